"""The application around :mod:`calibration` and :mod:`guidance`: recorded sequences, target
detection, the stereo rig and triangulation, files, synthetic rigs, rerun logging, the
pipeline and the ``rig`` command line.

Imports are lazy so that ``import rig`` stays cheap (the CLI starts fast)."""

from __future__ import annotations

_EXPORTS = {
    "StereoRig": "stereo_rig", "Triangulation": "stereo_rig", "Rectification": "stereo_rig",
    "load_rig": "files", "save_rig": "files", "save_camera_info": "files",
    "load_camera_info": "files", "RigFileError": "files",
    "parse_board": "boards", "detect": "detect", "detect_stereo_sequence": "sequences",
    "SequenceError": "sequences", "make_stereo_sequence": "synth", "render_board": "synth",
    "calibrate_rig": "pipeline", "RigCalibration": "pipeline", "Recording": "recording",
    "read_recording": "recording", "run_demo": "demo",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'rig' has no attribute {name!r}")
