"""``lens="auto"``: the simplest lens model the views support, by cross-validation.

Each candidate lens (:data:`CANDIDATES`) is calibrated K times, each time on the views of
K − 1 folds (:func:`calibration.folds.diversity_folds`: the views dealt out by their rank in
the view selection's farthest-point order).  Every view of the held-out fold then gets only
its pose, from the trained intrinsics (:func:`heldout_poses`: the board's homography on the
undistorted points, eqs. (8)–(14) with F = 1, then eq. (16) over the pose alone), and its
reprojection RMS, over its points within the training views' reach (:func:`within_reach`),
is its held-out error.  A lens is scored by the mean of the held-out per-view RMS values;
its *excess* is the mean of its per-view differences to the best lens (the one of the
smallest mean), with the standard error of those paired differences (sample standard
deviation / √V).

Choice: of the candidates not meaningfully worse than the best — excess at most
``max(one standard error, RELATIVE_MARGIN × the best's held-out RMS)`` — the simplest.
The standard error is the one-standard-error rule (Breiman et al. 1984, *Classification and
Regression Trees*, §3.4.3) on paired differences: every lens sees the same noise on the
same views, so the spread of the per-view RMS between views (a standard error of
0.005–0.007 px at 15 views and 0.3 px of noise) cancels in the differences, while a misfit
concentrated on the views reaching the image corners stands out (with the unpaired rule,
k1k2p1p2 was kept on views of a k3 lens that it missed by 0.02 px RMS).  The margin of
0.5 % is a misfit below a tenth of the noise (√(1.005² − 1) ≈ 0.1): differences of
0.001 px can be a few standard errors and still mean nothing.  Measured on 12 seeds ×
4 lenses at 15 views and 0.3 px (``tests/calibration/test_lens_selection.py``'s cameras):
the true lens's excess reached 0.27 % of the best, every simpler candidate's was at least
0.64 %; the standard error alone chose right in 45 of 48 cases, with the margin in 48 (47
with the final rational camera: once its trained denominator had a root inside a held-out
view).

Simplicity: the fewest free intrinsics, at a tie the pinhole before the fisheye —
k1k2p1p2 (8), fisheye (8), k1k2p1p2k3 (9), rational (12) for mao2004.  The fisheye is a
different family, not a nesting: it is always evaluated and enters at its parameter count.
On a narrow lens the two 8-parameter models fit alike (the fisheye's polynomial in θ
follows tan θ, its principal point takes up the decentering: 0.015 px RMS apart on the
paper's camera), and the tie goes to the paper's model.  The splined lens
(:mod:`calibration.splined`, its curvature weight chosen within each fold's calibration by
:mod:`calibration.spline_weight`) comes after every parametric lens whatever its effective
parameter count (shown in the table): it is chosen only where every parametric lens's
held-out excess over it is beyond their standard error and the margin — where it predicts
the held-out views better than each of them.  A candidate whose calibration
fails on some fold (a pinhole model on rays it cannot reach, a rational lens that does not
converge) is *infeasible* in the table, not an error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .calibrate import calibrate_camera, free_parameters, per_view_rms, validated_views
from .camera import CameraModel
from .errors import CalibrationError, InvalidInputError, TooFewViewsError
from .folds import diversity_folds, point_features, within_reach
from .homography import fit_homographies
from .poses import rvec_from_rotation
from .refine import Observations, refine
from .splined import is_splined
from .stage1 import extrinsics_from_homographies

#: The candidate lenses in order of simplicity (free intrinsics 8, 8, 9, 12 for mao2004).
CANDIDATES = ("k1k2p1p2", "fisheye", "k1k2p1p2k3", "rational")
#: Every lens that may be a candidate: the parametric ones, then the splined lens
#: (:mod:`calibration.splined`, its default grid), last in simplicity; its parameter count
#: is the effective one of its calibrations (the hat matrix's trace, less the poses').
ALL_CANDIDATES = (*CANDIDATES, "splined")
#: Excess over the best held-out RMS, as a fraction of it, that is not meaningful (0.5 %:
#: a misfit below a tenth of the noise); see the module docstring.
RELATIVE_MARGIN = 0.005
#: A held-out view is scored on at least this many points within the training views'
#: reach (:func:`within_reach`), or not at all.
MIN_SCORED_POINTS = 10
#: Held-out poses start from the points within this angle of the axis (when a view has
#: at least 8 there): tan θ grows without bound near 90°, where a fisheye's undistorted
#: points would dominate the homography's least squares.
POSE_START_MAX_ANGLE = np.deg2rad(70.0)


@dataclass
class LensScore:
    """One row of the selection table.

    Attributes
    ----------
    lens : str
    n_params : int
        Free intrinsics.
    heldout_rms : float
        Mean over the views of each view's held-out reprojection RMS, pixels (NaN when
        infeasible).
    heldout_se : float
        Its standard error, pixels.
    excess, excess_se : float
        Mean per-view difference of the held-out RMS to the best lens's, and its standard
        error, pixels (0 for the best).
    train_rms : float
        Mean over the folds of the training calibration's RMS, pixels.
    status : str
        ``"ok"`` or ``"infeasible"``.
    reason : str
        Why infeasible (the fold and the calibration's error).
    per_view : array, shape (V,)
        Held-out RMS of each view, pixels (NaN for a view not scored).
    """

    lens: str
    n_params: int
    heldout_rms: float
    heldout_se: float
    train_rms: float
    status: str
    excess: float = np.nan
    excess_se: float = np.nan
    reason: str = ""
    per_view: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def to_dict(self) -> dict:
        def num(v):
            return float(v) if np.isfinite(v) else None

        return {"lens": self.lens, "n_params": self.n_params,
                "heldout_rms_px": num(self.heldout_rms), "heldout_se_px": num(self.heldout_se),
                "excess_px": num(self.excess), "excess_se_px": num(self.excess_se),
                "train_rms_px": num(self.train_rms), "status": self.status,
                "reason": self.reason}


@dataclass
class LensSelection:
    """What :func:`select_lens` chose, and the table it chose from.

    Attributes
    ----------
    lens : str
        The chosen lens.
    best : str
        The lens of the smallest held-out error.
    scores : list of LensScore
        One per candidate, in order of simplicity.
    folds : array of int, shape (V,)
        The fold of each view.
    n_scored : int
        Views scored (with ``MIN_SCORED_POINTS`` held-out points within reach).
    n_beyond : int
        Held-out points left out, beyond their training views' reach (:func:`within_reach`).
    dropped : dict
        ``{fold: reason}`` of the folds every candidate failed to calibrate (their views are
        not scored).
    """

    lens: str
    best: str
    scores: list
    folds: np.ndarray
    n_scored: int = 0
    n_beyond: int = 0
    dropped: dict = field(default_factory=dict)

    def table(self) -> str:
        """The selection table as text, one row per candidate."""
        k = int(self.folds.max()) + 1
        lines = [f"lens auto: {k}-fold cross-validation over {len(self.folds)} views "
                 f"(held-out views: pose only, trained intrinsics; {self.n_scored} scored, "
                 f"{self.n_beyond} points beyond the training views' reach left out)",
                 f"{'lens':>11} {'params':>6} {'held-out rms':>12} {'± se':>7} "
                 f"{'excess':>8} {'± se':>7} {'train rms':>9}  status"]
        for s in self.scores:
            if s.status == "ok":
                lines.append(f"{s.lens:>11} {s.n_params:>6} {s.heldout_rms:>12.4f} "
                             f"{s.heldout_se:>7.4f} {s.excess:>+8.4f} {s.excess_se:>7.4f} "
                             f"{s.train_rms:>9.4f}  ok"
                             + ("  <- chosen" if s.lens == self.lens else ""))
            else:
                lines.append(f"{s.lens:>11} {s.n_params:>6} {'—':>12} {'':>7} {'':>8} "
                             f"{'':>7} {'':>9}  infeasible: {s.reason}")
        lines += [f"fold {k} dropped, every lens failed on its training views: {r}"
                  for k, r in self.dropped.items()]
        lines.append(f"chosen {self.lens}: the simplest whose held-out excess over the best "
                     f"({self.best}) is within one standard error or "
                     f"{100 * RELATIVE_MARGIN:g} % (pixels)")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"chosen": self.lens, "best": self.best,
                "rule": "simplest lens whose held-out rms exceeds the best's by at most one "
                        "standard error of the paired per-view differences or "
                        f"{100 * RELATIVE_MARGIN:g} % of the best's",
                "n_folds": int(self.folds.max()) + 1, "folds": [int(f) for f in self.folds],
                "views_scored": self.n_scored, "points_beyond_reach": self.n_beyond,
                "folds_dropped": {str(k): r for k, r in self.dropped.items()},
                "table": [s.to_dict() for s in self.scores]}


def heldout_poses(camera: CameraModel, object_points, image_points):
    """Each view's pose with the intrinsics fixed (a PnP on the camera's lens).

    The pose starts from the homography of the board to the undistorted points (eqs.
    (8)–(11)) and its extrinsics (eqs. (13)–(14) with fx = fy = 1), and is refined by eq.
    (16) with every intrinsic fixed (:func:`calibration.refine.refine`).

    Parameters
    ----------
    camera : CameraModel
    object_points : list of arrays, shape (N_i, 3)
    image_points : list of arrays, shape (N_i, 2)

    Returns
    -------
    rvecs, tvecs : arrays, shape (V, 3)
    per_view_rms : array, shape (V,)
        Pixels.

    Raises
    ------
    CalibrationError
        The pose refinement failed (e.g. put the board behind the camera).
    """
    obs = Observations.from_lists(object_points, image_points)
    xy = camera.undistort_normalized(obs.uv)
    near = obs.mask & (np.hypot(xy[..., 0], xy[..., 1]) < np.tan(POSE_START_MAX_ANGLE))
    start = np.where(near.sum(axis=1, keepdims=True) >= 8, near, obs.mask)
    H = fit_homographies(obs.X[..., :2], xy, start)
    R, t = extrinsics_from_homographies(H, 1.0, 1.0)
    free = np.zeros(len(camera.params), dtype=bool)
    res = refine(obs, camera.params, rvec_from_rotation(R), t, free, lens=camera.lens)
    return res.rvecs, res.tvecs, per_view_rms(obs, res.residuals)


def _cross_validate(objs, imgs, size, lens: str, folds: np.ndarray, scored: list,
                    options: dict):
    """One candidate's held-out per-view RMS (V,; NaN where a view is not scored), its mean
    training RMS and ``{fold: reason}`` of the folds whose calibration failed."""
    per_view = np.full(len(objs), np.nan)
    train, failed, effective = [], {}, []
    for k in range(int(folds.max()) + 1):
        test = [i for i in np.nonzero(folds == k)[0] if scored[i].sum() >= MIN_SCORED_POINTS]
        fit = np.nonzero(folds != k)[0]
        try:
            res = calibrate_camera([objs[i] for i in fit], [imgs[i] for i in fit], size,
                                   lens=lens, **options)
            if test:  # the held-out boards bent as the training views found the board
                bend = res.board_warp.bend if res.board_warp is not None else np.asarray
                per_view[test] = heldout_poses(res.camera,
                                               [bend(objs[i][scored[i]]) for i in test],
                                               [imgs[i][scored[i]] for i in test])[2]
        except CalibrationError as exc:
            failed[k] = str(exc)
            continue
        train.append(res.rms)
        effective.append(res.n_effective - 6 * len(fit))
    return per_view, float(np.mean(train)) if train else np.nan, failed, effective


def _scores(runs: dict, folds: np.ndarray, model: str):
    """The table's rows from each candidate's :func:`_cross_validate`, and the folds that
    failed for every candidate (``{fold: reason}``: their training views, not a lens, are
    at fault — e.g. too few tilted boards left for stage 1; their views go unscored)."""
    dropped = set.intersection(*(set(f) for _, _, f, _ in runs.values()))
    if len(dropped) == int(folds.max()) + 1:
        raise InvalidInputError("lens auto: every candidate lens failed to calibrate on "
                                "every fold (" + "; ".join(
                                    f"{lens}: {f[0]}" for lens, (_, _, f, _) in runs.items())
                                + "); check the correspondences or pass a lens")
    reasons = {k: next(iter(runs.values()))[2][k] for k in sorted(dropped)}
    counted = ~np.isin(folds, sorted(dropped))
    scores = []
    for lens, (per_view, train, failed, effective) in runs.items():
        n_params = int(free_parameters(model, lens).sum())
        if is_splined(lens):  # regularised coefficients are not all free
            n_params = int(round(np.mean(effective))) if effective else 10**6
        per_view = np.where(counted, per_view, np.nan)
        bad = [f"fold {k}: {r}" for k, r in failed.items() if k not in dropped]
        pv = per_view[np.isfinite(per_view)]
        if not bad and len(pv) < 2:
            bad = ["fewer than 2 views scored"]
        if bad:
            scores.append(LensScore(lens, n_params, np.nan, np.nan, np.nan, "infeasible",
                                    reason=bad[0], per_view=per_view))
        else:
            se = float(pv.std(ddof=1) / np.sqrt(len(pv)))
            scores.append(LensScore(lens, n_params, float(pv.mean()), se, train, "ok",
                                    per_view=per_view))
    return scores, reasons


def _choose(scores: list):
    """The best and the chosen :class:`LensScore` (the rule of the module docstring); the
    excess of every feasible one filled in."""
    ok = [s for s in scores if s.status == "ok"]
    if not ok:
        raise InvalidInputError("lens auto: every candidate lens failed to calibrate on "
                                "some fold (" + "; ".join(f"{s.lens}: {s.reason}"
                                                          for s in scores)
                                + "); check the correspondences or pass a lens")
    best = min(ok, key=lambda s: s.heldout_rms)
    for s in ok:
        d = (s.per_view - best.per_view)[np.isfinite(best.per_view)]
        s.excess, s.excess_se = float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d)))
    margin = RELATIVE_MARGIN * best.heldout_rms
    # the splined lens after every parametric one, whatever its effective count: it is
    # chosen only where it predicts the held-out views meaningfully better than all of them
    chosen = min((s for s in ok if s.excess <= max(s.excess_se, margin)),
                 key=lambda s: (is_splined(s.lens), s.n_params, ALL_CANDIDATES.index(s.lens)))
    return best, chosen


def select_lens(object_points, image_points, image_size, *, features=None, folds=None,
                n_folds: int = 5, candidates=CANDIDATES, model: str = "mao2004",
                **options) -> LensSelection:
    """Choose the lens model by K-fold cross-validation (see the module docstring).

    Parameters
    ----------
    object_points, image_points, image_size
        As :func:`calibration.calibrate_camera`.
    features : array, shape (V, F), optional
        The view selection's measures of each view (``rig`` passes ROS's X, Y, size, skew
        scaled by their ranges); default :func:`calibration.folds.point_features`.
    folds : array of int, shape (V,), optional
        The fold of each view, instead of the rule of :func:`diversity_folds`.
    n_folds : int
        K (at most V; default 5).
    candidates : sequence of str
        Lenses to compare, a subset of :data:`ALL_CANDIDATES` (taken in its order).
    model : {"mao2004", "zhang2000"}
    **options
        Passed to every :func:`calibrate_camera` (``loss``, ``f_scale``, ``method``,
        ``centre_rule``).

    Returns
    -------
    LensSelection

    Raises
    ------
    TooFewViewsError
        Fewer than 4 views, or a training set of fewer than 3.
    InvalidInputError
        A candidate that is not a lens, bad folds, or every candidate infeasible.
    """
    if len(object_points) < 4:
        raise TooFewViewsError(f"lens auto needs at least 4 views to cross-validate, got "
                               f"{len(object_points)}; record more views or pass a lens")
    objs, imgs, size = validated_views(object_points, image_points, image_size, model,
                                       min_views=4)
    unknown = [c for c in candidates if c not in ALL_CANDIDATES]
    if unknown or not len(candidates):
        raise InvalidInputError(f"candidates must be among {ALL_CANDIDATES}, got "
                                f"{candidates!r}")
    if folds is None:
        feats = point_features(imgs, size) if features is None else np.asarray(features)
        if len(feats) != len(objs):
            raise InvalidInputError(f"{len(feats)} rows of features for {len(objs)} views; "
                                    "pass one row per view")
        folds = diversity_folds(feats, min(n_folds, len(objs)))
    folds = np.asarray(folds, dtype=int)
    k = int(folds.max()) + 1 if len(folds) == len(objs) and folds.min(initial=0) >= 0 else 0
    if k < 2 or np.any(np.bincount(folds, minlength=k) == 0):
        raise InvalidInputError(f"folds must give each of the {len(objs)} views a fold "
                                "0 … K−1 (K ≥ 2, none empty)")
    if len(objs) - np.bincount(folds).max() < 3:
        raise TooFewViewsError(f"lens auto: a training set of {len(objs)} views in {k} folds "
                               "has fewer than 3 views; record more views")
    scored = within_reach(imgs, folds, size)
    n_scored = sum(int(m.sum() >= MIN_SCORED_POINTS) for m in scored)
    if n_scored < 3:
        raise TooFewViewsError(f"lens auto: only {n_scored} views have {MIN_SCORED_POINTS} "
                               "points within the other views' reach; record more views")
    runs = {lens: _cross_validate(objs, imgs, size, lens, folds, scored,
                                  dict(options, model=model))
            for lens in ALL_CANDIDATES if lens in candidates}
    scores, dropped = _scores(runs, folds, model)
    best, chosen = _choose(scores)
    n_scored = int(np.isfinite(best.per_view).sum())
    return LensSelection(chosen.lens, best.lens, scores, folds, n_scored,
                         sum(int((~m).sum()) for m in scored), dropped)
