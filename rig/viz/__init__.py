"""rerun recordings: the writer, what each stage logs, viewers, readback."""
