"""The curvature weight of a splined lens, chosen from its views by held-out prediction.

The splined lens's field (:mod:`calibration.splined`) is held smooth by its curvature prior
``ρ₂ = λ₂ f ∇²_h C``.  Too stiff a λ₂ leaves the lens's real shape in the residuals; too weak
a one fits the noise.  Neither shows in the training RMS, which only falls as λ₂ does.  What
shows both is how well the calibration predicts a view it has not seen: each view v is left
out, the lens fitted to the others, and v's pose alone fitted to its corners with that lens
(as :func:`calibration.lens_selection.heldout_poses` scores a lens); the held-out error is
the RMS of those residuals over every view — a criterion a weaker prior cannot game by
fitting the noise.  Chosen: the stiffest weight whose held-out sum of squares exceeds the
least by at most one standard error of the paired per-view differences (the
one-standard-error rule of :mod:`calibration.lens_selection`): the differences between
neighbouring weights are often below the noise of their estimate, and the linearisation
below is optimistic where it errs — at a weak weight, for a view that alone covers a part
of the image, the core and the field trade along a flat valley the one Gauss–Newton step
does not follow (measured on a rendered fisheye, 14 views, 10 × 6, λ₂ = 0.01: 0.43 px
predicted, 0.60 px left out, two more views 8 % and 12 % low; the other views and every
view at λ₂ = 0.1 within 4 %, ``tests/calibration/test_spline_weight.py``).

Leaving each view out and solving again would cost V solves per weight.  Instead the
problem is linearised at the solution of the starting weight (the projection is linear in
the field's coefficients, so the Gauss–Newton model is close): with ``r_v`` and ``J_v =
[Js_v, Jp_v]`` a view's residuals and Jacobian on the shared parameters and its pose, and
``Π_v = I − Jp_v Jp_v⁺`` the projection that fits its pose away,

    ``W_v = Π_v Js_v``,  ``ṙ_v = Π_v r_v``  (the view's rows with its pose eliminated)
    ``S(λ) = Σ_v W_vᵀ W_v + Λ(λ)``,  ``b(λ) = −Σ_v W_vᵀ ṙ_v − g_Λ(λ)``       (W1)
    ``δ(λ) = S⁻¹ b``: the step to the optimum at λ; fit residuals ``ṙ_v + W_v δ``
    ``δ_v(λ) = (S − W_vᵀW_v)⁻¹ (b + W_vᵀ ṙ_v)``: without view v; held out ``ṙ_v + W_v δ_v``

(Λ, g_Λ the prior's normal matrix and gradient, :func:`calibration.splined.prior_blocks`;
the Schur complement of the poses, as :func:`calibration.refine.solve_schur`).  Each weight
then costs V solves of the shared block (0.4 s on the Udacity set's 18 views, 16 × 9), not
V bundle adjustments; the calibration is solved again only at the chosen weight, from the
linearised optimum there.  Held-out points beyond the reach of every other view are left
out for every weight alike (:func:`calibration.folds.within_reach`: extrapolation, not
what the calibration of all views has).

Beside it the table gives generalised cross-validation (Craven & Wahba 1979), the
leave-one-*point*-out estimate ``N·RSS / (N − p_eff)²`` (N residual coordinates, p_eff the
hat matrix's trace, :func:`calibration.splined.effective_parameters`), as a per-point RMS
``√(RSS / n) · N / (N − p_eff)``.  It is not the criterion: the corners of one view share
their pose's and the board's errors, so leaving one point out flatters a weak prior.

Conventions as :mod:`calibration.refine` (residuals in pixels, model minus observed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import splined
from .board_warp import BoardWarp
from .errors import ConvergenceError
from .folds import within_reach
from .refine import BundleProblem, Observations, RefineResult, refine

#: Curvature weights tried, × :data:`calibration.splined.CURVATURE_WEIGHT`: a factor √3
#: apart from 1/27 to 9 (0.0037 … 0.9).
FACTORS = 3.0 ** (np.arange(-6, 5) / 2)
#: Most solves at a chosen weight: one (a second, where the choice linearised at the first
#: moves again, would be a step within the first's standard error and cost as much again:
#: the splined problem's flat valley takes the solver 30–100 iterations from any start).
MAX_RESOLVES = 1


@dataclass
class WeightChoice:
    """The curvature weights tried and their held-out figures (:func:`weight_curve`).

    Attributes
    ----------
    weights : array, shape (K,)
        λ₂ tried.
    heldout_rms : array, shape (K,)
        RMS per point over every view's held-out residuals (pixels).
    fit_rms : array, shape (K,)
        RMS per point of the fit of all views (pixels).
    gcv_rms : array, shape (K,)
        Generalised cross-validation as an RMS per point (pixels).
    n_effective : array, shape (K,)
        Effective parameters (the hat matrix's trace, poses included).
    chosen : float
        The stiffest weight within one standard error of the smallest held-out error.
    start : float
        The weight the linearisation was made at.
    n_views, n_points : int
        Views scored and their points.
    n_solves : int
        Bundle solves spent at chosen weights.
    per_view : array, shape (K, V)
        Each view's held-out RMS per point (pixels; NaN for a view not scored).
    steps : array, shape (K, m + 6 V)
        The Gauss–Newton step (W1) from the solution to each weight's optimum, in the
        solver's parameter vector (:class:`calibration.refine.BundleProblem`).
    note : str
        Why the chosen weight was not solved at (its solve failed), or empty.
    """

    weights: np.ndarray
    heldout_rms: np.ndarray
    fit_rms: np.ndarray
    gcv_rms: np.ndarray
    n_effective: np.ndarray
    chosen: float
    start: float
    n_views: int
    n_points: int
    n_solves: int = 0
    per_view: np.ndarray | None = None
    steps: np.ndarray | None = None
    note: str = ""

    def at(self, weight: float) -> int:
        """Index of the tried weight nearest ``weight`` (in log)."""
        return int(np.argmin(np.abs(np.log(self.weights / weight))))

    def line(self) -> str:
        """One line for the summary: the chosen weight, why, and its neighbours'."""
        k = self.at(self.chosen)
        b = int(np.argmin(self.heldout_rms))
        near = sorted({j for j in (k - 2, b, k + 2) if 0 <= j < len(self.weights)} - {k})
        return (f"curvature weight {self.chosen:.3g} by leave-one-view-out ({self.n_views} "
                f"views, the stiffest within 1 se of the least): held-out "
                f"{self.heldout_rms[k]:.3f} px per point (fit {self.fit_rms[k]:.3f}); "
                + ", ".join(f"{self.heldout_rms[j]:.3f} at {self.weights[j]:.3g}" for j in near)
                + (f"; {self.note}" if self.note else ""))

    def to_dict(self) -> dict:
        return {"rule": "the stiffest curvature weight whose leave-one-view-out sum of squares "
                        "(linearised at the solution) is within one standard error of the "
                        "least",
                "chosen": float(self.chosen), "weights": self.weights.tolist(),
                "heldout_rms_px": self.heldout_rms.tolist(), "fit_rms_px": self.fit_rms.tolist(),
                "gcv_rms_px": self.gcv_rms.tolist(), "n_effective": self.n_effective.tolist(),
                "views": self.n_views, "points": self.n_points, "solves": self.n_solves}


def _pose_eliminated(r: np.ndarray, Js: np.ndarray, Jp: np.ndarray, factors: bool = False):
    """``Π r, Π Js`` with ``Π = I − Jp Jp⁺`` (rows of one view; Jp of rank 6), and with
    ``factors`` the QR of Jp (Q, R)."""
    Q, Rq = np.linalg.qr(Jp)
    out = r - Q @ (Q.T @ r), Js - Q @ (Q.T @ Js)
    return (*out, Q, Rq) if factors else out


def weight_curve(obs: Observations, res: RefineResult, free: np.ndarray,
                 warp: BoardWarp | None, lens: str, image_size, weights=None, scored=None,
                 rolling=None) -> WeightChoice:
    """Held-out, fit and GCV figures of curvature weights, linearised at ``res`` (W1).

    Parameters
    ----------
    obs : Observations
        The views ``res`` was solved on (a linear loss: outliers already rejected).
    res : RefineResult
        The solution at ``lens``'s weight.
    free : array of bool
        The free intrinsics.
    warp : BoardWarp, optional
        The board warp ``res`` estimated.
    lens : str
        A complete splined lens (:func:`calibration.splined.is_complete`).
    image_size : (width, height)
    weights : array, optional
        λ₂ to try (default :data:`FACTORS` × :data:`calibration.splined.CURVATURE_WEIGHT`).
    scored : list of bool arrays, shape (N_i,), optional
        The points of each view scored held out (default those within the other views'
        reach, :func:`calibration.folds.within_reach`).
    rolling : RollingShutter, optional
        The rolling shutter ``res`` estimated the line delay of
        (:mod:`calibration.rolling_shutter`): its column is among the shared ones.

    Returns
    -------
    WeightChoice
    """
    weights = splined.CURVATURE_WEIGHT * FACTORS if weights is None else np.asarray(weights)
    problem = BundleProblem(obs, res.params, free, lens=lens, warp=warp, rolling=rolling)
    r, J = problem.jacobian_rows(res.x)  # (V, 2, N), (V, m + 6, 2, N); 0 where masked
    V, m = obs.n_views, problem.m
    R = r.reshape(V, -1)
    Jv = J.reshape(V, m + 6, -1).transpose(0, 2, 1)  # (V, 2N, m + 6)
    rows = np.concatenate([obs.mask, obs.mask], axis=1)  # R's u rows, then its v rows
    if scored is None:
        scored = within_reach([obs.uv[v][obs.mask[v]] for v in range(V)], np.arange(V),
                              image_size)
    sc_rows = np.zeros_like(rows)
    for v in range(V):
        pts = np.zeros(obs.mask.shape[1], bool)
        pts[np.nonzero(obs.mask[v])[0][np.asarray(scored[v], bool)]] = True
        sc_rows[v] = np.concatenate([pts, pts])
    W, rd, Wsc, rsc, qr = [], [], [], [], []
    for v in range(V):
        k = rows[v]
        rv, Wv, Q, Rq = _pose_eliminated(R[v, k], Jv[v, k, :m], Jv[v, k, m:], factors=True)
        W.append(Wv)
        rd.append(rv)
        qr.append((Q, Rq))
        s = sc_rows[v]
        if s.sum() >= 12:  # a pose and a few points to spare
            rs, Ws = _pose_eliminated(R[v, s], Jv[v, s, :m], Jv[v, s, m:])
        else:
            rs, Ws = None, None
        Wsc.append(Ws)
        rsc.append(rs)
    S_data = sum(w.T @ w for w in W)
    h = sum(w.T @ q for w, q in zip(W, rd, strict=True))
    n_points = int(obs.mask.sum())
    N = 2 * n_points
    n_total = m + 6 * V
    k_i = problem.m_intr
    held_views = [v for v in range(V) if Wsc[v] is not None]
    held_points = sum(int(sc_rows[v].sum()) // 2 for v in held_views)
    out = np.zeros((4, len(weights)))
    steps = np.zeros((len(weights), len(res.x)))
    ss = np.full((len(weights), V), np.nan)  # each view's held-out sum of squares
    for j, w in enumerate(weights):
        _, A_p, g_p = splined.prior_blocks(res.params, splined.with_weight(lens, w), free)
        P = np.zeros((m, m))
        P[:k_i, :k_i] = A_p
        g = np.zeros(m)
        g[:k_i] = g_p
        S = S_data + P
        b = -h - g
        d = np.linalg.solve(S, b)
        steps[j, :m] = d
        for v, (Q, Rq) in enumerate(qr):  # each pose's step: −Jp⁺ (r + Js δ)
            y = R[v, rows[v]] + Jv[v, rows[v], :m] @ d
            steps[j, m + 6 * v:m + 6 * v + 6] = -np.linalg.solve(Rq, Q.T @ y)
        rss = sum(float(np.sum((q + w_ @ d) ** 2)) for w_, q in zip(W, rd, strict=True))
        p_eff = n_total - float(np.trace(np.linalg.solve(S, P)))
        for v in held_views:
            dv = np.linalg.solve(S - W[v].T @ W[v], b + W[v].T @ rd[v])
            ss[j, v] = float(np.sum((rsc[v] + Wsc[v] @ dv) ** 2))
        out[:, j] = (np.sqrt(np.nansum(ss[j]) / max(held_points, 1)), np.sqrt(rss / n_points),
                     np.sqrt(rss / n_points) * N / max(N - p_eff, 1.0), p_eff)
    return WeightChoice(np.asarray(weights, float), *out, chosen=_one_se(weights, ss),
                        start=splined.curvature_weight(lens), n_views=len(held_views),
                        n_points=held_points,
                        per_view=np.sqrt(ss / np.maximum(sc_rows.sum(axis=1) // 2, 1)),
                        steps=steps)


def _one_se(weights: np.ndarray, ss: np.ndarray) -> float:
    """The stiffest weight whose held-out sum of squares exceeds the least by at most one
    standard error of the paired per-view differences (the one-standard-error rule, as
    :mod:`calibration.lens_selection`)."""
    ok = np.isfinite(ss).all(axis=0)
    total = ss[:, ok].sum(axis=1)
    b = int(np.argmin(total))
    d = ss[:, ok] - ss[b, ok]
    se = d.std(axis=1, ddof=1) * np.sqrt(ok.sum()) if ok.sum() > 1 else np.zeros(len(d))
    within = np.nonzero(total - total[b] <= se)[0]
    return float(weights[within[np.argmax(weights[within])]])


def chosen_fit(obs: Observations, res: RefineResult, free: np.ndarray,
               warp: BoardWarp | None, lens: str, image_size, method: str = "auto",
               rolling=None):
    """The solution at the curvature weight chosen by held-out prediction.

    Parameters
    ----------
    obs, res, free, warp, image_size
        As :func:`weight_curve`; ``res`` solved with a linear loss at ``lens``'s weight.
    lens : str
        A complete splined lens without a weight in its name (its weight is
        :data:`calibration.splined.CURVATURE_WEIGHT`).
    method : str
        The solver (:func:`calibration.refine.refine`).
    rolling : RollingShutter, optional
        As :func:`weight_curve`: the re-solves estimate the line delay too.

    Returns
    -------
    lens : str
        ``lens`` with the chosen weight in its name (``…-curv0.033``).
    res : RefineResult
        The solution at it (its ``nit``, ``nfev`` include the re-solves').
    choice : WeightChoice
        The figures, linearised at the returned solution.
    """
    lens = splined.with_weight(lens, splined.curvature_weight(lens))
    choice = weight_curve(obs, res, free, warp, lens, image_size, rolling=rolling)
    solves = 0
    while solves < MAX_RESOLVES and choice.at(choice.chosen) != choice.at(choice.start):
        lens = splined.with_weight(lens, choice.chosen)
        # from the linearised optimum: the valley of the core against the field is flat,
        # and the solver's own steps along it are many
        start = BundleProblem(obs, res.params, free, lens=lens, warp=warp, rolling=rolling)
        x0 = res.x + choice.steps[choice.at(choice.chosen)]
        p0, rv0, tv0 = start.unpack(x0)
        try:
            nxt = refine(obs, p0, rv0, tv0, free, method=method, lens=lens, warp=warp,
                         warp0=start.warp_of(x0), rolling=rolling,
                         line_delay0=start.line_delay_of(x0))
        except ConvergenceError:  # keep the solution the views did give
            lens = splined.with_weight(lens, choice.start)
            choice.note = (f"the solve at {choice.chosen:.3g} did not converge: kept "
                           f"{choice.start:.3g}")
            break
        nxt.nit += res.nit
        nxt.nfev += res.nfev
        res = nxt
        solves += 1
        choice = weight_curve(obs, res, free, warp, lens, image_size, weights=choice.weights,
                              rolling=rolling)
    # the weight the last solve was at is the one reported (a further move stays unsolved)
    choice.chosen = splined.curvature_weight(lens)
    choice.n_solves = solves
    return lens, res, choice


__all__ = ["FACTORS", "WeightChoice", "chosen_fit", "weight_curve"]
