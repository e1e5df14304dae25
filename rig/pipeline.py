"""From recorded sequences to a calibrated rig: the path a user's data takes.

``calibrate_rig`` = :func:`rig.io.sequences.detect_stereo_sequence` (parallel detection pass,
cache, view selection) → :func:`calibration.calibrate_stereo` (two-stage calibration of each
camera, then the joint refinement) → a :class:`rig.stereo.rig.StereoRig` with its
uncertainty and provenance, and the vertical disparity of the rectified corners.

Free-running cameras and bags go through :func:`detect_synchronized` instead of the first
step: each camera's stream is detected alone with its stamps and the two are paired at
common instants (:mod:`rig.stereo.sync`).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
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
from rig.errors import (
    DegenerateRigError,
    RigCalibrationError,
    SequenceError,
    TooFewPairsError,
    quote,
)
from rig.io.atomic import OutputSet
from rig.io.prescreen import prescreen_stride
from rig.io.sequences import (
    StereoDetections,
    StereoView,
    cache_file,
    detect_stereo_sequence,
    open_stereo,
    select_views,
    selection_features,
    view_coverage,
)
from rig.io.streams import (
    NAME_STAMP_SOURCE,
    CameraFrames,
    CameraStream,
    bag_frames,
    camera_frames,
    detect_stream,
    stamp_kind,
    subset_frames,
)
from rig.lens_auto import AUTO, auto_lens
from rig.stereo.rig import StereoRig
from rig.stereo.sync import (
    SyncError,
    Track,
    board_poses,
    body_velocities,
    estimate_offset,
    frame_period,
    pair_at_instants,
)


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
    lens_selection : LensSelection, optional
        ``--lens auto``'s table (:mod:`rig.lens_auto`; also in ``rig.meta["lens_selection"]``).
    """

    rig: StereoRig
    stereo: StereoCalibrationResult
    detections: StereoDetections
    vertical_disparity: dict
    timings: dict
    warnings: list = field(default_factory=list)
    lens_selection: object = None

    def summary(self) -> str:
        s = self.stereo
        views = self.detections.views
        worst = np.argsort(s.per_view_rms.max(axis=1))[::-1][:3]
        vd = self.vertical_disparity
        selection = [] if self.lens_selection is None else [self.lens_selection.table()]
        return "\n".join(["detection: " + self.detections.summary()] + selection + [
            s.summary(views=False),
            "worst frames (rms left/right px): " + ", ".join(
                f"#{views[v].frame} {views[v].names[0]} "
                f"({s.per_view_rms[v, 0]:.3f}/{s.per_view_rms[v, 1]:.3f})" for v in worst),
            f"rectified corners: vertical disparity mean {vd['mean_abs']:.4f} px, "
            f"rms {vd['rms']:.4f}, max {vd['max_abs']:.4f}",
            "timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items()),
        ] + rejection_lines(self.rig.meta["loss"], self.rig.meta["corners_rejected"])
            + [f"WARNING: {w}" for w in self.warnings])


#: The default loss of ``rig calibrate`` and its inlier scale (px), chosen by measurement
#: (README, "Robust by default"): Huber at 1 px matches the linear loss on clean corners
#: (it is quadratic there) and bounds the pull of a mis-detected one; the rejection
#: threshold of :func:`calibration.calibrate_camera` is then max(5 σ_robust, 3 px).
DEFAULT_LOSS = "huber"
DEFAULT_F_SCALE = 1.0


def loss_meta(loss: str, f_scale: float) -> dict:
    """``{"loss", "f_scale_px", "robust", "text"}`` of a calibration, for files and output."""
    robust = loss != "linear"
    default = (loss, f_scale) == (DEFAULT_LOSS, DEFAULT_F_SCALE)
    text = (f"loss {loss} (f_scale {f_scale:g} px{', the default' if default else ''}; "
            "outlier corners rejected, --loss linear turns it off)" if robust
            else "loss linear (no outlier rejection)")
    return {"loss": loss, "f_scale_px": float(f_scale), "robust": robust, "text": text}


def rejected_corner_list(views, result, camera: str, names) -> list[dict]:
    """The corners a robust calibration rejected, by frame and corner id.

    Parameters
    ----------
    views : list
        The calibrated views, each with ``frame`` and ``ids`` (board corner ids), in the
        order of ``result``'s views.
    result : CalibrationResult
        Its ``rejected`` (view index, index in the view, residual px).
    camera : str
        ``"left"``, ``"right"`` or the one camera's name.
    names : list of str
        The frame names (files) of ``views``.

    Returns
    -------
    list of dict
        ``{"camera", "frame", "name", "corner", "residual_px"}``, worst first.
    """
    out = [{"camera": camera, "frame": int(views[r.view].frame), "name": str(names[r.view]),
            "corner": int(views[r.view].ids[r.index]), "residual_px": float(r.residual)}
           for r in result.rejected]
    return sorted(out, key=lambda d: -d["residual_px"])


def rejection_lines(loss: dict, rejected: list[dict], limit: int = 20) -> list[str]:
    """The report's lines on the loss and the rejected corners (at most ``limit`` listed)."""
    lines = [f"{loss['text']}: {len(rejected)} corners rejected"]
    lines += [f"  rejected {d['camera']} frame {d['frame']} corner {d['corner']}: "
              f"{d['residual_px']:.2f} px ({d['name']})" for d in rejected[:limit]]
    if len(rejected) > limit:
        lines.append(f"  ... and {len(rejected) - limit} more (all in the JSON file's meta)")
    return lines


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


def baseline_std(stereo: StereoCalibrationResult) -> float:
    """1σ of the baseline ``|T|`` (metres), to first order from the covariance of T.

    ``σ² = uᵀ Σ_T u`` with ``u = T / |T|`` (the gradient of ``|T|``).
    """
    names = list(stereo.covariance_names)
    idx = [names.index(f"T.{a}") for a in "xyz"]
    cov_T = np.asarray(stereo.covariance)[np.ix_(idx, idx)]
    u = np.asarray(stereo.T, float).reshape(3)
    u = u / np.linalg.norm(u)
    return float(np.sqrt(u @ cov_T @ u))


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
                f"and the baseline ({np.linalg.norm(stereo.T):.4g}) are 1000× too large: "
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


def _calibration_failure(exc: CalibrationError, det: StereoDetections, model: str,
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


SYNC_CONVENTION = "right = left + offset (the right frame stamped t shows the left's t - offset)"


def parse_sync(text: str) -> tuple[str, float]:
    """``auto | none | stamps | frames:N | seconds:S`` to ``(mode, value)``.

    Raises
    ------
    SequenceError
        Anything else (the message lists the forms).
    """
    t = str(text).strip().lower()
    if t in ("auto", "none", "stamps"):
        return t, 0.0
    mode, _, val = t.partition(":")
    try:
        # within a million frames or seconds; float() also reads '1_000' and '١٢'
        if (mode in ("frames", "seconds") and "_" not in val and val.isascii()
                and abs(float(val)) <= 1e6):
            return mode, float(val)
    except ValueError:
        pass
    raise SequenceError(f"--sync {quote(text)}: use auto, none, stamps, frames:N or seconds:S "
                        "(N, S may be fractional and negative, within ±1e6, no underscores; "
                        "right = left + offset)")


def _track(stream: CameraStream) -> Track:
    found = [d.found for d in stream.detections]
    return Track(np.asarray(stream.frames.times, float),
                 [d.ids if ok else np.zeros(0, np.int64)
                  for d, ok in zip(stream.detections, found, strict=True)],
                 [d.corners if ok else np.zeros((0, 2))
                  for d, ok in zip(stream.detections, found, strict=True)])


def _board_velocities(stream: CameraStream, track: Track, board, side: str,
                      n_views: int = 20):
    """A first calibration of one camera (≤ n_views evenly spread frames), then PnP in
    every frame and the board's body-frame velocities (:func:`rig.stereo.sync.body_velocities`)."""
    obj_all = board.object_points()
    found = np.nonzero(track.found())[0]
    if len(found) < 3:
        raise SyncError(f"the board was found in only {len(found)} {side} frames; "
                        "cannot estimate the time offset")
    pick = found[np.unique(np.linspace(0, len(found) - 1, min(n_views, len(found))).astype(int))]
    first = calibrate_camera([obj_all[track.ids[k]] for k in pick],
                             [track.corners[k] for k in pick], stream.image_size)
    rv, tv = board_poses(first.camera, [obj_all[i] for i in track.ids], track.corners)
    x0, x1, y0, y1 = board.extent()
    return body_velocities(track.times, rv, tv, float(np.hypot(x1 - x0, y1 - y0)))


def nearest_stamps(t_left: np.ndarray, t_right: np.ndarray, tolerance: float) -> dict:
    """``{left frame: right frame}`` of the nearest right stamp within ``tolerance``.

    Parameters
    ----------
    t_left : array, shape (N,)
    t_right : array, shape (M,), M ≥ 1
        Stamps (s) on a common clock.
    tolerance : float
        Largest stamp difference (s).
    """
    t_right = np.asarray(t_right, float)
    partner = {}
    for k, t in enumerate(np.asarray(t_left, float)):
        j = int(np.argmin(np.abs(t_right - t)))
        if abs(t_right[j] - t) <= tolerance:
            partner[k] = j
    return partner


def _nearest_stamp_pairs(left: Track, right: Track, tolerance: float):
    """Pairs by nearest stamp within ``tolerance`` (s): ``(pairs, dropped, partner)``,
    ``partner[left frame] = right frame``."""
    pairs, dropped, used = [], [], nearest_stamps(left.times, right.times, tolerance)
    for k in range(len(left.times)):
        if k not in used:
            dropped.append((k, f"no right frame within {tolerance * 1e3:.1f} ms"))
            continue
        j = used[k]
        if not (len(left.ids[k]) and len(right.ids[j])):
            side = "left" if not len(left.ids[k]) else "right"
            dropped.append((k, f"{side}: no board"))
            continue
        ids, il, ir = np.intersect1d(left.ids[k], right.ids[j], assume_unique=True,
                                     return_indices=True)
        if len(ids) < 4:
            dropped.append((k, f"only {len(ids)} corners seen in both views"))
            continue
        pairs.append((k, ids, left.corners[k][il], right.corners[j][ir]))
    return pairs, dropped, used


def detect_synchronized(left, right, board, sync: str = "auto", *, fps=None,
                        tolerance: float | None = None, max_views: int = 40,
                        progress: bool = True, workers: int | None = None,
                        min_pairs: int = 3, out_dir=None, cache: bool = True,
                        cache_path=None) -> StereoDetections:
    """Detect each camera's stream alone, put them in time, and pair them at common instants.

    Parameters
    ----------
    left, right
        Image folders, globs or videos (each with its own stamps, see :mod:`rig.io.streams`),
        or :class:`rig.io.streams.CameraFrames` (e.g. :func:`rig.io.streams.bag_frames`).
    board : str or Board
    sync : str
        ``auto`` (offset from the board's motion, :func:`rig.stereo.sync.estimate_offset`),
        ``frames:N`` (N left frame periods), ``seconds:S``, or ``stamps`` (the stamps are
        already common: nearest stamp within ``tolerance``, no interpolation).  With an
        offset, the right corners are interpolated at the left frames' instants
        (:func:`rig.stereo.sync.pair_at_instants`).
    fps : (float, float), optional
        Frame rates of stamp-less image folders.
    tolerance : float, optional
        ``stamps`` only: largest stamp difference (s), default half a left frame.
    max_views, progress, workers, min_pairs, out_dir, cache, cache_path
        As :func:`rig.io.sequences.detect_stereo_sequence`; the cache holds each camera's
        frames alone (as the one-camera pass's), so a second run detects nothing again.

    Returns
    -------
    StereoDetections
        ``views[i].frame`` is the left frame index; ``sync`` holds the mode, the offset
        (s and left frames) with its 1σ, the convention, the frame rates and the stamps' source.
    """
    from rig.targets.boards import parse_board

    mode, value = parse_sync(sync)
    if tolerance is not None and not (np.isfinite(tolerance) and tolerance > 0):
        raise SequenceError(f"the sync tolerance (--sync-tolerance) must be a finite number "
                            f"of seconds above 0, got {float(tolerance):.3g}")
    board = parse_board(board)
    fps_l, fps_r = fps if fps else (None, None)
    cache_path = cache_file(out_dir, cache, cache_path)
    streams = [detect_stream(spec if isinstance(spec, CameraFrames)
                             else camera_frames(spec, side, f), board, workers=workers,
                             progress=progress, side=side, cache_path=cache_path)
               for spec, side, f in ((left, "left", fps_l), (right, "right", fps_r))]
    tl, tr = (_track(st) for st in streams)
    period = tl.period
    info = {"mode": mode, "convention": SYNC_CONVENTION, "fps_left": 1.0 / period,
            "fps_right": 1.0 / tr.period, "stamps_left": streams[0].frames.stamp_source,
            "stamps_right": streams[1].frames.stamp_source}
    unpaired: list = []
    if mode == "stamps":
        tol = 0.5 * period if tolerance is None else tolerance
        pairs, dropped, used = _nearest_stamp_pairs(tl, tr, tol)
        partners = set(used.values())
        unpaired = [("right", j, streams[1].frames.names[j]) for j in range(len(tr.times))
                    if j not in partners]
        info["partner"] = {int(k): int(j) for k, j in used.items()}
        info.update(offset_s=0.0, std_s=0.0, tolerance_s=tol,
                    text=f"paired by nearest stamp within {tol * 1e3:.1f} ms")
    else:
        if mode == "auto":
            t_l, v_l = _board_velocities(streams[0], tl, board, "left")
            t_r, v_r = _board_velocities(streams[1], tr, board, "right")
            est = estimate_offset(t_l, v_l, t_r, v_r, period)
            offset, std, how = est.offset, est.std, "estimated from the board's motion"
        else:
            offset = value * period if mode == "frames" else value
            std, how = 0.0, "given"
        pairs, dropped = pair_at_instants(tl, tr, offset)
        info.update(offset_s=offset, std_s=std,
                    text=f"right = left {'+' if offset >= 0 else '-'} {abs(offset):.6f} s "
                         f"± {std:.6f} s "
                         f"({offset / period:+.3f} ± {std / period:.3f} left frames, {how}); "
                         "right corners interpolated at the left frames' instants")
    info["offset_frames"] = info["offset_s"] / period
    info["std_frames"] = info["std_s"] / period
    return _stereo_detections(streams, board, pairs, dropped, unpaired, info, max_views,
                              min_pairs, cache_path)


def _stereo_detections(streams, board, pairs, dropped, unpaired, info, max_views,
                       min_pairs, cache_path=None) -> StereoDetections:
    """Pairs into :class:`StereoDetections` (view selection as the stereo pass)."""
    sl, sr = streams
    rejected = sorted(dropped + [(k, f"left: {d.reason}") for k, d in enumerate(sl.detections)
                                 if not d.found])
    if len(pairs) < min_pairs:
        raise TooFewPairsError(
            f"only {len(pairs)} usable pairs after synchronizing (need {min_pairs}); board in "
            f"{sum(d.found for d in sl.detections)} left and "
            f"{sum(d.found for d in sr.detections)} right frames; {info['text']}")
    obj_all = board.object_points()
    partner = info.pop("partner", None)

    def right_name(k: int) -> str:
        if partner is not None:
            return sr.frames.names[partner[k]]
        return f"right at {sl.frames.times[k] + info['offset_s']:.6f} s (interpolated)"

    views = [StereoView(k, ids, uv_l, uv_r, obj_all[ids], (sl.frames.names[k], right_name(k)))
             for k, ids, uv_l, uv_r in pairs]
    feats = np.array([np.concatenate([selection_features(board, v.ids, v.left, sl.image_size),
                                      selection_features(board, v.ids, v.right, sr.image_size)])
                      for v in views])
    keep = select_views(feats, max_views)
    return StereoDetections(
        board=board, views=[views[k] for k in keep], usable=[v.frame for v in views],
        rejected=rejected, unpaired=unpaired, coverage=view_coverage(feats[keep]),
        image_size_left=sl.image_size, image_size_right=sr.image_size,
        n_pairs=len(sl.detections), n_detected=sl.n_detected + sr.n_detected,
        cache_path=cache_path, sync=info)


def _detect(left, right, board, side_by_side, sync, bag, topics, common: dict,
            timing: dict) -> StereoDetections:
    """The detection pass of :func:`calibrate_rig`: by index, or in time (bags, ``sync``,
    stamped inputs whose frame i are not each other's, :func:`index_pairing_breaks`).

    Long because it is the one place that chooses the pairing: by default index, stamps
    for a bag or where the inputs' stamps break index pairing (refused, naming ``--sync
    auto``, when those stamps are no common instants: :func:`free_running_stamps`), and
    ``--prescreen`` on stamp pairs (:func:`sample_stamp_pairs`)."""
    from rig.targets.boards import parse_board

    board = parse_board(board)  # a bad spec is named before any input is opened
    note = None
    defaulted, given = sync is None, (left, right)
    if sync is None:  # the default: by index, unless the inputs' own stamps say otherwise
        sync = "none"
        if bag is None and not side_by_side and common.get("prescreen") is None:
            broken = index_pairing_breaks(left, right)
            if broken:  # its stamps were read once: the pass in time takes them as they are
                note, (left, right) = broken
                sync = "stamps"
    if bag is not None:
        if left is not None or right is not None or side_by_side or not topics \
                or len(topics) != 2:
            raise SequenceError("give a bag with two topics (--bag FILE --topics LEFT RIGHT), "
                                "or --left/--right, not both")
        left, right = (bag_frames(bag, t) for t in topics)
        sync = "stamps" if parse_sync(sync)[0] == "none" else sync
    if parse_sync(sync)[0] == "none":
        return detect_stereo_sequence(left, right, board, side_by_side=side_by_side, **common)
    if side_by_side:
        raise SequenceError(f"--sync {sync}: one side-by-side video holds both views at the "
                            "same instants; use --sync none")
    if defaulted and sync == "stamps":
        what = (f"the bag {bag} ({topics[0]}, {topics[1]})" if bag is not None
                else f"{given[0]} and {given[1]}")
        skew = free_running_stamps(left.times, right.times)
        if skew:
            raise SyncError(f"{what}: {skew}: free-running cameras? give --sync auto (the "
                            "offset from the board's motion, the right corners interpolated "
                            "at the left instants), or --sync stamps (--sync none) to pair them by "
                            "stamp (by index) anyway")
    prescreen = common.pop("prescreen", None)
    sampled = None
    if prescreen is not None:
        if parse_sync(sync)[0] != "stamps" or not all(
                isinstance(f, CameraFrames) and f.video is None for f in (left, right)):
            raise SequenceError(
                f"--prescreen samples frames by index; it cannot be combined with "
                f"--sync {sync} (streams put in time need every frame's corners)")
        left, right, timing, sampled = sample_stamp_pairs(left, right, prescreen.budget,
                                                          timing)
    det = detect_synchronized(left, right, board, sync, **timing, **common)
    if note:
        det.sync["text"] += f" ({note}; --sync none pairs by index)"
        det.sync["why"] = note
    if sampled:
        det.sync["text"] += f"; {sampled}"
        det.sync["prescreen"] = sampled
    return det


#: Pairs by nearest stamp are of one instant when their stamps differ by at most this many
#: left frame periods (median over the pairs); beyond, the cameras run free of each other.
MAX_STAMP_SKEW_PERIODS = 0.1


def free_running_stamps(t_left, t_right) -> str | None:
    """Why two streams' stamps are no common instants (None when they are).

    Each left frame is paired with the nearest right stamp within half a left period
    (:func:`nearest_stamps`); a hardware trigger, or one driver stamping both images, gives
    the pairs one stamp (a few ms of jitter at most), two free-running cameras (25 and
    30 fps, or one rate at another phase) stamps a fraction of a period apart: beyond
    ``MAX_STAMP_SKEW_PERIODS`` (median), nearest-stamp pairs are two instants of a moving
    board.

    Returns
    -------
    str or None
        E.g. ``"paired by nearest stamp, the left and right stamps differ by a median of
        6.7 ms (0.20 left frames; 30 and 25 fps)"``.
    """
    tl, tr = np.asarray(t_left, float), np.asarray(t_right, float)
    if len(tl) < 2 or len(tr) < 2:
        return None
    period = frame_period(tl)
    pairs = nearest_stamps(tl, tr, 0.5 * period)
    if not pairs:
        return None
    skew = float(np.median([abs(tr[j] - tl[k]) for k, j in pairs.items()]))
    if skew <= MAX_STAMP_SKEW_PERIODS * period:
        return None
    return (f"paired by nearest stamp, the left and right stamps differ by a median of "
            f"{skew * 1e3:.1f} ms ({skew / period:.2f} left frames; "
            f"{1 / period:.3g} and {1 / frame_period(tr):.3g} fps)")


def sample_stamp_pairs(left: CameraFrames, right: CameraFrames, budget: int, timing: dict):
    """``--prescreen`` for streams paired by stamp (a bag, stamped image folders): every
    ``stride``-th of the nearest-stamp pairs (:func:`rig.io.prescreen.prescreen_stride`),
    each stream cut to those frames before anything is decoded.

    Returns
    -------
    (CameraFrames, CameraFrames, dict, str)
        The two streams' sampled frames, ``timing`` with the full streams' tolerance (half
        a left period, unless given), and what was sampled.
    """
    period = frame_period(left.times)
    tol = timing.get("tolerance")
    tol = 0.5 * period if tol is None else tol
    pairs = nearest_stamps(left.times, right.times, tol)
    ks = sorted(pairs)
    stride = prescreen_stride(len(ks), budget)
    pick = ks[::stride]
    text = (f"--prescreen: {len(pick)} of the {len(ks)} stamp pairs sampled (one in "
            f"{stride}), frame numbers count the sampled frames")
    return (subset_frames(left, pick), subset_frames(right, sorted({pairs[k] for k in pick})),
            {**timing, "tolerance": tol}, text)


def index_pairing_breaks(left, right):
    """Why frame i of the left input is not frame i of the right one by their own stamps,
    when both carry stamps on one clock, with the frames read (None when they agree, or
    without such stamps).

    Image folders' stamps (an EuRoC ``data.csv`` or stamps in the file names) are read always;
    videos' container stamps only when their declared frame counts differ (reading them
    decodes the whole video).  The stamps count as one clock when nearest-stamp pairing
    within half a frame pairs at least half the frames: a dropped or an extra frame in one
    stream then breaks index pairing from there on (every later pair would be two instants);
    extra frames at the end of one stream do not (the index pass reports them unpaired).
    Frame i of each within half a frame of each other, but a median fraction of a frame
    apart (:func:`free_running_stamps`: free-running cameras at one rate), break it too.

    Parameters
    ----------
    left, right
        As :func:`calibrate_rig`.

    Returns
    -------
    (str, (CameraFrames, CameraFrames)) or None
        Why, e.g. ``"both inputs carry stamps (data.csv) and left frame 5 (…) is +50.0 ms
        from right frame 5 (…): 20 left and 19 right frames, paired by stamp"``, and the
        two cameras' frames and stamps (:func:`rig.io.streams.camera_frames`), so that the
        pass in time does not read a video's stamps again.
    """
    import cv2

    src = open_stereo(left, right)
    cams = (src.left, src.right)
    if all(c.kind == "video" for c in cams):
        counts = []
        for c in cams:
            cap = cv2.VideoCapture(str(c.video))
            counts.append(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
            cap.release()
        if counts[0] == counts[1] and counts[0] > 0:
            return None
    elif not all(c.kind == "images" for c in cams):
        return None
    frames = [camera_frames(spec, side) for spec, side in ((left, "left"), (right, "right"))]
    kinds = {stamp_kind(f.stamp_source) for f in frames}
    if not kinds <= {"data.csv", NAME_STAMP_SOURCE, "container"} or len(kinds) != 1:
        return None
    # the unit read from file names, once when both sides' are one
    source = "; ".join(dict.fromkeys(f.stamp_source for f in frames))
    tl, tr = (np.asarray(f.times, float) for f in frames)
    if len(tl) < 2 or len(tr) < 1:
        return None
    tol = 0.5 * frame_period(tl)
    n = min(len(tl), len(tr))
    off = np.nonzero(np.abs(tl[:n] - tr[:n]) > tol)[0]
    if not len(off):  # the longer stream's last frames are reported unpaired by index
        skew = free_running_stamps(tl, tr)  # one rate at another phase: refused by _detect
        return None if skew is None else (
            f"both inputs carry stamps ({source}); {skew}", tuple(frames))
    if len(nearest_stamps(tl, tr, tol)) < 0.5 * n:
        return None  # not one clock: index pairing stays (free-running: --sync auto)
    k = int(off[0])
    return (f"both inputs carry stamps ({source}) and left frame {k} "
            f"({frames[0].names[k]}) is {1e3 * (tr[k] - tl[k]):+.1f} ms from right frame {k} "
            f"({frames[1].names[k]}): {len(tl)} left and {len(tr)} right frames, "
            "paired by stamp"), tuple(frames)


def calibrate_rig(left, right=None, board="chessboard:9x6:0.025", *, side_by_side=False,
                  model: str = "mao2004", max_views: int = 40, out_dir=None,
                  progress: bool = True, loss: str = DEFAULT_LOSS,
                  f_scale: float = DEFAULT_F_SCALE, workers: int | None = None,
                  sync: str | None = None, fps=None,
                  sync_tolerance: float | None = None, bag=None,
                  topics=None, cache: bool = True, lens: str = "k1k2p1p2",
                  prescreen=None) -> RigCalibration:
    """Calibrate a stereo rig from two recorded sequences (or one side-by-side video).

    Parameters
    ----------
    left, right
        Image folders, globs or video files (see :func:`rig.io.sequences.open_stereo`).
    board : str or Board
        ``chessboard:COLSxROWS:SQUARE`` etc. (see :func:`rig.targets.boards.parse_board`).
    model : {"mao2004", "zhang2000"}
        The initialisation.
    lens : {"k1k2p1p2", "k1k2p1p2k3", "rational", "fisheye", "auto"}
        The distortion model of both cameras; ``"auto"`` chooses it by cross-validation on
        the left camera's views (:mod:`rig.lens_auto`).
    max_views : int
        Cap on the views kept for calibration (diverse subset).
    out_dir : path, optional
        Where the detection cache lives.
    sync : str, optional
        ``none`` pairs frame i with frame i; ``auto``, ``stamps``,
        ``frames:N`` or ``seconds:S`` put the streams in time first
        (:func:`detect_synchronized`, each camera's frames cached alone).  The default
        (None) is ``none``, or ``stamps`` when both inputs carry stamps on one clock that
        index pairing contradicts (a dropped frame: :func:`index_pairing_breaks`).
    fps : (float, float), optional
        Frame rates of stamp-less image folders (with ``sync``).
    sync_tolerance : float, optional
        ``sync="stamps"``: largest stamp difference (s).
    bag : path, optional
        A ROS 1 or ROS 2 bag instead of ``left``/``right``; ``topics`` = (left, right) image
        topics; ``sync="none"`` then means ``"stamps"`` (pairing by header stamp).
    loss, f_scale : str, float
        Robust loss of the single-camera stage and its inlier scale (px), see
        :func:`calibration.calibrate_camera`; default :data:`DEFAULT_LOSS` at
        :data:`DEFAULT_F_SCALE`.  ``"linear"`` rejects nothing.
    cache : bool
        Read and write the detection cache (default true; for every input kind).
    prescreen : rig.io.prescreen.Prescreen, optional
        Detect only a sample of a long recording's pairs (``sync="none"``, see
        :mod:`rig.io.prescreen`; or a bag's stamp pairs, :func:`sample_stamp_pairs`).

    Returns
    -------
    RigCalibration
    """
    t0 = time.perf_counter()
    det = _detect(left, right, board, side_by_side, sync, bag, topics,
                  {"out_dir": out_dir, "cache": cache, "max_views": max_views,
                   "progress": progress, "workers": workers, "prescreen": prescreen},
                  {"fps": fps, "tolerance": sync_tolerance})
    t1 = time.perf_counter()
    if det.image_size_left != det.image_size_right:
        size_r = det.image_size_right
    else:
        size_r = None
    selection = None
    if lens == AUTO:
        selection = auto_lens(det.board, [v.ids for v in det.views],
                              [v.object_points for v in det.views], [v.left for v in det.views],
                              det.image_size_left, "the left camera", model=model,
                              loss=loss, f_scale=f_scale)
        lens = selection.lens
    t_sel = time.perf_counter()
    try:
        stereo = calibrate_stereo([v.object_points for v in det.views],
                                  [v.left for v in det.views], [v.right for v in det.views],
                                  det.image_size_left, model=model, right_image_size=size_r,
                                  loss=loss, f_scale=f_scale, lens=lens)
    except CalibrationError as exc:
        raise _calibration_failure(exc, det, model, lens) from exc
    t2 = time.perf_counter()
    check_baseline(stereo, (f"{bag}:{topics[0]}", f"{bag}:{topics[1]}") if bag is not None
                   else (str(left), None if right is None else str(right)))
    warnings = rig_warnings(stereo, det.board)
    meta = {
        "model": model,
        "lens": lens,
        "inputs": ({"bag": str(bag), "topics": list(topics)} if bag is not None else
                   {"left": str(left), "right": None if right is None else str(right),
                    "side_by_side": bool(side_by_side)}),
        "board": det.board.spec,
        "frames_used": det.frames,
        "frames_rejected": [[int(f), r] for f, r in det.rejected],
        "loss": loss_meta(loss, f_scale),
        "corners_rejected": sorted(
            rejected_corner_list(det.views, stereo.mono_left, "left",
                                 [v.names[0] for v in det.views])
            + rejected_corner_list(det.views, stereo.mono_right, "right",
                                   [v.names[1] for v in det.views]),
            key=lambda d: -d["residual_px"]),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command_line": " ".join(sys.argv),
    }
    if warnings:
        meta["warnings"] = warnings
    if selection is not None:
        meta["lens_selection"] = selection.to_dict()
    if det.sync:
        meta["sync"] = dict(det.sync)
    rig = StereoRig(stereo.left, stereo.right, stereo.R, stereo.T, meta=meta,
                    uncertainty=uncertainty_dict(stereo))
    rect = rig.rectify(maps=False)
    uv_l = np.concatenate([v.left for v in det.views])
    uv_r = np.concatenate([v.right for v in det.views])
    vd = rig.vertical_disparity(uv_l, uv_r, rect)
    t3 = time.perf_counter()
    return RigCalibration(rig, stereo, det,
                          {"mean_abs": vd.mean_abs, "max_abs": vd.max_abs, "rms": vd.rms},
                          {"detection": t1 - t0,
                           **({"lens selection": t_sel - t1} if selection else {}),
                           "calibration": t2 - t_sel, "rectification": t3 - t2}, warnings,
                          selection)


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
    from rig.io.atomic import check_distinct_outputs, check_output_dir, check_output_file
    from rig.io.rigfiles import JSON_SUFFIXES, OPENCV_SUFFIXES

    paths = [check_output_file(out, "--out", OPENCV_SUFFIXES + JSON_SUFFIXES)
             for out in outputs]
    if camera_info_dir is not None:
        directory = check_output_dir(camera_info_dir, "--camera-info")
        paths += [directory / "left.yaml", directory / "right.yaml"]
    return check_distinct_outputs(paths)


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
