"""Rolling shutter: each image row exposed at its own instant, the line delay estimated.

A rolling-shutter sensor reads its rows one after the other; Kalibr models it so, and so
does this module.  Conventions:

- Row ``v`` is the pixel row from the top, OpenCV's (``v = 0`` the centre of the first
  row).  As Kalibr, a frame's time ``t_k`` is the exposure of its first row, and row ``v``
  is exposed at

      t = t_k + d · v,                                                        (1)

  ``d`` the line delay.  A view's pose (rvec, tvec) is the board's at its *reference row*
  ``v_ref``, the middle row ``(H − 1) / 2`` (at ``t_k + d v_ref``): which row is the
  reference changes only the instant a pose means, not ``d``, and the middle halves the
  longest time ``τ = d (v − v_ref)`` over which eq. (2) extrapolates, so that its error
  from the board's acceleration ``a``, ``½ a τ²``, drops fourfold.
- ``d`` is a bundle's parameter in **microseconds per row** (:data:`LINE_DELAY_NAME`), so
  that its Jacobian column is of the order of the intrinsics' (0.1 px per µs/row for a board
  moving 300 px/s on row 500); the readout time of a frame is ``d · (H − 1)``.

The board moves over a frame's readout (``d · H`` ≈ 10–30 ms); to first order at constant
velocity, so a corner observed on row ``v`` sits where the board's pose at the reference
row puts it, moved by its image velocity over ``d · (v − v_ref)``:

    uv(v) = π(pose_k, X) + 10⁻⁶ d · (v − v_ref) · u̇v,                         (2)

``u̇v`` (px/s) the corner's image velocity at its exposure, eq. (4).  The model uses the
*observed* row for ``v`` (Kalibr does too): the implicit row of the exact model differs from
it by ``d v̇ v`` ≪ 1 row.  The velocity is measured, not estimated with the pose: within one
frame the line delay and the board's velocity enter eq. (2) only as their product, so one
frame cannot tell a fast board on a slow shutter from a slow board on a fast one.  The
neighbouring frames can: the derivative of a polynomial in time through a corner's pixels
in the frames around k,

    p̊ = Σ_f w_f uv_f,                                                           (3)

with ``w_f`` the velocity weights of the frames (1/s): ``±1 / (t_{k+1} − t_{k−1})`` for the
central difference of frames k ± 1, exact for motion quadratic in time; the five-point
``(1, −8, 0, 8, −1) / 12 h`` of frames k − 2 … k + 2, exact for quartic motion (a hand-held
board's jerk ``j`` biases the central difference by ``j h² / 6``: on the project's smooth
path at 10 px per frame on 576 rows its velocities were 5–8 % off, the five-point ones 1 %).
``p̊`` is the velocity of the corner a frame shows, at its own row's instant, which is not
quite the board's image velocity: the corner is exposed later the lower it sits, so as it
moves down by ``p̊_v`` per second its instant runs ``1 + d p̊_v`` times faster than the
frames' (``p = u(t_k + d p_v)``, so ``p̊ = u̇ (1 + d p̊_v)``), and eq. (2) takes

    u̇v = p̊ / (1 + d p̊_v)                                                         (4)

(1.6 % at 400 px/s and 40 µs/row; left out, ``d`` came out 1.2 % high on 40 exact views).
:func:`view_velocities` computes ``p̊`` and then takes, at every corner, the view's velocity
field fitted to them, cubic in (u, v): the motion field of a plane under a pinhole is
quadratic, and a lens's distortion bends it, little but not nothing (on a 768 × 576 render of
the project's smooth path, exact corners, the quadratic field put ``d`` 0.14 % high, the
cubic one 0.00 %; a quadratic with fewer than 20 corners).  The field smooths the
differences' noise (√2 σ per frame interval, which biases ``d`` as noise in a regressor does)
and fills the corners a neighbour lacks; its median speed is the board's velocity per view
that a calibration reports.

Eq. (2) is first order: the velocity is taken constant over ``τ = d (v − v_ref)``, so an
acceleration ``a`` leaves ``½ a τ²`` (0.02 px for 900 px/s² over 7 ms).

The velocities are measured, so their own noise is in ``d``'s σ.  Eq. (3) and the field are
linear in the frames' corners: with ``F`` the field's map from the corners every frame saw
to all of the view's (:func:`velocity_field`), a noise ``ε_f`` of frame f's corners moves the
velocities by ``F Σ_f w_f ε_f``.  The frames of eq. (3) are not the view (its weight is 0 in
the five-point and the central difference), their noise is taken independent of each other
and of the view's, each with the view's own covariance ``Σ_v``
(:mod:`calibration.noise_model`, the neighbouring frames are as near in time as they are
alike), so that the velocities' error is ``A ε`` with ``ε ~ Σ_v`` and

    A = (Σ_f w_f²)^½ F,                                                            (5)

:func:`view_velocity_noise`.  Through eq. (2) it moves corner i's model by
``10⁻⁶ τ_i (A ε)_i / (1 + d p̊_v)``: the residuals carry a second noise,
``T A ε`` (``T`` the diagonal of those factors), independent of the corners' own, and the
sandwich's middle takes its ``Jᵀ T A Σ_v Aᵀ T J`` beside ``Jᵀ Σ_v J``
(:meth:`RollingShutter.velocity_error_rows`).  Being a smooth field over the view, that
error is nearly a scale of the view's velocity, which ``d`` cannot tell from itself: it is
the share of ``d``'s σ that does not average down over the corners, only over the views.

The acceleration's term ``½ a τ²`` of eq. (2)'s first order is small, but it is
not orthogonal to ``d``'s column: a board in the upper half of the image has every τ < 0,
and ``τ²`` then runs with ``τ``, so that the delay takes up about ``½ a τ / u̇`` of it
(0.6 % on the project's smooth path at 10 px per frame).  Where the frames' accelerations are
measured too (the second derivative of the same polynomial, the field fitted to them as to
the velocities), the shift takes the second-order term.  The velocity is measured at the
corner's own exposure, the end of the interval from the reference instant, so that
``u(t_ref + τ) = u(t_ref) + τ u̇(t_ref + τ) − ½ τ² ü``, and

    uv(v) = π(pose_k, X) + 10⁻⁶ d · (v − v_ref) · u̇v − ½ τ² ü.                    (6)

On a render of that path (exact corners on their implicit rows, 40 views) the delay came
out 0.61 % high with eq. (2), 0.26 % with eq. (6).

The line delay enters a bundle as one shared parameter after the intrinsics (and the board
warp): its Jacobian column ``∂uv/∂d = 10⁻⁶ (v − v_ref) p̊ / (1 + d p̊_v)²`` involves no
pose, so the arrowhead structure of :mod:`calibration.refine` stays as it is, and its σ
comes from the same covariance (the sandwich of :mod:`calibration.noise_model`) as every
other parameter's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The line delay's name in a bundle's shared block (µs per row).
LINE_DELAY_NAME = "line_delay_us"
#: Seconds per unit of the line delay parameter.
MICROSECOND = 1e-6

__all__ = ["ImageVelocities", "LINE_DELAY_NAME", "LineDelayEstimate", "RollingShutter",
           "line_delay_estimate", "velocity_field", "view_velocities", "view_velocity_noise"]


#: Fewest known corners for a cubic velocity field (fewer: quadratic from 9, affine from 4).
CUBIC_FIELD_CORNERS = 20


def _field_basis(uv: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    """``1, u, v, u², u v, v², u³, u² v, u v², v³`` (N, 10) of pixels normalised about
    ``centre`` by ``scale``."""
    x, y = ((np.asarray(uv, float) - centre) / scale).T
    return np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y, x**3, x * x * y,
                            x * y * y, y**3])


def _field_map(uv: np.ndarray, known: np.ndarray, query: np.ndarray) -> np.ndarray:
    """The linear map (Q, K) from the velocities of the K ``known`` (N,) corners among
    ``uv`` (N, 2) to the fitted field's at pixels ``query`` (Q, 2): least squares of a field
    cubic in (u, v) (quadratic with fewer than :data:`CUBIC_FIELD_CORNERS` known corners,
    affine with fewer than 9, constant with fewer than 4)."""
    k = np.asarray(known, bool)
    if not k.any():
        return np.zeros((len(query), 0))
    centre = uv[k].mean(axis=0)
    scale = max(float(np.ptp(uv[k], axis=0).max()), 1.0)
    n = int(k.sum())
    n_terms = 10 if n >= CUBIC_FIELD_CORNERS else 6 if n >= 9 else 3 if n >= 4 else 1
    B = _field_basis(uv[k], centre, scale)[:, :n_terms]
    return _field_basis(query, centre, scale)[:, :n_terms] @ np.linalg.pinv(B)


def velocity_field(uv: np.ndarray, velocity: np.ndarray, known: np.ndarray,
                   query: np.ndarray) -> np.ndarray:
    """The view's image velocity at pixels ``query`` (Q, 2) from the corners ``uv`` (N, 2)
    whose ``velocity`` (N, 2) is ``known`` (N,): least squares of a field cubic in (u, v)
    (:func:`_field_map`)."""
    k = np.asarray(known, bool)
    return _field_map(np.asarray(uv, float), k, query) @ np.asarray(velocity, float)[k]


def _frame_velocities(ids: np.ndarray, frames, weights) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (3) at a view's corners ``ids`` (N,): the raw velocities (N, 2) and which corners
    every frame of non-zero weight saw (N,)."""
    ids = np.asarray(ids)
    vel = np.zeros((len(ids), 2))
    known = np.ones(len(ids), bool)
    for (f_ids, f_uv), w in zip(frames, np.asarray(weights, float), strict=True):
        if w == 0:
            continue
        pos = {int(i): k for k, i in enumerate(f_ids)}
        at = np.array([pos.get(int(i), -1) for i in ids], dtype=int)
        known &= at >= 0
        if known.any():
            vel += w * np.asarray(f_uv, float).reshape(-1, 2)[np.maximum(at, 0)]
    return vel, known


def view_velocities(ids: np.ndarray, uv: np.ndarray, frames, weights) -> np.ndarray:
    """Image velocity (N, 2), px/s, of a view's corners, eq. (3), smoothed by the view's
    velocity field (:func:`velocity_field`).

    Parameters
    ----------
    ids : int array, shape (N,)
        The view's corner ids; ``uv`` (N, 2) their pixels.
    frames : list of (ids (M,), uv (M, 2))
        The corners of the frames eq. (3) combines (the view's own among them when its
        weight is not 0).
    weights : array, shape (F,)
        Their velocity weights ``w_f`` (1/s), summing to 0.  Every corner takes the field
        fitted to the corners that every frame of non-zero weight saw (zeros if none).
    """
    uv = np.asarray(uv, float)
    vel, known = _frame_velocities(ids, frames, weights)
    return velocity_field(uv, vel, known, uv)


def view_velocity_noise(ids: np.ndarray, uv: np.ndarray, frames, weights) -> np.ndarray:
    """Eq. (5)'s ``A`` (N, N) of :func:`view_velocities` with the same arguments: the error
    of the view's velocities (px/s, per coordinate) is ``A ε`` for a noise ``ε`` (px) of the
    frames' corners at the view's corners, each frame's independent of the others'."""
    uv = np.asarray(uv, float)
    _, known = _frame_velocities(ids, frames, weights)
    w = np.asarray(weights, float)
    A = np.zeros((len(uv), len(uv)))
    A[:, known] = np.sqrt(float(w @ w)) * _field_map(uv, known, uv)
    return A


class ImageVelocities(list):
    """The views' corner velocities (a list of (N_i, 2) arrays, px/s, as
    :func:`calibration.calibrate_camera` takes them) with their noise: ``noise[i]`` is eq.
    (5)'s ``A`` (N_i, N_i) of view i (:func:`view_velocity_noise`), or ``noise`` None
    (velocities taken as exact); and their accelerations ``acceleration[i]`` (N_i, 2),
    px/s², for eq. (6) (None: eq. (2)).  Sliced, it keeps both of the views it keeps."""

    def __init__(self, velocities=(), noise=None, acceleration=None):
        super().__init__(velocities)
        self.noise = None if noise is None else list(noise)
        self.acceleration = None if acceleration is None else list(acceleration)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return ImageVelocities(
                list.__getitem__(self, index), None if self.noise is None else self.noise[index],
                None if self.acceleration is None else self.acceleration[index])
        return list.__getitem__(self, index)


def _padded(per_view, uv: np.ndarray) -> np.ndarray:
    """Per-view (N_i, 2) arrays stacked like a bundle's pixels ``uv`` (V, N, 2), zeros where
    a view has fewer corners."""
    out = np.zeros_like(uv)
    for v, w in enumerate(per_view):
        w = np.asarray(w, float).reshape(-1, 2)
        out[v, :len(w)] = w
    return out


@dataclass
class RollingShutter:
    """Eq. (2)'s data at every observed corner of a bundle.

    A corner on row ``v`` is exposed ``τ = 10⁻⁶ (d v − ℓ)`` seconds after the reference
    instant, ``ℓ`` (the *lead*, µs) being how long after row 0 that instant is: ``d v_ref``
    for one camera (eq. (2)); in a rig whose cameras start their frames together, the left
    camera's ``d_l v_ref,l`` for both, so that one pose serves both cameras' instants.

    Attributes
    ----------
    rows : array, shape (V, N)
        The observed row ``v`` of each (padded) corner.
    velocity : array, shape (V, N, 2)
        Its velocity across the frames ``p̊`` (px/s), eq. (3).
    reference : float
        ``v_ref``, the middle row.
    noise : array, shape (V, N, N), or None
        Eq. (5)'s ``A`` of each view (zeros where padded), None for exact velocities.
    acceleration : array, shape (V, N, 2), or None
        Each corner's acceleration ``ü`` (px/s²) of eq. (6), None for eq. (2).
    """

    rows: np.ndarray
    velocity: np.ndarray
    reference: float
    noise: np.ndarray | None = None
    acceleration: np.ndarray | None = None

    n = 1

    @classmethod
    def of(cls, uv: np.ndarray, velocities, height: int) -> RollingShutter:
        """From a bundle's observed pixels ``uv`` (V, N, 2), the views' velocities (a list of
        (N_i, 2) arrays, px/s, padded here with zeros as the observations are; an
        :class:`ImageVelocities` brings its noise) and the image height (rows), whose middle
        row is the reference."""
        uv = np.asarray(uv, float)
        noise = getattr(velocities, "noise", None)
        A = None
        if noise is not None:
            A = np.zeros(uv.shape[:2] + uv.shape[1:2])
            for v, a in enumerate(noise):
                a = np.asarray(a, float)
                A[v, :len(a), :len(a)] = a
        acc = getattr(velocities, "acceleration", None)
        return cls(uv[..., 1].copy(), _padded(velocities, uv), 0.5 * (height - 1), A,
                   None if acc is None else _padded(acc, uv))

    def velocity_error_rows(self, J: np.ndarray, d: float, lead: float | None = None
                            ) -> np.ndarray | None:
        """The Jacobian rows (V, N, 2, K) of the velocities' noise, eq. (5): ``Aᵀ T J`` of
        each view and coordinate, for the Jacobian ``J`` (V, N, 2, K) of this camera's
        coordinates (0 where masked) at a line delay ``d`` (µs/row) and ``lead`` (as
        :meth:`displacement`); the sandwich's middle takes ``Σ_c Lᵀ Σ_v L`` of them as it
        takes ``Jᵀ Σ_v J`` (:func:`calibration.noise_model.meat_blocks`).  None for exact
        velocities."""
        if self.noise is None:
            return None
        t = (self._tau(d, lead) / self._slowdown(d))[..., 0]  # (V, N): px per px/s of error
        return np.einsum("vji,vj,vjck->vick", self.noise, t, J)

    def _slowdown(self, d: float) -> np.ndarray:
        """``1 + d p̊_v`` (V, N, 1) of eq. (4) for a line delay ``d`` (µs/row)."""
        return 1.0 + MICROSECOND * float(d) * self.velocity[..., 1:]

    def _lead(self, d: float, lead: float | None) -> float:
        return float(d) * self.reference if lead is None else float(lead)

    def _tau(self, d: float, lead: float | None) -> np.ndarray:
        """``τ`` (V, N, 1), seconds from the reference instant to each corner's exposure."""
        return MICROSECOND * (float(d) * self.rows - self._lead(d, lead))[..., None]

    def _accel(self) -> np.ndarray | float:
        return 0.0 if self.acceleration is None else self.acceleration

    def displacement(self, d: float, lead: float | None = None) -> np.ndarray:
        """Eq. (2)'s shift (V, N, 2) of every corner for a line delay ``d`` (µs/row) and a
        reference instant ``lead`` µs after row 0 (default ``d v_ref``), with the image
        velocity of eq. (4) (and eq. (6)'s second-order term, with accelerations)."""
        tau = self._tau(d, lead)
        return tau * self.velocity / self._slowdown(d) - 0.5 * tau**2 * self._accel()

    def delay_column(self, d: float, lead: float | None = None) -> np.ndarray:
        """``∂uv/∂d`` (V, N, 2) at a fixed ``lead``, px per µs/row."""
        tau = self._tau(d, lead)
        s = self._slowdown(d)
        rows = MICROSECOND * self.rows[..., None]
        return (rows * self.velocity / s
                - tau * self.velocity * MICROSECOND * self.velocity[..., 1:] / s**2
                - tau * rows * self._accel())

    def lead_column(self, d: float, lead: float | None = None) -> np.ndarray:
        """``∂uv/∂ℓ`` (V, N, 2), px per µs."""
        return (-MICROSECOND * self.velocity / self._slowdown(d)
                + MICROSECOND * self._tau(d, lead) * self._accel())

    def point_column(self, d: float = 0.0) -> np.ndarray:
        """``∂uv/∂d`` (V, N, 2) at ``d`` of one camera (``ℓ = d v_ref``), px per µs/row,
        eqs. (2), (4)."""
        return self.delay_column(d) + self.reference * self.lead_column(d)

    def with_row_columns(self, J: np.ndarray, k: int, d: float) -> np.ndarray:
        """``J`` (V, K, 2, N) of :func:`calibration.camera.projection_rows`' layout with the
        line delay's column at ``d`` inserted at ``k`` (after the intrinsics and the warp):
        (V, K + 1, 2, N)."""
        col = self.point_column(d).transpose(0, 2, 1)[:, None]  # (V, 1, 2, N)
        return np.concatenate([J[:, :k], col, J[:, k:]], axis=1)

    def speeds(self, mask: np.ndarray) -> np.ndarray:
        """Each view's median corner speed (V,), px/s, over the corners in ``mask``."""
        s = np.linalg.norm(self.velocity, axis=-1)
        return np.array([float(np.median(s[v][mask[v]])) if mask[v].any() else 0.0
                         for v in range(len(s))])


@dataclass
class LineDelayEstimate:
    """The line delay a calibration found.

    Attributes
    ----------
    line_delay : float
        ``d`` (µs per row), eq. (1).
    std : float
        Its 1σ (µs per row), from the bundle's covariance.
    rows : int
        The image height (rows read out per frame).
    view_speed : array, shape (V,)
        Each view's median corner speed (px/s) that eq. (2) used: the board's velocity.
    """

    line_delay: float
    std: float
    rows: int
    view_speed: np.ndarray

    @property
    def readout(self) -> float:
        """The frame's readout time ``d (H − 1)``, seconds."""
        return MICROSECOND * self.line_delay * max(self.rows - 1, 0)

    def line(self) -> str:
        """One summary line: the delay with its 1σ, the readout it means, its significance."""
        z = abs(self.line_delay) / max(self.std, 1e-300)
        return (f"rolling shutter: line delay {self.line_delay:.2f} ± {self.std:.2f} µs/row "
                f"(readout {1e3 * self.readout:.2f} ms over {self.rows} rows; {z:.1f}σ from "
                "a global shutter; board speed median "
                f"{float(np.median(self.view_speed)) if len(self.view_speed) else 0.0:.0f} "
                "px/s)")

    def to_dict(self) -> dict:
        return {"model": "row v exposed at t_frame + line_delay * v (row 0 first, Kalibr's); "
                         "first-order board motion at each corner's measured image velocity",
                "unit": "us/row", "line_delay": float(self.line_delay),
                "std": float(self.std), "rows": int(self.rows),
                "readout_s": float(self.readout),
                "view_speed_px_per_s": [float(v) for v in self.view_speed]}


def line_delay_estimate(rolling: RollingShutter | None, d: float | None, cov: np.ndarray,
                        k: int, rows: int, mask: np.ndarray) -> LineDelayEstimate | None:
    """The :class:`LineDelayEstimate` of ``d`` whose variance is ``cov[k, k]`` of a bundle's
    shared covariance (None without a rolling shutter)."""
    if rolling is None:
        return None
    return LineDelayEstimate(float(d), float(np.sqrt(max(cov[k, k], 0.0))), int(rows),
                             rolling.speeds(mask))
