"""From recorded sequences to a calibrated rig: the path a user's data takes.

``calibrate_rig`` = the detection pass (:mod:`rig.detection`: parallel detection, cache, view
selection) → :func:`calibration.calibrate_stereo` (two-stage calibration of each camera,
then the joint refinement) → a :class:`rig.stereo.rig.StereoRig` with its uncertainty and
provenance, and the vertical disparity of the rectified corners.

The pass is chosen here, and here only the board spec is parsed and the inputs resolved
(once): frame pairs by index (:func:`rig.detection.stereo_pass.detect_stereo_sequence`),
or, for free-running cameras and bags, each camera's stream detected alone with its stamps
and the two paired at common instants (:func:`rig.detection.synchronized.detect_synchronized`).
The checks of the rig are :mod:`rig.rig_checks`, what it reports :mod:`rig.rig_report`,
its files :mod:`rig.rig_outputs`.
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from calibration import CalibrationError, StereoCalibrationResult, calibrate_stereo
from rig.beside import Beside
from rig.detection.prescreen import (
    AUTO_FACTOR,
    Prescreen,
    auto_prescreen,
    prescreen_stride,
)
from rig.detection.results import StereoDetections
from rig.detection.stamp_pairing import (
    free_running_stamps,
    index_pairing_breaks,
    sample_stamp_pairs,
)
from rig.detection.stereo_pass import detect_stereo_sequence
from rig.detection.sync_prescreen import detect_synchronized_sampled
from rig.detection.synchronized import detect_synchronized, parse_sync
from rig.errors import SequenceError
from rig.io.frames import open_stereo
from rig.io.projectionfields import stereo_projection_fields
from rig.io.streams import bag_frames, camera_frames
from rig.lens_auto import AUTO, auto_lens
from rig.quality.halves import halves_line, stereo_halves
from rig.quality.principal_point import principal_point_check, principal_point_line
from rig.report.data import view_label
from rig.rig_checks import calibration_failure, check_baseline, rig_warnings
from rig.rig_report import (
    BOARD_UNIT,
    DEFAULT_F_SCALE,
    DEFAULT_LOSS,
    loss_meta,
    rejected_corner_list,
    rejection_lines,
    uncertainty_dict,
)
from rig.rig_rolling import refusal, rolling_meta, rolling_motion, rolling_prescreen
from rig.stereo.offset_covariance import widened_for_offset
from rig.stereo.rectify import disparity_report
from rig.stereo.rig import StereoRig
from rig.stereo.sync import SyncError
from rig.targets.boards import parse_board

__all__ = ["RigCalibration", "calibrate_rig"]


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
        ``mean_abs``, ``max_abs``, ``rms`` (px) of the rectified corners of the kept views,
        with the rectification's ``board_scale`` and whether it is ``reported``
        (:func:`rig.stereo.rectify.disparity_report`).
    timings : dict
        Seconds per stage (``halves``: the halves' own solves, made beside the joint one,
        :mod:`rig.beside`).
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
        prescreened = self.rig.meta.get("prescreen")
        return "\n".join(["detection: " + self.detections.summary()]
                         + ([prescreened] if prescreened else []) + selection + [
            s.summary(views=False, board_unit=BOARD_UNIT),
            "worst frames (rms left/right px): " + ", ".join(
                f"{view_label(views[v].frame, views[v].names[0])} "
                f"({s.per_view_rms[v, 0]:.3f}/{s.per_view_rms[v, 1]:.3f})" for v in worst),
            vd["text"],
            "timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items()),
        ] + rejection_lines(self.rig.meta["loss"], self.rig.meta["corners_rejected"])
            + [f"WARNING: {w}" for w in self.warnings]
            + [line for line in [halves_line(self.rig.meta.get("halves")),
                                 principal_point_line(self.rig.meta.get("principal_point"))]
               if line])


def calibrate_rig(left, right=None, board="chessboard:9x6:0.025", *, side_by_side=False,
                  model: str = "mao2004", max_views: int = 40, out_dir=None,
                  progress: bool = True, loss: str = DEFAULT_LOSS,
                  f_scale: float = DEFAULT_F_SCALE, workers: int | None = None,
                  sync: str | None = None, fps=None,
                  sync_tolerance: float | None = None, bag=None,
                  topics=None, cache: bool = True, lens: str = "k1k2p1p2",
                  prescreen="auto", rectification=None, halves: bool = True,
                  left_out=None, prescreen_above: int | None = None,
                  flat_board: bool = False, views: str = "design",
                  rolling_shutter: bool = False) -> RigCalibration:
    """Calibrate a stereo rig from two recorded sequences (or one side-by-side video).

    Parameters
    ----------
    left, right
        Image folders, globs or video files (see :func:`rig.io.frames.open_stereo`).
    board : str or Board
        ``chessboard:COLSxROWS:SQUARE`` etc. (see :func:`rig.targets.boards.parse_board`).
    model : {"mao2004", "zhang2000"}
        The initialisation.
    lens : {"k1k2p1p2", "k1k2p1p2k3", "rational", "fisheye", "auto"}
        The distortion model of both cameras; ``"auto"`` chooses it by cross-validation on
        the left camera's views (:mod:`rig.lens_auto`).
    max_views : int
        Cap on the views kept for calibration.
    views : {"design", "spread"}
        How they are chosen (:func:`rig.detection.selection.choose_views`): for the
        calibration's precision (default, the A-optimal design) or spread over ROS's
        coverage measures.
    out_dir : path, optional
        Where the detection cache lives.
    sync : str, optional
        ``none`` pairs frame i with frame i; ``auto``, ``stamps``,
        ``frames:N`` or ``seconds:S`` put the streams in time first
        (:func:`rig.detection.synchronized.detect_synchronized`, each camera's frames
        cached alone).  The default
        (None) is ``none``, or ``stamps`` when both inputs carry stamps on one clock that
        index pairing contradicts (a dropped frame:
        :func:`rig.detection.stamp_pairing.index_pairing_breaks`).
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
    prescreen : rig.detection.prescreen.Prescreen or {"auto", "all"} or None
        Detect only a sample of a long recording's pairs (``sync="none"``, see
        :mod:`rig.detection.prescreen`; or a bag's stamp pairs,
        :func:`rig.detection.stamp_pairing.sample_stamp_pairs`).  ``"auto"`` (the default):
        ``Prescreen()`` when the inputs hold more than ``prescreen_above`` pairs (by index:
        a video's count from its header, an image folder's files; by stamp: the first
        stream's frames), said in ``rig.meta["prescreen"]`` and the summary; with a
        ``sync`` that puts the streams in time by the board's motion or an offset, about
        twice the budget's frames in windows (:mod:`rig.detection.sync_prescreen`).
        ``"all"`` or None: every pair.
    prescreen_above : int, optional
        ``prescreen="auto"``'s threshold (default
        :func:`rig.detection.prescreen.prescreen_threshold`: 2560 pairs); the budget is a
        :data:`~rig.detection.prescreen.AUTO_FACTOR`-th of it
        (:func:`rig.detection.prescreen.auto_prescreen`).
    rectification : rig.stereo.rectify.RectificationChoice, optional
        The rectification the rig's files carry and its corners are checked in (default:
        a pinhole up to 120°, lat-long beyond, at the original focal length).
    flat_board : bool
        Hold the board flat (default: estimate its warp, :mod:`calibration.board_warp`;
        in mm in ``rig.uncertainty["board_warp"]`` and the summary).
    rolling_shutter : bool
        Also estimate each camera's rolling shutter line delay from the board's motion in
        its own frames around the kept pairs (:mod:`rig.rig_rolling`; pairs by index, every
        pair detected): in ``rig.meta["rolling_shutter"]`` (µs/row, with its 1σ), the
        covariance and the summary.

    Returns
    -------
    RigCalibration
    """
    t0 = time.perf_counter()
    prescreen = rolling_prescreen(prescreen, sync, bag) if rolling_shutter else prescreen
    det, prescreened = _detect(left, right, board, side_by_side, sync, bag, topics,
                  {"out_dir": out_dir, "cache": cache, "max_views": max_views,
                   "progress": progress, "workers": workers,
                   "prescreen": _prescreen_choice(prescreen),
                   "left_out": left_out, "views": views, "neighbours": rolling_shutter},
                  {"fps": fps, "tolerance": sync_tolerance, "prescreen_above": prescreen_above})
    motion = rolling_motion(det, left, right, side_by_side, fps) if rolling_shutter else None
    t1 = time.perf_counter()
    size_r = det.image_size_right if det.image_size_right != det.image_size_left else None
    selection = None
    if lens == AUTO:
        selection = auto_lens(det.board, [v.ids for v in det.views],
                              [v.object_points for v in det.views], [v.left for v in det.views],
                              det.image_size_left, "the left camera", model=model,
                              loss=loss, f_scale=f_scale)
        lens = selection.lens
    t_sel = time.perf_counter()
    opts = dict(model=model, loss=loss, f_scale=f_scale, lens=lens, flat_board=flat_board,
                **({"image_velocities": motion[0]} if motion else {}))
    # the halves' two solves in a child process, beside the joint solve (rig.beside)
    halves_job = Beside(stereo_halves, _view_points(det), dict(
        right_image_size=size_r, **opts, progress=progress), fork=workers != 1) if halves else None
    stereo = _joint_solve(det, size_r, opts, halves_job)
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
        **({"prescreen": prescreened} if prescreened else {}),  # chosen by default: said
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command_line": " ".join(sys.argv),
    }
    if det.drops is not None:  # every corner dropped and view rejected, with its reason
        meta["detection"] = det.drops.to_dict()
    meta.update({"warnings": warnings} if warnings else {})
    _lens_meta(meta, selection, stereo)
    if det.sync:
        meta["sync"] = dict(det.sync)
    if motion:  # meta["rolling_shutter"] and its warnings
        rolling_meta(meta, warnings, stereo, motion, fps)
    t_wait = time.perf_counter()
    if halves_job is not None:
        meta["halves"] = halves_job.result()
    t_wait = time.perf_counter() - t_wait  # for the halves, once the joint solve was done
    t_halves = meta.get("halves", {}).get("seconds", 0.0)
    _views_meta(meta, stereo, det)
    rig = StereoRig(stereo.left, stereo.right, stereo.R, stereo.T, meta=meta,
                    uncertainty={**uncertainty_dict(stereo), "projection": stereo_projection_fields(
                        stereo, [v.object_points for v in det.views])},
                    rectification_choice=rectification)
    vd = disparity_report(rig, [v.left for v in det.views], [v.right for v in det.views])
    if "warning" in vd:
        warnings.append(vd["warning"])
        rig.meta.setdefault("warnings", warnings)
    t3 = time.perf_counter()
    return RigCalibration(rig, stereo, det, vd,
                          {"detection": t1 - t0,
                           **({"lens selection": t_sel - t1} if selection else {}),
                           "calibration": t2 - t_sel, "rectification": t3 - t2 - t_wait,
                           **({"halves": t_halves} if halves else {})}, warnings,
                          selection)


def _view_points(det: StereoDetections) -> tuple:
    """The kept views' board points, left and right corners, and the left image size."""
    return ([v.object_points for v in det.views], [v.left for v in det.views],
            [v.right for v in det.views], det.image_size_left)


def _joint_solve(det: StereoDetections, size_r, opts: dict, halves_job: Beside | None):
    """The joint solve of the kept views (free-running cameras: widened by the offset's own
    σ); should it fail, the halves beside it are stopped."""
    try:
        return widened_for_offset(calibrate_stereo(*_view_points(det), right_image_size=size_r,
                                                   **opts), det)
    except BaseException as exc:
        if halves_job is not None:
            halves_job.cancel()
        if isinstance(exc, CalibrationError):
            raise calibration_failure(exc, det, opts["model"], opts["lens"]) from exc
        raise


def _lens_meta(meta: dict, selection, stereo) -> None:
    """How the lens was chosen: ``--lens auto``'s table (``meta["lens_selection"]``) and a
    splined lens's curvature weight (``meta["spline_weight"]``: the left camera's choice,
    at which both cameras are fitted)."""
    if selection is not None:
        meta["lens_selection"] = selection.to_dict()
    if stereo.mono_left.spline_weight is not None:
        meta["spline_weight"] = stereo.mono_left.spline_weight.to_dict()


def _views_meta(meta: dict, stereo, det: StereoDetections) -> None:
    """How the views were chosen (``meta["views"]``) and whether they pin each camera's
    principal point down (``meta["principal_point"]``,
    :func:`rig.quality.principal_point.principal_point_check`)."""
    if det.selection:
        meta["views"] = det.selection
    meta["principal_point"] = principal_point_check(
        {side: (stereo.std.get(f"{side}.cx", 0.0), stereo.std.get(f"{side}.cy", 0.0),
                [getattr(v, side) for v in det.views], size)
         for side, size in (("left", det.image_size_left), ("right", det.image_size_right))},
        meta.get("halves"))


def _prescreen_choice(prescreen):
    """``calibrate_rig``'s ``prescreen``: a Prescreen, ``"auto"``, or None for every pair."""
    if prescreen is not None and not isinstance(prescreen, Prescreen) \
            and prescreen not in ("auto", "all"):
        raise ValueError(f"prescreen: a Prescreen, 'auto' or 'all', got {prescreen!r}")
    return None if prescreen == "all" else prescreen


def _header_pairs(src) -> int:
    """Frame pairs of index-paired inputs as their headers declare them: an image folder's
    files, a video's ``CAP_PROP_FRAME_COUNT`` (not decoded; the pass counts exactly).  Enough
    to choose the pass (:func:`rig.detection.prescreen.auto_prescreen`)."""
    counts = []
    for cam in (src.left,) if src.side_by_side else (src.left, src.right):
        if cam.kind == "images":
            counts.append(len(cam.paths))
            continue
        cap = cv2.VideoCapture(str(cam.video))
        counts.append(max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT))))
        cap.release()
    return min(counts)


def _auto_line(n_pairs: int, sampled: int, budget: int) -> str:
    """The summary's line on a pre-screening chosen by default."""
    return (f"pre-screened {sampled} of {n_pairs} pairs: the recording holds more than "
            f"{AUTO_FACTOR * budget} ({AUTO_FACTOR}× the {budget} sampled pairs the view "
            "budget needs); --prescreen all detects every pair")


def _detect(left, right, board, side_by_side, sync, bag, topics, common: dict,
            timing: dict) -> tuple[StereoDetections, str | None]:
    """The detection pass of :func:`calibrate_rig`: by index, or in time (bags, ``sync``,
    stamped inputs whose frame i are not each other's, :func:`index_pairing_breaks`).

    Long because it is the one place that chooses the pairing, and the one place that
    parses the board and resolves the inputs (each once): by default index, stamps for a
    bag or where the inputs' stamps break index pairing (refused, naming ``--sync auto``,
    when those stamps are no common instants: :func:`free_running_stamps`), and
    ``--prescreen`` on stamp pairs (:func:`sample_stamp_pairs`); ``prescreen="auto"``
    resolved on the pair count (:func:`auto_prescreen`).  Returns the detections and the
    summary's line on a pre-screening chosen by default (or None)."""
    board = parse_board(board)  # a bad spec is named before any input is opened
    note, streams = None, None  # streams: each camera's stamped frames, once read
    defaulted, given = sync is None, (left, right)
    above = timing.pop("prescreen_above", None)
    auto = common.get("prescreen") == "auto"
    if bag is not None:
        if left is not None or right is not None or side_by_side or not topics \
                or len(topics) != 2:
            raise SequenceError("give a bag with two topics (--bag FILE --topics LEFT RIGHT), "
                                "or --left/--right, not both")
        streams = tuple(bag_frames(bag, t) for t in topics)
        sync = "stamps" if sync is None or parse_sync(sync)[0] == "none" else sync
    else:
        if side_by_side and sync is not None and parse_sync(sync)[0] != "none":
            raise SequenceError(f"--sync {sync}: one side-by-side video holds both views at "
                                "the same instants; use --sync none")
        src = open_stereo(left, right, side_by_side=side_by_side)  # the inputs, resolved once
        if sync is None:  # the default: by index, unless the inputs' own stamps say otherwise
            sync = "none"
            if not side_by_side and not isinstance(common.get("prescreen"), Prescreen):
                broken = index_pairing_breaks(src)
                if broken:  # its stamps were read once: the pass in time takes them as they are
                    note, streams = broken
                    sync = "stamps"
        if parse_sync(sync)[0] == "none":
            line = None
            if auto:
                n = _header_pairs(src)
                common["prescreen"] = auto_prescreen(n, above)
            if isinstance(common["prescreen"], Prescreen):
                det = detect_stereo_sequence(src, board, **common)
                if auto:
                    stride = prescreen_stride(det.n_pairs, common["prescreen"].budget)
                    line = _auto_line(det.n_pairs, len(range(0, det.n_pairs, stride)),
                                      common["prescreen"].budget)
                return det, line
            return detect_stereo_sequence(src, board, **common), None
    if defaulted and sync == "stamps":
        what = (f"the bag {bag} ({topics[0]}, {topics[1]})" if bag is not None
                else f"{given[0]} and {given[1]}")
        skew = free_running_stamps(streams[0].times, streams[1].times)
        if skew:
            raise SyncError(f"{what}: {skew}: free-running cameras? give --sync auto (the "
                            "offset from the board's motion, the right corners interpolated "
                            "at the left instants), or --sync stamps (--sync none) to pair them by "
                            "stamp (by index) anyway")
    if common.pop("neighbours", False):  # a rolling shutter: pairs by index only
        refusal("stamps", None, None)
    prescreen = common.pop("prescreen", None)
    sampled, mode = None, parse_sync(sync)[0]
    if mode != "stamps" and (auto or prescreen is not None) and streams is None:
        fps_l, fps_r = timing["fps"] if timing["fps"] else (None, None)
        streams = (camera_frames(src.left, "left", fps_l),  # stamps only: no decoding
                   camera_frames(src.right, "right", fps_r))
    if auto:  # by default pairs by stamp of streams without a video, and streams put in time
        prescreen = None
        if mode != "stamps" or (streams is not None and all(f.video is None for f in streams)):
            prescreen = auto_prescreen(min(len(f.times) for f in streams), above)
    if prescreen is not None and mode != "stamps":  # the offset or the board's motion
        det = detect_synchronized_sampled(*streams, board, sync, budget=prescreen.budget,
                                          **common)
        return det, (f"pre-screened by default ({det.sync['prescreen']}): more than "
                     f"{AUTO_FACTOR * prescreen.budget} frames" if auto else None)
    if prescreen is not None:
        if streams is None or any(f.video is not None for f in streams):
            why = "a video's stamp pairs are not sampled"
            raise SequenceError(
                f"--prescreen {prescreen.budget} cannot be combined with --sync {sync} ({why});"
                " give --prescreen all, or --sync none to pre-screen pairs by index")
        *streams, timing, sampled = sample_stamp_pairs(*streams, prescreen.budget, timing)
    if streams is None:
        fps_l, fps_r = timing["fps"] if timing["fps"] else (None, None)
        streams = (camera_frames(src.left, "left", fps_l),
                   camera_frames(src.right, "right", fps_r))
    det = detect_synchronized(*streams, board, sync, tolerance=timing["tolerance"], **common)
    if note:
        det.sync["text"] += f" ({note}; --sync none pairs by index)"
        det.sync["why"] = note
    if sampled:
        det.sync["text"] += f"; {sampled}"
        det.sync["prescreen"] = sampled
    line = None
    if auto and sampled:
        line = (f"pre-screened by default ({sampled}): more than "
                f"{AUTO_FACTOR * prescreen.budget} pairs; --prescreen all detects every pair")
    return det, line
