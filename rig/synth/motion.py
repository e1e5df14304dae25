"""Free-running synthetic cameras: a board moved smoothly in time, each camera on its own clock.

The board follows a smooth path (:class:`BoardPath`): quintic splines (C⁴, so no jumps in
the jerk that a cubic spline has at its knots) of the position and of the rotation vector
through random key poses (tilts ≤ 45°, so the rotation vectors stay far from π)
(:func:`rig.synth.render.random_board_poses`, visited in nearest-neighbour order), timed so
that its corners move ``speed_px`` pixels per left frame on average in the left image
(key poses far apart get poses slerped in between, so the speed stays within a few
times that; it varies through the turns).

Clocks (the convention of :mod:`rig.stereo.sync`): the left camera's timeline is the true
time; the right camera's runs ``offset`` seconds ahead, *right = left + offset*: its frame
stamped ``s`` shows the instant ``s − offset``.  Each camera has its own frame rate.  A frame
stamped ``s`` is exposed over ``[s − exposure/2, s + exposure/2]``: motion blur is the
average of sub-frame renders over that interval.  With a line delay ``d`` (a rolling
shutter), row ``v`` is exposed ``d · v`` later (row 0 at the stamp, Kalibr's convention;
:mod:`rig.synth.rolling_shutter` renders each row at its own instant).

:func:`make_free_running_sequence` writes the frames (image folders with EuRoC/ASL
``data.csv`` stamps and stamp-named files, or one video per camera) and
``ground_truth.json`` with the true offset.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial.transform import Rotation, Slerp
from tqdm import tqdm

from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.io.atomic import atomic_write_text, write_image
from rig.stereo.rig import StereoRig
from rig.stereo.sync import Track
from rig.synth.render import (
    DEFAULT_BOARD,
    default_rig,
    random_board_poses,
    render_board,
    truth_rig_dict,
)
from rig.synth.rolling_shutter import render_rolling
from rig.targets.boards import Board, parse_board

__all__ = ["BoardPath", "make_free_running_sequence", "smooth_board_path", "STAMP_BASE_NS"]

#: Stamps are written as nanoseconds since the epoch from this base (2023-11-14 22:13:20).
STAMP_BASE_NS = 1_700_000_000_000_000_000


@dataclass
class BoardPath:
    """A smooth board trajectory ``T_leftcam_board(t)`` on ``[t_start, t_end]`` (s)."""

    position: object  # scipy BSpline, t -> (N, 3) metres
    rotation: object  # scipy BSpline, t -> (N, 3) rotation vectors
    t_start: float
    t_end: float

    def poses(self, t) -> np.ndarray:
        """``T_leftcam_board`` at the times ``t`` (s), shape (N, 4, 4)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if np.any(t < self.t_start - 1e-9) or np.any(t > self.t_end + 1e-9):
            raise ValueError(f"times outside the path's [{self.t_start:.3f}, "
                             f"{self.t_end:.3f}] s")
        M = np.tile(np.eye(4), (len(t), 1, 1))
        M[:, :3, :3] = rotation_from_rvec(self.rotation(t))
        M[:, :3, 3] = self.position(t)
        return M


def _left_corners(rig: StereoRig, board: Board, M: np.ndarray) -> np.ndarray:
    """Board corners in the left image for poses ``M (N, 4, 4)``, shape (N, C, 2)."""
    X = board.object_points()
    Xc = np.einsum("nij,cj->nci", M[:, :3, :3], X) + M[:, None, :3, 3]
    return rig.left.project(Xc.reshape(-1, 3)).reshape(len(M), len(X), 2)


def _subdivide(M: np.ndarray, chord: np.ndarray, step_px: float) -> np.ndarray:
    """Key poses ``M (K, 4, 4)`` with poses inserted (position lerp, rotation slerp) so that
    no chord between neighbours is much longer than ``step_px``: with uniform knots every
    knot interval then covers a similar distance, and the speed stays within a few × mean."""
    out = [M[0]]
    for k, c in enumerate(chord):
        n = max(1, int(np.ceil(c / step_px)))
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(M[k:k + 2, :3, :3]))
        for f in np.arange(1, n + 1) / n:
            P = np.eye(4)
            P[:3, :3] = slerp([f]).as_matrix()[0]
            P[:3, 3] = (1 - f) * M[k, :3, 3] + f * M[k + 1, :3, 3]
            out.append(P)
    return np.asarray(out)


#: Key poses re-ordered as one nearest-neighbour tour; beyond, batches are appended
#: (:func:`smooth_board_path`).  128 keys last about 10 s at 10 px per frame.
TOUR_KEYS = 128


def smooth_board_path(rig: StereoRig, board: Board | str, t_start: float, t_end: float,
                      fps: float, speed_px: float = 10.0, seed=None,
                      **pose_options) -> BoardPath:
    """A smooth board path covering ``[t_start, t_end]`` (s).

    Parameters
    ----------
    rig : StereoRig
    board : Board or str
    t_start, t_end : float
        Time span to cover (left timeline, s).
    fps : float
        Left frame rate: ``speed_px`` is per left frame.
    speed_px : float
        Mean corner speed in the left image (px per frame).
    seed : int or Generator, optional
    pose_options
        Passed to :func:`rig.synth.render.random_board_poses`.

    Returns
    -------
    BoardPath
    """
    board = parse_board(board)
    rng = np.random.default_rng(seed)
    need_px = (t_end - t_start) * fps * speed_px
    keys: list[np.ndarray] = []
    length = 0.0
    while length < 1.3 * need_px or len(keys) < 4:
        batch = random_board_poses(rig, board, 4, seed=rng, **pose_options)
        # nearest-neighbour order keeps the path short and inside the views; a long path
        # appends each batch in that order from its last key instead (re-ordering all keys
        # shortens the tour as they grow denser: the loop would not end for minutes of motion)
        start = max(0, len(keys) - 1) if len(keys) >= TOUR_KEYS else 0
        keys += batch
        uv = _left_corners(rig, board, np.asarray(keys[start:]))
        order, left = [0], set(range(1, len(uv)))
        while left:
            d = {j: np.mean(np.linalg.norm(uv[j] - uv[order[-1]], axis=1)) for j in left}
            order.append(min(d, key=d.get))
            left.discard(order[-1])
        keys[start:] = [keys[start + j] for j in order]
        uv = _left_corners(rig, board, np.asarray(keys))
        chord = np.mean(np.linalg.norm(np.diff(uv, axis=0), axis=2), axis=1)
        length = float(chord.sum())
    M = _subdivide(np.asarray(keys), chord, step_px=6 * speed_px)
    # uniform knots: with chord-length knots a quintic oscillates wildly where short and
    # long chords meet; the time rescaling below restores the mean speed
    s = np.arange(len(M), dtype=float)
    rv = rvec_from_rotation(M[:, :3, :3])
    path = BoardPath(make_interp_spline(s, M[:, :3, 3], k=5),
                     make_interp_spline(s, rv, k=5), 0.0, float(s[-1]))
    dense = np.linspace(0, s[-1], 40 * len(s))
    arc = np.mean(np.linalg.norm(np.diff(_left_corners(rig, board, path.poses(dense)),
                                         axis=0), axis=2), axis=1).sum()
    # time = (arc length in px) / (px per second), uniform in u: the board slows down and
    # speeds up with the spline (a varying speed is what fixes a time offset)
    times = t_start + s * arc / (speed_px * fps * s[-1])
    return BoardPath(make_interp_spline(times, M[:, :3, 3], k=5),
                     make_interp_spline(times, rv, k=5), float(times[0]), float(times[-1]))


def projected_track(path: BoardPath, board: Board, camera, T_cam_left: np.ndarray,
                    instants, stamps, sigma: float, rng: np.random.Generator) -> Track:
    """The corners one camera would report along ``path``, without rendering.

    Exact projections of the board at ``instants`` (s, on the path's clock) plus Gaussian
    noise ``sigma`` (px), all or none per frame as a chessboard detector reports them (none
    when a corner comes within 5 px of the border); stamped ``stamps``.  ``T_cam_left`` (4, 4)
    maps the rig's left frame into this camera's.
    """
    X = board.object_points()
    ids, corners = [], []
    w, h = camera.image_size
    for M in path.poses(instants):
        T = T_cam_left @ M
        uv = camera.project(X @ T[:3, :3].T + T[:3, 3])
        if np.all((uv > 5) & (uv < [w - 6, h - 6])):
            ids.append(np.arange(len(X)))
            corners.append(uv + rng.normal(0.0, sigma, uv.shape))
        else:
            ids.append(np.zeros(0, int))
            corners.append(np.zeros((0, 2)))
    return Track(np.asarray(stamps, float), ids, corners)


def _render_exposed(camera, path: BoardPath, T_cam_left: np.ndarray, t_mid: float,
                    exposure: float, n_sub: int, board: Board, noise: float, lighting,
                    supersample: int, rng, line_delay: float = 0.0) -> np.ndarray:
    """One frame exposed over ``[t_mid − exposure/2, t_mid + exposure/2]`` (mean of renders),
    row ``v`` ``line_delay · v`` later."""
    ts = t_mid + exposure * ((np.arange(n_sub) + 0.5) / n_sub - 0.5) if exposure > 0 \
        else np.array([t_mid])
    acc = np.zeros(camera.image_size[::-1], dtype=np.float32)
    for t, M in zip(ts, path.poses(ts), strict=True):
        if line_delay > 0:
            acc += render_rolling(camera, lambda times: T_cam_left @ path.poses(times), t,
                                  line_delay, board, supersample=supersample,
                                  lighting=lighting)
            continue
        T = T_cam_left @ M
        acc += render_board(camera, (rvec_from_rotation(T[:3, :3]), T[:3, 3]), board,
                            supersample=supersample, lighting=lighting)
    img = acc / len(ts)
    if noise > 0:
        img = img + rng.normal(0.0, noise, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _euroc_csv(stamps_ns, names) -> str:
    rows = ["#timestamp [ns],filename"] + [f"{s},{n}" for s, n in zip(stamps_ns, names,
                                                                        strict=True)]
    return "\n".join(rows) + "\n"


class _Sink:
    """Where one camera's rendered frames go: stamp-named PNGs + data.csv, or a video."""

    def __init__(self, out: Path, fmt: str, side: str, size, rate: float, stamp_ns: list):
        self.out, self.side, self.stamp_ns = out, side, stamp_ns
        self.names = [f"{s}.png" for s in stamp_ns]
        self.writer = self.tmp = None
        self.images: list = []
        self.keep = fmt in ("bag1", "bag2")  # the bag is written from memory at the end
        if fmt in ("mp4", "avi"):
            self.name = f"{side}.{fmt}"
            self.tmp = out / f".{side}.{os.getpid()}.tmp.{fmt}"
            fourcc = {"mp4": "mp4v", "avi": "MJPG"}[fmt]
            self.writer = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter_fourcc(*fourcc), rate,
                                          size, True)
            if not self.writer.isOpened():
                raise RuntimeError(f"cannot open a {fourcc} video writer for {self.tmp}")
        else:
            self.name = side
            (out / side).mkdir(exist_ok=True)

    def write(self, k: int, img: np.ndarray) -> None:
        if self.writer is not None:
            self.writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
            return
        write_image(self.out / self.side / self.names[k], img)
        if self.keep:
            self.images.append(img)

    def finish(self) -> list:
        if self.writer is not None:
            self.writer.release()
            self.writer = None
            os.replace(self.tmp, self.out / self.name)
        else:
            atomic_write_text(self.out / self.side / "data.csv",
                              _euroc_csv(self.stamp_ns, self.names))
        return self.images

    def close(self) -> None:
        if self.writer is not None:  # failed midway: no partial video left behind
            self.writer.release()
            self.tmp.unlink(missing_ok=True)


#: Topics of the synthetic bags: a raw left camera and a JPEG-compressed right one.
BAG_TOPICS = ("/cam0/image_raw", "/cam1/image_raw/compressed")


def _write_bag(out: Path, fmt: str, frames: dict, images: dict, drop_right, late_right):
    from rig.io.bags import write_stereo_bag

    name = "stereo.bag" if fmt == "bag1" else "stereo_bag2"
    dest = out / name
    if dest.is_dir():
        import shutil

        shutil.rmtree(dest)
    dest.unlink(missing_ok=True)
    streams = {}
    for topic, side, compressed in ((BAG_TOPICS[0], "left", False),
                                    (BAG_TOPICS[1], "right", True)):
        idx = [k for k in range(len(images[side]))
               if not (side == "right" and k in set(drop_right))]
        stamps = np.array([frames[side][k]["stamp_ns"] for k in idx], dtype=np.int64)
        # a "late" frame is received three frame periods after its stamp: out of order
        period = int(np.median(np.diff(stamps))) if len(stamps) > 1 else 0
        received = stamps + np.array([3 * period if (side == "right" and k in set(late_right))
                                      else 0 for k in idx], dtype=np.int64)
        streams[topic] = (stamps, [images[side][k] for k in idx], compressed, received)
    write_stereo_bag(dest, fmt, streams)
    return name, list(BAG_TOPICS)


def make_free_running_sequence(out_dir, n_frames: int = 90, fps: float = 30.0,
                               fps_right: float | None = None, offset: float = 0.0,
                               exposure: float = 0.0, speed_px: float = 10.0,
                               fmt: str = "png", noise: float = 1.0,
                               board: Board | str = DEFAULT_BOARD,
                               rig: StereoRig | None = None, supersample: int = 3,
                               lighting: float = 0.1, seed: int | None = 0,
                               progress: bool = True, drop_right=(), late_right=(),
                               line_delay: float | tuple = 0.0, cameras=("left", "right"),
                               **pose_options) -> dict:
    """Render two free-running cameras watching a smoothly moving board; write them.

    Parameters
    ----------
    out_dir : path
        ``fmt="png"``: ``left/`` and ``right/`` hold ``<stamp ns>.png`` and an EuRoC/ASL
        ``data.csv`` (``#timestamp [ns],filename``); ``"mp4"``/``"avi"``: ``left.<fmt>``
        and ``right.<fmt>`` at their own frame rates (container stamps from 0);
        ``"bag1"``/``"bag2"``: ``stereo.bag`` (ROS 1) or ``stereo_bag2/`` (ROS 2, sqlite3)
        with a raw ``mono8`` topic ``/cam0/image_raw`` and a JPEG
        ``/cam1/image_raw/compressed`` one, header-stamped, plus the same frames as PNG
        folders (for comparison).  Always ``ground_truth.json``.
    n_frames : int
        Left frames; the right camera records the same duration at ``fps_right``.
    fps, fps_right : float
        Frame rates (Hz); ``fps_right`` defaults to ``fps``.
    offset : float
        Right = left + ``offset`` (s): the right frame stamped ``s`` shows instant
        ``s − offset``.
    exposure : float
        Exposure time (s); > 0 averages sub-frame renders (about one per pixel of motion,
        2–9 of them) for motion blur.
    speed_px : float
        Mean corner speed in the left image, px per left frame.
    fmt, noise, board, rig, supersample, lighting, seed, progress
        As :func:`rig.synth.render.make_stereo_sequence` (``lighting``: one gradient per
        camera for the whole recording).
    drop_right, late_right : sequences of int
        Bags only: right frames left out of the bag, and right frames received three
        periods late (so they arrive out of order).
    line_delay : float or (float, float)
        Rolling shutter of both cameras, or of the left and the right one (s per row; 0,
        default: a global shutter): row ``v`` of the frame stamped ``s`` shows the instant
        ``s + line_delay · v``.
    cameras : sequence of {"left", "right"}
        The cameras rendered (default both; ``("left",)``: one camera's recording).
    pose_options
        Passed to :func:`rig.synth.render.random_board_poses`.

    Returns
    -------
    ground_truth : dict
        As written: ``rig``, ``board``, ``sync`` (``offset_s``, ``convention``,
        ``fps_left``, ``fps_right``, ``exposure_s``), ``files`` and per camera ``frames``
        (``index``, ``stamp_ns``, ``time`` (the true instant, left timeline),
        ``T_leftcam_board``).
    """
    if fmt not in ("png", "mp4", "avi", "bag1", "bag2"):
        raise ValueError(f"fmt must be 'png', 'mp4', 'avi', 'bag1' or 'bag2', got {fmt!r}")
    fps_right = float(fps_right or fps)
    delays = dict(zip(("left", "right"), np.broadcast_to(np.asarray(line_delay, float), 2)
                      .tolist(), strict=True))
    if fps <= 0 or fps_right <= 0 or n_frames < 2 or exposure < 0 or min(delays.values()) < 0:
        raise ValueError("fps and fps_right must be > 0, n_frames ≥ 2, exposure ≥ 0 and "
                         "line_delay ≥ 0")
    board = parse_board(board)
    rig = rig or default_rig()
    rng = np.random.default_rng(seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_right = int(round(n_frames * fps_right / fps))
    stamps = {"left": np.arange(n_frames) / fps, "right": np.arange(n_right) / fps_right}
    instants = {"left": stamps["left"], "right": stamps["right"] - offset}
    # the path starts at a fixed time (unless the offset is larger), so that recordings
    # with different offsets but one seed show the left camera the same motion
    lo = -max(2.0, abs(offset)) - exposure
    readout = max(delays["left"] * rig.left.image_size[1],
                  delays["right"] * rig.right.image_size[1])
    hi = max(instants["left"][-1], instants["right"][-1]) + exposure + readout
    path = smooth_board_path(rig, board, lo, hi, fps, speed_px, seed=rng, **pose_options)
    n_sub = int(np.clip(np.ceil(speed_px * exposure * fps), 2, 9)) if exposure > 0 else 1
    T_right_left = np.eye(4)
    T_right_left[:3, :3], T_right_left[:3, 3] = rig.R, np.asarray(rig.T).reshape(3)
    cams = {"left": (rig.left, np.eye(4)), "right": (rig.right, T_right_left)}
    files, frames, kept = {}, {}, {}
    for side, (camera, T_cam_left) in ((s, cams[s]) for s in cameras):
        light = tuple(float(v) for v in rng.uniform(-lighting, lighting, 2))
        stamp_ns = [STAMP_BASE_NS + int(round(s * 1e9)) for s in stamps[side]]
        sink = _Sink(out, fmt, side, camera.image_size, fps if side == "left" else fps_right,
                     stamp_ns)
        files[side] = sink.name
        try:
            for k, t in enumerate(tqdm(instants[side], desc=f"rendering {side}",
                                       unit="frame", disable=not progress)):
                sink.write(k, _render_exposed(camera, path, T_cam_left, t, exposure, n_sub,
                                              board, noise, light, supersample, rng,
                                              delays[side]))
            kept[side] = sink.finish()
        finally:
            sink.close()
        frames[side] = [{"index": k, "stamp_ns": stamp_ns[k], "time": float(t),
                         "T_leftcam_board": M.tolist()}
                        for k, (t, M) in enumerate(zip(instants[side],
                                                       path.poses(instants[side]),
                                                       strict=True))]
    if fmt in ("bag1", "bag2"):
        files["bag"], files["topics"] = _write_bag(out, fmt, frames, kept, drop_right,
                                                   late_right)
    gt = {
        "rig": truth_rig_dict(rig),
        "convention": "X_right = R @ X_left + T; T_leftcam_board maps board into left camera",
        "board": board.spec,
        "format": fmt,
        "files": files,
        "sync": {"offset_s": float(offset), "offset_frames": float(offset * fps),
                 "convention": "right = left + offset: the right frame stamped s shows the "
                               "instant stamped s - offset on the left",
                 "fps_left": float(fps), "fps_right": fps_right, "exposure_s": float(exposure),
                 "line_delay_s": float(delays["left"]),
                 **({"line_delay_right_s": delays["right"]}
                    if delays["right"] != delays["left"] else {}),
                 "speed_px_per_frame": float(speed_px)},
        "render": {"supersample": supersample, "noise_sigma": noise, "lighting": lighting,
                   "seed": seed, "sub_frames": n_sub},
        "frames": frames,
        "bag": {"dropped_right": [int(k) for k in drop_right],
                "late_right": [int(k) for k in late_right]} if fmt.startswith("bag") else None,
    }
    atomic_write_text(out / "ground_truth.json", json.dumps(gt, indent=1))
    return gt
