"""What is checked of a calibrated rig: a baseline that resolves depth, warnings of a rig that
is valid but looks wrong, and the frames to blame when the calibration fails."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calibration import (
    CalibrationError,
    StereoCalibrationResult,
    calibrate_camera,
    rotation_from_rvec,
    rvec_from_rotation,
)
from rig.detection.results import StereoDetections
from rig.errors import DegenerateRigError, RigCalibrationError

__all__ = ["calibration_failure", "check_baseline", "rig_warnings", "stereo_inconsistency"]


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


#: A board pattern larger than this (m) is taken for a size given in millimetres.
BOARD_PLAUSIBLE_M = 2.0
#: A rig whose rms is this many times its cameras' own (and above ``OUT_OF_TIME_PX``) was
#: given pairs whose two views do not show one board pose: one instant of a moving board.
OUT_OF_TIME_RATIO = 5.0
OUT_OF_TIME_PX = 0.5


def rig_warnings(stereo: StereoCalibrationResult, board=None) -> list[str]:
    """What looks wrong with a valid rig: left and right cameras swapped, a board size that
    was most likely given in millimetres, pairs whose two views are not one instant.

    The right camera's centre in the left frame is ``C = -Rᵀ T``; for a side-by-side rig it
    lies to the right (C_x > 0).  C_x < 0, with x its larger component (not a vertical
    rig), means the inputs are most likely swapped.  A pattern wider than
    :data:`BOARD_PLAUSIBLE_M` scales T (and the baseline) by the same mistake.
    """
    C = -stereo.R.T @ stereo.T
    out = []
    mono = max(stereo.mono_left.rms, stereo.mono_right.rms)
    if stereo.rms > max(OUT_OF_TIME_RATIO * mono, OUT_OF_TIME_PX):
        # each camera alone fits its own pose per view, so timing cannot show there
        out.append(
            f"the rig's rms ({stereo.rms:.3g} px) is {stereo.rms / max(mono, 1e-12):.0f}× "
            f"its cameras' own ({mono:.3g} px): the two views of a pair do not show one "
            "board pose (cameras not triggered together while the board moved, or frames "
            "paired wrongly); for free-running cameras give --sync auto")
    if board is not None:
        x0, x1, y0, y1 = board.pattern_extent()
        if max(x1 - x0, y1 - y0) > BOARD_PLAUSIBLE_M:
            out.append(
                f"the board {board.spec} is {max(x1 - x0, y1 - y0):.4g} m across: sizes are "
                "in metres (a 35 mm square is 0.035); if they were given in millimetres, T "
                f"and the baseline ({np.linalg.norm(stereo.T):.4g} m) are 1000× too large: "
                "calibrate again with the size in metres")
    if C[0] < 0 and abs(C[0]) > abs(C[1]):
        out.append(
            f"the cameras look swapped: the right camera's centre is {abs(C[0]):.4g} m to the "
            "LEFT of the left camera (T_x > 0); if so, exchange --left and --right and "
            "calibrate again")
    return out


def stereo_inconsistency(views, image_size_left, image_size_right=None,
                         model: str = "mao2004", lens: str = "k1k2p1p2") -> np.ndarray:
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
    lens : str
        One of :data:`calibration.camera.LENSES`.

    Returns
    -------
    rms : ndarray, shape (V,)
        Pixels, per view; NaN for all views when a single-camera calibration fails too.
    """
    objs = [v.object_points for v in views]
    try:
        ml = calibrate_camera(objs, [v.left for v in views], image_size_left, model=model,
                              lens=lens)
        mr = calibrate_camera(objs, [v.right for v in views],
                              image_size_right or image_size_left, model=model, lens=lens)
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


def calibration_failure(exc: CalibrationError, det: StereoDetections, model: str,
                         lens: str = "k1k2p1p2") -> RigCalibrationError:
    """The error of a failed stereo calibration, naming the frames most likely to blame
    (or the assumed frame rates of streams put in time, the likelier cause)."""
    assumed = [f"{side}: {det.sync[f'stamps_{side}']}" for side in ("left", "right")
               if "assumed" in str((det.sync or {}).get(f"stamps_{side}", ""))]
    if assumed and det.sync.get("mode") != "stamps":
        return RigCalibrationError(  # a rate assumed wrong puts the streams out of time
            f"the calibration failed: {exc}; the frames were put in time by stamps that were "
            f"assumed ({'; '.join(assumed)}): give each camera's frame rate (--fps, "
            "--fps-right) or inputs with stamps (an EuRoC data.csv, stamps in the file names, "
            "videos)")
    views = det.views
    rms = stereo_inconsistency(views, det.image_size_left, det.image_size_right, model, lens)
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
