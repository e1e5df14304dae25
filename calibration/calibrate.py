"""``calibrate_camera``: the two-stage method of Mao, Zou & Zhu (2004) and Zhang's baseline.

Models
------
``"mao2004"``
    No skew; fx, fy, Cx, Cy, radial k1 k2 and tangential p1 p2 (the paper's k3 k4).
    Stage 1 (:mod:`calibration.stage1`) starts from the points near the image centre;
    stage 2 minimizes eq. (16) over all points and every view's pose.
``"zhang2000"``
    Skew γ, radial k1 k2.  Zhang's closed form (:mod:`calibration.zhang`) from all points,
    then the full refinement (γ fixed to 0 with two views).

Lenses
------
``lens=`` chooses the distortion model next to the initialisation (``model=``):
``"k1k2p1p2"`` (the paper's, default), ``"k1k2p1p2k3"`` (OpenCV's five), ``"rational"``
(OpenCV's eight, k1…k6 p1 p2) and ``"fisheye"`` (Kannala–Brandt, as ``cv2.fisheye``); see
:mod:`calibration.camera`.  Stage 1 is the ideal of the lens with its coefficients at 0 (the
pinhole, or the equidistant r = f θ for the fisheye) on the centre points; stage 2 frees
every coefficient (only the radial ones for zhang2000).

Both refinements are trust-region least squares (scipy's TRF — Coleman & Li — or the
Schur-complement trust region of :mod:`calibration.refine` for many views).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import spline_weight, splined, stage1, zhang
from .board_warp import WARP_NAMES, BoardWarp, WarpEstimate, warp_estimate
from .camera import LENSES, CameraModel, intrinsic_names, valid_lens
from .errors import (
    ConvergenceError,
    DegenerateConfigurationError,
    DegenerateViewError,
    InvalidInputError,
    TooFewViewsError,
)
from .homography import check_view_geometry
from .noise_model import bundle_covariance
from .refine import (
    BundleProblem,
    Observations,
    RefineResult,
    arrowhead_covariance,
    covariance_blocks,
    refine,
)
from .rolling_shutter import LINE_DELAY_NAME, LineDelayEstimate, RollingShutter, line_delay_estimate

MODELS = ("mao2004", "zhang2000")
LOSSES = ("linear", "huber", "soft_l1", "cauchy", "arctan")



def free_parameters(model: str, lens: str = "k1k2p1p2") -> np.ndarray:
    """Which intrinsics a model estimates, bool (5 + n_dist,), ``intrinsic_names(lens)`` order.

    mao2004: all but the skew.  zhang2000: the skew and the radial coefficients (k1 k2 for
    the paper's lens, as Zhang; every k of the others), the tangential p1 p2 fixed at 0.
    """
    names = intrinsic_names(lens)
    if model == "mao2004":
        return np.array([n != "skew" for n in names])
    return np.array([n[0] != "p" for n in names])


def model_parameters(model: str, lens: str = "k1k2p1p2") -> list[tuple[int, str]]:
    """``(index, name)`` of the intrinsics a model estimates, ``intrinsic_names(lens)`` order."""
    free = free_parameters(model, lens)
    return [(k, n) for k, n in enumerate(intrinsic_names(lens)) if free[k]]


#: Which of INTRINSIC_NAMES each model estimates for the paper's lens (the others stay at
#: their start value); :func:`free_parameters` for every lens.
FREE_INTRINSICS = {model: free_parameters(model) for model in MODELS}
#: The largest robust-loss inlier scale (px): far beyond any image, and its square is finite.
MAX_F_SCALE = 1e6
#: The smallest (px): a millionth of a pixel, far below any corner's noise; a smaller one
#: overflows the squared scaled residuals (1 px / 1e-300).
MIN_F_SCALE = 1e-6
#: The least span and the largest coordinate of a board's points (board units: a nanometre
#: to a thousand kilometres in metres); beyond them the homographies' normal equations
#: under- or overflow (a board scaled by 1e200 gave numpy's "Singular matrix").
OBJECT_EXTENT = (1e-9, 1e9)
#: The largest image side (px) of a calibration.
MAX_IMAGE_SIDE = 1_000_000


@dataclass
class RejectedCorner:
    """A corner dropped as an outlier: its view, index in the view, and residual (px)."""

    view: int
    index: int
    residual: float


@dataclass
class CalibrationResult:
    """Everything :func:`calibrate_camera` found.

    Attributes
    ----------
    camera : CameraModel
        Its ``lens`` is the lens calibrated, ``dist`` its coefficients in OpenCV's order.
    model : str
    rvecs, tvecs : array, shape (V, 3)
        Board poses ``T_cam_board`` (Rodrigues vector, translation in board units).
    rms : float
        √(mean of squared point distances), pixels.
    mean_error, std_error : float
        S̄ and σ(S) of the paper's Table 2: mean and sample standard deviation (N − 1) of
        the Euclidean distances between observed and reprojected points.
    mean_residual : array, shape (2,)
        (ΔU, ΔV): mean of observed minus reprojected, per axis.
    per_view_rms : array, shape (V,)
    residuals : list of arrays, shape (N_i, 2)
        Observed minus reprojected, per view (rejected corners included).
    sigma : float
        Residual standard deviation per coordinate, √(Σr² / (2N − n_params)).
    std : dict
        1σ of each free intrinsic under the residuals' own noise (per-view levels,
        correlated neighbours: :mod:`calibration.noise_model`); fixed ones are 0.
    std_rvecs, std_tvecs : array, shape (V, 3)
    covariance : array, shape (m, m)
        Covariance of the free intrinsics, in the order of ``free_names``.
    free_names : tuple of str
    stage1 : CameraModel
        The initial estimate (stage 1 for mao2004, the closed form for zhang2000).
    stage1_linear : CameraModel
        Before the eq. (15) refinement (or before Zhang's radial least squares).
    stage1_points : list of bool arrays, shape (N_i,)
        The points stage 1 used (all points for zhang2000).
    stage1_nit : int
    nit, nfev, njev, status, message, method : solver diagnostics of stage 2
    rejected : list of RejectedCorner
    elapsed : float
        Seconds.
    normal_blocks : (A, B, C) or None
        JᵀJ at the optimum for unit noise by blocks (:func:`calibration.refine.arrowhead_blocks`:
        A (m, m) the free intrinsics, B (V, m, 6), C (V, 6, 6) each view's pose), so that
        ``sigma² (JᵀJ)⁻¹`` is the covariance of every parameter, poses included
        (:mod:`calibration.projection_uncertainty` propagates it to projections).  With a
        board warp, A and B also cover its two parameters (``shared_names``).
    meat_blocks : (MA, MB, MC) or None
        ``Σ_v J_vᵀ Σ_v J_v`` by the same blocks (px²): the covariance of every parameter is
        ``H⁻¹ M H⁻¹`` (:func:`calibration.noise_model.sandwich_propagated`).
    noise : calibration.noise_model.NoiseModel
        The corners' noise the covariance assumes.
    board_warp : WarpEstimate or None
        The board's deviation from a plane (:mod:`calibration.board_warp`), None when the
        board was held flat (``flat_board=True``).
    rolling_shutter : LineDelayEstimate or None
        The line delay (:mod:`calibration.rolling_shutter`), when ``image_velocities`` were
        given.
    """

    camera: CameraModel
    model: str
    rvecs: np.ndarray
    tvecs: np.ndarray
    rms: float
    mean_error: float
    std_error: float
    mean_residual: np.ndarray
    per_view_rms: np.ndarray
    residuals: list
    sigma: float
    std: dict
    std_rvecs: np.ndarray
    std_tvecs: np.ndarray
    covariance: np.ndarray
    free_names: tuple
    stage1: CameraModel
    stage1_linear: CameraModel
    stage1_points: list
    stage1_nit: int
    nit: int
    nfev: int
    njev: int
    status: int
    message: str
    method: str
    loss: str = "linear"
    rejected: list = field(default_factory=list)
    elapsed: float = 0.0
    normal_blocks: tuple | None = None
    meat_blocks: tuple | None = None
    noise: object = None
    board_warp: WarpEstimate | None = None
    rolling_shutter: LineDelayEstimate | None = None
    #: Parameters the data determine (intrinsics and poses): their count, or for a splined
    #: lens the trace of the hat matrix (:func:`calibration.splined.effective_parameters`).
    n_effective: float = 0.0
    #: A splined lens's curvature weight as chosen (:class:`calibration.spline_weight.
    #: WeightChoice`), None for any other lens or a weight the lens's name fixed.
    spline_weight: object = None

    @property
    def n_views(self) -> int:
        return len(self.rvecs)

    @property
    def shared_names(self) -> tuple:
        """Names of the columns of ``normal_blocks``' A: the free intrinsics, then the
        board warp's when it was estimated."""
        return (self.free_names + (WARP_NAMES if self.board_warp is not None else ())
                + ((LINE_DELAY_NAME,) if self.rolling_shutter is not None else ()))

    @property
    def n_points(self) -> int:
        return int(sum(len(r) for r in self.residuals)) - len(self.rejected)

    def summary(self, views: bool = True, board_unit: tuple = (1.0, "board units")) -> str:
        """A readable table of the result.

        Parameters
        ----------
        views : bool
            Also the worst views and the rejected corners by view index (False: a caller
            that names its frames lists them itself).
        board_unit : (float, str)
            Scale and name of the unit the board warp is shown in (``(1000, "mm")`` for a
            board in metres).
        """
        c = self.camera
        lines = [
            f"model {self.model}: {self.n_views} views, {self.n_points} points, "
            f"solver {self.method} ({self.loss}), {self.nit} iterations, "
            f"{self.nfev} evaluations — {self.message}",
            f"{'param':>6} {'value':>14} {'±1σ':>12} {'stage 1':>14}   (f, c, skew in px)",
        ]
        s1 = self.stage1.params
        for k, name in model_parameters(self.model, c.lens):
            if k >= 5 and splined.is_splined(c.lens):  # hundreds of control points: one line
                lines.append(f"{c.lens}: field up to {c.spline_field_px:.2f} px over "
                             f"{len(c.dist)} control points, {self.n_effective:.1f} effective "
                             "parameters")
                if self.spline_weight is not None:
                    lines.append(self.spline_weight.line())
                break
            fmt = ".4f" if k < 5 else ".7f"
            lines.append(f"{name:>6} {c.params[k]:>14{fmt}} {self.std.get(name, 0.0):>12.2g} "
                         f"{s1[k]:>14{fmt}}")
        # the paper's Table 2 columns, named: a reader of the summary has not read the paper
        lines.append(f"rms {self.rms:.6f} px; residual length mean S̄ {self.mean_error:.6f} px, "
                     f"std σ(S) {self.std_error:.6f} px; mean residual ΔU "
                     f"{self.mean_residual[0]:+.6f} px, ΔV {self.mean_residual[1]:+.6f} px")
        if self.board_warp is not None:
            lines.append(self.board_warp.line(*board_unit))
        if self.rolling_shutter is not None:
            lines.append(self.rolling_shutter.line())
        if not views:
            return "\n".join(lines)
        worst = np.argsort(self.per_view_rms)[::-1][:3]
        lines.append("worst views (rms px): " + ", ".join(
            f"{int(v)}: {self.per_view_rms[v]:.3f}" for v in worst))
        if self.rejected:
            lines.append(f"rejected {len(self.rejected)} corners as outliers: " + ", ".join(
                f"view {r.view} #{r.index} ({r.residual:.1f} px)" for r in self.rejected[:10])
                + (" …" if len(self.rejected) > 10 else ""))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "camera": self.camera.to_dict(),
            "std": {k: float(v) for k, v in self.std.items()},
            "rms": self.rms, "mean_error": self.mean_error, "std_error": self.std_error,
            "mean_residual": [float(v) for v in self.mean_residual],
            "per_view_rms": [float(v) for v in self.per_view_rms],
            "stage1": self.stage1.to_dict(),
            "iterations": self.nit, "evaluations": self.nfev,
            "rejected": [[r.view, r.index, r.residual] for r in self.rejected],
            "board_warp": None if self.board_warp is None else self.board_warp.to_dict(),
            **({"rolling_shutter": self.rolling_shutter.to_dict()}
               if self.rolling_shutter is not None else {}),
            **({} if self.spline_weight is None
               else {"spline_weight": self.spline_weight.to_dict()}),
        }


def validated_views(object_points, image_points, image_size, model: str, min_views: int):
    """The views as float arrays, checked, and the image size as ints.

    Returns ``(object_points, image_points, (width, height))``: lists of arrays (N_i, 3) and
    (N_i, 2).  Raises an :class:`InvalidInputError` / :class:`TooFewViewsError` naming the
    view and what is wrong (shapes, NaN/inf, points outside the image, too few views).
    """
    if model not in MODELS:
        raise InvalidInputError(f"model must be one of {MODELS}, got {model!r}; pass the "
                                "initialisation as model= and the distortion as lens=")
    try:
        w, h = (int(v) for v in image_size)
    except (TypeError, ValueError, OverflowError):  # int(inf) overflows
        raise InvalidInputError(
            f"image_size must be (width, height) in pixels, got {image_size!r}") from None
    if not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
        raise InvalidInputError(f"image_size must be 1 to {MAX_IMAGE_SIDE} pixels a side, got "
                                f"{w:.3g}×{h:.3g}")
    if len(object_points) != len(image_points):
        raise InvalidInputError(
            f"{len(object_points)} views of object points but {len(image_points)} of image "
            "points; pass one array of each per view")
    if len(object_points) < min_views:
        raise TooFewViewsError(
            f"model {model} needs at least {min_views} views, got {len(object_points)}; "
            "record more views of the board at different tilts")
    objs, imgs = [], []
    for i, (X, uv) in enumerate(zip(object_points, image_points, strict=True)):
        X = np.asarray(X, dtype=float)
        uv = np.asarray(uv, dtype=float)
        if X.ndim == 2 and X.shape[1] == 2:
            X = np.column_stack([X, np.zeros(len(X))])
        uv = uv.reshape(-1, 2) if uv.ndim == 3 and uv.shape[1] == 1 else uv
        if X.ndim != 2 or X.shape[1] != 3:
            raise InvalidInputError(
                f"view {i}: object points must be (N, 3), got {X.shape}", view=i)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise InvalidInputError(
                f"view {i}: image points must be (N, 2), got {uv.shape}", view=i)
        if len(X) != len(uv):
            raise InvalidInputError(
                f"view {i}: {len(X)} object points but {len(uv)} image points; they must "
                "correspond one to one", view=i)
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(uv))):
            raise InvalidInputError(
                f"view {i} contains NaN or inf coordinates; drop those points", view=i)
        extent = float(np.ptp(X[:, :2], axis=0).max()) if len(X) else 0.0
        largest = float(np.abs(X).max(initial=0.0))
        if 0 < extent < OBJECT_EXTENT[0] or largest > OBJECT_EXTENT[1]:
            raise InvalidInputError(
                f"view {i}: the object points span {extent:.3g} board units, with coordinates "
                f"up to {largest:.3g}; the board must span at least {OBJECT_EXTENT[0]:g} and "
                f"lie within ±{OBJECT_EXTENT[1]:g} units: check the board's square size",
                view=i)
        if np.abs(X[:, 2]).max(initial=0.0) > 1e-9 * max(1.0, np.abs(X).max(initial=0.0)):
            raise InvalidInputError(
                f"view {i}: the object points must lie on the plane z = 0 (planar target)",
                view=i)
        out = (uv[:, 0] < -0.5) | (uv[:, 0] > w - 0.5) | (uv[:, 1] < -0.5) | (uv[:, 1] > h - 0.5)
        if out.any():
            k = int(np.nonzero(out)[0][0])
            raise InvalidInputError(
                f"view {i}: point {k} at {uv[k]} lies outside the {w}×{h} image "
                f"({int(out.sum())} such points); check image_size and the detections", view=i)
        check_view_geometry(X[:, :2], view=i)
        objs.append(X)
        imgs.append(uv)
    return objs, imgs, (w, h)


def _check_focal_determined(cov_unit: np.ndarray, params: np.ndarray) -> None:
    """Raise when 1 px of noise would move fx or fy by more than 25 %.

    Degenerate views (e.g. boards parallel to the image plane) can still fit the points,
    so this looks at how well the views determine the focal lengths instead.
    """
    var = np.diag(cov_unit)[:2]
    f_unit = np.sqrt(np.maximum(var, 0.0)) / params[:2]
    # a variance ≤ 0 (or NaN) is the inverse of a singular JᵀJ: not determined either
    if not (np.all(var > 0) and np.all(np.isfinite(f_unit))) or f_unit.max() > 0.25:
        by = (f"by {100 * np.nanmax(f_unit):.0f} %" if np.all(var > 0)
              else "without bound: JᵀJ is singular")
        raise DegenerateConfigurationError(
            f"the focal lengths are not determined by these views (1 px of noise moves them "
            f"{by}): the boards are (nearly) parallel to the image plane or tilted about one "
            "axis only — add views tilted by 20–45° about different axes")


def _check_determined(obs, params, rvecs, tvecs, free, lens: str = "k1k2p1p2") -> None:
    problem = BundleProblem(obs, params, free, lens=lens)
    _, A, B, C, _, _ = problem.normal_blocks(problem.pack(params, rvecs, tvecs))
    try:
        cov_unit, _ = arrowhead_covariance(A, B, C, 1.0)
    except np.linalg.LinAlgError:
        cov_unit = np.full((len(A), len(A)), np.inf)
    _check_focal_determined(cov_unit, params)


def per_view_rms(obs: Observations, residuals: np.ndarray) -> np.ndarray:
    """Reprojection RMS of each view (px), shape (V,), over its observed points
    (``residuals`` (V, N, 2) as :func:`calibration.refine.refine` returns them; NaN for a
    view with none)."""
    d2 = np.where(obs.mask, (residuals**2).sum(axis=-1), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(d2.sum(axis=1) / obs.mask.sum(axis=1))


def _statistics(obs: Observations, residuals: np.ndarray, n_params: int):
    r = residuals[obs.mask]
    d = np.linalg.norm(r, axis=1)
    n = len(d)
    per_view = per_view_rms(obs, residuals)
    dof = max(2 * n - n_params, 1)
    return dict(rms=float(np.sqrt((d**2).mean())), mean_error=float(d.mean()),
                std_error=float(d.std(ddof=1)) if n > 1 else 0.0,
                mean_residual=r.mean(axis=0), per_view_rms=per_view,
                sigma=float(np.sqrt((r**2).sum() / dof)))


def _lens_start(p9: np.ndarray, lens: str) -> np.ndarray:
    """Zhang's closed form (the paper's 9 intrinsics) as the start of ``lens``'s vector.

    Its k1 k2 carry over to the pinhole lenses; the fisheye starts at the equidistant ideal.
    """
    p = np.zeros(len(intrinsic_names(lens)))
    p[:5] = p9[:5]
    if lens in LENSES and lens != "fisheye":
        p[5:9] = p9[5:9]
    return p


def calibrate_camera(object_points, image_points, image_size, model: str = "mao2004",
                     loss: str = "linear", f_scale: float = 1.0,
                     outlier_threshold: float | None = None, method: str = "auto",
                     centre_rule: stage1.CentreRule | None = None,
                     lens: str = "k1k2p1p2", flat_board: bool = False,
                     image_velocities=None, noise_model: bool = True) -> CalibrationResult:
    """Calibrate one camera from views of a planar target.

    Parameters
    ----------
    object_points : list of arrays, shape (N_i, 3)
        Board points of each view on the plane z = 0 (any length unit; the poses use it).
    image_points : list of arrays, shape (N_i, 2)
        Their detected pixels.
    image_size : (width, height)
    model : {"mao2004", "zhang2000"}
        The initialisation: the two-stage method from the centre points, or Zhang's.
    loss : {"linear", "huber", "soft_l1", "cauchy", "arctan"}
        Robust loss of stage 2 (scipy's names), with inlier scale ``f_scale`` pixels.  With a
        robust loss, corners whose residual exceeds ``outlier_threshold`` pixels (default
        ``max(5 σ_robust, 3 f_scale)``, σ_robust = 1.4826 × the median absolute residual per
        coordinate) are rejected, reported in ``result.rejected``, and the problem is solved
        once more with a linear loss on the remaining corners.
    method : {"auto", "trf", "schur"}
        Stage-2 solver (see :func:`calibration.refine.refine`).
    centre_rule : CentreRule, optional
        How stage 1 picks the points near the image centre.
    lens : {"k1k2p1p2", "k1k2p1p2k3", "rational", "fisheye"}
        The distortion model (:data:`calibration.camera.LENSES`).
    flat_board : bool
        Hold the board flat.  By default stage 2 also estimates its warp, mrcal's
        two-parameter paraboloid shared by every view (:mod:`calibration.board_warp`,
        ``result.board_warp``).
    image_velocities : list of arrays, shape (N_i, 2), optional
        Each corner's image velocity (px/s) from the neighbouring frames of a video
        (:func:`calibration.rolling_shutter.view_velocities`): stage 2 then also estimates a
        rolling shutter's line delay (:mod:`calibration.rolling_shutter`,
        ``result.rolling_shutter``).
    noise_model : bool
        The covariance under the residuals' own noise (default,
        :mod:`calibration.noise_model`); False: ``σ² (JᵀJ)⁻¹`` of independent noise of one
        level, without ``noise`` and ``meat_blocks`` (for a caller that takes the estimate
        further and makes its own covariance: :func:`calibration.calibrate_stereo`'s
        single-camera stage, a third of the stereo calibration's time otherwise).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        A subclass naming the view and the cause (bad input, too few views, degenerate
        views or configuration, non-convergence).
    """
    t0 = time.perf_counter()
    _check_options(loss, f_scale, lens)
    objs, imgs, size = validated_views(object_points, image_points, image_size, model, min_views=2)
    obs = Observations.from_lists(objs, imgs)
    rolling = _rolling_shutter(obs, objs, image_velocities, size[1])
    if splined.is_splined(lens):
        lens = splined.knots_lens(lens, size)
    free = free_parameters(model, lens)
    p0, p_lin, rv0, tv0, s1_points, s1_nit = _initial_estimate(objs, imgs, size, model, lens,
                                                                centre_rule, free)
    warp = None if flat_board else BoardWarp.of(obs.X, obs.mask)
    if splined.is_splined(lens):  # the grid spans the image under stage 1's core
        lens = splined.lens_for_image(lens, size, p0)
    try:
        if lens == "rational":
            # the denominator first at 1: from the numerator's fit, the joint step does not
            # reach the optimum where a root of the denominator cancels one of the numerator
            poly = free & (np.arange(len(free)) < 10)
            pre = refine(obs, p0, rv0, tv0, poly, method=method, loss=loss, f_scale=f_scale,
                         lens=lens)
            p0, rv0, tv0 = pre.params, pre.rvecs, pre.tvecs
        res: RefineResult = refine(obs, p0, rv0, tv0, free, method=method, loss=loss,
                                   f_scale=f_scale, lens=lens, warp=warp, rolling=rolling)
    except ConvergenceError:
        # a degenerate set of views is the usual reason: say so when it is
        _check_determined(obs, p0, rv0, tv0, free, lens)
        raise
    rejected: list[RejectedCorner] = []
    if loss != "linear":
        obs, rejected = _without_outliers(obs, res, f_scale, outlier_threshold)
        nit0, nfev0 = res.nit, res.nfev
        res = refine(obs, res.params, res.rvecs, res.tvecs, free, method=method, lens=lens,
                     warp=warp, warp0=res.warp, rolling=rolling, line_delay0=res.line_delay)
        res.nit += nit0
        res.nfev += nfev0
    weight = None
    if splined.is_splined(lens) and not splined.has_weight(lens):  # λ₂ from the views
        lens, res, weight = spline_weight.chosen_fit(obs, res, free, warp, lens, size, method,
                                                     rolling)

    m = int(free.sum())
    nw = 0 if warp is None else warp.n
    n_params = m + nw + (0 if rolling is None else rolling.n) + 6 * obs.n_views
    if res.blocks is None:  # scipy's TRF: the normal blocks at its optimum, computed once
        res.blocks = BundleProblem(obs, res.params, res.free, lens=lens, warp=warp,
                                   rolling=rolling).normal_blocks(res.x)[1:4]
    cov_unit, std_pose_unit, H_inv = _unit_covariance(obs, res, warp, rolling)
    if splined.is_splined(lens):  # regularised coefficients are not all free
        n_params = splined.effective_parameters(
            n_params, cov_unit[:m, :m], splined.prior_blocks(res.params, lens, free)[1])
    st = _statistics(obs, res.residuals, n_params)
    _check_focal_determined(cov_unit, res.params)
    honest = None if not noise_model else bundle_covariance(
        BundleProblem(obs, res.params, res.free, lens=lens, warp=warp, rolling=rolling),
        res.x, res.blocks, H_inv)
    cov, std_pose = ((honest.cov, honest.std_pose) if honest is not None  # else σ² (JᵀJ)⁻¹
                     else (st["sigma"] ** 2 * cov_unit, st["sigma"] * std_pose_unit))
    board_warp = warp_estimate(warp, res.warp, cov, m)
    line_delay = line_delay_estimate(rolling, res.line_delay, cov, m + nw, size[1], obs.mask)
    cov = cov[:m, :m]  # the intrinsics' (the warp's block is in board_warp)
    std_free = np.sqrt(np.maximum(np.diag(cov), 0.0))
    names = intrinsic_names(lens)
    free_names = tuple(n for n, f in zip(names, free, strict=True) if f)
    std = {n: 0.0 for n in names}
    std.update(dict(zip(free_names, std_free, strict=True)))
    camera = CameraModel.from_params(res.params, image_size=size, lens=lens)
    residual_list = [res.residuals[i, : len(X)].copy() for i, X in enumerate(objs)]
    return CalibrationResult(
        camera=camera, model=model, rvecs=res.rvecs, tvecs=res.tvecs,
        residuals=residual_list, std=std, std_rvecs=std_pose[:, :3],
        std_tvecs=std_pose[:, 3:], covariance=cov, free_names=free_names,
        stage1=CameraModel.from_params(p0, image_size=size, lens=lens),
        stage1_linear=CameraModel.from_params(p_lin, image_size=size, lens=lens),
        stage1_points=s1_points, stage1_nit=s1_nit, nit=res.nit, nfev=res.nfev,
        njev=res.njev, status=res.status, message=res.message, method=res.method, loss=loss,
        rejected=rejected, elapsed=time.perf_counter() - t0, normal_blocks=res.blocks,
        meat_blocks=honest and honest.meat, noise=honest and honest.noise, board_warp=board_warp,
        rolling_shutter=line_delay, n_effective=float(n_params), spline_weight=weight, **st)


#: Most parameters for which :func:`_unit_covariance` falls back to the dense Jacobian's QR.
DENSE_COVARIANCE_MAX = 2000


def _rolling_shutter(obs: Observations, objs: list, velocities, height: int
                     ) -> RollingShutter | None:
    """Eq. (2) of :mod:`calibration.rolling_shutter` for the views' image velocities (None
    without them), each view's checked against its points."""
    if velocities is None:
        return None
    if len(velocities) != len(objs):
        raise InvalidInputError(f"{len(velocities)} views of image velocities for "
                                f"{len(objs)} views; give one (N_i, 2) array per view")
    for i, (w, X) in enumerate(zip(velocities, objs, strict=True)):
        w = np.asarray(w, float)
        if w.shape != (len(X), 2) or not np.all(np.isfinite(w)):
            raise InvalidInputError(f"view {i}: image velocities must be finite, one (u, v) "
                                    f"per point ({len(X)}, 2), got {w.shape}", view=i)
    return RollingShutter.of(obs.uv, velocities, height)


def _unit_covariance(obs: Observations, res: RefineResult, warp: BoardWarp | None,
                     rolling: RollingShutter | None = None):
    """``(JᵀJ)⁻¹`` of the shared parameters, each pose's 1σ at unit noise, and the whole dense
    ``(JᵀJ)⁻¹`` where it was needed (else None).

    By the Schur complement of the normal blocks; where that comes out with a variance ≤ 0
    (JᵀJ singular to its last digits: the rational lens at an optimum where a root of its
    denominator cancels one of its numerator), from the QR of the column-scaled Jacobian
    instead, which keeps twice the digits (its condition number is JᵀJ's square root).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        cov, std_pose = covariance_blocks(obs, res, 1.0, warp, rolling)
    n = len(cov) + 6 * obs.n_views
    if (np.all(np.diag(cov) > 0) and np.all(np.isfinite(cov))) or n > DENSE_COVARIANCE_MAX:
        return cov, std_pose, None
    J = BundleProblem(obs, res.params, res.free, lens=res.lens, warp=warp,
                      rolling=rolling).dense_jacobian(res.x)
    d = np.maximum(np.linalg.norm(J, axis=0), 1e-300)
    try:
        R_inv = np.linalg.inv(np.linalg.qr(J / d, mode="r"))
    except np.linalg.LinAlgError:
        return cov, std_pose, None
    full = (R_inv @ R_inv.T) / np.outer(d, d)
    m = len(cov)
    return full[:m, :m], np.sqrt(np.maximum(np.diag(full)[m:], 0.0)).reshape(-1, 6), full


def _check_options(loss: str, f_scale, lens: str) -> None:
    if loss not in LOSSES:
        raise InvalidInputError(f"loss must be one of {LOSSES}, got {loss!r}")
    # f_scale sets the robust loss's inlier scale and the rejection threshold: NaN, 0 or a
    # negative scale would silently reject good corners (every comparison with NaN fails)
    number = isinstance(f_scale, int | float | np.floating | np.integer) and not isinstance(
        f_scale, bool)
    if not (number and MIN_F_SCALE <= f_scale <= MAX_F_SCALE):  # NaN fails it too
        got = f"{float(f_scale):.3g}" if number and abs(f_scale) < 1e308 else repr(f_scale)[:40]
        raise InvalidInputError(
            f"f_scale must be a finite number of pixels, at least {MIN_F_SCALE:g} and at most "
            f"{MAX_F_SCALE:g} "
            f"(the robust loss's inlier scale, e.g. 1.0), got {got}")
    if not valid_lens(lens):
        raise InvalidInputError(f"lens must be one of {LENSES} or splined[-NxM], got {lens!r}")
    if splined.is_splined(lens):
        try:
            splined.grid_of(lens)
        except ValueError as exc:
            raise InvalidInputError(f"lens {lens!r}: {exc}") from None


def _initial_estimate(objs, imgs, size, model: str, lens: str, centre_rule, free: np.ndarray):
    """Start of stage 2: ``(params, params_linear, rvecs, tvecs, stage-1 points, stage-1
    iterations)`` of mao2004's stage 1 (§3.1) or of Zhang's closed form.  With Zhang and two
    views the skew cannot be determined: it is fixed at 0 (``free`` is changed in place)."""
    if model == "mao2004":
        s1 = stage1.initial_estimate(objs, imgs, size, rule=centre_rule, lens=lens)
        return s1.params, s1.params_linear, s1.rvecs, s1.tvecs, s1.centre_masks, s1.nit
    p0, p_lin, rv0, tv0 = zhang.initial_estimate(objs, imgs)
    p0, p_lin = _lens_start(p0, lens), _lens_start(p_lin, lens)
    if len(objs) < 3:
        free[4] = False  # two views cannot determine the skew
        p0 = p0.copy()
        p0[4] = 0.0
    return p0, p_lin, rv0, tv0, [np.ones(len(X), dtype=bool) for X in objs], 0


def _without_outliers(obs: Observations, res: RefineResult, f_scale: float,
                      outlier_threshold: float | None):
    """The observations without the corners beyond ``max(5 σ_robust, 3 f_scale)`` px (or
    ``outlier_threshold``), and those corners (:class:`RejectedCorner`).

    A view whose corners were (nearly) all rejected is a bad frame, not a few bad corners:
    it is named rather than left to fail on a singular pose block.
    """
    r = res.residuals[obs.mask]
    sig = 1.4826 * np.median(np.abs(r))
    thr = outlier_threshold if outlier_threshold is not None else max(5 * sig, 3 * f_scale)
    d = np.linalg.norm(res.residuals, axis=-1)
    bad = obs.mask & (d > thr)
    rejected = [RejectedCorner(int(v), int(k), float(d[v, k]))
                for v, k in zip(*np.nonzero(bad), strict=True)]
    obs = obs.subset(~bad)
    for v in range(obs.n_views):
        kept = obs.X[v][obs.mask[v], :2]
        try:
            check_view_geometry(kept, view=v)
        except DegenerateViewError as exc:
            n_bad = int(bad[v].sum())
            raise DegenerateViewError(
                f"view {v}: {n_bad} of {n_bad + len(kept)} corners were rejected as "
                f"outliers (residual > {thr:.2g} px), too few remain ({exc}); drop this "
                "frame (a blurred or mis-detected board) and calibrate again",
                view=v) from None
    return obs, rejected
