"""``rig calibrate``'s report and frame options: ``--report DIR`` / ``--no-report``
(:mod:`rig.report`), ``--exclude FRAME,…`` and ``--skip-odd-sizes``
(:class:`rig.io.sizes.LeftOut`)."""

from __future__ import annotations

import sys

__all__ = ["add_report_options", "left_out", "report_folder", "write_report"]


def add_report_options(parser) -> None:
    """The four options (read back by :func:`report_folder` and :func:`left_out`)."""
    parser.add_argument("--report", metavar="DIR",
                        help="write the report folder (per-view errors, residuals, coverage "
                        "verdict, previews, index.html) in DIR (default: report/ beside the "
                        "first --out)")
    parser.add_argument("--no-report", action="store_true",
                        help="write no report folder (default: one is written)")
    parser.add_argument("--exclude", metavar="FRAME,…",
                        help="leave out these frames (pairs): numbers from 0 (the index into the "
                        "sorted inputs, as the summary, the drops list, the report's per-view "
                        "chart and the recording's frame timeline number them) or file names "
                        "(default: none)")
    parser.add_argument("--skip-odd-sizes", action="store_true",
                        help="leave out (and list) the images of another size than most, "
                        "instead of refusing the set (default: refuse it)")


def report_folder(args, first_out):
    """The report directory of the run (None with ``--no-report``), checked before any
    work."""
    from rig.report.write import report_dir

    return report_dir(args.report, args.no_report, first_out)


def left_out(args):
    """``--exclude`` and ``--skip-odd-sizes`` as a :class:`rig.io.sizes.LeftOut`."""
    from rig.io.sizes import LeftOut

    tokens = tuple(t.strip() for t in (args.exclude or "").split(",") if t.strip())
    return LeftOut(tokens, bool(args.skip_odd_sizes))


def write_report(calibration, directory, output_set) -> None:
    """Add the report of ``calibration`` to the run's set (nothing when ``directory`` is
    None); its verdicts are printed."""
    if directory is None:
        return
    from rig.report.write import write_report as write

    doc = write(calibration, directory, output_set, calibration.summary())
    for cam, v in doc["coverage"].items():
        print(f"coverage {cam}: {v['verdict']}", file=sys.stdout)
