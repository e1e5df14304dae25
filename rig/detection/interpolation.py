"""One camera's corners at the other camera's instants, for any hand-held motion.

Free-running cameras see the board at different instants; the right camera's corners are
interpolated at the left frames' instants (``t + δ`` on the right's timeline,
:mod:`rig.stereo.sync` for δ).  No one interpolant suits every motion: a quintic through
six frames follows a smooth sweep to 0.01 px but amplifies the corners' noise and rings on
a stop-and-go jerk, a straight line is robust but cuts every curve.  So each track chooses
its own, by its held-out error.

Candidates (:data:`CANDIDATES`)
-------------------------------
Local polynomials in time through ``n`` neighbouring frames (half on each side of the
instant), of degree ``d``: exact (Lagrange, ``d = n − 1``) or least squares (``d < n − 1``,
which smooths the detector's noise).  At an instant ``tq`` the interpolated corner is
``Σ w_i uv_i`` with ``w`` the first row of the pseudo-inverse of the Vandermonde matrix of
``(t_i − tq) / h`` (``h`` the frame period), its velocity the second row over ``h``.

Choice by held-out error (:func:`choose_interpolant`)
-----------------------------------------------------
Every frame ``j`` of the track whose neighbours are there is predicted from its ``n``
nearest other frames (leave one frame out), and compared with its detection.  The mean
squared residual of candidate ``c`` is ``m_c = b_c² + σ² (1 + |w_c|²)``: its bias (the motion
it cannot follow) plus the noise of frame ``j`` and of its nodes.  A held-out frame sits in
a gap twice as wide as an instant between frames, where the bias is smaller: the bias is
the first neglected term, ``f⁽ᵈ⁺¹⁾ hᵈ⁺¹/(d+1)! · β`` with ``β = Σ w_i ((t_i − tq)/h)ᵈ⁺¹``,
so it is rescaled by ``β_query / β_held-out`` (e.g. 0.24 for a line, 0.09 for the quintic,
the query 0.4 of a frame after a node).  The corners' noise comes from the board itself
where its points lie on a grid: fourth differences of five corners along a row cancel the
projection up to ~0.001 px and leave ``70 σ²`` (:func:`spatial_noise`); otherwise it is, per
frame, the
smallest ``m_c / (1 + |w_c|²)`` over the candidates (the best candidate's bias taken as
none), its lower quartile over the frames — an upper bound, as the held-out bias is there.
The predicted error at the instants is then ``b_c² (β_q/β_j)² + σ² |w_q|²``, and the
candidate with the smallest is used for the whole track.

Instants left out (:func:`pair_interpolated`)
---------------------------------------------
Besides a missing neighbour or the board out of view, an instant is left out when

- the motion is too jerky there: its predicted error exceeds a few times the corners' noise
  (:func:`limits`).  The error at an instant is read off the interpolant's disagreement with
  the same interpolant on the windows one frame earlier and later: both neglect the same
  derivative, with factors ``β`` and ``β_s``, so the bias is ``|Δ| β / (β − β_s)`` (the
  noise of ``Δ`` taken out); without a shifted window, from the held-out residuals of the
  frames around it;
- the motion is too fast for the offset's uncertainty: ``σ_δ · |v|`` (the fastest corner's
  speed times the offset's 1σ, the shift a 1σ error of the offset gives it) is well above
  the recording's median (:func:`limits`).

Both are counted (the summary says how many).  The corners' velocities of the kept pairs
are returned, so that the offset's σ can enter the rig's covariance
(:func:`rig.stereo.offset_covariance.with_offset_uncertainty`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from rig.stereo.sync import GAP_PERIODS, Track
from rig.targets.pairs import Corners, shared_corners

__all__ = ["CANDIDATES", "InterpolantChoice", "Interpolation", "choose_interpolant",
           "pair_instants", "pair_interpolated", "poly_weights", "spatial_noise"]

#: ``(name, frames, degree)``: Lagrange when degree = frames − 1, least squares otherwise.
#: Odd degrees only: the held-out frame's nodes are symmetric about it, which cancels an odd
#: first neglected term (an even degree's) there but not between frames, so its held-out
#: error would not predict its error at the instants.
CANDIDATES = (
    ("linear", 2, 1),
    ("cubic", 4, 3),
    ("cubic (least squares, 6 frames)", 6, 3),
    ("quintic", 6, 5),
)

#: The quantile over the frames of the best held-out residual taken as the corners' noise.
NOISE_QUANTILE = 0.25
LOCAL = (-2, 4)

#: Default thresholds of :func:`pair_interpolated` (:func:`limits`).
MIN_INTERP_PX = 0.02
NOISE_TIMES = 3.0
KEEP_AT_LEAST = 0.5
MIN_OFFSET_PX = 0.05
FAST_TIMES = 2.0
#: The largest corner step between the frames around an instant: a fast swing (25 px a frame
#: on average) interpolates well where its predicted error says so, the limit only guards
#: against a detection of another board position (hand-held bench: 27 → 71 pairs kept).
MAX_STEP_PX = 60.0


def poly_weights(t_nodes: np.ndarray, tq: float, degree: int, h: float):
    """Weights of a local polynomial through the nodes, evaluated at ``tq``.

    Parameters
    ----------
    t_nodes : array, shape (n,)
        Node times (s).
    tq : float
        Query time (s).
    degree : int
        ``n − 1``: Lagrange; less: least squares.
    h : float
        Time unit (s), the frame period.

    Returns
    -------
    w : array, shape (n,)
        Value weights: ``uv(tq) ≈ Σ w_i uv_i``.
    dw : array, shape (n,)
        Velocity weights (1/s).
    beta : float
        ``Σ w_i ((t_i − tq)/h)^(degree+1)``: the first neglected term's factor (module doc).
    """
    s = (np.asarray(t_nodes, float) - tq) / h
    # stamps of a steady rate repeat the same few geometries: weights computed once each
    w, dw1, beta = _unit_weights(tuple(np.round(s, 9)), degree)
    return w, dw1 / h, beta


@lru_cache(maxsize=4096)
def _unit_weights(s: tuple, degree: int):
    s = np.asarray(s)
    V = np.vander(s, degree + 1, increasing=True)
    P = np.linalg.solve(V.T @ V, V.T)  # the pseudo-inverse of a full-rank V
    w = P[0]
    dw = P[1] if degree >= 1 else np.zeros_like(w)
    w.setflags(write=False)
    dw.setflags(write=False)
    return w, dw, float(w @ s ** (degree + 1))


def _window(k: int, n: int) -> np.ndarray:
    """The ``n`` frames around an instant just after frame ``k``: k − n/2 + 1 … k + n/2."""
    return np.arange(k - n // 2 + 1, k + n // 2 + 1)


def _held_out(j: int, n: int) -> np.ndarray:
    """The ``n`` frames nearest frame ``j`` without it: j − n/2 … j + n/2, j left out."""
    return np.concatenate([np.arange(j - n // 2, j), np.arange(j + 1, j + n // 2 + 1)])


class _Nodes:
    """Checks and gathers a track's corners over a set of frames."""

    def __init__(self, track: Track):
        self.track = track
        self.t = np.asarray(track.times, float)
        self.gap = GAP_PERIODS * track.period
        self.found = track.found()

    def usable(self, nodes: np.ndarray) -> str:
        """Why the frames ``nodes`` cannot serve ("" when they can)."""
        if nodes[0] < 0 or nodes[-1] >= len(self.t):
            return "outside the other camera's recording"
        # a held-out frame's nodes step over it: two periods there are no gap
        if np.any(np.diff(self.t[nodes]) > self.gap * np.diff(nodes)):
            return "a neighbouring frame of the other camera is missing (gap in stamps)"
        if not self.found[nodes].all():
            return "a neighbouring frame of the other camera has no board"
        return ""

    def corners(self, nodes: np.ndarray, ids=None):
        """``(ids (N,), uv (n, N, 2))`` of the corners every node (and ``ids``) has."""
        tr = self.track
        common = tr.ids[nodes[0]] if ids is None else ids
        for i in nodes[1:] if ids is None else nodes:
            if len(tr.ids[i]) != len(common) or not np.array_equal(tr.ids[i], common):
                common = np.intersect1d(common, tr.ids[i], assume_unique=True)
        uv = np.stack([tr.corners[i] if len(tr.ids[i]) == len(common)
                       else tr.corners[i][np.searchsorted(tr.ids[i], common)] for i in nodes])
        return common, uv


@dataclass
class InterpolantChoice:
    """Result of :func:`choose_interpolant`.

    Attributes
    ----------
    name : str
    frames, degree : int
    predicted_px : dict
        Predicted RMS error (px per coordinate) at the queries, per candidate name.
    held_out_px : dict
        RMS held-out residual (px per coordinate), per candidate name.
    noise_px : float
        The corners' noise estimate σ (px per coordinate).
    n_held_out : int
        Frames held out for the chosen candidate.
    ratio : float
        The chosen candidate's ``(β_query / β_held-out)²`` (module doc).
    held_out_sq : dict
        ``{frame: mean squared held-out residual}`` of the chosen candidate.
    """

    name: str
    frames: int
    degree: int
    predicted_px: dict
    held_out_px: dict
    noise_px: float
    n_held_out: int
    ratio: float
    held_out_sq: dict = field(repr=False, default_factory=dict)
    noise_gain: float = 0.0  # mean |w|² of the held-out predictions

    def predicted_at(self, k: int, w_query: np.ndarray, beta_query: float,
                     beta_held: float) -> float:
        """Predicted RMS error (px per coordinate) at an instant just after frame ``k``,
        from the held-out residuals of frames k − 1 … k + 2 (those that were held out)."""
        loc = [self.held_out_sq[j] for j in range(k - 1, k + 3) if j in self.held_out_sq]
        s2 = self.noise_px ** 2
        if not loc:
            bias2 = 0.0
        else:
            bias2 = max(float(np.mean(loc)) - s2 * (1 + self.noise_gain), 0.0)
        r = (beta_query / beta_held) ** 2 if beta_held else 1.0
        return float(np.sqrt(bias2 * r + s2 * float(w_query @ w_query)))


def _held_out_residuals(nodes_of: _Nodes, n: int, d: int, h: float):
    """Per frame ``j``: (mean squared residual, |w|², β) of predicting it from its n nearest."""
    out = {}
    t = nodes_of.t
    for j in range(len(t)):
        if not nodes_of.found[j]:
            continue
        nodes = _held_out(j, n)
        if nodes_of.usable(nodes):
            continue
        ids, uv = nodes_of.corners(nodes, nodes_of.track.ids[j])
        if len(ids) < 4:
            continue
        w, _, beta = poly_weights(t[nodes], t[j], d, h)
        obs = nodes_of.track.corners[j][np.searchsorted(nodes_of.track.ids[j], ids)]
        r = np.einsum("f,fnd->nd", w, uv) - obs
        out[j] = (float(np.mean(r ** 2)), float(w @ w), beta)
    return out


def _query_geometry(t: np.ndarray, queries: np.ndarray, n: int, d: int, h: float):
    """Mean |w|² and β² of a candidate at the queries that fall inside the track."""
    w2, b2 = [], []
    for tq in queries:
        k = int(np.searchsorted(t, tq, side="right")) - 1
        nodes = _window(k, n)
        if nodes[0] < 0 or nodes[-1] >= len(t):
            continue
        w, _, beta = poly_weights(t[nodes], tq, d, h)
        w2.append(float(w @ w))
        b2.append(beta ** 2)
    return (float(np.mean(w2)), float(np.mean(b2))) if w2 else (np.nan, np.nan)


#: Fourth differences along a row of equally spaced corners: noise gain Σc² = 70, and the
#: projection's own curvature (perspective, lens) leaves ~0.001 px (a tilted board, k1 0.2).
_D4 = np.array([1.0, -4.0, 6.0, -4.0, 1.0])


def _grid_lines(object_points: np.ndarray) -> list:
    """Runs of five equally spaced, collinear board points along x and y: (L, 5) ids."""
    X = np.asarray(object_points, float)[:, :2]
    runs = []
    for axis in (0, 1):
        other = X[:, 1 - axis]
        for v in np.unique(np.round(other, 9)):
            line = np.nonzero(np.abs(other - v) < 1e-9)[0]
            line = line[np.argsort(X[line, axis])]
            x = X[line, axis]
            for i in range(len(line) - 4):
                steps = np.diff(x[i:i + 5])
                if steps[0] > 0 and np.allclose(steps, steps[0], rtol=1e-6):
                    runs.append(line[i:i + 5])
    return runs


def spatial_noise(track: Track, object_points) -> float | None:
    """The corners' noise σ (px per coordinate) from fourth differences along the board's
    rows and columns in each frame (no motion involved), median over the frames; None
    without five equally spaced corners in a line (``object_points`` (N, 3), by id)."""
    runs = _grid_lines(object_points)
    if not runs:
        return None
    runs = np.asarray(runs)
    per_frame = []
    for ids, uv in zip(track.ids, track.corners, strict=True):
        if not len(ids):
            continue
        pos = np.full(len(object_points), -1)
        pos[ids] = np.arange(len(ids))
        full = runs[(pos[runs] >= 0).all(axis=1)]
        if not len(full):
            continue
        d = np.einsum("i,lid->ld", _D4, uv[pos[full]])
        per_frame.append(float(np.mean(d ** 2)) / float(_D4 @ _D4))
    return float(np.sqrt(np.median(per_frame))) if per_frame else None


def choose_interpolant(track: Track, queries, candidates=CANDIDATES,
                       noise_px: float | None = None) -> InterpolantChoice:
    """The candidate with the smallest predicted error at ``queries`` (module doc).

    Parameters
    ----------
    track : Track
        The stream to interpolate.
    queries : array, shape (Q,)
        The instants (s, the track's timeline) it will be interpolated at.
    candidates : sequence of (name, frames, degree)
    noise_px : float, optional
        The corners' noise σ (px per coordinate, e.g. :func:`spatial_noise`); default: from
        the held-out residuals themselves (an upper bound, module doc).

    Returns
    -------
    InterpolantChoice
        The first candidate (the line) when no frame can be held out.
    """
    h = track.period
    nodes_of = _Nodes(track)
    queries = np.asarray(queries, float)
    stats = {}
    for name, n, d in candidates:
        res = _held_out_residuals(nodes_of, n, d, h)
        wq2, bq2 = _query_geometry(nodes_of.t, queries, n, d, h)
        if not res or not np.isfinite(wq2):
            continue
        m = float(np.mean([r[0] for r in res.values()]))
        w2 = float(np.mean([r[1] for r in res.values()]))
        bj2 = float(np.mean([r[2] ** 2 for r in res.values()]))
        stats[name] = (n, d, m, w2, bq2 / bj2 if bj2 > 0 else 1.0, wq2, res)
    if not stats:
        name, n, d = candidates[0]
        return InterpolantChoice(name, n, d, {}, {}, 0.0, 0, 1.0)
    # per frame, the candidate that explains it best, its residual taken as noise alone; a
    # low quantile over the frames, as a jerk inflates the frames around it
    per_frame: dict = {}
    for _, _, _, _, _, _, res in stats.values():
        for j, (mj, wj, _) in res.items():
            per_frame[j] = min(per_frame.get(j, np.inf), mj / (1 + wj))
    s2 = float(np.quantile(list(per_frame.values()), NOISE_QUANTILE)) if noise_px is None \
        else float(noise_px) ** 2
    predicted = {name: float(np.sqrt(max(m - s2 * (1 + w2), 0.0) * ratio + s2 * wq2))
                 for name, (_, _, m, w2, ratio, wq2, _) in stats.items()}
    best = min(predicted, key=predicted.get)
    n, d, m, w2, ratio, _, res = stats[best]
    return InterpolantChoice(
        best, n, d, predicted, {k: float(np.sqrt(v[2])) for k, v in stats.items()},
        float(np.sqrt(s2)), len(res), ratio, {j: r[0] for j, r in res.items()}, w2)


def _shifted_error(nodes_of: _Nodes, j: int, tq: float, n: int, d: int, h: float,
                   ids: np.ndarray, uv_q: np.ndarray, w: np.ndarray, beta: float,
                   noise: float) -> float | None:
    """The interpolant's bias at ``tq`` from its disagreement with the same interpolant on
    the windows one frame earlier and later (module doc), px per coordinate; None when
    neither shifted window is there."""
    t = nodes_of.t
    nodes = _window(j, n)
    out = []
    for shift in (-1, 1):
        ns = _window(j + shift, n)
        if nodes_of.usable(ns):
            continue
        ids_s, uv_s = nodes_of.corners(ns, ids)
        if len(ids_s) < 4:
            continue
        ws, _, beta_s = poly_weights(t[ns], tq, d, h)
        if abs(beta - beta_s) < 1e-12:
            continue
        sel = np.searchsorted(ids, ids_s)
        diff = np.einsum("f,fnd->nd", ws, uv_s) - uv_q[sel]
        # the noise of the difference: both windows' weights on the frames they span
        union = np.union1d(nodes, ns)
        wd = np.zeros(len(union))
        wd[np.searchsorted(union, nodes)] -= w
        wd[np.searchsorted(union, ns)] += ws
        bias2 = max(float(np.mean(diff ** 2)) - noise ** 2 * float(wd @ wd), 0.0)
        out.append(bias2 * (beta / (beta - beta_s)) ** 2)
    return float(np.sqrt(max(out) + noise ** 2 * float(w @ w))) if out else None


@dataclass
class Interpolation:
    """What :func:`pair_interpolated` did besides the pairs.

    Attributes
    ----------
    choice : InterpolantChoice
    n_fast : int
        Instants left out: the motion too fast for the offset's σ.
    n_jerky : int
        Instants left out: the predicted interpolation error too large.
    velocity : dict
        ``{left frame: ((N, 2), (N, 2))}``: how far the pair's left and right corners (its
        ids, in its order) move per second of error of the offset (px/s).
    predicted_px : dict
        ``{left frame: predicted RMS interpolation error (px per coordinate)}`` of the pairs.
    max_offset_px, max_interp_px : float
        The thresholds used.
    choice_left : InterpolantChoice or None
        The left track's, when its corners were interpolated too (midpoint instants).
    instants : dict
        ``{left frame: instant of the pair (s, left timeline)}``.
    cross : rig.detection.cross_interpolation.CrossPairs or None
        When the pairs were made again from both cameras' frames.
    """

    choice: InterpolantChoice
    n_fast: int
    n_jerky: int
    velocity: dict = field(repr=False)
    predicted_px: dict = field(repr=False)
    max_offset_px: float
    max_interp_px: float
    choice_left: InterpolantChoice | None = None
    instants: dict = field(repr=False, default_factory=dict)
    cross: object = field(repr=False, default=None)

    def text(self) -> str:
        """One line for the summary."""
        c, cl = self.choice, self.choice_left
        pred = np.array(list(self.predicted_px.values()))
        line = ("both cameras' corners interpolated halfway between their frames "
                f"(left {cl.name}, right {c.name}" if cl is not None else
                f"right corners interpolated ({c.name}")
        line += (f", chosen by their held-out error: predicted "
                 f"{np.median(pred) if len(pred) else np.nan:.3f} px, noise "
                 f"{c.noise_px:.3f} px)")
        if self.n_fast:
            line += (f"; {self.n_fast} instants left out, the board too fast for the offset's "
                     f"σ (σ_δ × speed > {self.max_offset_px:.3f} px)")
        if self.n_jerky:
            line += (f"; {self.n_jerky} instants left out, the motion too jerky to interpolate "
                     f"(predicted error > {self.max_interp_px:.3f} px)")
        if self.cross is not None:
            line += "; " + self.cross.text()
        return line

    def to_dict(self) -> dict:
        c = self.choice
        return {"interpolant": c.name, "interpolant_frames": c.frames,
                "interpolant_degree": c.degree, "noise_px": c.noise_px,
                "noise_px_left": None if self.choice_left is None else self.choice_left.noise_px,
                "predicted_px": c.predicted_px, "held_out_px": c.held_out_px,
                "interpolant_left": None if self.choice_left is None else self.choice_left.name,
                "instants": "midpoint" if self.choice_left is not None else "left frames",
                "left_out_fast": self.n_fast, "left_out_jerky": self.n_jerky,
                "max_offset_px": self.max_offset_px, "max_interp_px": self.max_interp_px,
                "cross_passes": 0 if self.cross is None else self.cross.iterations,
                "left_out_blur": 0 if self.cross is None else self.cross.n_blurred,
                "cross_misfit_px": None if self.cross is None else float(np.nanmedian(
                    list(self.cross.misfit_px.values()) or [np.nan]))}


class _Interpolator:
    """One track interpolated at any instant with its chosen interpolant."""

    def __init__(self, track: Track, choice: InterpolantChoice, max_step_px: float):
        self.nodes_of, self.choice, self.max_step_px = _Nodes(track), choice, max_step_px
        self.h = track.period
        self.beta_held = poly_weights(_held_out(0, choice.frames) * self.h, 0.0,
                                      choice.degree, self.h)[2]

    def at(self, tq: float):
        """``(ids (N,), uv (N, 2), velocity (N, 2) px/s, predicted error px)`` at ``tq``
        (this track's timeline), or the reason it cannot be interpolated there (str)."""
        n, d, h, nodes_of = self.choice.frames, self.choice.degree, self.h, self.nodes_of
        t = nodes_of.t
        j = int(np.searchsorted(t, tq, side="right")) - 1
        nodes = _window(j, n)
        why = nodes_of.usable(nodes)
        if why:
            return why
        ids, uv = nodes_of.corners(nodes)
        if len(ids) < 4:
            return "the neighbouring frames share too few corners"
        a, b = n // 2 - 1, n // 2  # the frames just before and after
        step = float(np.max(np.linalg.norm(uv[b] - uv[a], axis=1)))
        if step > self.max_step_px:
            return f"fast motion ({step:.1f} px between frames > {self.max_step_px:g})"
        w, dw, beta = poly_weights(t[nodes], tq, d, h)
        uv_q = np.einsum("f,fnd->nd", w, uv)
        err = _shifted_error(nodes_of, j, tq, n, d, h, ids, uv_q, w, beta,
                             self.choice.noise_px)
        if err is None:  # no shifted window: from the held-out residuals around it
            err = self.choice.predicted_at(j, w, beta, self.beta_held)
        return ids, uv_q, np.einsum("f,fnd->nd", dw, uv), err


def _observed(track: Track, k: int):
    return track.ids[k], track.corners[k], np.zeros_like(track.corners[k]), 0.0


def pair_instants(left: Track, right: Track, offset: float, midpoint: bool = True):
    """``{left frame: instant (s, left timeline)}`` where each left frame with a board is
    paired: its own instant, or (``midpoint``) halfway to the nearest right frame's."""
    lt = np.asarray(left.times, float)
    ks = np.nonzero(left.found())[0]
    if not midpoint or not len(right.times):
        return {int(k): float(lt[k]) for k in ks}
    tr = np.asarray(right.times, float) - offset  # the right frames on the left timeline
    j = np.clip(np.searchsorted(tr, lt[ks]), 1, len(tr) - 1) if len(tr) > 1 \
        else np.zeros(len(ks), int)
    if len(tr) > 1:
        j = np.where(np.abs(tr[j - 1] - lt[ks]) < np.abs(tr[j] - lt[ks]), j - 1, j)
    return {int(k): float(0.5 * (lt[k] + tr[i])) for k, i in zip(ks, j, strict=True)}


def pair_interpolated(left: Track, right: Track, offset: float, offset_std: float = 0.0,
                      max_interp_px: float | None = None,
                      max_offset_px: float | None = None,
                      max_step_px: float = MAX_STEP_PX, choice=None,
                      object_points=None, midpoint: bool = True):
    """Corner pairs of the two cameras at common instants, interpolated there.

    By default each left frame is paired at the instant halfway between it and the nearest
    right frame, both cameras' corners interpolated there (``midpoint``): the two
    interpolants then sit at mirrored places between their frames (0.2 and 0.8 of a frame
    for cameras 7.4 frames apart), their leading error terms (``β``, module doc) are the
    same, and as both cameras see the same motion their biases nearly cancel from the
    disparity — which is what the extrinsics are made of.  ``midpoint=False`` pairs at the
    left frames' own instants, the right corners alone interpolated.

    Parameters
    ----------
    left, right : Track
    offset, offset_std : float
        ``δ`` (s, right = left + δ) and its 1σ (s).
    max_interp_px : float, optional
        Largest predicted interpolation error (px per coordinate, both cameras') of an
        instant kept; default from the corners' noise (:func:`limits`).
    max_offset_px : float, optional
        Largest ``σ_δ |v|`` (px) of the fastest corner of an instant kept; default from the
        instants' median (:func:`limits`).
    max_step_px : float
        Largest corner displacement (px) between the frames around an instant.
    choice : InterpolantChoice or (InterpolantChoice, InterpolantChoice), optional
        The right track's (or the left's and the right's); default
        :func:`choose_interpolant` at the instants.
    object_points : array, shape (N, 3), optional
        The board's points by id: the corners' noise from the board's rows
        (:func:`spatial_noise`) rather than from the held-out residuals.
    midpoint : bool

    Returns
    -------
    pairs : list of (int, array (M,), array (M, 2), array (M, 2))
        ``(left frame, ids, uv_left, uv_right)``, as :func:`rig.stereo.sync.pair_at_instants`.
    dropped : list of (int, str)
        ``(left frame, reason)`` of the left frames with a board not paired.
    interpolation : Interpolation
    """
    instants = pair_instants(left, right, offset, midpoint)
    lt = np.asarray(left.times, float)
    interpolate_left = any(abs(tq - lt[k]) > 1e-9 * left.period for k, tq in instants.items())
    tq_all = np.array(list(instants.values()))

    def chosen(track, queries):
        noise = None if object_points is None else spatial_noise(track, object_points)
        return choose_interpolant(track, queries, noise_px=noise)

    if isinstance(choice, tuple):
        choice_l, choice_r = choice
    else:
        choice_r = choice if choice is not None else chosen(right, tq_all + offset)
        choice_l = chosen(left, tq_all) if interpolate_left else None
    at_r = _Interpolator(right, choice_r, max_step_px)
    at_l = _Interpolator(left, choice_l, max_step_px) if interpolate_left else None
    dropped, found = [], []
    for k, tq in instants.items():
        got_l = at_l.at(tq) if at_l is not None else _observed(left, k)
        got_r = at_r.at(tq + offset)
        if isinstance(got_l, str) or isinstance(got_r, str):
            side = "left" if isinstance(got_l, str) else "right"
            why = got_l if side == "left" else got_r
            dropped.append((k, why.replace("the other camera", f"the {side} camera")
                            if at_l is not None else why))
            continue
        ids_l, uv_l, v_l, e_l = got_l
        ids_r, uv_r, v_r, e_r = got_r
        ids, a, b = shared_corners(Corners(ids_l, uv_l), Corners(ids_r, uv_r))
        if len(ids) < 4:
            dropped.append((k, f"only {len(ids)} corners seen in both views"))
            continue
        v_l, v_r = v_l[np.searchsorted(ids_l, ids)], v_r[np.searchsorted(ids_r, ids)]
        # an offset error e moves the left query by −e/2 (midpoint) and the right one by
        # +e/2 (or +e at the left's own instants): the pair's shifts per second of error
        share = 0.5 if at_l is not None else 1.0
        shifts = (-(1.0 - share) * v_l, share * v_r)
        disparity = np.linalg.norm(shifts[1] - shifts[0], axis=1)
        found.append((k, ids, a, b, shifts, float(np.hypot(e_l, e_r)),
                      offset_std * float(np.max(disparity)), tq))
    noise = float(np.hypot(choice_r.noise_px, choice_l.noise_px if choice_l else 0.0))
    lim_interp, lim_offset = limits(np.array([f[5] for f in found]),
                                    np.array([f[6] for f in found]), noise,
                                    max_interp_px, max_offset_px)
    pairs, shift_of, predicted, at = [], {}, {}, {}
    n_fast = n_jerky = 0
    for k, ids, a, b, shifts, err, shift, tq in found:
        if err > lim_interp:
            n_jerky += 1
            dropped.append((k, f"jerky motion (predicted interpolation error {err:.3f} px "
                               f"> {lim_interp:.3f})"))
        elif shift > lim_offset:
            n_fast += 1
            dropped.append((k, f"too fast for the offset's uncertainty (σ_δ × speed "
                               f"{shift:.3f} px > {lim_offset:.3f})"))
        else:
            pairs.append((k, ids, a, b))
            shift_of[k], predicted[k], at[k] = shifts, err, tq
    dropped.sort()
    return pairs, dropped, Interpolation(choice_r, n_fast, n_jerky, shift_of, predicted,
                                         lim_offset, lim_interp, choice_l, at)


def limits(err: np.ndarray, shift: np.ndarray, noise: float, max_interp_px: float | None,
           max_offset_px: float | None, keep: float = KEEP_AT_LEAST) -> tuple[float, float]:
    """The thresholds of :func:`pair_interpolated` (px): given, or by default

    - interpolation: ``max(MIN_INTERP_PX, NOISE_TIMES σ)``, the predicted error
      comparable to the corners' own noise — raised to the ``keep`` quantile of the
      predicted errors when it would leave out more than ``1 − keep`` of the instants;
    - offset: ``max(MIN_OFFSET_PX, FAST_TIMES × median σ_δ|v|)``: the instants much faster
      than the recording's typical motion (the offset's error moves every instant, the
      covariance counts the rest).

    Parameters
    ----------
    err, shift : arrays, shape (Q,)
        Predicted interpolation errors and ``σ_δ |v|`` of the candidate instants.
    """
    if max_interp_px is None:
        lim = max(MIN_INTERP_PX, NOISE_TIMES * noise)
        if len(err) and np.mean(err <= lim) < keep:
            lim = float(np.quantile(err, keep))
    else:
        lim = float(max_interp_px)
    if max_offset_px is None:
        lim_o = max(MIN_OFFSET_PX, FAST_TIMES * float(np.median(shift)) if len(shift) else 0.0)
    else:
        lim_o = float(max_offset_px)
    return lim, lim_o
