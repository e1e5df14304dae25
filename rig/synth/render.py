"""Synthetic stereo rigs: board images rendered through the exact camera model.

Rendering is by inverse mapping.  Each output pixel is sampled at ``s²`` sub-pixel points
(``supersample=s``; an n-rooks lattice, see :func:`sample_offsets`; pixel centres at
integer coordinates as OpenCV); every sample is undistorted to a viewing ray with the camera's own
model (Newton's method, :func:`calibration.lenses.undistort_into`, as
``CameraModel.undistort_normalized``, to 1e-12 in normalized coordinates), the ray is
intersected with the board plane (the homography ``[r1 r2 t]⁻¹``), the board texture is
looked up analytically at the hit point (:meth:`rig.targets.boards.Board.texture`, or any
``texture(xy_board (N, 2)) -> intensities (N,)`` callback, values in [0, 1], NaN for "not
on the board"), and the samples are averaged (box-filter antialiasing).  Then, optionally,
a lighting gradient, a Gaussian blur and Gaussian noise are applied, in that order.

The undistorted sample grid of a camera is computed once and cached (about 1 s for
768 × 576 at 3 × 3); a frame then renders in ~0.2–0.4 s.

Rig conventions: the left camera frame is the rig frame; a point maps into the right
camera by ``X_right = R @ X_left + T``.  Board poses are ``T_leftcam_board``.
"""

from __future__ import annotations

import json
import os
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from calibration.board_warp import board_extent, warp_height
from calibration.camera import CameraModel
from calibration.lenses import (
    DISTORT_SCRATCH,
    UNDISTORT_SCRATCH,
    distort,
    distortion_into,
    undistort_into,
    undistortion_start_into,
)
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.errors import OutputPathError, SceneError
from rig.io.atomic import atomic_write_text, write_image
from rig.stereo.rig import StereoRig
from rig.targets.boards import Board, parse_board

__all__ = [
    "DEFAULT_BOARD",
    "default_rig",
    "make_stereo_sequence",
    "random_board_poses",
    "render_board",
    "render_stereo",
    "rig_from_truth_dict",
    "truth_rig_dict",
    "sample_offsets",
]

#: Default synthetic board: 10 × 7 squares of 35 mm (0.42 × 0.315 m with its margin), which
#: fills 40–90 % of the 768-pixel width between 0.6 and 1.5 m.
DEFAULT_BOARD = "chessboard:9x6:0.035"

#: Grey level (0–1) of the background around the board.
BACKGROUND = 0.45

#: A fisheye's samples from this angle off its axis on see the background (degrees): no board
#: in front of the camera is there (see :func:`_undistort_exact`).
FISHEYE_MAX_RAY_DEG = 89.9


def truth_rig_dict(rig: StereoRig) -> dict:
    """The rig entry of a synthetic sequence's ``ground_truth.json``: ``{"left", "right"``
    (camera dicts), ``"R"``, ``"T"}``, JSON-ready.  (The rig *file* format, with provenance
    and uncertainty, is :func:`rig.io.rigfiles.rig_to_dict`.)"""
    return {"left": rig.left.to_dict(), "right": rig.right.to_dict(),
            "R": np.asarray(rig.R).tolist(), "T": np.asarray(rig.T).reshape(3).tolist()}


def rig_from_truth_dict(d: dict) -> StereoRig:
    """Inverse of :func:`truth_rig_dict` (e.g. ``rig_from_truth_dict(ground_truth["rig"])``)."""
    return StereoRig(CameraModel.from_dict(d["left"]), CameraModel.from_dict(d["right"]),
                     np.asarray(d["R"], dtype=float), np.asarray(d["T"], dtype=float))


def default_rig() -> StereoRig:
    """The paper's §4.1 camera without its skew on the left, a slightly different one on the right.

    Left: :data:`rig.synth.paper_sim.PAPER_CAMERA` with γ = 0 (the stereo model has no skew):
    768 × 576, fx 850, fy 800, cx 380, cy 280, dist (0.2, 0.1, 0.001, 0.002).
    Right: fx 845, fy 798, cx 390, cy 284, dist (0.18, 0.09, −0.0008, 0.0015).  The right
    camera sits 0.12 m along +x of the left one (``T ≈ (−0.12, 0, 0)``), turned by
    ``rvec = (0.01, −0.02, 0.005)`` rad (≈1.3°).
    """
    left = CameraModel(850.0, 800.0, 380.0, 280.0, dist=(0.2, 0.1, 0.001, 0.002),
                       image_size=(768, 576))
    right = CameraModel(845.0, 798.0, 390.0, 284.0, dist=(0.18, 0.09, -0.0008, 0.0015),
                        image_size=(768, 576))
    R = rotation_from_rvec(np.array([0.01, -0.02, 0.005]))
    C_right = np.array([0.12, 0.0, 0.0])  # right camera centre in the left frame
    T = -R @ C_right
    return StereoRig(left, right, R, T)


# --------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------

_RAY_CACHE: OrderedDict = OrderedDict()
_BOX_CACHE: OrderedDict = OrderedDict()


def _undistort_exact(xy_d: np.ndarray, dist: np.ndarray, tol: float = 1e-12,
                     lens: str = "k1k2p1p2") -> np.ndarray:
    """Invert eq. (5) to ``tol`` by Newton's method from a 1st-order guess.

    The camera module's own :func:`calibration.lenses.undistort_into` on the model's one
    implementation (:func:`calibration.lenses.distortion_into`), started at
    ``2 xy_d − distort(xy_d)`` (for the fisheye at its equidistant ideal,
    :func:`calibration.lenses.undistortion_start_into`); raises if the residual stays above
    ``tol``.

    Parameters
    ----------
    xy_d : array, shape (..., 2)
        Distorted normalized coordinates.
    dist : array, shape (n_dist,)
        The lens's coefficients (``CameraModel.dist``).
    lens : str
        ``CameraModel.lens``.

    Returns
    -------
    xy : array, shape (..., 2)
        Ideal normalized coordinates; NaN for a fisheye's points from
        :data:`FISHEYE_MAX_RAY_DEG` off-axis on (``r_d ≥ θ_d`` there): rays at 90° and beyond
        have no normalized coordinates ``(X/Z, Y/Z)``, and in the last tenth of a degree
        before it (r = tan θ > 570) Newton's method does not reach ``tol``.
    """
    if lens == "fisheye":
        r_max = np.tan(np.deg2rad(FISHEYE_MAX_RAY_DEG))
        r_edge = distort(np.array([[r_max, 0.0]]), dist, lens=lens)[0, 0]
        seen = np.hypot(xy_d[..., 0], xy_d[..., 1]) < r_edge
        if not seen.all():
            out = np.full(xy_d.shape, np.nan)
            out[seen] = _undistort_exact(xy_d[seen], dist, tol, lens)
            return out
    rows = np.ascontiguousarray(np.moveaxis(xy_d.reshape(-1, 2), -1, 0))  # (2, n)
    scratch = np.empty((UNDISTORT_SCRATCH, rows.shape[1]))
    xy = np.empty_like(rows)
    if lens == "fisheye":
        undistortion_start_into(rows[0], rows[1], xy[0], xy[1], lens)
    else:
        first_x, first_y = distortion_into(rows[0], rows[1], dist, scratch[:DISTORT_SCRATCH],
                                           lens=lens)
        np.subtract(2.0 * rows[0], first_x, out=xy[0])
        np.subtract(2.0 * rows[1], first_y, out=xy[1])
    resid = undistort_into(rows[0], rows[1], dist, xy[0], xy[1], scratch, 90, tol, lens)
    if not resid < tol:
        raise RuntimeError(
            f"undistortion of the pixel grid did not converge (residual {resid:.2e}); "
            f"the distortion {dist} is not invertible over the image"
        )
    return xy.T.reshape(xy_d.shape)


def sample_offsets(supersample: int) -> np.ndarray:
    """Sub-pixel sample offsets of :func:`render_board`, shape (s², 2), in (−½, ½).

    An "n-rooks" rank-1 lattice of ``n = s²`` points ``((k + ½)/n, ({k g/n} + ½/n))``
    (``g`` maximizing the smallest distance between points, wrapped): every sample has its
    own column *and* row, so an edge near the pixel axes — the usual case for a board —
    is resolved in ``n`` steps instead of the ``s`` of a regular ``s × s`` grid.
    """
    n = supersample * supersample
    k = np.arange(n)
    if n == 1:
        return np.zeros((1, 2))
    best_g, best_d = 1, -1.0
    for g in range(1, n):
        if np.gcd(g, n) != 1:
            continue
        pts = np.stack([(k + 0.5) / n, ((k * g) % n + 0.5) / n], axis=-1)
        d = np.abs(pts[:, None] - pts[None])
        d = np.minimum(d, 1.0 - d)
        dist = np.sqrt((d ** 2).sum(-1)) + np.eye(n) * 9.0
        if dist.min() > best_d + 1e-12:
            best_g, best_d = g, dist.min()
    return np.stack([(k + 0.5) / n, ((k * best_g) % n + 0.5) / n], axis=-1) - 0.5


def pixel_sample_grid(camera: CameraModel, supersample: int, box=None) -> np.ndarray:
    """Ideal normalized coordinates of all sub-pixel samples, shape (H, W, s², 2) float32.

    ``box = (u0, v0, u1, v1)`` (integer pixels, end exclusive) restricts the grid to that
    window, shape (v1 − v0, u1 − u0, s², 2); the last few such windows are kept apart from
    the full-image grids (which are the expensive ones to recompute).
    """
    w, h = camera.image_size
    u0, v0, u1, v1 = (0, 0, w, h) if box is None else (int(b) for b in box)
    key = (tuple(camera.params), camera.lens, w, h, supersample) + (
        () if box is None else (u0, v0, u1, v1))
    cache = _RAY_CACHE if box is None else _BOX_CACHE
    grid = cache.get(key)
    if grid is not None:
        cache.move_to_end(key)
        return grid
    offs = sample_offsets(supersample)
    n = len(offs)
    out = np.empty((v1 - v0, u1 - u0, n, 2), dtype=np.float32)
    u = np.arange(u0, u1, dtype=np.float64)[None, :, None] + offs[None, None, :, 0]
    step = max(1, (1 << 20) // (max(u1 - u0, 1) * n))
    for r0 in range(v0, v1, step):
        rows = np.arange(r0, min(v1, r0 + step), dtype=np.float64)
        v = rows[:, None, None] + offs[None, None, :, 1]
        uv = np.stack(np.broadcast_arrays(u, v), axis=-1)
        out[r0 - v0:r0 - v0 + len(rows)] = _undistort_exact(camera.distorted_from_pixels(uv),
                                                            camera.dist, lens=camera.lens)
    cache[key] = out
    while len(cache) > 4:
        cache.popitem(last=False)
    return out


def _pose_matrix(T_cam_board) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(T_cam_board, tuple | list) and len(T_cam_board) == 2:
        R = rotation_from_rvec(np.asarray(T_cam_board[0], dtype=float).reshape(3))
        t = np.asarray(T_cam_board[1], dtype=float).reshape(3)
        return R, t
    M = np.asarray(T_cam_board, dtype=float)
    if M.shape not in ((4, 4), (3, 4)):
        raise ValueError(
            f"T_cam_board must be a 4×4 (or 3×4) matrix or an (rvec, tvec) pair, got {M.shape}"
        )
    return M[:3, :3], M[:3, 3]


def render_board(camera: CameraModel, T_cam_board, board: Board | str | None = None,
                 supersample: int = 3, *, texture=None, background: float = BACKGROUND,
                 blur_sigma: float = 0.0, noise_sigma: float = 0.0,
                 lighting: tuple[float, float] = (0.0, 0.0), rng=None,
                 warp=None, rows: tuple[int, int] | None = None,
                 rounded: bool = True) -> np.ndarray:
    """Render a board seen by a camera.

    Parameters
    ----------
    camera : CameraModel
        With ``image_size`` set.
    T_cam_board : array, shape (4, 4), or (rvec, tvec)
        Board pose in the camera frame.
    board : Board or str, optional
        Its :meth:`~rig.targets.boards.Board.texture` is used unless ``texture`` is given.
    supersample : int
        ``s²`` samples per pixel (1 = no antialiasing), see :func:`sample_offsets`.
    texture : callable, optional
        ``texture(xy_board (N, 2) float32) -> (N,)`` intensities in [0, 1], NaN off the board.
    background : float
        Intensity (0–1) where no board is hit.
    blur_sigma : float
        Gaussian blur sigma in pixels (0: none).
    noise_sigma : float
        Gaussian noise sigma in grey levels (0–255 scale).
    lighting : (float, float)
        Multiplicative gradient: intensity × ``(1 + gu (u/W − ½) + gv (v/H − ½))``.
    rng : numpy Generator or int, optional
        For the noise.
    warp : (float, float), optional
        ``(c_x, c_y)`` (board units): the board bent as :mod:`calibration.board_warp`
        models it, over the extent of its corners (needs ``board``).
    rows : (int, int), optional
        Render only rows ``r0`` to ``r1`` (end exclusive; no blur), shape (r1 − r0, W): a
        rolling shutter's band (:mod:`rig.synth.rolling_shutter`).
    rounded : bool
        Round and clip to uint8 (default); False returns the float32 intensities (0–255).

    Returns
    -------
    image : array, shape (H, W), uint8
    """
    w, h = camera.image_size
    if w <= 0 or h <= 0:
        raise ValueError("camera.image_size must be set (width, height) to render")
    if supersample < 1:
        raise ValueError(f"supersample must be ≥ 1, got {supersample}")
    if texture is None:
        if board is None:
            raise ValueError("give a board or a texture callback to render")
        texture = parse_board(board).texture
    R, t = _pose_matrix(T_cam_board)
    H = np.column_stack([R[:, 0], R[:, 1], t])
    Hi = np.linalg.inv(H).astype(np.float32)
    r0, r1 = (0, h) if rows is None else (int(rows[0]), int(rows[1]))
    if rows is not None and (blur_sigma > 0 or not 0 <= r0 < r1 <= h):
        raise ValueError(f"rows {rows}: give 0 ≤ r0 < r1 ≤ {h}, without blur")
    grid = pixel_sample_grid(camera, supersample)[r0:r1]
    x = grid[..., 0]
    y = grid[..., 1]
    wz = Hi[2, 0] * x + Hi[2, 1] * y + Hi[2, 2]
    front = wz > 0
    inv = np.where(front, 1.0 / np.where(front, wz, 1.0), np.float32(np.nan))
    bx = (Hi[0, 0] * x + Hi[0, 1] * y + Hi[0, 2]) * inv
    by = (Hi[1, 0] * x + Hi[1, 1] * y + Hi[1, 2]) * inv
    if warp is not None:
        bx, by = _warped_hits(R, t, x, y, bx, by, warp,
                              board_extent(parse_board(board).object_points()))
    xy = np.stack([bx.ravel(), by.ravel()], axis=-1)
    vals = np.asarray(texture(xy), dtype=np.float32).reshape(bx.shape)
    vals = np.where(np.isfinite(vals), vals, np.float32(background))
    img = vals.mean(axis=-1)
    if lighting[0] or lighting[1]:
        gu = (np.arange(w, dtype=np.float32) / w - 0.5) * lighting[0]
        gv = (np.arange(r0, r1, dtype=np.float32) / h - 0.5) * lighting[1]
        img = img * (1.0 + gu[None, :] + gv[:, None])
    img = img * 255.0
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if noise_sigma > 0:
        rng = np.random.default_rng(rng)
        img = img + rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    if not rounded:
        return img.astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _warped_hits(R, t, x, y, bx, by, warp, extent, iterations: int = 3):
    """Where the rays ``(x, y, 1)`` meet the warped board ``z = h(x_b, y_b)`` (board frame),
    from their hits ``bx, by`` of its plane: fixed-point steps along each ray (each shrinks
    the error by the board's slope times the ray's, ~0.02 for a millimetre on a 20 cm board).
    """
    o = (-R.T @ t).astype(np.float32)  # the camera centre in the board frame
    Rf = R.astype(np.float32)
    d = [Rf[0, k] * x + Rf[1, k] * y + Rf[2, k] for k in range(3)]  # Rᵀ (x, y, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_dz = 1 / d[2]
        for _ in range(iterations):
            s = (warp_height(bx, by, warp, extent) - o[2]) * inv_dz
            bx, by = o[0] + s * d[0], o[1] + s * d[1]
    return bx, by


def render_stereo(rig: StereoRig, T_left_board, board: Board | str, **kwargs):
    """Render both views of a board at pose ``T_leftcam_board``; returns (left, right)."""
    R, t = _pose_matrix(T_left_board)
    Rr = rig.R @ R
    tr = rig.R @ t + rig.T
    rng = np.random.default_rng(kwargs.pop("rng", None))
    left = render_board(rig.left, (rvec_from_rotation(R), t), board, rng=rng, **kwargs)
    right = render_board(rig.right, (rvec_from_rotation(Rr), tr), board, rng=rng, **kwargs)
    return left, right


# --------------------------------------------------------------------------------------
# Board trajectories
# --------------------------------------------------------------------------------------


def _outline_dense(board: Board, n: int = 8) -> np.ndarray:
    c = board.outline()
    pts = [c[k] + (c[(k + 1) % 4] - c[k]) * f for k in range(4) for f in np.linspace(0, 1, n,
                                                                                     endpoint=False)]
    return np.asarray(pts)


def _visible(camera: CameraModel, R, t, pts, margin_px: float) -> bool:
    X = pts @ R.T + t
    if np.any(X[:, 2] <= 0.05):
        return False
    # Seen from the printed side: the board normal (z) points away from the camera.
    if float(R[:, 2] @ t) <= 0:
        return False
    uv = camera.project(X)
    w, h = camera.image_size
    return bool(np.all((uv >= margin_px) & (uv <= [w - 1 - margin_px, h - 1 - margin_px])))


def random_board_poses(rig: StereoRig, board: Board | str, n: int, seed=None,
                       distance=(0.6, 1.5), max_tilt_deg: float = 45.0,
                       max_roll_deg: float = 25.0, margin_px: float = 8.0,
                       max_tries: int = 100000) -> list[np.ndarray]:
    """Random plausible board poses, the whole sheet visible in both cameras.

    Parameters
    ----------
    rig : StereoRig
    board : Board or str
    n : int
        Number of poses.
    seed : int or Generator, optional
    distance : (float, float)
        Range of the board centre's depth in the left camera (metres), sampled uniformly.
    max_tilt_deg : float
        Largest angle between the board normal and the left optical axis; the tilt axis is
        uniform in the board plane, the angle uniform in ``[0, max_tilt_deg]``.
    max_roll_deg : float
        Largest in-plane rotation about the normal.
    margin_px : float
        The sheet's outline stays this far inside both images.

    Returns
    -------
    poses : list of array, shape (4, 4)
        ``T_leftcam_board``.
    """
    board = parse_board(board)
    rng = np.random.default_rng(seed)
    outline = _outline_dense(board)
    x0, x1, y0, y1 = board.extent()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    w, h = rig.left.image_size
    poses = []
    for _ in range(max_tries):
        if len(poses) == n:
            break
        z = rng.uniform(*distance)
        uv = np.array([rng.uniform(0.2 * w, 0.8 * w), rng.uniform(0.2 * h, 0.8 * h)])
        xy = rig.left.undistort_normalized(uv)
        c_cam = np.array([xy[0] * z, xy[1] * z, z])
        tilt = np.deg2rad(rng.uniform(0.0, max_tilt_deg))
        phi = rng.uniform(0, 2 * np.pi)
        roll = np.deg2rad(rng.uniform(-max_roll_deg, max_roll_deg))
        R = rotation_from_rvec(tilt * np.array([np.cos(phi), np.sin(phi), 0.0])) \
            @ rotation_from_rvec(np.array([0.0, 0.0, roll]))
        t = c_cam - R @ centre_b
        if not _visible(rig.left, R, t, outline, margin_px):
            continue
        Rr, tr = rig.R @ R, rig.R @ t + rig.T
        if not _visible(rig.right, Rr, tr, outline, margin_px):
            continue
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = t
        poses.append(M)
    if len(poses) < n:
        raise SceneError(
            f"found only {len(poses)} of {n} board poses visible in both cameras; widen "
            "the distance range or use a smaller board"
        )
    return poses


# --------------------------------------------------------------------------------------
# Sequences on disk
# --------------------------------------------------------------------------------------


def _video_writer(path: Path, size: tuple[int, int], fps: float):
    fourcc = {"mp4": "mp4v", "avi": "MJPG"}[path.suffix.lower().lstrip(".")]
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, size, True)
    if not wr.isOpened():
        raise OutputPathError(f"cannot open a {fourcc} video writer for {path} (no such codec "
                              "in this OpenCV build?); try --format png")
    return wr


def make_stereo_sequence(out_dir, n_frames: int = 20, seed: int | None = 0,
                         fmt: str = "png", noise: float = 1.0, blur: float = 0.0,
                         board: Board | str = DEFAULT_BOARD, rig: StereoRig | None = None,
                         supersample: int = 3, lighting: float = 0.1, fps: float = 10.0,
                         side_by_side: bool = False, progress: bool = True,
                         **pose_options) -> dict:
    """Render a stereo sequence of a board and write it with its ground truth.

    Parameters
    ----------
    out_dir : path
        Created if needed.  ``fmt="png"`` writes ``left/NNNN.png`` and ``right/NNNN.png``;
        ``fmt="mp4"`` or ``"avi"`` writes ``left.mp4`` and ``right.mp4`` (mp4v / MJPG), or
        one ``stereo.mp4`` with the two views side by side when ``side_by_side``.  Always
        ``ground_truth.json``.
    n_frames : int
    seed : int, optional
        Seeds the poses, the lighting and the noise.
    fmt : {"png", "mp4", "avi"}
    noise : float
        Gaussian noise sigma (grey levels).
    blur : float
        Gaussian blur sigma (pixels).
    board : Board or str
    rig : rig.stereo.rig.StereoRig, optional
        Defaults to :func:`default_rig`.
    supersample : int
    lighting : float
        Largest lighting-gradient amplitude; each frame draws ``(gu, gv)`` uniformly in
        ``[−lighting, lighting]``.
    fps : float
        For videos.
    side_by_side : bool
        With a video format: one video of width 2 W, left view in the left half.
    pose_options
        Passed to :func:`random_board_poses` (``distance``, ``max_tilt_deg``, ...).

    Returns
    -------
    ground_truth : dict
        As written to ``ground_truth.json``: ``rig`` (``left``, ``right`` camera dicts, ``R``,
        ``T``), ``board`` (spec), ``format``, ``files``, ``render`` settings and ``frames``:
        a list of ``{"index", "T_leftcam_board" (4×4), "rvec", "tvec", "lighting"}``.
    """
    if fmt not in ("png", "mp4", "avi"):
        raise ValueError(f"fmt must be 'png', 'mp4' or 'avi', got {fmt!r}")
    if side_by_side and fmt == "png":
        raise ValueError("side_by_side needs a video format (fmt='mp4' or 'avi')")
    board = parse_board(board)
    rig = rig or default_rig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    poses = random_board_poses(rig, board, n_frames, seed=rng, **pose_options)
    wl, hl = rig.left.image_size
    files: dict = {}
    writers = {}
    # videos are written under temporary names and renamed once complete
    tmp_of = {}

    def video(key: str, size) -> None:
        dest = out / files[key]
        tmp_of[key] = dest.with_name(f".{dest.stem}.{os.getpid()}.tmp{dest.suffix}")
        writers[key] = _video_writer(tmp_of[key], size, fps)

    if fmt == "png":
        (out / "left").mkdir(exist_ok=True)
        (out / "right").mkdir(exist_ok=True)
        files = {"left": "left", "right": "right"}
    elif side_by_side:
        if rig.left.image_size != rig.right.image_size:
            raise ValueError("side_by_side needs two cameras of the same image size")
        files = {"stereo": f"stereo.{fmt}"}
        video("stereo", (2 * wl, hl))
    else:
        files = {"left": f"left.{fmt}", "right": f"right.{fmt}"}
        video("left", rig.left.image_size)
        video("right", rig.right.image_size)
    frames = []
    complete = False
    try:
        for i, M in enumerate(tqdm(poses, desc="rendering", unit="pair", disable=not progress)):
            light = tuple(float(v) for v in rng.uniform(-lighting, lighting, 2))
            left, right = render_stereo(rig, M, board, supersample=supersample,
                                        blur_sigma=blur, noise_sigma=noise, lighting=light,
                                        rng=rng)
            if fmt == "png":
                write_image(out / "left" / f"{i:04d}.png", left)
                write_image(out / "right" / f"{i:04d}.png", right)
            elif side_by_side:
                writers["stereo"].write(cv2.cvtColor(np.hstack([left, right]),
                                                     cv2.COLOR_GRAY2BGR))
            else:
                writers["left"].write(cv2.cvtColor(left, cv2.COLOR_GRAY2BGR))
                writers["right"].write(cv2.cvtColor(right, cv2.COLOR_GRAY2BGR))
            frames.append({
                "index": i, "T_leftcam_board": M.tolist(),
                "rvec": rvec_from_rotation(M[:3, :3]).tolist(), "tvec": M[:3, 3].tolist(),
                "lighting": list(light),
            })
        complete = True
    finally:
        for wr in writers.values():
            wr.release()
        for key, tmp in tmp_of.items():
            if complete:
                os.replace(tmp, out / files[key])
            else:
                tmp.unlink(missing_ok=True)
    gt = {
        "rig": truth_rig_dict(rig),
        "convention": "X_right = R @ X_left + T; T_leftcam_board maps board into left camera",
        "board": board.spec,
        "format": fmt,
        "side_by_side": bool(side_by_side),
        "files": files,
        "render": {"supersample": supersample, "noise_sigma": noise, "blur_sigma": blur,
                   "lighting": lighting, "seed": seed, "fps": fps},
        "frames": frames,
    }
    atomic_write_text(out / "ground_truth.json", json.dumps(gt, indent=1))
    return gt
