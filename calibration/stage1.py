"""Stage 1 of Mao, Zou & Zhu (2004): an ideal pinhole model from the points near the image
centre (paper §3.1).

Near the image centre the distortion terms of eq. (5) are small, so the ideal model of
eq. (3) holds well there.  With (Cx, Cy) at the image centre, each view's homography of
eq. (9) gives two linear equations in (1/fx², 1/fy²) (eq. (12)); stacked over all views
they are solved by linear least squares.  r34 follows from eq. (13) and the extrinsics from
eq. (14); R is projected onto the nearest rotation.  Finally eq. (15) refines F, Rᵢ, Tᵢ on
the centre points with the ideal model.

Centre-point rule
-----------------
Per view, the points are sorted by their distance to the image centre and the radius
grows from ``radius_fraction`` × (half the image diagonal) in steps of 10 % until the disc
holds at least ``min_points`` points whose board coordinates are well spread (the smaller
singular value of the centred board coordinates is at least ``min_spread`` × the larger,
i.e. not a thin strip).  A view that never reaches that uses all its points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from .camera import intrinsic_names, projection_rows
from .errors import ConvergenceError, DegenerateConfigurationError
from .homography import fit_homographies
from .poses import nearest_rotation, rvec_from_rotation
from .refine import Observations, refine


@dataclass
class CentreRule:
    """The centre-point selection rule (see the module docstring)."""

    radius_fraction: float = 0.35
    min_points: int = 12
    min_spread: float = 0.3

    def select(self, xy_board: np.ndarray, uv: np.ndarray, mask: np.ndarray,
               centre: np.ndarray, half_diag: float) -> np.ndarray:
        """Centre points of every view at once.

        Parameters
        ----------
        xy_board : array, shape (V, N, 2)
        uv : array, shape (V, N, 2)
        mask : array of bool, shape (V, N)
            Valid points (padding is False).

        Returns
        -------
        sel : array of bool, shape (V, N)
            The smallest disc of radius ``r0 · 1.1^k`` (k = 0, 1, …) about the image centre
            that holds ``min_points`` well-spread points; all points if none does.
        """
        d = np.where(mask, np.linalg.norm(uv - centre, axis=-1), np.inf)
        r0 = self.radius_fraction * half_diag
        d_sorted = np.sort(d, axis=1)
        n_valid = mask.sum(axis=1)
        kth = d_sorted[np.arange(len(d)), np.minimum(self.min_points, n_valid) - 1]
        k = np.ceil(np.log(np.maximum(kth / r0, 1.0)) / np.log(1.1))
        d_max = np.where(mask, d, -np.inf).max(axis=1)
        pending = np.ones(len(d), dtype=bool)
        sel = np.zeros_like(mask)
        while pending.any():
            radius = r0 * 1.1**k
            cand = d <= radius[:, None]
            spread = _spread(xy_board, cand)
            ok = pending & ((cand.sum(axis=1) >= self.min_points) & (spread >= self.min_spread))
            give_up = pending & ~ok & (radius > d_max)
            sel[ok] = cand[ok]
            sel[give_up] = mask[give_up]
            pending &= ~(ok | give_up)
            k = k + 1
        return sel


def _spread(xy: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """Ratio of the smaller to the larger singular value of the selected, centred points."""
    w = sel.astype(float)[..., None]
    n = np.maximum(w.sum(axis=1), 1.0)
    c = (xy - (xy * w).sum(axis=1, keepdims=True) / n[:, None]) * w
    C = np.einsum("vni,vnj->vij", c, c)
    ev = np.linalg.eigvalsh(C)  # ascending
    return np.sqrt(np.maximum(ev[:, 0], 0.0) / np.maximum(ev[:, 1], 1e-300))


@dataclass
class Stage1Result:
    """Initial values of stage 1.

    Attributes
    ----------
    params_linear : array, shape (5 + n_dist,)
        fx, fy from eq. (12) with (Cx, Cy) at the image centre, no distortion.
    params : array, shape (5 + n_dist,)
        After the eq. (15) refinement on the centre points.
    rvecs, tvecs : array, shape (V, 3)
        Board poses after eq. (15).
    centre_masks : list of bool arrays
        The points each view used (shape (N_i,) each).
    homographies : array, shape (V, 3, 3)
    nit : int
        Iterations of the eq. (15) refinement.
    """

    params_linear: np.ndarray
    params: np.ndarray
    rvecs: np.ndarray
    tvecs: np.ndarray
    centre_masks: list
    homographies: np.ndarray
    nit: int


def focal_lengths_from_homographies(H: np.ndarray) -> tuple[float, float]:
    """Solve eq. (12) stacked over all views by linear least squares.

    Parameters
    ----------
    H : array, shape (V, 3, 3)
        Homographies of the centred image coordinates (eq. (9)), any scale.

    Returns
    -------
    fx, fy : float
    """
    A = H / H[:, 2:3, 2:3]
    a1, a2 = A[:, 0, 0], A[:, 0, 1]
    a4, a5 = A[:, 1, 0], A[:, 1, 1]
    a7, a8 = A[:, 2, 0], A[:, 2, 1]
    M = np.concatenate([np.stack([a1**2 - a2**2, a4**2 - a5**2], axis=1),
                        np.stack([a1 * a2, a4 * a5], axis=1)])
    b = np.concatenate([a8**2 - a7**2, -a7 * a8])
    # Each view's pair of equations has its own scale; normalize the rows so that every
    # equation weighs alike in the least-squares fit.
    w = 1.0 / np.maximum(np.linalg.norm(M, axis=1), 1e-300)
    Mw, bw = M * w[:, None], b * w
    sv = np.linalg.svd(Mw, compute_uv=False)
    rhs_scale = np.linalg.norm(bw)
    if sv[-1] < 1e-9 * sv[0] or rhs_scale < 1e-12:
        raise DegenerateConfigurationError(
            "eq. (12) is singular: the boards are (nearly) parallel to the image plane in every "
            "view, so the focal lengths are not observable — tilt the board by 20–45° in "
            "several views")
    inv_f2, *_ = np.linalg.lstsq(Mw, bw, rcond=None)
    if np.any(inv_f2 <= 0):
        # Strong distortion even near the centre (wide-angle lenses) can make a few views'
        # equations inconsistent and drag the stacked solution negative.  Fall back to a
        # robust fit: start from the median of the views' own 2×2 solutions and reweight
        # the stacked rows (Cauchy weights on the residuals, scale from their MAD).
        inv_f2 = _robust_focal_solution(Mw, bw)
    if inv_f2 is None or np.any(inv_f2 <= 0):
        raise DegenerateConfigurationError(
            f"eq. (12) gave non-positive 1/f² ({inv_f2}): the views do not determine the focal "
            "lengths (boards nearly parallel to the image plane, or all tilted about one axis) "
            "— add views with the board tilted by 20–45° about different axes")
    return float(1.0 / np.sqrt(inv_f2[0])), float(1.0 / np.sqrt(inv_f2[1]))


def _robust_focal_solution(Mw: np.ndarray, bw: np.ndarray, iterations: int = 20):
    """Robust solution of the stacked eq. (12) rows (2 per view), or None."""
    V = len(Mw) // 2
    per_view = []
    for i in range(V):
        M2 = Mw[[i, V + i]]
        if abs(np.linalg.det(M2)) > 1e-12 * np.abs(M2).max() ** 2:
            sol = np.linalg.solve(M2, bw[[i, V + i]])
            if np.all(sol > 0):
                per_view.append(sol)
    if not per_view:
        return None
    x = np.median(np.array(per_view), axis=0)
    for _ in range(iterations):
        r = Mw @ x - bw
        scale = 1.4826 * np.median(np.abs(r)) + 1e-300
        w = 1.0 / (1.0 + (r / (2.385 * scale)) ** 2)
        x_new, *_ = np.linalg.lstsq(Mw * w[:, None], bw * w, rcond=None)
        if np.allclose(x_new, x, rtol=1e-10, atol=0):
            return x_new
        x = x_new
    return x


def extrinsics_from_homographies(H: np.ndarray, fx: float, fy: float):
    """Eqs. (13)–(14): board poses from homographies of centred image coordinates.

    Parameters
    ----------
    H : array, shape (V, 3, 3)

    Returns
    -------
    R : array, shape (V, 3, 3)
        Nearest rotations to ``[r1, r2, r1 × r2]``.
    t : array, shape (V, 3)
    """
    A = H / H[:, 2:3, 2:3]
    inv_f2 = np.array([1.0 / fx**2, 1.0 / fy**2, 1.0])
    # eq. (13): two expressions of r34; their mean is symmetric in the two columns
    s1 = (A[:, :, 0] ** 2 * inv_f2).sum(axis=1)
    s2 = (A[:, :, 1] ** 2 * inv_f2).sum(axis=1)
    r34 = 0.5 * (1.0 / np.sqrt(s1) + 1.0 / np.sqrt(s2))
    Rt = np.array([1.0 / fx, 1.0 / fy, 1.0])[None, :, None] * (r34[:, None, None] * A)  # (14)
    r1, r2, t = Rt[:, :, 0], Rt[:, :, 1], Rt[:, :, 2]
    R = nearest_rotation(np.stack([r1, r2, np.cross(r1, r2)], axis=-1))
    return R, t


def initial_estimate(object_points, image_points, image_size, rule: CentreRule | None = None,
                     refine_centre: bool = True, lens: str = "k1k2p1p2") -> Stage1Result:
    """Stage 1: the lens's ideal model from the points near the image centre.

    The ideal is the pinhole for the pinhole lenses and the equidistant projection
    (r = f θ) for the fisheye: the same eq. (15) with the lens's coefficients held at 0.
    Near the centre the two agree to third order in θ, so the pinhole homographies of
    eqs. (8)–(14) start both.

    Parameters
    ----------
    object_points : list of arrays, shape (N_i, 3)
        Board points, z = 0.
    image_points : list of arrays, shape (N_i, 2)
    image_size : (width, height)
    rule : CentreRule, optional
    lens : str
        One of :data:`calibration.camera.LENSES`; the parameter vectors are its
        (5 + n_dist,).

    Returns
    -------
    Stage1Result
    """
    rule = rule or CentreRule()
    w, h = image_size
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    half_diag = 0.5 * np.hypot(w, h)
    obs = Observations.from_lists(object_points, image_points)
    sel = rule.select(obs.X[..., :2], obs.uv, obs.mask, centre, half_diag)
    Hs = fit_homographies(obs.X[..., :2], obs.uv - centre, sel)  # eqs. (8)–(11)
    masks = [sel[i, : len(X)].copy() for i, X in enumerate(object_points)]
    params_lin = np.zeros(len(intrinsic_names(lens)))
    try:
        fx, fy = focal_lengths_from_homographies(Hs)
        R, tvecs = extrinsics_from_homographies(Hs, fx, fy)
        rvecs = rvec_from_rotation(R)
    except DegenerateConfigurationError:
        # A fisheye whose boards are all far off-axis: the pinhole homographies of its
        # centre points need not give real focal lengths; the fisheye start searches.
        if lens != "fisheye":
            raise
        fx = fy = max(w, h) / np.pi
        rvecs = tvecs = None
    params_lin[:4] = fx, fy, centre[0], centre[1]
    if lens == "fisheye":
        params_lin, rvecs, tvecs = _fisheye_start(obs, params_lin, rvecs, tvecs, (w, h))
    if not refine_centre:
        return Stage1Result(params_lin, params_lin.copy(), rvecs, tvecs, masks, Hs, 0)
    # eq. (15): F (fx, fy, Cx, Cy) and the poses on the centre points, ideal model.
    # Initial values need not be polished to the last digit: stop at a 1e-6 relative
    # decrease of the cost.
    free = np.arange(len(params_lin)) < 4
    if lens == "fisheye":
        return _fisheye_refined(obs, sel, params_lin, rvecs, tvecs, masks, Hs)
    res = refine(obs.subset(sel, compact=True), params_lin, rvecs, tvecs, free,
                 method="schur", ftol=1e-6, lens=lens)
    return Stage1Result(params_lin, res.params, res.rvecs, res.tvecs, masks, Hs, res.nit)


def _fisheye_refined(obs: Observations, sel: np.ndarray, params_lin: np.ndarray,
                     rvecs: np.ndarray, tvecs: np.ndarray, masks, Hs) -> Stage1Result:
    """Eq. (15) for the fisheye: the equidistant ideal refined on the centre points or, where
    that turns a board behind the camera, on all points, or else left at its start.

    Boards far off-axis have few centre points each, near 90° off-axis for some, and a step
    of the refinement on them was seen to carry such a board through 90° to behind the
    camera (a 175° and a 190° lens, 5 views 55–89° off-axis, 1 of 20 trials); the
    equidistant ideal holds over the whole image (the coefficients are small corrections),
    so all points determine the same start better, and stage 2 reaches the optimum from
    the unrefined start too.
    """
    free = np.arange(len(params_lin)) < 4
    for subset in (obs.subset(sel, compact=True), obs):
        try:
            res = refine(subset, params_lin, rvecs, tvecs, free, method="schur", ftol=1e-6,
                         lens="fisheye")
        except ConvergenceError:
            continue
        rv, tv = _better_fisheye_poses(obs, res.params, res.rvecs, res.tvecs)
        return Stage1Result(params_lin, res.params, rv, tv, masks, Hs, res.nit)
    return Stage1Result(params_lin, params_lin.copy(), rvecs, tvecs, masks, Hs, 0)


def poses_from_rays(X_board: np.ndarray, rays: np.ndarray, mask: np.ndarray):
    """Board poses ``T_cam_board`` from unit viewing rays, by a DLT in ray space.

    A plane's points map to their rays by a homography, ``d ∝ H (x, y, 1)ᵀ`` with
    ``H = λ [r₁ r₂ t]``; ``d × H X = 0`` is linear in ``H`` and, unlike the pinhole
    homography of eq. (9) on ``(x/z, y/z)``, holds for rays at or beyond 90° off-axis, where a
    fisheye still sees.  The sign of ``H`` puts the points in front along their rays
    (``dᵀ H X > 0``); the rotation is the nearest to ``[r₁ r₂ r₁×r₂]``.

    Parameters
    ----------
    X_board : array, shape (V, N, 3)
        Board points (z = 0).
    rays : array, shape (V, N, 3)
        Their unit rays in the camera frame.
    mask : array of bool, shape (V, N)

    Returns
    -------
    rvecs, tvecs : arrays, shape (V, 3)
    """
    w = mask.astype(float)[..., None]
    xy = X_board[..., :2]
    n = np.maximum(w.sum(axis=1), 1.0)  # (V, 1)
    c = (w * xy).sum(axis=1) / n  # (V, 2): centred and scaled for conditioning
    spread = (w[..., 0] * np.linalg.norm(xy - c[:, None], axis=-1)).sum(axis=1) / n[:, 0]
    s = np.sqrt(2) / np.maximum(spread, 1e-12)
    Xh = np.concatenate([(xy - c[:, None]) * s[:, None, None], np.ones(xy.shape[:2] + (1,))],
                        axis=-1) * w  # masked points give zero rows
    d = np.where(w > 0, rays, 0.0)
    zero = np.zeros_like(Xh)
    # d × (H X) = 0: three rows per point acting on vec(H) (row-major).
    A = np.concatenate([
        np.concatenate([zero, -d[..., 2:3] * Xh, d[..., 1:2] * Xh], axis=-1),
        np.concatenate([d[..., 2:3] * Xh, zero, -d[..., 0:1] * Xh], axis=-1),
        np.concatenate([-d[..., 1:2] * Xh, d[..., 0:1] * Xh, zero], axis=-1)], axis=1)
    # The null vector from the 9 × 9 normal matrix: one batched eigh, not V SVDs.
    h = np.linalg.eigh(np.einsum("vri,vrj->vij", A, A))[1][..., 0]
    Tn = np.zeros((len(s), 3, 3))
    Tn[:, 0, 0] = Tn[:, 1, 1] = s
    Tn[:, :2, 2] = -s[:, None] * c
    Tn[:, 2, 2] = 1.0
    H = h.reshape(-1, 3, 3) @ Tn
    Hx = np.einsum("vij,vnj->vni", H, np.concatenate([xy, np.ones(xy.shape[:2] + (1,))], -1))
    H *= np.where((Hx * d).sum(axis=(1, 2)) < 0, -1.0, 1.0)[:, None, None]
    lam = 0.5 * (np.linalg.norm(H[:, :, 0], axis=1) + np.linalg.norm(H[:, :, 1], axis=1))
    r1, r2 = H[:, :, 0] / lam[:, None], H[:, :, 1] / lam[:, None]
    R = nearest_rotation(np.stack([r1, r2, np.cross(r1, r2)], axis=-1))
    return rvec_from_rotation(R), H[:, :, 2] / lam[:, None]


def _equidistant_rays(uv: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Unit rays (..., 3) of pixels (..., 2) under the equidistant ideal ``θ = |m|``,
    ``m = ((u − cx) / fx, (v − cy) / fy)``; valid at and beyond 90° off-axis."""
    fx, fy, cx, cy = params[:4]
    m = np.stack([(uv[..., 0] - cx) / fx, (uv[..., 1] - cy) / fy], axis=-1)
    theta = np.linalg.norm(m, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(theta > 0, np.sin(theta) / theta, 1.0)
    return np.concatenate([m * k[..., None], np.cos(theta)[..., None]], axis=-1)


def _ideal_errors(obs: Observations, params: np.ndarray, rvecs: np.ndarray,
                  tvecs: np.ndarray) -> np.ndarray:
    """Sum of squared reprojection errors (px²) of each view (V,) under the equidistant
    ideal ``params``; inf for a view with a point behind the camera."""
    uv, X_cam = projection_rows(params, rvecs, tvecs, obs.X, lens="fisheye")[:2]
    e2 = np.where(obs.mask, (uv[:, 0] - obs.uv[..., 0]) ** 2 + (uv[:, 1] - obs.uv[..., 1]) ** 2,
                  0.0)
    behind = ((X_cam[:, 2] <= 0) & obs.mask).any(axis=1)
    return np.where(behind, np.inf, e2.sum(axis=1))


#: The focal lengths the fisheye start searches, over ``max(w, h) / π`` (a 180° lens across
#: the larger side, OpenCV's fisheye start): from about 300° across down to about 40°.
FISHEYE_FOCAL_RANGE = (0.3, 4.0)


def _fisheye_start(obs: Observations, params: np.ndarray, rvecs: np.ndarray,
                   tvecs: np.ndarray, size: tuple[int, int]):
    """The start of the fisheye's stage 1: eqs. (12)–(14)'s, or a focal length searched
    under the equidistant ideal with each view's pose from :func:`poses_from_rays`,
    whichever reprojects all points better (the search alone when ``rvecs`` is None: eq.
    (12) failed); ``(params, rvecs, tvecs)``.

    Eq. (12) needs views near the image centre, where the fisheye is nearly a pinhole; with
    few views, all far off-axis, it was seen to give fx 437, fy 7488 px for a lens of 245
    (5 views up to 85° off-axis), from which no refinement recovers.  The search is a
    log-spaced scan of ``FISHEYE_FOCAL_RANGE`` (fx = fy, the centre at the image centre),
    then a bounded Brent search between the best's neighbours.
    """
    f0 = max(size) / np.pi

    def cost(f):
        p = params.copy()
        p[:2] = f
        rv, tv = poses_from_rays(obs.X, _equidistant_rays(obs.uv, p), obs.mask)
        return float(np.sum(_ideal_errors(obs, p, rv, tv))), p, rv, tv

    grid = f0 * np.geomspace(*FISHEYE_FOCAL_RANGE, 25)
    k = int(np.argmin([cost(f)[0] for f in grid]))
    bracket = (grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)])
    # a focal length that puts a board behind the camera costs inf; Brent's parabola through
    # it would be inf − inf (NaN, and a RuntimeWarning): a huge finite cost instead
    best = minimize_scalar(lambda f: min(cost(f)[0], 1e300), bounds=bracket, method="bounded",
                           options={"xatol": 1e-3 * bracket[0], "maxiter": 20})
    searched = cost(best.x)
    if rvecs is None:  # eq. (12) gave no focal lengths
        return searched[1:]
    rv_h, tv_h = _better_fisheye_poses(obs, params, rvecs, tvecs)
    if np.isfinite(searched[0]) and searched[0] < np.sum(_ideal_errors(obs, params, rv_h,
                                                                       tv_h)):
        return searched[1:]
    return params, rv_h, tv_h


def _better_fisheye_poses(obs: Observations, params: np.ndarray, rvecs: np.ndarray,
                          tvecs: np.ndarray):
    """Each view's pose from stage 1 or from :func:`poses_from_rays` on all its points under
    the equidistant ideal (``θ = r / f``), whichever reprojects them better.

    Stage 1's poses fit the centre points through the pinhole homographies, which a board far
    off-axis bends out of shape (``tan θ`` against ``θ``); started there, the refinement on
    the centre points was seen to turn such a board behind the camera (5 views up to 85°
    off-axis, 1 of 40 trials).  Used before that refinement and after it.
    """
    rv_ray, tv_ray = poses_from_rays(obs.X, _equidistant_rays(obs.uv, params), obs.mask)
    better = _ideal_errors(obs, params, rv_ray, tv_ray) < _ideal_errors(obs, params, rvecs,
                                                                        tvecs)
    return (np.where(better[:, None], rv_ray, rvecs), np.where(better[:, None], tv_ray, tvecs))
