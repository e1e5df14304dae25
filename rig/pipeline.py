"""From recorded sequences to a calibrated rig: the path a user's data takes.

``calibrate_rig`` = :func:`rig.io.sequences.detect_stereo_sequence` (parallel detection pass,
cache, view selection) → :func:`calibration.calibrate_stereo` (two-stage calibration of each
camera, then the joint refinement) → a :class:`rig.stereo.rig.StereoRig` with its
uncertainty and provenance, and the vertical disparity of the rectified corners.
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration import (
    CalibrationError,
    StereoCalibrationResult,
    calibrate_camera,
    calibrate_stereo,
    rotation_from_rvec,
    rvec_from_rotation,
)
from rig.errors import DegenerateRigError, RigCalibrationError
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
    warnings : list of str
        What looks wrong with a rig that is still valid (also in ``rig.meta["warnings"]``).
    """

    rig: StereoRig
    stereo: StereoCalibrationResult
    detections: StereoDetections
    vertical_disparity: dict
    timings: dict
    warnings: list = field(default_factory=list)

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
        ] + [f"WARNING: {w}" for w in self.warnings])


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


#: A baseline shorter than this many σ of T is noise, not a baseline.
BASELINE_SIGMAS = 5.0
#: ... or shorter than this fraction of the median distance of the boards (1 mm at 1 m).
MIN_BASELINE_RATIO = 1e-3


def check_baseline(stereo: StereoCalibrationResult, inputs: tuple[str, str | None]) -> None:
    """Refuse a rig whose baseline cannot resolve depth.

    The same sequence given as left and right calibrates to a baseline of ~1e-14 m that
    triangulates everything to (0, 0, 0) with σ = 0; any baseline within a few σ of zero,
    or a tiny fraction of the distance to the boards, is as useless.

    Parameters
    ----------
    stereo : StereoCalibrationResult
        Its ``T`` (board units, metres), ``std["T"]`` and ``tvecs`` (boards in the left frame).
    inputs : (str, str or None)
        The left and right inputs as given, for the message.

    Raises
    ------
    DegenerateRigError
        Naming the baseline, its resolvable limit and what to check.
    """
    baseline = float(np.linalg.norm(stereo.T))
    sigma_T = float(np.linalg.norm(stereo.std["T"]))
    distance = float(np.median(np.linalg.norm(stereo.tvecs, axis=1)))
    limit = max(BASELINE_SIGMAS * sigma_T, MIN_BASELINE_RATIO * distance)
    if baseline >= limit:
        return
    same = inputs[1] is not None and Path(inputs[0]).resolve() == Path(inputs[1]).resolve()
    hint = ("--left and --right name the same input: give each camera's own recording" if same
            else "check that --left and --right are two different cameras' recordings (not "
            "one sequence, or a copy of it, given twice) and that the cameras were apart")
    raise DegenerateRigError(
        f"the calibrated baseline {baseline:.3g} m is not resolvable (below {limit:.3g} m: "
        f"{BASELINE_SIGMAS:g}σ of T = {BASELINE_SIGMAS * sigma_T:.3g} m, or "
        f"{MIN_BASELINE_RATIO:g} of the boards' median distance {distance:.3g} m); {hint}; "
        "nothing was written")


def rig_warnings(stereo: StereoCalibrationResult) -> list[str]:
    """What looks wrong with a valid rig: for now, left and right cameras swapped.

    The right camera's centre in the left frame is ``C = -Rᵀ T``; for a side-by-side rig it
    lies to the right (C_x > 0).  C_x < 0, with x its larger component (not a vertical
    rig), means the inputs are most likely swapped.
    """
    C = -stereo.R.T @ stereo.T
    out = []
    if C[0] < 0 and abs(C[0]) > abs(C[1]):
        out.append(
            f"the cameras look swapped: the right camera's centre is {abs(C[0]):.4g} m to the "
            "LEFT of the left camera (T_x > 0); if so, exchange --left and --right and "
            "calibrate again")
    return out


def stereo_inconsistency(views, image_size_left, image_size_right=None,
                         model: str = "mao2004") -> np.ndarray:
    """How far each view's right corners lie from where its left view puts them (px RMS).

    Each camera is calibrated alone; each view v then gives a relative pose
    ``T_right_left = T_right_board,v · T_left_board,v⁻¹``; their element-wise median (of
    the rotation vectors and translations) is a robust estimate of the rig, and a view
    whose board was mis-detected in one image (a partly decoded frame, a wrong board)
    puts its right corners far from the detected ones.

    Parameters
    ----------
    views : list of StereoView
        Object points (board frame, metres) and left/right pixels of each view.
    image_size_left, image_size_right : (int, int)
        Pixels; the right defaults to the left.
    model : {"mao2004", "zhang2000"}

    Returns
    -------
    rms : ndarray, shape (V,)
        Pixels, per view; NaN for all views when a single-camera calibration fails too.
    """
    objs = [v.object_points for v in views]
    try:
        ml = calibrate_camera(objs, [v.left for v in views], image_size_left, model=model)
        mr = calibrate_camera(objs, [v.right for v in views],
                              image_size_right or image_size_left, model=model)
    except CalibrationError:
        return np.full(len(views), np.nan)
    R_l = rotation_from_rvec(ml.rvecs)  # (V, 3, 3) of T_left_board
    R_r = rotation_from_rvec(mr.rvecs)
    R_rl = R_r @ R_l.transpose(0, 2, 1)  # (V, 3, 3) T_right_left per view
    t_rl = mr.tvecs - np.einsum("vij,vj->vi", R_rl, ml.tvecs)
    R_med = rotation_from_rvec(np.median(rvec_from_rotation(R_rl), axis=0))
    t_med = np.median(t_rl, axis=0)
    rms = np.empty(len(views))
    for k, v in enumerate(views):
        X_left = v.object_points @ R_l[k].T + ml.tvecs[k]
        uv = mr.camera.project(X_left @ R_med.T + t_med)
        rms[k] = np.sqrt(np.mean(np.sum((uv - v.right) ** 2, axis=1)))
    return rms


def _calibration_failure(exc: CalibrationError, det: StereoDetections, model: str
                         ) -> RigCalibrationError:
    """The error of a failed stereo calibration, naming the frames most likely to blame."""
    views = det.views
    rms = stereo_inconsistency(views, det.image_size_left, det.image_size_right, model)
    order = [int(k) for k in np.argsort(-np.nan_to_num(rms, nan=-1.0))[:3]
             if np.isfinite(rms[k])]
    # a frame stands out when it is far (5×) beyond the typical view and beyond noise
    stand_out = [k for k in order if rms[k] > max(5 * np.nanmedian(rms), 2.0)]
    order = stand_out or order
    if exc.view is not None and exc.view not in order:
        order = [exc.view] + order[:2]
    if not order:
        return RigCalibrationError(f"the calibration failed: {exc}")
    lead = "" if stand_out or exc.view is not None else "none stands out; the worst: "
    worst = lead + ", ".join(
        f"#{views[k].frame} ({views[k].names[0]}" + (
            f": right corners {rms[k]:.1f} px from where its left view puts them)"
            if np.isfinite(rms[k]) else ")")
        for k in order)
    return RigCalibrationError(
        f"the calibration failed: {exc}; the frames most likely to blame: {worst}; look at "
        "them (a partly decoded frame, another board in view) and calibrate without them",
        frames=[views[k].frame for k in order])


def calibrate_rig(left, right=None, board="chessboard:9x6:0.025", *, side_by_side=False,
                  model: str = "mao2004", max_views: int = 40, out_dir=None,
                  progress: bool = True, loss: str = "linear",
                  workers: int | None = None) -> RigCalibration:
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

    Returns
    -------
    RigCalibration
    """
    t0 = time.perf_counter()
    det = detect_stereo_sequence(left, right, board, side_by_side=side_by_side,
                                 out_dir=out_dir, max_views=max_views, progress=progress,
                                 workers=workers)
    t1 = time.perf_counter()
    if det.image_size_left != det.image_size_right:
        size_r = det.image_size_right
    else:
        size_r = None
    try:
        stereo = calibrate_stereo([v.object_points for v in det.views],
                                  [v.left for v in det.views], [v.right for v in det.views],
                                  det.image_size_left, model=model, right_image_size=size_r,
                                  loss=loss)
    except CalibrationError as exc:
        raise _calibration_failure(exc, det, model) from exc
    t2 = time.perf_counter()
    check_baseline(stereo, (str(left), None if right is None else str(right)))
    warnings = rig_warnings(stereo)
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
    if warnings:
        meta["warnings"] = warnings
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
                           "rectification": t3 - t2}, warnings)


def write_rig_outputs(rig: StereoRig, outputs, camera_info_dir=None) -> list[Path]:
    """Write the rig in every requested format (chosen by extension), atomically."""
    from rig.io.rigfiles import save_camera_info, save_rig

    written = []
    for out in outputs:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        written.append(save_rig(rig, out))
    if camera_info_dir:
        Path(camera_info_dir).mkdir(parents=True, exist_ok=True)
        written.extend(save_camera_info(rig, camera_info_dir))
    return written
