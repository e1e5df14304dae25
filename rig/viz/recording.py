"""Rerun recording of a rig run: cameras, corners, boards, triangulated targets, the arm.

One :class:`Recording` wraps one ``rr.RecordingStream`` that is saved headless to an
``.rrd`` file (optionally teed to a viewer spawned on 127.0.0.1).  Every method takes plain
numpy arrays (and :class:`~calibration.camera.CameraModel`-like objects, duck-typed through
``K`` and ``image_size``; the robot through its URDF path, joint tree and link placements,
``guidance.urdf_robot.UrdfRobot``), so this module imports nothing from :mod:`guidance`.
Viewer processes are in :mod:`rig.viz.viewer`, reading files back in
:mod:`rig.viz.readback`.

Written against rerun-sdk 0.41.0 (pinned in pyproject), whose facts this relies on:

- ``RecordingStream.save(path)`` streams to a file; ``flush()`` + ``disconnect()`` write the
  RRD footer (manifest).  ``rr.chunk.RrdReader(path).stream()`` reads the chunks back;
  ``RrdReader(path).store()`` refuses a file without footer, ``rerun rrd verify FILE``
  checks footers by default.
- Transforms use named frames: an entity without ``CoordinateFrame`` lives in the implicit
  frame ``tf#/<entity/path>``; ``tf#/`` is the root (our world).  ``rr.urdf.UrdfTree`` logs a
  URDF headless: geometry entities carry ``CoordinateFrame(<prefix><link>)`` and the joint
  transforms are static ``Transform3D(parent_frame=<prefix><parent link>,
  child_frame=<prefix><child link>)`` rows on one entity; a joint is animated by logging a
  temporal ``Transform3D`` with the same parent/child frames on another entity.
- The viewer puts pixel *centres* at ``(i + 0.5, j + 0.5)`` (rerun issue #3896); the project
  (like OpenCV) puts the centre of the top-left pixel at ``(0, 0)``.  All 2D positions and
  the Pinhole principal point are therefore shifted by :data:`PIXEL_OFFSET` (0.5 px) when
  logged, so that corners, reprojections and projected 3D content land on the right pixels.
  :func:`rig.viz.readback.read_recording` returns what is stored, i.e. shifted values.

Entity layout (world = robot base frame, metres, X forward, Y left, Z up —
``ViewCoordinates.RIGHT_HAND_Z_UP`` logged static at ``/``):

====================================  =================================================
``rig/{name}``                        Transform3D ``T_world_cam`` + Pinhole (K, RDF)
``rig/{name}/image``                  Image
``rig/{name}/image/detected``         Points2D of detected corners (timeline ``frame``)
``rig/{name}/image/reprojected``      Points2D of reprojected corners
``rig/{name}/image/residuals``        Arrows2D reprojected → detected, × exaggerate
``board``, ``board/points``           Transform3D ``T_world_board`` + Points3D (board frame)
``board/plane``                       Mesh3D: the board as a textured quad (planar grids)
``robot/...``                         URDF geometry (loader), ``robot/tf_static``
``robot/joint_transforms/{joint}``    temporal Transform3D per joint (timeline ``sim_time``)
====================================  =================================================

Timelines: ``frame`` (sequence: image-pair index) and ``sim_time`` (duration, seconds).
Methods that take ``frame=None, t=None`` log *static* geometry when both are ``None``
(static data shadows temporal data on the same entity path, so do not mix both on one path);
scalars and text logs are never static (they then carry only rerun's automatic ``log_time``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import uuid
import weakref
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from calibration.poses import check_transform
from rig.viz.extents import LoggedExtents
from rig.viz.readback import has_footer
from rig.viz.viewer import spawn_local_viewer

#: Timeline of image-pair indices (sequence).
FRAME_TIMELINE = "frame"
#: Timeline of simulated time (duration, seconds).
SIM_TIMELINE = "sim_time"
#: Added to every pixel coordinate: project (0, 0) = centre of the top-left pixel, rerun's
#: viewer (0.5, 0.5).
PIXEL_OFFSET = 0.5
#: World axes: the robot base frame, Z up.
WORLD_VIEW_COORDINATES = rr.ViewCoordinates.RIGHT_HAND_Z_UP
#: Root transform frame of the entity tree (the world).
WORLD_FRAME = "tf#/"

#: One colour per camera, in every plot, frustum and point of a camera: left orange, right
#: blue (far apart in hue and for the common colour-vision deficiencies); one camera alone
#: is left's.
CAMERA_COLORS = {"left": (255, 140, 0), "right": (40, 120, 255), "camera": (255, 140, 0)}
#: Corner markers, the same in every camera: detected corners as larger translucent green
#: discs, reprojected ones as small red dots drawn on top (so both are seen where they
#: coincide), the residual arrows between the two.  Radii negative: UI points, not pixels.
DETECTED_STYLE = {"colors": [0, 230, 0, 160], "radii": -3.5, "draw_order": 30.0}
REPROJECTED_STYLE = {"colors": [255, 40, 40], "radii": -1.5, "draw_order": 32.0}
RESIDUAL_STYLE = {"colors": [255, 200, 0], "radii": -1.0, "draw_order": 31.0}

#: Margin (m) around the arm's link origins in the scene's box: the links' own thickness.
ARM_PADDING = 0.12

#: Characters of a log row that a log pane half the width of a 1600-px window shows whole.
LOG_ROW_CHARS = 96

_LEVELS = {"TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL"}


# --------------------------------------------------------------------------------------
# Small numeric helpers
# --------------------------------------------------------------------------------------


def _as_points(points, dim: int, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim == 1 and p.size == dim:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}), got {p.shape}")
    return p


def quaternion_xyzw_from_matrix(R) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)``, shape (..., 4), of rotation matrices (..., 3, 3).

    Shepperd's method (numerically safe for every angle); ``w >= 0``.
    """
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        tr = np.trace(m)
        diag = np.diag(m)
        k = int(np.argmax(np.r_[tr, diag]))
        if k == 0:
            s = 2.0 * np.sqrt(max(1.0 + tr, 0.0))
            q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s,
                 0.25 * s]
        elif k == 1:
            s = 2.0 * np.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
            q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s,
                 (m[2, 1] - m[1, 2]) / s]
        elif k == 2:
            s = 2.0 * np.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 0.0))
            q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s,
                 (m[0, 2] - m[2, 0]) / s]
        else:
            s = 2.0 * np.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 0.0))
            q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s,
                 (m[1, 0] - m[0, 1]) / s]
        q = np.asarray(q)
        q /= np.linalg.norm(q)
        out[i] = -q if q[3] < 0 else q
    return out.reshape(R.shape[:-2] + (4,))


def ellipsoid_axes(covariances, n_sigma: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes and orientations of ``n_sigma`` covariance ellipsoids.

    Parameters
    ----------
    covariances : array, shape (N, 3, 3)
        Symmetric positive semi-definite (small negative eigenvalues from round-off are
        clipped to 0).
    n_sigma : float

    Returns
    -------
    half_sizes : array, shape (N, 3)
        ``n_sigma * sqrt(eigenvalues)``, ascending.
    rotations : array, shape (N, 3, 3)
        Proper rotations whose columns are the matching principal axes, so that
        ``cov = R diag((half/n_sigma)²) Rᵀ``.
    """
    C = np.asarray(covariances, dtype=float)
    if C.ndim == 2:
        C = C[None]
    if C.ndim != 3 or C.shape[1:] != (3, 3):
        raise ValueError(f"covariances must have shape (N, 3, 3), got {C.shape}")
    if not np.all(np.isfinite(C)):
        raise ValueError("covariances contain NaN or inf")
    C = 0.5 * (C + np.swapaxes(C, 1, 2))
    w, V = np.linalg.eigh(C)
    scale = np.maximum(np.abs(w).max(axis=1, keepdims=True), 1e-300)
    if np.any(w < -1e-9 * scale):
        raise ValueError("covariances must be positive semi-definite")
    w = np.clip(w, 0.0, None)
    V = V.copy()
    flip = np.linalg.det(V) < 0
    V[flip, :, 2] *= -1.0
    return float(n_sigma) * np.sqrt(w), V


def board_quad(points, pixels_per_square: int = 8) -> tuple[np.ndarray, np.ndarray] | None:
    """The board as a quad with a chessboard texture, one square beyond its outer corners.

    Parameters
    ----------
    points : array, shape (N, 3)
        Board points in the board frame; a quad only for a full planar grid (``z = 0``,
        ``nx × ny`` distinct x and y, regular steps), else None (e.g. a ChArUco subset).

    Returns
    -------
    corners : array, shape (4, 3)
        Board frame, counter-clockwise from (x min, y min).
    texture : array, shape (H, W, 3), uint8
        Black and white squares, texture row 0 at y min (rerun's texture coordinates).
    """
    P = np.asarray(points, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 4 or np.ptp(P[:, 2]) > 1e-9:
        return None
    xs, ys = np.unique(np.round(P[:, 0], 9)), np.unique(np.round(P[:, 1], 9))
    if len(xs) < 2 or len(ys) < 2 or len(xs) * len(ys) != len(P):
        return None
    dx, dy = np.diff(xs), np.diff(ys)
    if np.ptp(dx) > 1e-6 * dx.mean() or np.ptp(dy) > 1e-6 * dy.mean():
        return None
    x0, x1, y0, y1 = xs[0] - dx[0], xs[-1] + dx[0], ys[0] - dy[0], ys[-1] + dy[0]
    z = float(P[0, 2])
    corners = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
    j, i = np.mgrid[0:len(ys) + 1, 0:len(xs) + 1]
    cells = np.where((i + j) % 2 == 0, 20, 235).astype(np.uint8)
    tex = np.kron(cells, np.ones((pixels_per_square, pixels_per_square), np.uint8))
    return corners, np.repeat(tex[:, :, None], 3, axis=2)


@contextlib.contextmanager
def _sigint_deferred():
    """Hold back Ctrl-C while the footer is written; re-raise it afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    try:
        previous = signal.signal(signal.SIGINT, lambda *a: received.append(a))
    except ValueError:  # not the main interpreter
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if received:
            raise KeyboardInterrupt


def _close_stream(stream: rr.RecordingStream, timeout: float) -> Exception | None:
    """Flush and disconnect (which writes the file footer); return the flush error if any.

    A flush fails e.g. when a spawned viewer has gone away; the file sink is still
    finalized by ``disconnect``.
    """
    error = None
    try:
        stream.flush(timeout_sec=timeout)
    except Exception as err:  # noqa: BLE001 - reported by the caller
        error = err
    finally:
        stream.disconnect()
    return error


# --------------------------------------------------------------------------------------
# The recording
# --------------------------------------------------------------------------------------


class Recording:
    """One rerun recording of a run, written to ``path``.

    Parameters
    ----------
    path : str or Path
        ``.rrd`` file, overwritten.  Parent directories are created.
    application_id : str
    spawn : bool
        Also stream to a native viewer on ``127.0.0.1:port`` (started with
        :func:`spawn_local_viewer` unless one already listens there).  No port is opened
        otherwise.
    recording_id : str, optional
        Default: a fresh UUID (so that two recordings of one process never merge).
    port : int
        Viewer port for ``spawn=True``.
    robot_prefix : str
        Entity path (and transform-frame prefix) of the robot.
    viewer_args : tuple of str
        Extra ``rerun`` arguments for the spawned viewer (e.g. ``("--headless",)``).
    blueprint : rerun.blueprint.Blueprint or callable, optional
        The viewer layout stored in the file (and sent to a spawned viewer), e.g.
        :func:`rig.viz.layout.default_blueprint`; it names the timeline the viewer opens on.
        A callable ``f(recording) -> Blueprint`` is called when the file is closed, so that
        the layout can use what was logged (:attr:`plot_extents`, the plots' ranges, for
        legends that cover no data; :attr:`scene_box` to frame the 3-D view); a spawned
        viewer gets ``f(recording)`` at the start (nothing logged yet) and again at the end.

    Use as a context manager; :meth:`close` (also on Ctrl-C) flushes and writes the footer
    so that the file is complete; when the block raises another exception the file is
    discarded and a previous one at ``path`` is kept.
    """

    def __init__(self, path, application_id: str = "stereo-rig", spawn: bool = False, *,
                 recording_id: str | None = None, port: int = 9876,
                 robot_prefix: str = "robot", viewer_args: tuple[str, ...] = (),
                 blueprint=None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.application_id = application_id
        self.robot_prefix = robot_prefix.strip("/")
        self.viewer_process: subprocess.Popen | None = None
        self._closed = False
        self._tee_to_viewer = bool(spawn)
        self._lock = threading.RLock()
        self._urdf: dict[str, Any] | None = None
        self._seen = LoggedExtents()
        self._layout = blueprint if callable(blueprint) else None
        if self._layout is not None:
            blueprint = self._layout(self) if spawn else None
        self._stream = rr.RecordingStream(
            application_id, recording_id=recording_id or uuid.uuid4().hex,
            make_default=False, make_thread_default=False)
        # The stream goes to a temporary file beside the destination, renamed over it by
        # close() once the footer is written: an interrupted or failed run never leaves a
        # truncated recording and never replaces a good previous one.
        self._write_path = self.path.with_name(
            f".{self.path.name}.{uuid.uuid4().hex[:8]}.tmp{self.path.suffix}")
        if spawn:
            self.viewer_process = spawn_local_viewer(port, extra_args=tuple(viewer_args))
            self._stream.set_sinks(rr.FileSink(self._write_path),
                                   rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
            if blueprint is not None:
                self._stream.send_blueprint(blueprint)
        else:
            self._stream.save(self._write_path, default_blueprint=blueprint)
        self._finalizer = weakref.finalize(self, _close_stream, self._stream, 5.0)
        self._log("/", WORLD_VIEW_COORDINATES, static=True)

    # -- lifecycle -------------------------------------------------------------------

    @property
    def stream(self) -> rr.RecordingStream:
        """The underlying ``rr.RecordingStream`` (for anything not wrapped here)."""
        return self._stream

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def plot_extents(self) -> dict[str, tuple[int, float, float]]:
        """``{"/entity/path": (series, lowest, highest)}`` of every :meth:`log_scalar`
        entity so far (:class:`rig.viz.extents.LoggedExtents`)."""
        return dict(self._seen.plots)

    @property
    def plot_times(self) -> dict[str, tuple[float, float]]:
        """``{timeline: (first, last)}`` of the :meth:`log_scalar` rows so far."""
        return dict(self._seen.times)

    @property
    def scene_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(lowest, highest)`` world corners of the cameras, boards and 3-D points so far."""
        box = self._seen.scene
        return None if box is None else (box[0].copy(), box[1].copy())

    def flush(self, timeout: float = 30.0) -> None:
        """Push everything logged so far to the file (no footer)."""
        self._check_open()
        self._stream.flush(timeout_sec=timeout)

    def close(self, timeout: float = 30.0, keep: bool = True) -> None:
        """Flush, write the footer and close the file.  Idempotent.

        ``keep=False`` discards the file instead: a previous file at ``path`` is untouched
        (the context manager does so when its block raised anything but
        ``KeyboardInterrupt``, so that a failed run never replaces a good recording).
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            with _sigint_deferred():
                self._finalizer.detach()
                if keep and self._layout is not None:  # the layout, now that the data are known
                    try:
                        self._stream.send_blueprint(self._layout(self),
                                                    make_active=True, make_default=True)
                    except Exception as exc:  # noqa: BLE001 - the data matter more than the layout
                        import warnings

                        warnings.warn(f"{self.path}: no layout stored ({exc})", RuntimeWarning,
                                      stacklevel=2)
                error = _close_stream(self._stream, timeout)
                complete = keep and has_footer(self._write_path)
                if not keep:
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(self._write_path)
                    return
                if complete:
                    os.replace(self._write_path, self.path)
                else:
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(self._write_path)
            if error is not None:
                if not self._tee_to_viewer or not complete:
                    raise RuntimeError(f"could not complete {self.path}: {error}") from error
                import warnings

                warnings.warn(f"the viewer did not receive everything ({error}); "
                              f"{self.path} is complete", RuntimeWarning, stacklevel=2)
            elif not complete:
                raise RuntimeError(f"could not complete {self.path}: the recording has no "
                                   "footer; the previous file (if any) is untouched")

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # Ctrl-C keeps what was logged (a user stopping a long run wants to look at it); a
        # failure discards the file so that it never replaces a good earlier one.
        self.close(keep=exc_type is None or issubclass(exc_type, KeyboardInterrupt))

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"Recording({str(self.path)!r}, application_id={self.application_id!r}, {state})"

    # -- plumbing ----------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"recording {self.path} is closed")

    def _log(self, entity: str, *archetypes, static: bool = False, frame=None, t=None) -> None:
        """Log on exactly the requested timelines (the stream's time cursor is reset)."""
        self._check_open()
        with self._lock:
            if static:
                self._stream.log(entity, *archetypes, static=True)
                return
            self._stream.reset_time()
            if frame is not None:
                self._stream.set_time(FRAME_TIMELINE, sequence=int(frame))
            if t is not None:
                self._stream.set_time(SIM_TIMELINE, duration=float(t))
            try:
                self._stream.log(entity, *archetypes)
            finally:
                self._stream.reset_time()

    def log(self, entity: str, *archetypes, static: bool = False, frame=None, t=None) -> None:
        """Log any rerun archetypes at ``entity`` on the ``frame`` / ``sim_time`` timelines
        (static when neither is given and ``static`` is True)."""
        self._log(entity, *archetypes, static=static, frame=frame, t=t)

    @staticmethod
    def _transform(T: np.ndarray, **kw) -> rr.Transform3D:
        return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3], **kw)

    # -- cameras and images --------------------------------------------------------------

    def log_camera(self, name: str, camera, T_world_cam, image=None, frame=None,
                   image_plane_distance: float | None = None) -> None:
        """Camera ``rig/{name}``: pose, pinhole intrinsics and optionally an image.

        Parameters
        ----------
        name : str
            e.g. ``"left"``.
        camera : CameraModel
            Uses ``K`` (3×3, skew included) and ``image_size`` ``(width, height)``;
            distortion cannot be shown by a pinhole and is ignored.
        T_world_cam : array, shape (4, 4)
            Camera pose (camera coordinates to world), e.g. ``T_world_left`` and for the
            right camera ``calibration.poses.stereo_right_pose(T_world_left, R, T)``.
        image : array (H, W) or (H, W, 3|4), optional
            Logged with :meth:`log_image`.
        frame : int, optional
            Timeline ``frame``; static when None.
        """
        T = check_transform(T_world_cam, name="T_world_cam")
        K = np.asarray(camera.K, dtype=float).copy()
        K[0, 2] += PIXEL_OFFSET
        K[1, 2] += PIXEL_OFFSET
        w, h = (int(v) for v in getattr(camera, "image_size", (0, 0)))
        if (w <= 0 or h <= 0) and image is not None:
            h, w = np.asarray(image).shape[:2]
        color = CAMERA_COLORS.get(name)
        pinhole = rr.Pinhole(
            image_from_camera=K,
            resolution=[w, h] if w > 0 and h > 0 else None,
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=image_plane_distance,
            color=color,
        )
        self._log(f"rig/{name}", self._transform(T), pinhole, static=frame is None, frame=frame)
        self._seen.add_points(T[:3, 3])
        if image is not None:
            self.log_image(name, image, frame=frame)

    def log_image(self, name: str, image, frame=None, color_model: str | None = None,
                  t=None) -> None:
        """Image at ``rig/{name}/image`` on ``frame`` and/or ``sim_time = t`` (static when
        both are None: a static image would shadow every temporal one of the camera).

        ``color_model``: e.g. ``"BGR"`` for OpenCV colour images; default L / RGB / RGBA
        from the channel count.
        """
        img = np.asarray(image)
        if img.ndim not in (2, 3):
            raise ValueError(f"image must be (H, W) or (H, W, C), got {img.shape}")
        self._log(f"rig/{name}/image", rr.Image(img, color_model=color_model),
                  static=frame is None and t is None, frame=frame, t=t)

    def log_corners(self, name: str, frame: int, detected, reprojected,
                    exaggerate: float = 10.0) -> None:
        """Detected and reprojected corners and their residuals in ``rig/{name}/image``,
        drawn as :data:`DETECTED_STYLE`, :data:`REPROJECTED_STYLE`, :data:`RESIDUAL_STYLE`.

        Parameters
        ----------
        detected, reprojected : array, shape (N, 2)
            Pixels (project convention); rows with NaN in either are skipped.
        exaggerate : float
            Residual arrows ``reprojected → detected`` are drawn ``exaggerate`` times longer.
        """
        d = _as_points(detected, 2, "detected")
        r = _as_points(reprojected, 2, "reprojected")
        if d.shape != r.shape:
            raise ValueError(f"detected {d.shape} and reprojected {r.shape} differ in shape")
        ok = np.all(np.isfinite(d), axis=1) & np.all(np.isfinite(r), axis=1)
        d, r = d[ok] + PIXEL_OFFSET, r[ok] + PIXEL_OFFSET
        base = f"rig/{name}/image"
        self._log(f"{base}/detected", rr.Points2D(d, **DETECTED_STYLE), frame=frame)
        self._log(f"{base}/reprojected", rr.Points2D(r, **REPROJECTED_STYLE), frame=frame)
        self._log(f"{base}/residuals",
                  rr.Arrows2D(origins=r, vectors=float(exaggerate) * (d - r), **RESIDUAL_STYLE),
                  frame=frame)

    def log_board_pose(self, frame: int, T_world_board, board_points, name: str = "board",
                       axis_length: float = 0.05) -> None:
        """Calibration board ``{name}``: pose, its points (board frame) and, for a planar
        grid, the board as a textured quad (:func:`board_quad`) at ``frame``."""
        T = check_transform(T_world_board, name="T_world_board")
        P = _as_points(board_points, 3, "board_points")
        self._log(name, self._transform(T), rr.TransformAxes3D(axis_length), frame=frame)
        self._log(f"{name}/points", rr.Points3D(P, colors=[230, 230, 230], radii=-2.0),
                  frame=frame)
        self._seen.add_points(P @ T[:3, :3].T + T[:3, 3])
        quad = board_quad(P)
        if quad is not None:
            corners, texture = quad
            self._log(f"{name}/plane",
                      rr.Mesh3D(vertex_positions=corners, triangle_indices=[[0, 1, 2], [0, 2, 3]],
                                vertex_texcoords=[[0, 0], [1, 0], [1, 1], [0, 1]],
                                albedo_texture=texture),
                      frame=frame)

    # -- 3D content ------------------------------------------------------------------

    def log_points3d(self, path: str, points, colors=None, radii=None, labels=None,
                     frame=None, t=None, show_labels: bool | None = None) -> None:
        """Points3D (world coordinates unless ``path`` is under a transformed entity).

        ``show_labels=False`` keeps the labels off the 3-D view (the viewer still shows them
        when a point is hovered or selected); None lets the viewer decide (it draws them).
        """
        P = _as_points(points, 3, "points")
        self._log(path, rr.Points3D(P, colors=colors, radii=radii, labels=labels,
                                    show_labels=show_labels),
                  static=frame is None and t is None, frame=frame, t=t)
        self._seen.add_points(P)

    def log_ellipsoids(self, path: str, centers, covariances, n_sigma: float = 3.0,
                       colors=None, frame=None, t=None) -> None:
        """Uncertainty ellipsoids: half sizes and rotations from the covariances' eigenvectors.

        Parameters
        ----------
        centers : array, shape (N, 3)
        covariances : array, shape (N, 3, 3)
        n_sigma : float
            Half sizes are ``n_sigma`` standard deviations along each principal axis.
        """
        c = _as_points(centers, 3, "centers")
        half, R = ellipsoid_axes(covariances, n_sigma)
        if half.shape[0] != c.shape[0]:
            raise ValueError(f"{c.shape[0]} centers but {half.shape[0]} covariances")
        self._log(path,
                  rr.Ellipsoids3D(centers=c, half_sizes=half,
                                  quaternions=quaternion_xyzw_from_matrix(R), colors=colors),
                  static=frame is None and t is None, frame=frame, t=t)

    def log_path3d(self, path: str, points, t=None, frame=None, color=None,
                   radius: float | None = None) -> None:
        """Tool-tip path as a line strip.

        ``t`` may be a scalar (the whole strip at that ``sim_time``) or an array (T,) of the
        points' times: the strip is then logged growing, ``points[:k+1]`` at ``t[k]``.
        """
        P = _as_points(points, 3, "points")
        kw = dict(colors=color, radii=radius)
        if t is not None and np.ndim(t) == 1:
            ts = np.asarray(t, dtype=float)
            if ts.shape[0] != P.shape[0]:
                raise ValueError(f"{P.shape[0]} points but {ts.shape[0]} times")
            for k in range(P.shape[0]):
                self._log(path, rr.LineStrips3D([P[: k + 1]], **kw), frame=frame, t=ts[k])
            return
        self._log(path, rr.LineStrips3D([P], **kw), static=frame is None and t is None,
                  frame=frame, t=t)

    # -- the robot ------------------------------------------------------------------------

    def log_robot_urdf(self, robot, T_world_base=None, use_loader: bool = True) -> None:
        """Log the robot once (static) from its URDF and prepare joint animation.

        Parameters
        ----------
        robot : guidance.urdf_robot.UrdfRobot
            E.g. ``guidance.Puma560()``: its ``urdf_path`` (the link geometry is drawn from
            it), its joint tree ``joints`` (``{joint: (parent link, child link)}``) and
            ``root_link``, and ``link_placements(q)`` (``(link, T_base_link)`` at joints
            ``q``): the link transforms are the model the arm is commanded with, so the arm
            shown is the arm driven, and the URDF is read once per run, by the robot.
        T_world_base : array, shape (4, 4), optional
            Pose of the URDF root link in the world (identity: the world is the base frame).
        use_loader : bool
            With it (default) rerun's own URDF support (``rr.urdf.UrdfTree``) logs the link
            geometry and static joint transforms under ``{robot_prefix}``, frames named
            ``{robot_prefix}/{link}``.  If the loader fails (e.g. missing mesh files) or
            ``use_loader=False``, the arm is drawn as line segments between joint origins,
            one entity per link in its own frame.
        """
        urdf_path = Path(robot.urdf_path)
        if not urdf_path.is_file():
            raise FileNotFoundError(f"URDF not found: {urdf_path}")
        T_wb = (np.eye(4) if T_world_base is None
                else check_transform(T_world_base, name="T_world_base"))
        prefix = self.robot_prefix
        fp = f"{prefix}/"
        root = robot.root_link
        loader = None
        if use_loader:
            try:
                tree = rr.urdf.UrdfTree.from_file_path(
                    urdf_path, prefix, frame_prefix=fp,
                    static_transform_entity_path=f"{prefix}/tf_static")
                self._check_open()
                tree.log_urdf_to_recording(self._stream)
                loader = tree
            except Exception as err:  # noqa: BLE001 - fall back to drawing the arm
                self.log_text(f"{prefix}/log", f"URDF loader failed ({err}); drawing links",
                              "WARN")
        self._urdf = {"robot": robot, "joints": dict(robot.joints), "prefix": fp,
                      "root": root, "loader": loader, "T_world_base": T_wb}
        neutral = list(robot.link_placements(np.zeros(len(robot.joint_names))))
        self._frame_arm(neutral)
        self._log(f"{prefix}/world_from_base",
                  self._transform(T_wb, parent_frame=WORLD_FRAME, child_frame=fp + root),
                  static=True)
        if loader is None:
            T_neutral = self._link_transforms(neutral)
            self._draw_links(T_neutral, fp)
            # Static joint transforms at the neutral configuration (as the loader does).
            for jname, T in T_neutral.items():
                parent, child = robot.joints[jname]
                self._log(f"{prefix}/tf_static/{jname}",
                          self._transform(T, parent_frame=fp + parent, child_frame=fp + child),
                          static=True)

    def _link_transforms(self, placements) -> dict[str, np.ndarray]:
        """``T_parent_child`` (4×4) of every URDF joint from the robot's link ``placements``
        (``(link, T_base_link)`` pairs at some joint values)."""
        P = dict(placements)
        return {jname: np.linalg.inv(P[parent]) @ P[child]
                for jname, (parent, child) in self._urdf["joints"].items()}

    def _draw_links(self, T_neutral: dict[str, np.ndarray], fp: str) -> None:
        """The arm without geometry: a segment from each link's origin to its children's."""
        joints = self._urdf["joints"]
        children: dict[str, list[np.ndarray]] = {}
        for jname, (parent, _child) in joints.items():
            children.setdefault(parent, []).append(T_neutral[jname][:3, 3])
        for link, ends in children.items():
            strips = [np.array([np.zeros(3), e]) for e in ends]
            self._log(f"{self.robot_prefix}/links/{link}", rr.CoordinateFrame(fp + link),
                      rr.LineStrips3D(strips, radii=0.01, colors=[255, 160, 40]),
                      rr.TransformAxes3D(0.05), static=True)
        leaves = {c for _p, c in joints.values()} - set(children)
        for link in leaves:
            self._log(f"{self.robot_prefix}/links/{link}", rr.CoordinateFrame(fp + link),
                      rr.TransformAxes3D(0.05), static=True)

    def _frame_arm(self, placements) -> None:
        """The arm's link origins (``(link, T_base_link)`` placements) into the scene's box,
        so that the 3-D view frames the arm wherever it reaches (:func:`rig.viz.layout.
        scene_eye`)."""
        T_wb = self._urdf["T_world_base"]
        origins = np.array([T[:3, 3] for _link, T in placements])
        self._seen.add_points(origins @ T_wb[:3, :3].T + T_wb[:3, 3], pad=ARM_PADDING)

    def joint_transforms(self, joint_names, q) -> dict[str, np.ndarray]:
        """``T_parent_child`` of each named joint at the given joint values (the robot's
        forward kinematics).  Joints not named are at zero.
        """
        names = list(joint_names)
        Ts = self._link_transforms(self._urdf_placements(names, q))
        return {n: Ts[n] for n in names}

    def _urdf_placements(self, names: list, q) -> list:
        """The robot's link placements with the ``names`` joints at ``q``, the others at 0."""
        full = self._full_joints(names, q)  # says so first if no robot was logged
        return list(self._urdf["robot"].link_placements(full))

    def _full_joints(self, joint_names, q) -> np.ndarray:
        """All the robot's joint values, the named ones at ``q``, the others at zero."""
        if self._urdf is None:
            raise RuntimeError("call log_robot_urdf first")
        movable = list(self._urdf["robot"].joint_names)
        names = list(joint_names)
        qv = np.asarray(q, dtype=float).reshape(-1)
        if len(names) != qv.size:
            raise ValueError(f"{len(names)} joint names but {qv.size} values")
        full = np.zeros(len(movable))
        for n, v in zip(names, qv, strict=True):
            if n not in movable:
                raise KeyError(f"joint {n!r} not in the URDF (movable joints: {movable})")
            full[movable.index(n)] = v
        return full

    def log_joint_transforms(self, joint_names, q, t: float, frame=None) -> None:
        """Move the arm: one temporal Transform3D per named joint at ``sim_time = t``.

        Logged at ``{robot_prefix}/joint_transforms/{joint}`` with the joint's parent/child
        link frames, so it overrides the URDF's static transform from time ``t`` on.
        """
        names = list(joint_names)
        placements = self._urdf_placements(names, q)
        Ts = self._link_transforms(placements)
        self._frame_arm(placements)
        fp = self._urdf["prefix"]
        for n in names:
            T = Ts[n]
            parent, child = self._urdf["joints"][n]
            self._log(f"{self.robot_prefix}/joint_transforms/{n}",
                      self._transform(T, parent_frame=fp + parent, child_frame=fp + child),
                      t=t, frame=frame)

    # -- plots and logs -------------------------------------------------------------------

    def log_scalar(self, path: str, value, frame=None, t=None) -> None:
        """Scalar (or a vector of series) for time plots (RMS, IK error, joint angles…)."""
        v = np.atleast_1d(np.asarray(value, dtype=float))
        if v.ndim != 1:
            raise ValueError(f"value must be a scalar or 1-D, got shape {v.shape}")
        self._log(path, rr.Scalars(v), frame=frame, t=t)
        self._seen.add_scalars(path, v, {FRAME_TIMELINE: frame, SIM_TIMELINE: t})

    def log_text(self, path: str, text: str, level: str = "INFO", frame=None, t=None) -> None:
        """Text-log entry; level one of TRACE DEBUG INFO WARN ERROR CRITICAL."""
        lvl = str(level).upper()
        if lvl == "WARNING":
            lvl = "WARN"
        if lvl not in _LEVELS:
            raise ValueError(f"level must be one of {sorted(_LEVELS)}, got {level!r}")
        self._log(path, rr.TextLog(str(text), level=lvl), frame=frame, t=t)

    def log_text_rows(self, path: str, text: str, level: str = "INFO", frame=None,
                      t=None) -> None:
        """:meth:`log_text` once per non-empty line of ``text``: the log view shows one
        line per row, so a multi-line entry (a summary, a report) was cut to its first.  A
        line longer than :data:`LOG_ROW_CHARS` goes on in rows of its own, indented, cut
        between words (the view cuts a row at its pane's width)."""
        import textwrap

        for line in str(text).splitlines():
            if not line.strip():
                continue
            if len(line) <= LOG_ROW_CHARS:  # tables keep their columns
                rows = [line]
            else:
                rows = textwrap.wrap(line, LOG_ROW_CHARS, subsequent_indent="    ",
                                     break_long_words=False, break_on_hyphens=False)
            for row in rows:
                self.log_text(path, row, level, frame=frame, t=t)

    def log_histogram(self, path: str, values, bins: int | np.ndarray = 30,
                      range: tuple[float, float] | None = None, frame=None, t=None,
                      color=None) -> tuple[np.ndarray, np.ndarray]:
        """Distribution of ``values`` (e.g. residual norms) as a BarChart (bars in ``color``,
        RGB(A), e.g. the camera's :data:`CAMERA_COLORS`); returns ``(counts, edges)`` of
        ``np.histogram``.  Non-finite values are dropped."""
        v = np.asarray(values, dtype=float).reshape(-1)
        v = v[np.isfinite(v)]
        counts, edges = np.histogram(v, bins=bins, range=range)
        self._log(path,
                  rr.BarChart(counts.astype(np.float64), abscissa=0.5 * (edges[:-1] + edges[1:]),
                              widths=np.diff(edges), color=color),
                  static=frame is None and t is None, frame=frame, t=t)
        return counts, edges


__all__ = [
    "CAMERA_COLORS",
    "DETECTED_STYLE",
    "REPROJECTED_STYLE",
    "RESIDUAL_STYLE",
    "FRAME_TIMELINE",
    "PIXEL_OFFSET",
    "SIM_TIMELINE",
    "WORLD_FRAME",
    "WORLD_VIEW_COORDINATES",
    "Recording",
    "board_quad",
    "ellipsoid_axes",
    "quaternion_xyzw_from_matrix",
]
