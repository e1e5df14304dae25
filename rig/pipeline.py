"""From recorded sequences to a calibrated rig: the path a user's data takes.

``calibrate_rig`` = :func:`rig.io.sequences.detect_stereo_sequence` (parallel detection pass,
cache, view selection) → :func:`calibration.calibrate_stereo` (two-stage calibration of each
camera, then the joint refinement) → a :class:`rig.stereo.rig.StereoRig` with its
uncertainty and provenance, and the vertical disparity of the rectified corners.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration import StereoCalibrationResult, calibrate_stereo
from rig.errors import OutputPathError
from rig.io.atomic import OutputSet
from rig.io.sequences import StereoDetections, detect_stereo_sequence
from rig.stereo.rig import StereoRig


@dataclass
class RigCalibration:
    """A calibrated rig and how it was obtained.

    Attributes
    ----------
    rig : StereoRig
        With ``meta`` (model, inputs, board, frames used, date, command line) and
        ``uncertainty`` (1σ of every parameter).
    stereo : StereoCalibrationResult
    detections : StereoDetections
    vertical_disparity : dict
        ``mean_abs``, ``max_abs``, ``rms`` (px) of the rectified corners of the kept views.
    timings : dict
        Seconds per stage.
    """

    rig: StereoRig
    stereo: StereoCalibrationResult
    detections: StereoDetections
    vertical_disparity: dict
    timings: dict

    def summary(self) -> str:
        s = self.stereo
        frames = self.detections.frames
        worst = np.argsort(s.per_view_rms.max(axis=1))[::-1][:3]
        vd = self.vertical_disparity
        return "\n".join([
            "detection: " + self.detections.summary(),
            s.summary(),
            "worst frames: " + ", ".join(
                f"#{frames[v]} ({s.per_view_rms[v, 0]:.3f}/{s.per_view_rms[v, 1]:.3f} px)"
                for v in worst),
            f"rectified corners: vertical disparity mean {vd['mean_abs']:.4f} px, "
            f"rms {vd['rms']:.4f}, max {vd['max_abs']:.4f}",
            "timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items()),
        ])


def uncertainty_dict(stereo: StereoCalibrationResult) -> dict:
    """1σ of every parameter of a stereo calibration, JSON-friendly."""
    return {
        "std": {k: (np.asarray(v).tolist() if np.ndim(v) else float(v))
                for k, v in stereo.std.items()},
        "covariance_names": list(stereo.covariance_names),
        "covariance": np.asarray(stereo.covariance).tolist(),
        "sigma_px": stereo.sigma,
        "rms_px": {"left": stereo.rms_left, "right": stereo.rms_right, "both": stereo.rms},
        "epipolar_px": stereo.epipolar,
    }


def calibrate_rig(left, right=None, board="chessboard:9x6:0.025", *, side_by_side=False,
                  model: str = "mao2004", max_views: int = 40, out_dir=None,
                  progress: bool = True, loss: str = "linear",
                  workers: int | None = None, cache: bool = True) -> RigCalibration:
    """Calibrate a stereo rig from two recorded sequences (or one side-by-side video).

    Parameters
    ----------
    left, right
        Image folders, globs or video files (see :func:`rig.io.sequences.open_stereo`).
    board : str or Board
        ``chessboard:COLSxROWS:SQUARE`` etc. (see :func:`rig.targets.boards.parse_board`).
    model : {"mao2004", "zhang2000"}
    max_views : int
        Cap on the views kept for calibration (diverse subset).
    out_dir : path, optional
        Where the detection cache lives.
    cache : bool
        Read and write the detection cache (default true).

    Returns
    -------
    RigCalibration
    """
    t0 = time.perf_counter()
    det = detect_stereo_sequence(left, right, board, side_by_side=side_by_side,
                                 out_dir=out_dir, cache=cache, max_views=max_views,
                                 progress=progress, workers=workers)
    t1 = time.perf_counter()
    if det.image_size_left != det.image_size_right:
        size_r = det.image_size_right
    else:
        size_r = None
    stereo = calibrate_stereo([v.object_points for v in det.views],
                              [v.left for v in det.views], [v.right for v in det.views],
                              det.image_size_left, model=model, right_image_size=size_r,
                              loss=loss)
    t2 = time.perf_counter()
    meta = {
        "model": model,
        "inputs": {"left": str(left), "right": None if right is None else str(right),
                   "side_by_side": bool(side_by_side)},
        "board": det.board.spec,
        "frames_used": det.frames,
        "frames_rejected": [[int(f), r] for f, r in det.rejected],
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command_line": " ".join(sys.argv),
    }
    rig = StereoRig(stereo.left, stereo.right, stereo.R, stereo.T, meta=meta,
                    uncertainty=uncertainty_dict(stereo))
    rect = rig.rectify(maps=False)
    uv_l = np.concatenate([v.left for v in det.views])
    uv_r = np.concatenate([v.right for v in det.views])
    vd = rig.vertical_disparity(uv_l, uv_r, rect)
    t3 = time.perf_counter()
    return RigCalibration(rig, stereo, det,
                          {"mean_abs": vd.mean_abs, "max_abs": vd.max_abs, "rms": vd.rms},
                          {"detection": t1 - t0, "calibration": t2 - t1,
                           "rectification": t3 - t2})


def rig_output_paths(outputs, camera_info_dir=None) -> list[Path]:
    """Every file that :func:`write_rig_outputs` will write, checked before any work.

    Parameters
    ----------
    outputs : list of path
        Rig files (``.yaml``/``.yml``/``.xml`` OpenCV, ``.json`` project format).
    camera_info_dir : path, optional
        Directory of the ROS camera_info ``left.yaml``/``right.yaml``.

    Returns
    -------
    paths : list of pathlib.Path
        The rig files, then the two camera_info files.

    Raises
    ------
    OutputPathError
        A wrong extension, an unwritable path, a ``camera_info_dir`` that is a file, or one
        file given twice (named).
    """
    from rig.io.atomic import check_output_dir, check_output_file
    from rig.io.rigfiles import JSON_SUFFIXES, OPENCV_SUFFIXES

    paths = [check_output_file(out, "--out", OPENCV_SUFFIXES + JSON_SUFFIXES)
             for out in outputs]
    if camera_info_dir is not None:
        directory = check_output_dir(camera_info_dir, "--camera-info")
        paths += [directory / "left.yaml", directory / "right.yaml"]
    seen: dict[Path, Path] = {}
    for p in paths:
        key = p.absolute()
        if key in seen:
            raise OutputPathError(f"{p} would be written twice in one run; give each output "
                                  "its own path")
        seen[key] = p
    return paths


def write_rig_outputs(rig: StereoRig, outputs, camera_info_dir=None,
                      output_set: OutputSet | None = None) -> list[Path]:
    """Write the rig in every requested format (chosen by extension), as one set.

    Every file is written to a temporary first; only when all are complete are they renamed
    onto their destinations (:class:`rig.io.atomic.OutputSet`), so that a failure replaces
    none of them.

    Parameters
    ----------
    rig : StereoRig
    outputs : list of path
        See :func:`rig_output_paths` (checked here too).
    camera_info_dir : path, optional
        Also ROS camera_info ``left.yaml``/``right.yaml`` in this directory (created).
    output_set : OutputSet, optional
        Add the files to this set (its owner commits them, with its other files); default:
        a set of their own, committed before returning.

    Returns
    -------
    paths : list of pathlib.Path
    """
    from rig.io.rigfiles import save_camera_info, save_rig

    paths = rig_output_paths(outputs, camera_info_dir)
    n_rig = len(outputs)
    with contextlib.ExitStack() as stack:
        outs = output_set if output_set is not None else stack.enter_context(OutputSet())
        for p in paths[:n_rig]:
            save_rig(rig, outs.path(p, make_parents=True))
        if camera_info_dir is not None:
            # A trailing separator: a directory, even before it exists.
            save_camera_info(rig, os.path.join(camera_info_dir, ""), output_set=outs)
    return paths
