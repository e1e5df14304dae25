"""Hand-held board motion rendered by OpenCV alone (independent of :mod:`rig.synth`).

A second renderer for the free-running bench (``bench_freerun.py``), so that the
interpolation is not measured only on the project's own renderer and paths:

- the board is a texture (a chessboard with a white margin on a grey background);
- each camera's pixels are turned into rays once (``cv2.undistortPoints`` iterated to
  1e-10, of a dense, supersampled pixel grid), intersected with the board's plane at
  each instant, and the texture is sampled there with ``cv2.remap``; the supersampled
  image is averaged down (``INTER_AREA``), exposed over several sub-frame instants (motion
  blur), blurred (optics) and given Gaussian noise;
- the true corners are ``cv2.projectPoints`` of the board's corners at the frame's mid-
  exposure instant (the renderer's inverse projection is checked against it to 1e-3 px).

Paths (:func:`hand_path`) are ``T_left_board(t)`` (4, 4) for any real ``t``: ``smooth``
(slow sinusoids, ~10 px a frame), ``jerky`` (stop-and-go at ~1.3 Hz with transitions of a
frame or two, plus an 8 Hz tremor), ``fast`` (~25 px a frame, blurred), ``rotating`` (in-
plane spin and tilts at up to ~3 rad/s).  Frame convention ``X_cam = R X_board + t``; metres.
"""

from __future__ import annotations

import cv2
import numpy as np

from calibration.poses import rotation_from_rvec
from rig.targets.boards import Board

__all__ = ["PATH_KINDS", "hand_path", "Renderer", "true_corners", "mean_speed_px"]

PATH_KINDS = ("smooth", "jerky", "fast", "rotating")


#: The board facing the cameras as OpenCV poses it: x right, y down, z away from them.
R_FACING = np.eye(3)


def _poses(center, rvec, board: Board) -> np.ndarray:
    """``T_cam_board`` (N, 4, 4) with the board's middle at ``center`` (N, 3), turned by
    ``rvec`` (N, 3) in its own frame from :data:`R_FACING` (z: in-plane spin)."""
    x0, x1, y0, y1 = board.pattern_extent()
    mid = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0])
    R = R_FACING @ rotation_from_rvec(rvec)
    T = np.tile(np.eye(4), (len(center), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = center - R @ mid
    return T


class _Sines:
    """Σ a sin(2π f t + φ) per axis: a smooth random signal, shape (N, D) at t (N,)."""

    def __init__(self, rng, amp, f_lo, f_hi, n=3):
        amp = np.asarray(amp, float)
        self.a = amp[None, :] * rng.uniform(0.4, 1.0, (n, len(amp))) / np.sqrt(n)
        self.f = rng.uniform(f_lo, f_hi, (n, len(amp)))
        self.p = rng.uniform(0, 2 * np.pi, (n, len(amp)))

    def __call__(self, t):
        t = np.asarray(t, float)[:, None, None]
        return np.sum(self.a * np.sin(2 * np.pi * self.f * t + self.p), axis=1)


def mean_speed_px(poses_fn, board, camera, fps, t0, t1) -> float:
    """Mean corner displacement (px) per frame of ``poses_fn`` in ``camera`` over [t0, t1]."""
    t = np.arange(t0, t1, 1.0 / fps)
    uv = np.stack([true_corners(camera, T, board) for T in poses_fn(t)])
    return float(np.mean(np.linalg.norm(np.diff(uv, axis=0), axis=2)))


def hand_path(kind: str, board: Board, camera, seed: int, fps: float = 30.0,
              t0: float = -1.0, t1: float = 6.0, speed_px: float | None = None):
    """``poses(t) -> T_left_board (N, 4, 4)`` of one hand-held path kind (module doc).

    ``speed_px`` (mean corner speed in the left image per frame over [t0, t1]) defaults to
    25 for ``fast`` and 10 otherwise; the base motion's clock is scaled to reach it.
    """
    if kind not in PATH_KINDS:
        raise ValueError(f"kind must be one of {PATH_KINDS}, got {kind!r}")
    rng = np.random.default_rng(seed)
    speed_px = speed_px or (25.0 if kind == "fast" else 10.0)
    c0 = np.array([0.06, 0.0, 0.85])
    r0 = np.zeros(3)
    if kind == "rotating":
        pos = _Sines(rng, [0.06, 0.04, 0.06], 0.1, 0.4)
        rot = _Sines(rng, [0.45, 0.45, 0.6], 0.4, 1.0)
    else:
        pos = _Sines(rng, [0.16, 0.10, 0.12], 0.1, 0.5)
        rot = _Sines(rng, [0.35, 0.35, 0.2], 0.1, 0.5)
    tremor_pos = _Sines(rng, [0.0008, 0.0008, 0.0008], 7.0, 9.0) if kind == "jerky" else None
    tremor_rot = _Sines(rng, [0.002, 0.002, 0.002], 7.0, 9.0) if kind == "jerky" else None
    # stop-and-go: the base clock runs at 0.1× and 1.9× in turns, switching within a frame
    # or two (a tanh of a square wave), integrated on a fine grid
    f_go, phase = rng.uniform(1.1, 1.5), rng.uniform(0, 2 * np.pi)
    fine = np.arange(t0 - 1.0, t1 + 1.0, 1e-4)
    rate = 1.0 + (0.9 * np.tanh(np.sin(2 * np.pi * f_go * fine + phase) / 0.15)
                  if kind == "jerky" else np.zeros_like(fine))
    tau_fine = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * 1e-4)])

    def base(t, scale):
        tau = scale * np.interp(t, fine, tau_fine)
        c, r = c0 + pos(tau), r0 + rot(tau)
        if tremor_pos is not None:
            c, r = c + tremor_pos(t), r + tremor_rot(t)
        return _poses(c, r, board)

    # the clock scale that gives the mean speed (the tremor is not scaled: it stays at 8 Hz)
    scale = 1.0
    for _ in range(3):
        v = mean_speed_px(lambda t, c=scale: base(t, c), board, camera, fps, t0 + 1.0,
                          t1 - 1.0)
        scale *= speed_px / v
    return lambda t: base(np.atleast_1d(np.asarray(t, float)), scale)


def true_corners(camera, T_cam_board: np.ndarray, board: Board) -> np.ndarray:
    """``cv2.projectPoints`` of the board's corners (N, 2) at pose ``T_cam_board`` (4, 4)."""
    K, dist = camera.to_opencv()
    rv, _ = cv2.Rodrigues(T_cam_board[:3, :3])
    uv, _ = cv2.projectPoints(board.object_points().reshape(-1, 1, 3), rv,
                              T_cam_board[:3, 3].reshape(3, 1), K, dist)
    return uv.reshape(-1, 2)


class Renderer:
    """Renders one camera's view of the board texture (module doc).

    Parameters
    ----------
    camera : calibration.camera.CameraModel
        Its K and dist as OpenCV takes them (``to_opencv``), and ``image_size``.
    board : Board
    supersample : int
        Sub-pixels per pixel and axis.
    px_per_square : int
        Texture resolution.
    """

    def __init__(self, camera, board: Board, supersample: int = 2, px_per_square: int = 64):
        self.camera, self.board, self.ss = camera, board, supersample
        K, dist = camera.to_opencv()
        w, h = camera.image_size
        u = (np.arange(w * supersample) + 0.5) / supersample - 0.5
        v = (np.arange(h * supersample) + 0.5) / supersample - 0.5
        uu, vv = np.meshgrid(u, v)
        pix = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
        xy = cv2.undistortPoints(pix, K, dist, criteria=crit).reshape(-1, 2)
        self.rays = np.column_stack([xy, np.ones(len(xy))])  # (P, 3), z = 1
        self._x = xy[:, 0].reshape(h * supersample, w * supersample).astype(np.float32)
        self._y = xy[:, 1].reshape(h * supersample, w * supersample).astype(np.float32)
        self.shape = (h * supersample, w * supersample)
        self._pix = pix.reshape(-1, 2)
        s = board.square
        x0, x1, y0, y1 = board.extent()
        self.ppm = px_per_square / s
        self.origin = (x0, y0)
        tw, th = int(round((x1 - x0) * self.ppm)), int(round((y1 - y0) * self.ppm))
        tx = x0 + (np.arange(tw) + 0.5) / self.ppm
        ty = y0 + (np.arange(th) + 0.5) / self.ppm
        gx, gy = np.meshgrid(tx, ty)
        dark = board._dark(gx, gy)
        tex = np.where(dark, 30.0, 220.0).astype(np.float32)
        self.texture = cv2.GaussianBlur(tex, (0, 0), 0.6)
        self.background = 110.0

    def check(self, T_cam_board: np.ndarray, n: int = 200, seed: int = 0) -> float:
        """Largest distance (px) between sampled pixels and ``cv2.projectPoints`` of the
        board points the renderer maps them to (its inverse projection's error)."""
        rng = np.random.default_rng(seed)
        idx = rng.choice(len(self.rays), n, replace=False)
        Xb = self._board_points(T_cam_board, self.rays[idx])
        K, dist = self.camera.to_opencv()
        rv, _ = cv2.Rodrigues(T_cam_board[:3, :3])
        uv, _ = cv2.projectPoints(Xb.reshape(-1, 1, 3), rv, T_cam_board[:3, 3].reshape(3, 1),
                                  K, dist)
        return float(np.max(np.linalg.norm(uv.reshape(-1, 2) - self._pix[idx], axis=1)))

    @staticmethod
    def _board_points(T, rays):
        R, t = T[:3, :3], T[:3, 3]
        n = R[:, 2]
        lam = (n @ t) / (rays @ n)
        X = rays * lam[:, None]
        Xb = (X - t) @ R
        Xb[lam <= 0] = np.nan
        return Xb

    def _one(self, T) -> np.ndarray:
        # rays ∝ [r1 r2 t] (X, Y, 1): the board point of a ray is a homography of it
        H = np.linalg.inv(np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])).astype(np.float32)
        x, y = self._x, self._y
        w = H[2, 0] * x + H[2, 1] * y + H[2, 2]
        front = w > 0  # w = 1 / depth: the plane ahead of the camera
        inv_w = np.where(front, 1.0 / w, np.nan).astype(np.float32)
        sx, sy = np.float32(self.ppm), self.origin
        mx = ((H[0, 0] * x + H[0, 1] * y + H[0, 2]) * inv_w - sy[0]) * sx - 0.5
        my = ((H[1, 0] * x + H[1, 1] * y + H[1, 2]) * inv_w - sy[1]) * sx - 0.5
        mx[~np.isfinite(mx)] = -1e4
        my[~np.isfinite(my)] = -1e4
        return cv2.remap(self.texture, mx.astype(np.float32), my.astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=self.background)

    def render(self, poses: np.ndarray, noise: float, blur: float, rng) -> np.ndarray:
        """One frame exposed over the poses ``(S, 4, 4)`` (their mean), uint8 (H, W)."""
        acc = np.zeros(self.shape, np.float32)
        for T in poses:
            acc += self._one(T)
        w, h = self.camera.image_size
        img = cv2.resize(acc / len(poses), (w, h), interpolation=cv2.INTER_AREA)
        if blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        img = img + rng.normal(0.0, noise, img.shape).astype(np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)
