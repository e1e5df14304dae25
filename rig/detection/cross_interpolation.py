"""Each camera's corners at the pairs' instants from both cameras' frames.

Free-running cameras sample the same motion at interleaved instants (7.4 frames apart:
every 0.4 and 0.6 of a frame).  Each camera's own track, interpolated alone
(:mod:`rig.detection.interpolation`), samples the motion at the frame rate: a hand's 8 Hz
tremor at 30 fps is a quarter of a cycle per frame, which a quintic through six frames
follows to ~0.015 px only, and that bias, shared by all the corners of a view, goes into
the rotation between the cameras.  The other camera's frames fill the gaps: mapped into
this camera's image through a first calibration of the rig, they double the sampling rate.

Mapping (:func:`mapped_corners`)
--------------------------------
The board's pose in the other camera, by PnP in each of its frames
(:func:`rig.stereo.sync.board_poses`, with the first calibration's intrinsics), is carried
into this camera (``X_this = R X_other + T``, ``T_this_other`` of the first calibration)
and projected there: every board point, at the other camera's instants.  PnP averages the
noise of the frame's corners; the mapping's error is that of the first calibration (the
rig's rotation, translation, both lenses), a smooth function of the board's pose.

Interpolant (:func:`cross_weights`)
-----------------------------------
At an instant ``tq`` (the left timeline), per corner and coordinate, one least-squares fit
through ``frames`` own frames and ``frames`` mapped ones around ``tq`` (times in frame
periods ``s = (t − tq)/h``)::

    own:     uv_i = f(s_i)                 f a polynomial of degree ``degree``
    mapped:  m_k  = f(s_k) + e(s_k)        e a polynomial of degree ``drift_degree``

``e`` is the mapping's error over the window, so the mapped frames bring the motion's
shape (its high-order terms) but not its position; the corner is ``f(0) = Σ w_i uv_i +
Σ w_k m_k`` with ``w`` the first row of the design matrix's pseudo-inverse (the same for
every corner of an instant).  ``Σ w_i = 1`` over the own frames and ``Σ w_k = 0`` over the
mapped ones: a constant or linear error of the mapping cancels exactly, a first calibration
0.3° off leaks ~2 % of its error into the pairs (rig/detection tests), so the pairs are
mapped again through the rig they give (:func:`pair_cross`, ``iterations``).  With six and
six frames and degree 7 the noise gain ``Σ w_i²`` is 0.58 (0.84 for the quintic alone),
and the fit keeps ``2 frames − degree − drift_degree − 2`` degrees of freedom, whose
residual (:attr:`CrossPairs.misfit_px`) measures what the window does not follow.

Motion blur (:func:`blur_limit`)
--------------------------------
A board moving during the exposure is found where its blurred image puts it, not where it
was at mid-exposure: an error smooth over the board, a different apparent pose in each
camera, and smooth in time (it follows the motion), so neither the board's rows
(:func:`rig.detection.interpolation.spatial_noise`) nor the fits' misfit show it, and no
interpolation averages it out.  It grows faster than the speed: on the hand-held bench the
fastest quarter of the views gave most of the baseline's error (rotating path, seed 1:
−0.035 of −0.031 %, the error of each view its linear response to its corners' true
errors), and the same errors shuffled between frames or between corners (the same sizes,
no structure) gave a third of it.  :func:`pair_cross` leaves out the pairs faster than
``BLUR_TIMES`` × the recording's median image speed (the fits' slopes, px per frame), never
below ``MIN_BLUR_PX``, with a count (:attr:`CrossPairs.n_blurred`).

Measured on the hand-held bench (tests/bench/bench_freerun.py, OpenCV renders, 6 seeds,
medians): the jerky path's disparities 0.0169 → 0.0065 px RMS against the truth (the
synchronized recording's own detections: 0.0094), rotation 0.0093° → 0.0024° (free /
synchronized 2.23 → 0.59); smooth, fast and rotating paths 0.0079–0.0091 → 0.0056–0.0062
px, rotation ÷ synchronized 0.66–0.77 (every pair kept).  With the blurred pairs left out,
free ÷ synchronized rotation and baseline: smooth 0.73, 0.54; jerky 1.26, 0.45 (was 0.59,
1.51: the fast half of a stop-and-go goes); fast 0.86, 0.57; rotating 0.72, 0.62.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from calibration import CalibrationError, calibrate_stereo
from calibration.poses import rotation_from_rvec
from rig.detection.interpolation import _window, pair_interpolated
from rig.stereo.sync import Track, board_poses

__all__ = ["BLUR_TIMES", "CrossPairs", "blur_limit", "cross_pairs", "cross_weights",
           "mapped_corners", "pair_cross", "spread_views"]

#: Own and mapped frames per window, the polynomial's degree, the mapping error's degree.
FRAMES, DEGREE, DRIFT_DEGREE = 6, 7, 1
#: Pairs faster than this many times the recording's median image speed are left out
#: (:func:`blur_limit`); slower than ``MIN_BLUR_PX`` per frame none is.
BLUR_TIMES, MIN_BLUR_PX = 1.5, 4.0


def blur_limit(speed_px, times: float = BLUR_TIMES, floor: float = MIN_BLUR_PX) -> float:
    """The fastest image speed (px per frame) of a pair kept: ``times`` × the median of
    ``speed_px`` (the pairs' speeds), never below ``floor`` (module doc, *Motion blur*)."""
    speed_px = np.asarray(speed_px, float)
    return max(float(floor), times * float(np.median(speed_px))) if len(speed_px) else np.inf


def spread_views(pairs: list, n: int) -> list:
    """At most ``n`` of ``pairs`` evenly spread over them (in their order)."""
    return [pairs[i] for i in np.unique(np.linspace(0, len(pairs) - 1,
                                                    min(n, len(pairs))).astype(int))]


def mapped_corners(track: Track, camera_from, camera_to, R: np.ndarray, T: np.ndarray,
                   object_points: np.ndarray) -> list:
    """Every board point as ``camera_to`` would see it at ``track``'s frames (module doc).

    Parameters
    ----------
    track : Track
        Frames of the camera ``camera_from``.
    camera_from, camera_to : calibration.camera.CameraModel
    R, T : arrays, shapes (3, 3), (3,)
        ``X_to = R X_from + T`` (``T_to_from``, units of ``object_points``).
    object_points : array, shape (N, 3)
        The board's points by id.

    Returns
    -------
    list of (array (N, 2) or None)
        Per frame, the pixels of all N board points; None without a pose.
    """
    X = np.asarray(object_points, float)
    rv, tv = board_poses(camera_from, [X[i] for i in track.ids], track.corners)
    out = []
    for k in range(len(track.ids)):
        if not np.isfinite(rv[k, 0]):
            out.append(None)
            continue
        X_from = X @ rotation_from_rvec(rv[k]).T + tv[k]
        out.append(camera_to.project(X_from @ np.asarray(R, float).T
                                     + np.asarray(T, float).reshape(3)))
    return out


def cross_weights(s_own, s_mapped, degree: int = DEGREE,
                  drift_degree: int = DRIFT_DEGREE) -> tuple[np.ndarray, np.ndarray]:
    """Weights of the joint fit at ``s = 0`` (module doc).

    Parameters
    ----------
    s_own, s_mapped : arrays, shapes (n,), (m,)
        Times of the own and the mapped frames relative to the instant (frame periods).
    degree, drift_degree : int

    Returns
    -------
    w : array, shape (n + m,)
        ``f(0) = w @ [uv_own; m_mapped]``.
    residual : array, shape (n + m, n + m)
        ``I − A A⁺``: the fit's residuals as a linear map of the samples.
    """
    return _weights(tuple(np.round(s_own, 9)), tuple(np.round(s_mapped, 9)), degree,
                    drift_degree)[:2]


@lru_cache(maxsize=4096)
def _weights(s_own: tuple, s_mapped: tuple, degree: int, drift_degree: int):
    so, sm = np.asarray(s_own), np.asarray(s_mapped)
    A = np.zeros((len(so) + len(sm), degree + 1 + drift_degree + 1))
    A[:len(so), :degree + 1] = np.vander(so, degree + 1, increasing=True)
    A[len(so):, :degree + 1] = np.vander(sm, degree + 1, increasing=True)
    A[len(so):, degree + 1:] = np.vander(sm, drift_degree + 1, increasing=True)
    P = np.linalg.pinv(A)
    res = np.eye(len(A)) - A @ P
    P.setflags(write=False)
    res.setflags(write=False)
    return P[0], res, P[1]


class _Side:
    """One camera's own frames and the other camera's mapped into it, on the left timeline."""

    def __init__(self, own: Track, t_own, mapped: list, t_mapped, h: float):
        self.own, self.t_own, self.mapped = own, np.asarray(t_own, float), mapped
        self.t_mapped, self.h = np.asarray(t_mapped, float), h

    def _nodes(self, t, tq, n):
        nodes = _window(int(np.searchsorted(t, tq, side="right")) - 1, n)
        return nodes if nodes[0] >= 0 and nodes[-1] < len(t) else None

    def at(self, tq: float, ids: np.ndarray, frames: int, degree: int, drift_degree: int):
        """``(ids, uv (N, 2), misfit px, (own frames, their weights), speed)`` at ``tq``, or
        None where a window is incomplete; ``speed`` the corners' RMS image speed (px per
        frame) from the fit's slope."""
        no, nm = self._nodes(self.t_own, tq, frames), self._nodes(self.t_mapped, tq, frames)
        if no is None or nm is None or any(self.mapped[k] is None for k in nm):
            return None
        for k in no:
            ids = np.intersect1d(ids, self.own.ids[k], assume_unique=True)
        if len(ids) < 4:
            return None
        uv = np.concatenate([
            np.stack([self.own.corners[k][np.searchsorted(self.own.ids[k], ids)]
                      for k in no]),
            np.stack([self.mapped[k][ids] for k in nm])])
        w, res, dw = _weights(tuple(np.round((self.t_own[no] - tq) / self.h, 9)),
                              tuple(np.round((self.t_mapped[nm] - tq) / self.h, 9)), degree,
                              drift_degree)
        dof = len(w) - (degree + 1) - (drift_degree + 1)
        r = np.einsum("ab,bnd->and", res, uv)
        misfit = float(np.sqrt(np.sum(r ** 2) / (dof * r.shape[1] * 2))) if dof > 0 \
            else np.nan
        speed = float(np.sqrt(np.mean(np.einsum("f,fnd->nd", dw, uv) ** 2) * 2))
        return ids, np.einsum("f,fnd->nd", w, uv), misfit, (no, w[:len(no)]), speed


@dataclass
class CrossPairs:
    """Result of :func:`cross_pairs` and :func:`pair_cross`.

    Attributes
    ----------
    pairs : list of (int, array (M,), array (M, 2), array (M, 2))
        ``(left frame, ids, uv_left, uv_right)``.
    velocity : dict
        ``{left frame: (shift_left (M, 2), shift_right (M, 2))}`` (px per second of offset
        error), restricted to the pair's ids.
    misfit_px : dict
        ``{left frame: RMS residual of the pair's two fits (px per coordinate)}``.
    weights : dict
        ``{left frame: ((left frames, weights), (right frames, weights))}``: the own frames
        each corner of the pair is a weighted sum of (besides the mapped ones), for
        :func:`rig.stereo.interpolation_covariance.with_interpolation_noise`.
    n_kept_own : int
        Pairs left as the own tracks interpolated them (a window of the other camera's
        frames incomplete there).
    speed_px : dict
        ``{left frame: the corners' RMS image speed (px per frame, both cameras)}``.
    n_blurred : int
        Pairs left out by :func:`pair_cross`: the board faster than ``max_speed_px``.
    max_speed_px : float
        That limit (px per frame; inf when none was applied).
    stereo : StereoCalibrationResult or None
        The calibration the last mapping came from.
    iterations : int
    """

    pairs: list
    velocity: dict = field(repr=False)
    misfit_px: dict = field(repr=False)
    weights: dict = field(repr=False)
    n_kept_own: int
    stereo: object = field(repr=False, default=None)
    iterations: int = 0
    speed_px: dict = field(repr=False, default_factory=dict)
    n_blurred: int = 0
    max_speed_px: float = np.inf

    def text(self) -> str:
        m = np.array([v for v in self.misfit_px.values() if np.isfinite(v)])
        line = (f"both cameras' frames combined at each instant (the other camera's mapped "
                f"through the rig, {self.iterations} passes; fit misfit "
                f"{np.median(m) if len(m) else np.nan:.3f} px)")
        if self.n_kept_own:
            line += f"; {self.n_kept_own} pairs from their own frames alone"
        if self.n_blurred:
            line += (f"; {self.n_blurred} pairs left out, the board too fast (motion blur: "
                     f"faster than {self.max_speed_px:.1f} px per frame)")
        return line


def cross_pairs(left: Track, right: Track, offset: float, pairs: list, instants: dict,
                velocity: dict, stereo, object_points, frames: int = FRAMES,
                degree: int = DEGREE, drift_degree: int = DRIFT_DEGREE) -> CrossPairs:
    """``pairs`` (:func:`rig.detection.interpolation.pair_interpolated`) again, both corners
    from both cameras' frames at the pairs' ``instants`` (module doc).

    Parameters
    ----------
    left, right : Track
    offset : float
        ``δ`` (s, right = left + δ).
    pairs, instants, velocity
        As :func:`pair_interpolated` returns them (its ``Interpolation.instants`` and
        ``.velocity``).
    stereo : StereoCalibrationResult
        A first calibration of the rig: ``left``, ``right``, ``R``, ``T``.
    object_points : array, shape (N, 3)
    frames, degree, drift_degree : int

    Returns
    -------
    CrossPairs
        A pair whose windows are incomplete is kept as it was (counted).
    """
    X = np.asarray(object_points, float)
    R, T = np.asarray(stereo.R, float), np.asarray(stereo.T, float).reshape(3)
    t_l = np.asarray(left.times, float)
    t_r = np.asarray(right.times, float) - offset
    h = left.period
    sides = (_Side(left, t_l, mapped_corners(right, stereo.right, stereo.left, R.T, -R.T @ T,
                                             X), t_r, h),
             _Side(right, t_r, mapped_corners(left, stereo.left, stereo.right, R, T, X),
                   t_l, h))
    out, vel, misfit, weights, speed, n_own = [], {}, {}, {}, {}, 0
    for k, ids, uv_l, uv_r in pairs:
        tq = instants[k]
        got = [s.at(tq, ids, frames, degree, drift_degree) for s in sides]
        if got[0] is None or got[1] is None:
            out.append((k, ids, uv_l, uv_r))
            vel[k], misfit[k] = velocity[k], np.nan
            n_own += 1
            continue
        common = np.intersect1d(got[0][0], got[1][0], assume_unique=True)
        a = got[0][1][np.searchsorted(got[0][0], common)]
        b = got[1][1][np.searchsorted(got[1][0], common)]
        sel = np.searchsorted(ids, common)
        out.append((k, common, a, b))
        vel[k] = (velocity[k][0][sel], velocity[k][1][sel])
        misfit[k] = float(np.hypot(got[0][2], got[1][2]))
        weights[k] = (got[0][3], got[1][3])
        speed[k] = float(np.sqrt(0.5 * (got[0][4] ** 2 + got[1][4] ** 2)))
    return CrossPairs(out, vel, misfit, weights, n_own, stereo, speed_px=speed)


def pair_cross(left: Track, right: Track, offset: float, offset_std: float, object_points,
               image_size, right_image_size=None, stereo=None, iterations: int = 2,
               max_views: int = 40, max_speed_px: float | None = None, **kw):
    """:func:`pair_interpolated`, then its pairs from both cameras' frames (module doc).

    Parameters
    ----------
    left, right, offset, offset_std
        As :func:`pair_interpolated`; ``kw`` is passed on to it.
    object_points : array, shape (N, 3)
    image_size, right_image_size : (int, int)
    stereo : StereoCalibrationResult, optional
        A first calibration of the rig; default from the pairs of the own tracks.
    iterations : int
        Passes: the rig calibrated from the pairs of one pass maps the next.
    max_views : int
        Views (evenly spread) of each calibration.
    max_speed_px : float, optional
        The fastest image speed (px per frame) of a pair kept; default :func:`blur_limit`
        of the pairs' speeds, ``np.inf`` keeps them all (module doc, *Motion blur*).

    Returns
    -------
    pairs, dropped, interpolation
        As :func:`pair_interpolated`; ``interpolation.velocity`` holds the cross pairs'
        shifts and ``interpolation.cross`` the :class:`CrossPairs` (None when no first
        calibration could be made: the own tracks' pairs are returned then).
    """
    X = np.asarray(object_points, float)
    pairs, dropped, info = pair_interpolated(left, right, offset, offset_std, object_points=X,
                                             **kw)
    cur = pairs
    cross = None
    for it in range(iterations):
        if stereo is None:
            sel = spread_views(cur, max_views)
            if len(sel) < 6:
                break
            try:
                stereo = calibrate_stereo([X[p[1]] for p in sel], [p[2] for p in sel],
                                          [p[3] for p in sel], image_size,
                                          right_image_size=right_image_size)
            except CalibrationError:
                break
        cross = cross_pairs(left, right, offset, pairs, info.instants, info.velocity,
                            stereo, X)
        cross.iterations = it + 1
        cur, stereo = cross.pairs, None
    if cross is not None:
        lim = blur_limit(list(cross.speed_px.values())) if max_speed_px is None \
            else float(max_speed_px)
        kept = []
        for p in cross.pairs:
            v = cross.speed_px.get(p[0], 0.0)
            if v > lim:
                dropped.append((p[0], f"too fast: motion blur biases the corners (image speed "
                                      f"{v:.1f} px per frame > {lim:.1f})"))
                for d in (cross.velocity, cross.weights, cross.misfit_px):
                    d.pop(p[0], None)
            else:
                kept.append(p)
        cross.pairs, cross.n_blurred, cross.max_speed_px = kept, len(cross.pairs) - len(kept), lim
        dropped.sort()
        info.velocity = cross.velocity
        info.cross = cross
        return cross.pairs, dropped, info
    return pairs, dropped, info
