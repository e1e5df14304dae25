"""Rolling-shutter synthetic data: corners and images whose rows are exposed one by one.

Convention (that of :mod:`calibration.rolling_shutter`): row ``v`` (pixels from the top) of
a frame at time ``t`` is exposed at ``t + d · v``, ``d`` the line delay (s per row; row 0
first, Kalibr's).

- :func:`rolling_shutter_views`: exact corners without rendering.  Each corner's row is the
  fixed point ``v = π_v(pose(t + d v), X)`` (the *implicit* row, not the first-order model the
  calibration fits), solved by iteration to 1e-9 px; the neighbouring frames at ``t ± 1/fps``
  are made the same way, so that their velocities are what a detector's tracks would give.
- :func:`render_rolling`: an image whose row bands each show the board at their own instant
  (:func:`rig.synth.render.render_board` on those rows only).  A band of ``b`` rows is
  rendered at its middle row's instant, so its rows are off by up to ``d b / 2`` in time: a
  corner moving ``s`` px/s is then off by at most ``s d b / 2`` px — 0.005 px for 300 px/s,
  30 µs/row and bands of one row (the default), far below a detector's noise.
"""

from __future__ import annotations

import numpy as np

from calibration.camera import CameraModel
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.synth.paper_sim import chessboard_points, random_camera_board_poses
from rig.synth.render import render_board

__all__ = ["MovingBoard", "exposed_corners", "render_rolling", "rolling_shutter_views"]


class MovingBoard:
    """A board pose in time: turning about its centre at ``omega`` (rad/s, camera frame) and
    moving at ``velocity`` + ``acceleration`` t (board units/s) from ``(R0, t0)`` at t = 0."""

    def __init__(self, R0, t0, centre, omega, velocity, acceleration):
        self.R0, self.t0 = np.asarray(R0, float), np.asarray(t0, float)
        self.centre = np.asarray(centre, float)
        self.omega, self.velocity = np.asarray(omega, float), np.asarray(velocity, float)
        self.acceleration = np.asarray(acceleration, float)

    def pose(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(R (…, 3, 3), t (…, 3))`` of ``T_cam_board`` at times ``t`` (…) (s)."""
        t = np.asarray(t, float)[..., None]
        Rt = rotation_from_rvec(self.omega * t)
        c = self.centre
        return (Rt @ self.R0, np.einsum("...ij,j->...i", Rt, self.t0 - c) + c
                + self.velocity * t + 0.5 * self.acceleration * t * t)

    def poses(self, times) -> np.ndarray:
        """``T_cam_board`` (K, 4, 4) at ``times`` (K,) (s): :func:`render_rolling`'s
        ``pose_at``."""
        R, t = self.pose(np.atleast_1d(np.asarray(times, float)))
        M = np.tile(np.eye(4), (len(R), 1, 1))
        M[:, :3, :3], M[:, :3, 3] = R, t
        return M


def exposed_corners(camera: CameraModel, X: np.ndarray, pose_at, t: float,
                    line_delay: float, iterations: int = 50) -> np.ndarray:
    """Pixels (N, 2) of board points ``X`` in a frame at ``t``: each at its own row's instant
    (the fixed point of the row, converged to 1e-9 px); ``pose_at(times (K,))`` gives
    ``T_cam_board`` (K, 4, 4) (:meth:`MovingBoard.poses`, ``BoardPath.poses``)."""
    M = pose_at(np.array([t]))[0]
    uv = camera.project(X @ M[:3, :3].T + M[:3, 3])
    for _ in range(iterations):
        M = pose_at(t + line_delay * uv[:, 1])
        new = camera.project(np.einsum("nij,nj->ni", M[:, :3, :3], X) + M[:, :3, 3])
        done = np.abs(new - uv).max() < 1e-9
        uv = new
        if done:
            break
    return uv


def rolling_shutter_views(camera: CameraModel, n_views: int, line_delay: float,
                          rng: np.random.Generator, speed_px: float = 10.0, fps: float = 30.0,
                          noise: float = 0.1, X_board: np.ndarray | None = None,
                          right=None, acceleration: float | None = None):
    """Noisy corners of ``n_views`` moving boards on a rolling shutter, with the neighbouring
    frames' corners (as a video's detections give them).

    Parameters
    ----------
    camera : CameraModel
    n_views : int
    line_delay : float
        ``d`` (s per row); 0 is a global shutter.
    rng : numpy Generator
    speed_px : float
        The corners' mean speed (px per frame) at each view.
    fps : float
        Frame rate (Hz): the neighbours are at ``t ± 1/fps``.
    noise : float
        Gaussian corner noise (px, per coordinate), independent in every frame.
    X_board : array, shape (N, 3), optional
        Board points (default :func:`rig.synth.paper_sim.chessboard_points`).
    acceleration : float, optional
        The board's acceleration over its speed, 1/s (default ``0.1 fps``: a tenth of the
        speed per frame).
    right : (CameraModel, array (4, 4), float), optional
        A second camera of a rig watching the same motion: ``(camera, T_right_left,
        line_delay)``, its frames at the same instants (a synchronized rig).

    Returns
    -------
    object_points : list of (N, 3) arrays
    frames : list of ((N, 2), (N, 2), (N, 2)) tuples
        Each view's corners in the previous frame, the view's frame and the next frame.
    rvecs, tvecs : arrays, shape (V, 3)
        The true poses at the view's time (its row 0).
    frames_right : list of tuples
        With ``right``: the second camera's frames as ``frames``.
    """
    X = chessboard_points() if X_board is None else X_board
    rvecs, tvecs = random_camera_board_poses(camera, X, n_views, rng)
    h = 1.0 / fps
    obj, frames, frames_right = [], [], []
    if right is not None:
        cam_r, T_rl, d_r = right[0], np.asarray(right[1], float), right[2]
    for rv, tv in zip(rvecs, tvecs, strict=True):
        R0 = rotation_from_rvec(rv)
        centre = R0 @ X.mean(axis=0) + tv
        # a random twist (half the image motion from the turn, half from the translation),
        # scaled so that the corners move speed_px per frame, plus a little acceleration
        omega, vel = rng.normal(size=3), rng.normal(size=3)
        omega *= 0.5 / np.linalg.norm(omega)
        vel *= 0.5 * centre[2] / np.linalg.norm(vel)
        board = MovingBoard(R0, tv, centre, omega, vel, np.zeros(3))
        uv0 = camera.project(X @ R0.T + tv)
        R1, t1 = board.pose(1e-4)
        uv1 = camera.project(X @ R1.T + t1)
        scale = speed_px * fps / float(np.linalg.norm(uv1 - uv0, axis=1).mean() / 1e-4)
        board = MovingBoard(R0, tv, centre, omega * scale, vel * scale,
                            rng.normal(size=3) * np.linalg.norm(vel * scale)
                            * (0.1 * fps if acceleration is None else acceleration))
        sides = [(camera, board.poses, line_delay, frames)]
        if right is not None:
            sides.append((cam_r, lambda ts, b=board: T_rl @ b.poses(ts), d_r, frames_right))
        for cam, pose_at, d, out in sides:
            views = [exposed_corners(cam, X, pose_at, t, d) for t in (-h, 0.0, h)]
            out.append(tuple(uv + rng.normal(0.0, noise, uv.shape) if noise > 0 else uv
                             for uv in views))
        obj.append(X.copy())
    if right is not None:
        return obj, frames, rvecs, tvecs, frames_right
    return obj, frames, rvecs, tvecs


def render_rolling(camera: CameraModel, pose_at, t: float, line_delay: float, board,
                   band: int = 1, **render_options) -> np.ndarray:
    """A frame at ``t`` whose rows are exposed one band at a time (module doc).

    Parameters
    ----------
    camera : CameraModel
    pose_at : callable
        ``pose_at(times (K,)) -> (K, 4, 4)`` ``T_cam_board`` at those instants (s).
    t : float
        The frame's time: row 0's instant.
    line_delay : float
        ``d`` (s per row).
    board : Board or str
    band : int
        Rows rendered at one instant (its middle row's).
    render_options
        Passed to :func:`rig.synth.render.render_board` (not ``rows``).

    Returns
    -------
    image : array, shape (H, W), float32 (0–255, not rounded)
    """
    w, h = camera.image_size
    starts = np.arange(0, h, max(1, int(band)))
    ends = np.minimum(starts + max(1, int(band)), h)
    poses = pose_at(t + line_delay * 0.5 * (starts + ends - 1))
    img = np.empty((h, w), np.float32)
    for r0, r1, M in zip(starts, ends, poses, strict=True):
        img[r0:r1] = render_board(camera, (rvec_from_rotation(M[:3, :3]), M[:3, 3]), board,
                                  rows=(int(r0), int(r1)), rounded=False, **render_options)
    return img
