"""One camera from its images: detection pass, view selection, robust calibration, files.

``calibrate_camera_images`` = :func:`rig.detection.camera_pass.detect_camera_sequence` (the stereo
pass's threads, cache and view selection, for one camera) → :func:`calibration.calibrate_camera`
(two-stage method, robust loss by default as ``rig calibrate``'s stereo path) → a
:class:`CameraCalibration` with its uncertainty and provenance.  The files are written by
:mod:`rig.io.camerafiles`.
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from calibration import CalibrationError, CalibrationResult, calibrate_camera
from rig.detection.camera_pass import detect_camera_sequence
from rig.detection.results import CameraDetections
from rig.detection.view_motion import rolling_warning, view_image_velocities
from rig.errors import RigCalibrationError
from rig.io.frames import open_camera
from rig.lens_auto import AUTO, auto_lens
from rig.quality.halves import camera_halves, halves_line
from rig.quality.principal_point import principal_point_check, principal_point_line
from rig.report.data import view_label
from rig.rig_report import (
    BOARD_UNIT,
    DEFAULT_F_SCALE,
    DEFAULT_LOSS,
    board_warp_dict,
    loss_meta,
    rejected_corner_list,
    rejection_lines,
)
from rig.targets import DetectorSettings
from rig.targets.boards import parse_board

__all__ = ["CameraCalibration", "calibrate_camera_images", "camera_uncertainty_dict"]


@dataclass
class CameraCalibration:
    """A calibrated camera and how it was obtained.

    Attributes
    ----------
    result : CalibrationResult
        ``result.camera`` is the camera; views in the order of ``detections.views``.
    detections : CameraDetections
    meta : dict
        Model, inputs, board, frames used and rejected, loss, rejected corners, date,
        command line.
    uncertainty : dict
        See :func:`camera_uncertainty_dict`.
    timings : dict
        Seconds per stage.
    lens_selection : LensSelection, optional
        ``--lens auto``'s table (:mod:`rig.lens_auto`; also in ``meta["lens_selection"]``).
    """

    result: CalibrationResult
    detections: CameraDetections
    meta: dict
    uncertainty: dict
    timings: dict = field(default_factory=dict)
    lens_selection: object = None

    @property
    def camera(self):
        return self.result.camera

    def summary(self) -> str:
        r = self.result
        names = [v.name for v in self.detections.views]
        worst = np.argsort(r.per_view_rms)[::-1][:3]
        return "\n".join(
            ["detection: " + self.detections.summary()]
            + ([] if self.lens_selection is None else [self.lens_selection.table()])
            + [r.summary(views=False, board_unit=BOARD_UNIT),
               "worst frames (rms px): " + ", ".join(  # numbered as the report's chart
                   f"{view_label(self.detections.views[v].frame, names[v])} "
                   f"({r.per_view_rms[v]:.3f})" for v in worst)]
            + rejection_lines(self.meta["loss"], self.meta["corners_rejected"])
            + [line for line in [self.meta.get("rolling_shutter", {}).get("warning"),
                                 halves_line(self.meta.get("halves")),
                                 principal_point_line(self.meta.get("principal_point"))]
               if line]
            + ["timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items())])


def camera_uncertainty_dict(result: CalibrationResult) -> dict:
    """1σ of every intrinsic and the covariance of the free ones, JSON-friendly (pixels), with
    the corners' noise they assume (``noise``: ``calibration.noise_model.NoiseModel.to_dict``)."""
    return {"std": {k: float(v) for k, v in result.std.items()},
            "covariance_names": list(result.free_names),
            "covariance": np.asarray(result.covariance).tolist(),
            "sigma_px": float(result.sigma), "rms_px": float(result.rms),
            "per_view_rms_px": [float(v) for v in result.per_view_rms],
            "board_warp": board_warp_dict(result.board_warp),
            **({"rolling_shutter": result.rolling_shutter.to_dict()}
               if result.rolling_shutter is not None else {}),
            **({"noise": result.noise.to_dict()} if result.noise is not None else {})}


def calibrate_camera_images(images, board="chessboard:9x6:0.025", *, model: str = "mao2004",
                            max_views: int = 40, out_dir=None, progress: bool = True,
                            loss: str = DEFAULT_LOSS, f_scale: float = DEFAULT_F_SCALE,
                            workers: int | None = None, cache: bool = True,
                            lens: str = "k1k2p1p2", halves: bool = True,
                            left_out=None, flat_board: bool = False,
                            views: str = "design", rolling_shutter: bool = False,
                            fps: float | None = None) -> CameraCalibration:
    """Calibrate one camera from an image folder, glob or video.

    Parameters
    ----------
    images : str, Path or list of paths
        Image folder, glob, list of image files, or a video file
        (:func:`rig.io.frames.open_camera`).
    board : str or Board
    model : {"mao2004", "zhang2000"}
    max_views : int
        Cap on the views kept.
    views : {"design", "spread"}
        How they are chosen (:func:`rig.detection.selection.choose_views`): for the focal
        lengths' and principal point's precision (default) or spread over ROS's coverage.
    out_dir : path, optional
        Where the detection cache lives.
    loss, f_scale : str, float
        As :func:`rig.pipeline.calibrate_rig` (robust by default).
    cache : bool
        Read and write the detection cache in ``out_dir``.
    lens : str
        Distortion model, one of :data:`calibration.camera.LENSES`, or ``"auto"``: chosen by
        cross-validation (:mod:`rig.lens_auto`).
    halves : bool
        Also solve the even and the odd views apart and compare them
        (:mod:`rig.quality.halves`; ``meta["halves"]``, a line of the summary).
    left_out : rig.io.sizes.LeftOut, optional
        Frames left out (``--exclude``, ``--skip-odd-sizes``), listed among the rejected.
    flat_board : bool
        Hold the board flat (default: estimate its warp, :mod:`calibration.board_warp`; in
        mm in ``uncertainty["board_warp"]`` and the summary).
    rolling_shutter : bool
        Also estimate a rolling shutter's line delay (:mod:`calibration.rolling_shutter`)
        from the board's motion between consecutive frames: views are kept only where a
        neighbouring frame is usable; in ``meta["rolling_shutter"]`` (µs/row, with its 1σ)
        and the summary.
    fps : float, optional
        Frame rate of image files without stamps (Hz; for ``rolling_shutter``: default
        that of :func:`rig.io.streams.camera_frames`, 30, said so in the meta).

    Returns
    -------
    CameraCalibration

    Raises
    ------
    SequenceError
        Unreadable input, mixed image sizes (every odd file named), too few boards.
    RigCalibrationError
        The calibration failed (names the view, when known, by its file).
    """
    t0 = time.perf_counter()
    # One camera: a board cut off by the image edge is usable (its ids are one placement
    # of the visible part; each view has its own pose).  Never so for a stereo pair.
    board = parse_board(board)  # the spec parsed and the input resolved once, here
    cam = open_camera(images, "--images")
    if rolling_shutter:  # the frames' instants, which the board's motion is measured over
        from rig.io.streams import camera_frames

        cam = camera_frames(cam, "camera", fps)
    det = detect_camera_sequence(cam, board, out_dir=out_dir,
                                 max_views=max_views, progress=progress, workers=workers,
                                 cache=cache, settings=DetectorSettings(partial_chessboard=True),
                                 left_out=left_out, views=views, neighbours=rolling_shutter)
    motion = view_image_velocities(det, cam.times) if rolling_shutter else None
    velocities = None if motion is None else motion.velocities
    t1 = time.perf_counter()
    views = det.views
    selection = None
    if lens == AUTO:
        selection = auto_lens(det.board, [v.ids for v in views],
                              [v.object_points for v in views], [v.corners for v in views],
                              det.image_size, str(images), model=model, loss=loss,
                              f_scale=f_scale)
        lens = selection.lens
    t_sel = time.perf_counter()
    try:
        res = calibrate_camera([v.object_points for v in views], [v.corners for v in views],
                               det.image_size, model=model, loss=loss, f_scale=f_scale,
                               lens=lens, flat_board=flat_board, image_velocities=velocities)
    except CalibrationError as exc:
        where = (f" (view {view_label(views[exc.view].frame, views[exc.view].name)}: look at "
                 "it and calibrate without it)" if getattr(exc, "view", None) is not None else "")
        raise RigCalibrationError(f"the calibration of {images} failed: {exc}{where}",
                                  frames=[views[exc.view].frame] if where else ()) from exc
    t2 = time.perf_counter()
    meta = {
        "model": model,
        "lens": lens,
        "inputs": {"images": str(images)},
        "board": det.board.spec,
        "image_size": list(det.image_size),
        "frames_used": [v.name for v in views],
        **({"views": det.selection} if det.selection else {}),
        "frames_rejected": [[det.names[f], r] for f, r in det.rejected],
        "loss": loss_meta(loss, f_scale),
        "corners_rejected": rejected_corner_list(views, res, "camera", [v.name for v in views]),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command_line": " ".join(sys.argv),
    }
    if res.rolling_shutter is not None:
        meta["rolling_shutter"] = {**res.rolling_shutter.to_dict(), **motion.to_dict(),
                                   "frame_times": cam.stamp_source,
                                   "warning": rolling_warning(motion, cam.stamp_source, fps)}
    if det.drops is not None:  # every corner dropped and view rejected, with its reason
        meta["detection"] = det.drops.to_dict()
    if selection is not None:
        meta["lens_selection"] = selection.to_dict()
    if res.spline_weight is not None:  # a splined lens's curvature weight and its curve
        meta["spline_weight"] = res.spline_weight.to_dict()
    if halves:
        meta["halves"] = camera_halves([v.object_points for v in views],
                                       [v.corners for v in views], det.image_size,
                                       model=model, loss=loss, f_scale=f_scale, lens=lens,
                                       progress=progress, path=str(images),
                                       flat_board=flat_board, image_velocities=velocities)
    meta["principal_point"] = principal_point_check(
        {"": (res.std.get("cx", 0.0), res.std.get("cy", 0.0), [v.corners for v in views],
              det.image_size)}, meta.get("halves"))
    t3 = time.perf_counter()
    return CameraCalibration(res, det, meta, camera_uncertainty_dict(res),
                             {"detection": t1 - t0,
                              **({"lens selection": t_sel - t1} if selection else {}),
                              "calibration": t2 - t_sel,
                              **({"halves": t3 - t2} if halves else {})}, selection)
