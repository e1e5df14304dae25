"""The application around :mod:`calibration` and :mod:`guidance`: recorded sequences, target
detection, the stereo rig and triangulation, files, synthetic rigs, rerun logging, the
pipeline and the ``rig`` command line.

Imports are lazy so that ``import rig`` stays cheap (the CLI starts fast)."""

from __future__ import annotations

_EXPORTS = {
    "StereoRig": "stereo.rig", "Triangulation": "stereo.triangulate",
    "Rectification": "stereo.rectify", "VerticalDisparity": "stereo.rectify",
    "load_rig": "io.rigfiles", "save_rig": "io.rigfiles", "save_camera_info": "io.camera_info",
    "load_camera_info": "io.camera_info", "RigFileError": "io.rigfiles",
    "parse_board": "targets.boards", "detect": "targets",
    "detect_stereo_sequence": "io.sequences", "SequenceError": "io.sequences",
    "make_stereo_sequence": "synth.render", "render_board": "synth.render",
    "calibrate_rig": "pipeline", "RigCalibration": "pipeline", "Recording": "viz.recording",
    "read_recording": "viz.readback", "run_demo": "demo",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'rig' has no attribute {name!r}")
