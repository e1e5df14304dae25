"""Time alignment of two free-running cameras from the board's own motion (no file I/O).

Convention: the time offset ``δ`` (seconds) runs *right = left + δ*: the instant stamped
``t`` on the left camera's timeline is stamped ``t + δ`` on the right one's.

Signal (:func:`body_velocities`)
--------------------------------
The unknown extrinsics ``X_right = R X_left + T`` cancel from the board's motion seen in its
own frame: with ``T_cam_board(t)`` from PnP in either camera, the increment
``T_cam_board(t_k)⁻¹ T_cam_board(t_{k+1}) = T_board(t_k)_board(t_{k+1})`` is the same for
both cameras (``R_right = R R_left``, ``t_right = R t_left + T``:
``R_rightᵀ Δt_right = R_leftᵀ Rᵀ R Δt_left``; the translation is taken in the board's frame
at mid-interval).  Its rotation vector and translation, divided
by the time step, give a 6-D body-frame velocity per frame interval (the translation is
divided by a characteristic length, the board's size, so both parts are in 1/s), corrected
to the interval's mid-point to second order (``− Δ²v / 24``), so that cameras at different
frame rates see the same signal.

Estimation (:func:`estimate_offset`)
------------------------------------
A coarse search over whole left frame periods minimizes the mean squared difference between
the left velocities and the right ones interpolated (cubic) at ``t + δ``; a bounded Brent
search within ±1 period of the best then refines ``δ`` to a fraction of a frame.  Its 1σ is
the least-squares one, ``σ_δ² = s² / Σ |∂r/∂δ|²`` with ``s²`` the residual variance, where
``Σ |∂r/∂δ|²`` is read off the curvature of the cost over ±1 frame (a parabola fit), so that
a motion too uniform to fix the offset shows as a flat cost and a large σ.

Pairing (:func:`interpolate_track`, :func:`pair_at_instants`)
-------------------------------------------------------------
Corners of one stream are interpolated at the other stream's instants from the frames
around each instant: quintic Lagrange through the six neighbouring frames (three on each
side); the two quartics through the first and the last five must agree within
``max_jerk_px``, else the motion is too jerky to interpolate safely.  Measured on rendered
smooth paths (120 frames, the board moving about 10 px a frame): the cubic through four
frames, used before, was 0.1 px off the true corners and left rotation errors of 0.050° (7.4
frames apart at 30 fps), 0.19° and 0.087° (30 against 25 fps) against the truth; the
quintic gives 0.021°, 0.014° and 0.019° and keeps more instants (103 of 120 against 83 at
7.4 frames), baseline and fx within 0.07 %.  An instant is dropped, with its reason, when
a neighbouring frame is missing (not detected or a gap in the stamps), when the board moved
more than ``max_step_px`` between the bracketing frames, or when the motion is jerky.
``rig calibrate --sync`` now pairs with :mod:`rig.detection.interpolation` (the interpolant
chosen per track, both cameras interpolated halfway between their frames), which holds for
hand-held motion too; these two stay as the benches' peer (tests/bench/bench_freerun.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import minimize_scalar

from calibration.camera import CameraModel
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.errors import SequenceError
from rig.targets.pairs import Corners, shared_corners

__all__ = [
    "SyncError",
    "SyncEstimate",
    "Track",
    "board_poses",
    "body_velocities",
    "estimate_offset",
    "frame_period",
    "interpolate_track",
    "pair_at_instants",
]

#: Two stamps farther apart than this many median periods are a gap (a dropped frame).
GAP_PERIODS = 1.5


def frame_period(times) -> float:
    """The median step (s) of a stream's stamps ``times`` (F,): its frame period, robust to
    a dropped frame; 1.0 with fewer than two stamps."""
    d = np.diff(np.asarray(times, dtype=float))
    return float(np.median(d)) if len(d) else 1.0


class SyncError(SequenceError):
    """The time offset between the streams cannot be estimated (the message says why)."""


@dataclass
class Track:
    """One camera's board detections over time.

    Attributes
    ----------
    times : array, shape (F,)
        Frame stamps on this camera's timeline (s), increasing.
    ids : list of arrays, shape (N_k,)
        Corner ids per frame (empty where the board was not found).
    corners : list of arrays, shape (N_k, 2)
        Their pixels.
    """

    times: np.ndarray
    ids: list
    corners: list

    @property
    def period(self) -> float:
        """Median frame period (s), :func:`frame_period`."""
        return frame_period(self.times)

    def found(self) -> np.ndarray:
        """Bool mask of the frames with a detected board, shape (F,)."""
        return np.array([len(i) > 0 for i in self.ids], dtype=bool)


@dataclass
class SyncEstimate:
    """Result of :func:`estimate_offset`.

    Attributes
    ----------
    offset : float
        ``δ`` (s): right = left + δ.
    std : float
        Its 1σ (s).
    coarse : float
        Best whole-period offset of the coarse search (s).
    period : float
        Left frame period (s), the unit of ``offset_frames``.
    n_samples : int
        Left velocity samples that entered the final cost.
    rms : float
        RMS velocity mismatch at the optimum (1/s).
    lags, costs : arrays, shape (L,)
        The coarse search's offsets (s) and costs.
    """

    offset: float
    std: float
    coarse: float
    period: float
    n_samples: int
    rms: float
    lags: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    costs: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def offset_frames(self) -> float:
        return self.offset / self.period

    @property
    def std_frames(self) -> float:
        return self.std / self.period


def board_poses(camera: CameraModel, object_points: list, image_points: list):
    """Board poses ``T_cam_board`` by PnP in every frame that has at least 4 corners.

    Parameters
    ----------
    camera : CameraModel
        A first calibration of this camera.
    object_points : list of arrays, shape (N_k, 3)
        Board points (metres, z = 0) per frame; empty arrays for frames without a board.
    image_points : list of arrays, shape (N_k, 2)
        Their pixels.

    Returns
    -------
    rvecs, tvecs : arrays, shape (F, 3)
        Rodrigues vectors and translations (metres), NaN where no pose was found.
    """
    K, dist = camera.to_opencv()
    F = len(object_points)
    rvecs = np.full((F, 3), np.nan)
    tvecs = np.full((F, 3), np.nan)
    for k, (X, uv) in enumerate(zip(object_points, image_points, strict=True)):
        if len(X) < 4:
            continue
        X = np.ascontiguousarray(X, dtype=np.float64).reshape(-1, 1, 3)
        uv = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        # IPPE is exact for a plane and has no initial guess to go wrong; LM then polishes
        ok, rv, tv = cv2.solvePnP(X, uv, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            continue
        rv, tv = cv2.solvePnPRefineLM(X, uv, K, dist, rv, tv)
        if tv[2, 0] > 0:
            rvecs[k], tvecs[k] = rv.ravel(), tv.ravel()
    return rvecs, tvecs


def body_velocities(times: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray,
                    length: float):
    """Body-frame velocities of the board between consecutive frames (see the module doc).

    Parameters
    ----------
    times : array, shape (F,)
        Frame stamps (s).
    rvecs, tvecs : arrays, shape (F, 3)
        ``T_cam_board`` per frame, NaN where unknown.
    length : float
        Characteristic length (m) dividing the translation part.

    Returns
    -------
    t_mid : array, shape (M,)
        Mid-times of the intervals between consecutive posed frames that are not a gap.
    velocity : array, shape (M, 6)
        ``(ω_board (rad/s), v_board / length (1/s))``.
    """
    times = np.asarray(times, dtype=float)
    ok = np.isfinite(rvecs).all(axis=1) & np.isfinite(tvecs).all(axis=1)
    period = frame_period(times)
    k = np.nonzero(ok[:-1] & ok[1:])[0]
    dt = times[k + 1] - times[k]
    k = k[dt <= GAP_PERIODS * period]
    if len(k) == 0:
        return np.zeros(0), np.zeros((0, 6))
    dt = (times[k + 1] - times[k])[:, None]
    Ra = rotation_from_rvec(rvecs[k])
    Rb = rotation_from_rvec(rvecs[k + 1])
    R_a_b = np.einsum("nji,njk->nik", Ra, Rb)  # R_aᵀ R_b
    rv_a_b = rvec_from_rotation(R_a_b)
    w = rv_a_b / dt
    # the displacement in the board's frame at mid-interval, not at its start (which would
    # lag by dt ω × v / 2, a bias that differs between cameras at different rates)
    R_mid = Ra @ rotation_from_rvec(0.5 * rv_a_b)
    v = np.einsum("nji,nj->ni", R_mid, tvecs[k + 1] - tvecs[k]) / (dt * length)
    vel = np.hstack([w, v])
    # the mean velocity over an interval is the mid-point one plus dt² v''/24: two cameras
    # at different rates would differ by that bias; remove it with the second difference of
    # the neighbouring intervals (where both are there), leaving an O(dt⁴) error
    inner = np.nonzero((k[1:-1] - k[:-2] == 1) & (k[2:] - k[1:-1] == 1))[0] + 1
    out = vel.copy()
    out[inner] -= (vel[inner + 1] - 2 * vel[inner] + vel[inner - 1]) / 24.0
    return 0.5 * (times[k] + times[k + 1]), out


def _interp_signal(t_s: np.ndarray, s: np.ndarray, tq: np.ndarray, max_dt: float):
    """Cubic (4-point Lagrange) interpolation of samples ``s (M, D)`` at ``tq (Q,)``.

    A linear one would flatten the signal's peaks by ``a (1 − a) h² s''/2``, which depends
    on where the queries fall between samples and so biases the offset between cameras at
    different rates.  Returns ``values (Q, D)`` and a mask of the queries whose four
    neighbouring samples exist with no step longer than ``max_dt``.
    """
    Q = len(tq)
    if len(t_s) < 4:
        return np.zeros((Q, s.shape[1])), np.zeros(Q, bool)
    j = np.searchsorted(t_s, tq, side="right") - 1
    inside = (j >= 1) & (j < len(t_s) - 2)
    j = np.clip(j, 1, len(t_s) - 3)
    nodes = j[:, None] + np.arange(-1, 3)[None, :]  # (Q, 4)
    tn = t_s[nodes]
    inside &= np.all(np.diff(tn, axis=1) <= max_dt, axis=1)
    w = np.ones((Q, 4))
    for i in range(4):
        for m in range(4):
            if i != m:
                w[:, i] *= (tq - tn[:, m]) / (tn[:, i] - tn[:, m])
    return np.einsum("qf,qfd->qd", w, s[nodes]), inside


def estimate_offset(t_left: np.ndarray, v_left: np.ndarray, t_right: np.ndarray,
                    v_right: np.ndarray, period: float, max_offset: float | None = None,
                    min_overlap: int = 12) -> SyncEstimate:
    """Time offset ``δ`` (right = left + δ) that best aligns two velocity signals.

    Parameters
    ----------
    t_left, v_left : arrays, shapes (M,), (M, D)
        Left sample times (left timeline, s) and values (e.g. :func:`body_velocities`).
    t_right, v_right : arrays, shapes (P,), (P, D)
        The right ones (right timeline).
    period : float
        Left frame period (s): the coarse search's step and the refinement's half-width.
    max_offset : float, optional
        Largest |δ| searched (default: as far as ``min_overlap`` samples still overlap).
    min_overlap : int
        Fewest left samples that must overlap the right signal at a tried offset.

    Returns
    -------
    SyncEstimate

    Raises
    ------
    SyncError
        Too few samples, or a motion too uniform to fix the offset (σ above a quarter frame).
    """
    if len(t_left) < min_overlap or len(t_right) < min_overlap:
        raise SyncError(
            f"only {len(t_left)} left and {len(t_right)} right board velocities (need "
            f"{min_overlap} each): the board must be seen in consecutive frames of both "
            "cameras; record longer or give the offset with --sync frames:N / seconds:S"
        )
    max_dt = GAP_PERIODS * period * 1.01

    def cost(delta: float):
        vr, ok = _interp_signal(t_right, v_right, t_left + delta, max_dt)
        return v_left[ok] - vr[ok]

    def mean_cost(delta: float) -> float:
        r = cost(delta)
        return float(np.mean(r ** 2)) if len(r) >= min_overlap else np.inf

    lo = t_right[0] - t_left[-1]
    hi = t_right[-1] - t_left[0]
    if max_offset is not None:
        lo, hi = max(lo, -max_offset), min(hi, max_offset)
    lags = np.arange(np.ceil(lo / period), np.floor(hi / period) + 1) * period
    costs = np.array([mean_cost(d) for d in lags])
    if not np.isfinite(costs).any():
        raise SyncError("the two streams never overlap by enough board motion to align "
                        "them; give the offset with --sync frames:N or seconds:S")
    coarse = float(lags[int(np.argmin(costs))])
    res = minimize_scalar(mean_cost, bounds=(coarse - period, coarse + period),
                          method="bounded", options={"xatol": 1e-4 * period})
    delta = float(res.x)
    r = cost(delta)
    n, D = r.shape
    # 1σ from the cost's curvature over ±1 frame (a parabola fit) rather than from the
    # interpolant's slopes at the optimum, which noise alone makes steep
    d = delta + period * np.linspace(-1.0, 1.0, 21)
    f = np.array([mean_cost(v) for v in d])
    ok = np.isfinite(f)
    curv = np.polyfit(d[ok] - delta, f[ok], 2)[0] if ok.sum() >= 5 else 0.0
    s2 = float(np.sum(r ** 2)) / max(n * D - 1, 1)
    std = float(np.sqrt(s2 / (curv * n * D))) if curv > 0 else np.inf
    if not std <= 0.25 * period:
        raise SyncError(
            f"the board's motion does not fix the time offset (1σ {std / period:.2f} "
            "frames): move it with varying speed and rotation, or give the offset with "
            "--sync frames:N / seconds:S"
        )
    return SyncEstimate(delta, std, coarse, period, n, float(np.sqrt(np.mean(r ** 2))),
                        lags, costs)


#: Frames an interpolated instant takes from the other stream, half on each side (module
#: doc: the quintic through six).
INTERPOLATION_NODES = 6


def _lagrange_weights(t: np.ndarray, tq: float) -> np.ndarray:
    """Weights of the Lagrange polynomial through the nodes ``t (n,)`` at ``tq``."""
    w = np.ones(len(t))
    for i in range(len(t)):
        for j in range(len(t)):
            if i != j:
                w[i] *= (tq - t[j]) / (t[i] - t[j])
    return w


def _common(ids_list: list) -> np.ndarray:
    out = ids_list[0]
    for ids in ids_list[1:]:
        out = np.intersect1d(out, ids, assume_unique=True)
    return out


def interpolate_track(track: Track, tq: float, max_step_px: float = 25.0,
                      max_jerk_px: float = 0.5):
    """The corners of a track at instant ``tq`` (its own timeline), if that is safe.

    Parameters
    ----------
    track : Track
    tq : float
        Instant (s).
    max_step_px : float
        Largest corner displacement (px) between the two bracketing frames.
    max_jerk_px : float
        Largest RMS difference (px) between the quartic interpolants through the first and
        the last five of the six neighbouring frames (an estimate of the quintic's error
        term times a few).

    Returns
    -------
    ids : array, shape (N,) or None
    uv : array, shape (N, 2) or None
        Interpolated pixels.
    reason : str
        Why the instant was dropped ("" when it was not).
    """
    t = track.times
    k = int(np.searchsorted(t, tq, side="right")) - 1
    h = INTERPOLATION_NODES // 2
    if k < h - 1 or k + h >= len(t):
        return None, None, "outside the other camera's recording"
    nodes = np.arange(k - h + 1, k + h + 1)
    gap = GAP_PERIODS * track.period
    if np.any(np.diff(t[nodes]) > gap):
        return None, None, "a neighbouring frame of the other camera is missing (gap in stamps)"
    if not all(len(track.ids[i]) for i in nodes):
        return None, None, "a neighbouring frame of the other camera has no board"
    ids = _common([track.ids[i] for i in nodes])
    if len(ids) < 4:
        return None, None, "the neighbouring frames share too few corners"
    uv = np.stack([track.corners[i][np.searchsorted(track.ids[i], ids)] for i in nodes])
    step = float(np.max(np.linalg.norm(uv[h] - uv[h - 1], axis=1)))
    if step > max_step_px:
        return None, None, f"fast motion ({step:.1f} px between frames > {max_step_px:g})"
    full = np.einsum("f,fnd->nd", _lagrange_weights(t[nodes], tq), uv)
    # the two lower-order interpolants through the first and the last n − 1 frames differ
    # by about the highest-order term: a large difference means motion too jerky
    early = np.einsum("f,fnd->nd", _lagrange_weights(t[nodes[:-1]], tq), uv[:-1])
    late = np.einsum("f,fnd->nd", _lagrange_weights(t[nodes[1:]], tq), uv[1:])
    jerk = float(np.sqrt(np.mean(np.sum((early - late) ** 2, axis=1))))
    if jerk > max_jerk_px:
        return None, None, f"jerky motion (interpolants differ by {jerk:.2f} px)"
    return ids, full, ""


def pair_at_instants(left: Track, right: Track, offset: float, max_step_px: float = 25.0,
                     max_jerk_px: float = 0.5):
    """Corner pairs at the left frames' instants, the right corners interpolated there.

    Parameters
    ----------
    left, right : Track
    offset : float
        ``δ`` (s), right = left + δ.
    max_step_px, max_jerk_px : float
        See :func:`interpolate_track`.

    Returns
    -------
    pairs : list of (int, array (M,), array (M, 2), array (M, 2))
        ``(left frame, ids, uv_left, uv_right)``.
    dropped : list of (int, str)
        ``(left frame, reason)`` of the left frames with a board that could not be paired.
    """
    pairs, dropped = [], []
    for k in range(len(left.times)):
        if not len(left.ids[k]):
            continue
        ids_r, uv_r, why = interpolate_track(right, left.times[k] + offset, max_step_px,
                                             max_jerk_px)
        if ids_r is None:
            dropped.append((k, why))
            continue
        ids, uv_l, uv_r = shared_corners(Corners(left.ids[k], left.corners[k]),
                                         Corners(ids_r, uv_r))
        if len(ids) < 4:
            dropped.append((k, f"only {len(ids)} corners seen in both views"))
            continue
        pairs.append((k, ids, uv_l, uv_r))
    return pairs, dropped
