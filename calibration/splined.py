"""The splined lens: a stereographic core plus a smooth B-spline correction field.

As mrcal's ``LENSMODEL_SPLINED_STEREOGRAPHIC``: a ray at angle θ off the axis, with ideal
normalized coordinates ``(x, y) = (X/Z, Y/Z)``, ``r = |(x, y)| = tan θ``, first goes
through the stereographic projection

    ``u = 2 tan(θ/2) (x, y) / r = 2 (x, y) / (1 + √(1 + r²))``                       (S1)

and then through a correction field over the stereographic plane,

    ``(x_d, y_d) = u + Δ(u)``,  ``Δ_c(u) = Σ_ab B_a(s_x) B_b(s_y) C_c[j + b, i + a]``  (S2)

a uniform cubic tensor-product B-spline of ``Nx × Ny`` control points per coordinate c
(B_a the uniform cubic basis, ``(i, s_x)`` the segment and the position in it of
``u_x``).  Pixels follow eq. (6) as for every lens: ``u_px = fx x_d + γ y_d + cx``.  The
coefficients ``dist`` are ``C_x`` then ``C_y``, each row-major ``(Ny, Nx)``, in normalized
units (× f for pixels).

The control grid spans the stereographic plane ``|u_x| ≤ 2 tan(fov_x / 4)`` (and the same
in y with fov_y) with its ``Nx − 3`` segments; beyond, the edge segment's cubic goes on.
A lens's name carries its grid, as mrcal's model strings do: ``"splined-16x9-fov125x84"``
(``Nx × Ny`` control points, the fields of view in degrees; ``"…-curv0.3"`` also fixes the
curvature weight λ₂, else the calibration chooses it); ``"splined"`` alone asks
:func:`calibration.calibrate.calibrate_camera` for the default grid of the image
(:func:`default_knots`) and ``"splined-NxM"`` for a chosen one, the field of view being
set from stage 1's core (:func:`lens_for_image`).

Where no corner constrains it, the field is held by a regularisation, a Gaussian prior
appended to the least squares as rows in pixels (:func:`regularization_rows`):

    ``ρ₀ = λ₀ f C``   (pulls the field to 0: the stereographic core where nothing is seen)
    ``ρ₂ = λ₂ f ∇²_h C``   (second differences along each axis: keeps the field smooth;
    λ₂ in the name, ``…-curv0.3``, or chosen from the views, :mod:`calibration.spline_weight`)

so the estimate is a posterior mean and its covariance ``σ² (JᵀJ + Λ)⁻¹``.  The number of
parameters the data determine is the trace of the hat matrix,
``p_eff = n − tr((JᵀJ + Λ)⁻¹ Λ)`` (:func:`effective_parameters`), not the count of
coefficients.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

import numpy as np

#: Regularisation weights of :func:`regularization_rows` (rows in pixels per pixel of field,
#: i.e. a prior of σ / λ pixels): the field's size and its second differences.  The ridge
#: only keeps the field defined far from every corner (the axis's rows,
#: :data:`CENTRE_WEIGHT`, tie the core down).  λ₂ was measured on rendered data of a
#: decentred fisheye reaching 84° (16 × 9 control points, 20 views, σ 0.3 px) and on the
#: Udacity set (18 views): λ₂ = 0.3 was too stiff for the fisheye (projection errors 2.3×
#: their predicted σ, mean χ² 8.7 for 2) though its Udacity halves agreed (worst z 2.4,
#: projection difference 1.6× the σ sum); 0.1 gave χ² 1.7 there and z 3.3 (fx), 2.2× on
#: Udacity; 0.03 fits the noise no better (σ 0.498 against 0.499 px on Udacity).  0.1 is
#: also where generalised cross-validation, N·RSS / (N − p_eff)², is least on both sets.
#: λ₂ is now the starting weight and the centre of those tried: a name without its own
#: (``…-curv0.03``) gets the one that predicts held-out views best
#: (:mod:`calibration.spline_weight`; Udacity 0.3, the real fisheye 0.011).
RIDGE_WEIGHT = 0.001
#: Weight of the rows that hold the field's value and gradient at the axis at 0.
CENTRE_WEIGHT = 100.0
CURVATURE_WEIGHT = 0.1
#: The field of view of a grid whose name gives none (degrees): the spline's domain before
#: stage 1 has found the core (where the field is 0 and the domain does not matter).
DEFAULT_FOV = 120.0
#: The least and the most control points per axis.
KNOT_RANGE = (4, 60)
#: The image's share that the grid spans beyond its edges (fov margin).
FOV_MARGIN = 1.1

_NAME = re.compile(r"^splined(?:-(\d+)x(\d+)(?:-fov([0-9.]+)x([0-9.]+))?"
                   r"(?:-curv([0-9.]+(?:e-?\d+)?))?)?$")


@dataclass(frozen=True)
class SplineGrid:
    """The control grid of a splined lens: ``nx × ny`` control points spanning
    ``|u_x| ≤ half_x``, ``|u_y| ≤ half_y`` of the stereographic plane (S1)."""

    nx: int
    ny: int
    half_x: float
    half_y: float

    @property
    def n_coefficients(self) -> int:
        return 2 * self.nx * self.ny

    @property
    def step(self) -> tuple[float, float]:
        return 2 * self.half_x / (self.nx - 3), 2 * self.half_y / (self.ny - 3)


def is_splined(lens) -> bool:
    """Whether ``lens`` names a splined lens (``"splined"``, ``"splined-NxM[-fovAxB]"``)."""
    return isinstance(lens, str) and _NAME.match(lens) is not None


def is_complete(lens: str) -> bool:
    """Whether a splined lens's name gives its grid and field of view."""
    m = _NAME.match(lens)
    return m is not None and m.group(3) is not None


@functools.lru_cache(maxsize=64)
def grid_of(lens: str) -> SplineGrid:
    """The :class:`SplineGrid` a splined lens's name gives (``"splined"``: 4 × 4 at
    :data:`DEFAULT_FOV`, a placeholder until :func:`knots_lens` sets the grid)."""
    m = _NAME.match(lens)
    if m is None:
        raise ValueError(f"{lens!r} is not a splined lens: write splined-NxM (e.g. splined-16x9)")
    nx, ny = (int(m.group(1)), int(m.group(2))) if m.group(1) else (4, 4)
    lo, hi = KNOT_RANGE
    if not (lo <= nx <= hi and lo <= ny <= hi):
        raise ValueError(f"spline knots {nx}x{ny}: each must be {lo} to {hi} control points")
    fx, fy = (float(m.group(3)), float(m.group(4))) if m.group(3) else (DEFAULT_FOV,) * 2
    if not (0 < fx < 360 and 0 < fy < 360):
        raise ValueError(f"{lens!r}: the fields of view must be 0 to 360 degrees")
    return SplineGrid(nx, ny, 2 * np.tan(np.radians(fx) / 4), 2 * np.tan(np.radians(fy) / 4))


def coefficient_names(lens: str) -> tuple[str, ...]:
    """Names of a splined lens's coefficients: ``sx_j_i`` then ``sy_j_i`` (row j, column i)."""
    g = grid_of(lens)
    return tuple(f"{c}_{j}_{i}" for c in ("sx", "sy") for j in range(g.ny) for i in range(g.nx))


def default_knots(image_size) -> tuple[int, int]:
    """The default grid of an image: one control point per ~80 px of its longer side, the
    other axis in proportion (16 × 9 for 1280 × 720), within :data:`KNOT_RANGE`."""
    w, h = (int(v) for v in image_size)
    nx = int(np.clip(round(max(w, h) / 80), 8, 30))
    ny = int(np.clip(round(nx * min(w, h) / max(w, h)), 6, 30))
    return (nx, ny) if w >= h else (ny, nx)


def parse_knots(text: str) -> tuple[int, int]:
    """``"NxM"`` as ``(N, M)`` control points, or a ValueError saying what to write."""
    m = re.fullmatch(r"\s*(\d{1,3})\s*[xX×]\s*(\d{1,3})\s*", str(text))
    lo, hi = KNOT_RANGE
    if m is None or not all(lo <= int(v) <= hi for v in m.groups()):
        raise ValueError(f"spline knots must be NxM with N, M from {lo} to {hi} (e.g. 16x9), "
                         f"got {str(text)[:40]!r}")
    return int(m.group(1)), int(m.group(2))


def knots_lens(lens: str, image_size) -> str:
    """``"splined-NxM"``: the grid a name gives, or the image's default for ``"splined"``."""
    m = _NAME.match(lens)
    if m is None:
        raise ValueError(f"{lens!r} is not a splined lens")
    if m.group(3) is not None:
        return lens
    nx, ny = (int(m.group(1)), int(m.group(2))) if m.group(1) else default_knots(image_size)
    name = f"splined-{nx}x{ny}"
    grid_of(name)  # the range check
    return name + (f"-curv{m.group(5)}" if m.group(5) else "")


def lens_for_image(lens: str, image_size, params) -> str:
    """The complete name of a splined lens whose grid spans the image (with
    :data:`FOV_MARGIN`) under the stereographic core ``params[:4]`` (fx, fy, cx, cy)."""
    if is_complete(lens):
        return lens
    m = _NAME.match(knots_lens(lens, image_size))
    w, h = image_size
    fx, fy, cx, cy = (float(v) for v in params[:4])
    half = (FOV_MARGIN * max(cx + 0.5, w - 0.5 - cx) / fx,
            FOV_MARGIN * max(cy + 0.5, h - 0.5 - cy) / fy)
    fov = [4 * np.degrees(np.arctan(hv / 2)) for hv in half]
    return (f"splined-{m.group(1)}x{m.group(2)}-fov{fov[0]:.1f}x{fov[1]:.1f}"
            + (f"-curv{m.group(5)}" if m.group(5) else ""))


def curvature_weight(lens: str) -> float:
    """λ₂ of a splined lens: the one its name gives (``…-curv0.03``), else
    :data:`CURVATURE_WEIGHT`."""
    m = _NAME.match(lens)
    if m is None:
        raise ValueError(f"{lens!r} is not a splined lens")
    return float(m.group(5)) if m.group(5) else CURVATURE_WEIGHT


def has_weight(lens: str) -> bool:
    """Whether a splined lens's name fixes its curvature weight (``…-curv0.03``): else
    :func:`calibration.calibrate.calibrate_camera` chooses it from the views
    (:mod:`calibration.spline_weight`)."""
    m = _NAME.match(lens)
    return m is not None and m.group(5) is not None


def with_weight(lens: str, weight: float) -> str:
    """The splined lens ``lens`` with curvature weight λ₂ = ``weight`` in its name."""
    m = _NAME.match(lens)
    if m is None or m.group(1) is None:
        raise ValueError(f"{lens!r} is not a splined lens with its grid (splined-NxM…)")
    base = lens[:m.start(5) - len("-curv")] if m.group(5) else lens
    return f"{base}-curv{float(weight):.4g}"


# --------------------------------------------------------------------------------------
# The projection (S1)–(S2) and its derivatives
# --------------------------------------------------------------------------------------


def _basis(s: np.ndarray):
    """Uniform cubic B-spline weights and their derivatives at ``s`` (shape S): two
    lists of 4 arrays."""
    t2 = s * s
    t3 = t2 * s
    m = 1.0 - s
    b = [m * m * m / 6.0, (3 * t3 - 6 * t2 + 4) / 6.0, (-3 * t3 + 3 * t2 + 3 * s + 1) / 6.0,
         t3 / 6.0]
    db = [-0.5 * m * m, 1.5 * t2 - 2 * s, -1.5 * t2 + s + 0.5, 0.5 * t2]
    return b, db


def _segments(u: np.ndarray, half: float, n: int):
    """Segment index (first control point) and position in it of coordinates ``u``."""
    h = 2 * half / (n - 3)
    t = (u + half) / h
    i = np.clip(np.floor(t), 0, n - 4).astype(np.intp)
    return i, t - i, h


def stereographic(x: np.ndarray, y: np.ndarray):
    """(S1) with its Jacobian: ``u_x, u_y, ∂u_x/∂x, ∂u_x/∂y (= ∂u_y/∂x), ∂u_y/∂y``."""
    w = np.sqrt(1.0 + x * x + y * y)
    s = 2.0 / (1.0 + w)
    q = 0.5 * s * s / w  # −ds/dx = q x
    return s * x, s * y, s - q * x * x, -q * x * y, s - q * y * y


def splined_into(x, y, dist, scratch, derivatives, d_dist, lens):
    """(S1)–(S2) on ideal normalized coordinates: the kernel of
    :func:`calibration.lenses.distortion_into` for a splined lens (same arguments and
    returns; ``d01`` and ``d10`` differ, the field's Jacobian is not symmetric).

    ``scratch`` is unused (the field's 16 weights per point do not fit its rows)."""
    g = grid_of(lens)
    c = np.asarray(dist, dtype=float)
    nc = g.nx * g.ny
    shape = x.shape
    ux, uy, s00, s01, s11 = stereographic(x, y)
    ix, sx, hx = _segments(ux.reshape(-1), g.half_x, g.nx)
    iy, sy, hy = _segments(uy.reshape(-1), g.half_y, g.ny)
    bx, dbx = _basis(sx)
    by, dby = _basis(sy)
    base = iy * g.nx + ix  # (P,)
    idx = np.stack([base + b * g.nx + a for b in range(4) for a in range(4)])  # (16, P)
    wts = np.stack([by[b] * bx[a] for b in range(4) for a in range(4)])
    cx_v, cy_v = c[:nc][idx], c[nc:][idx]
    xd = ux + (wts * cx_v).sum(axis=0).reshape(shape)
    yd = uy + (wts * cy_v).sum(axis=0).reshape(shape)
    if d_dist is not None:
        P = idx.shape[1]
        flat = d_dist.reshape(2, len(c), P)
        flat[:] = 0.0
        cols = np.broadcast_to(np.arange(P), idx.shape)
        flat[0, idx, cols] = wts
        flat[1, idx + nc, cols] = wts
    if not derivatives:
        return xd, yd
    wdx = np.stack([by[b] * dbx[a] for b in range(4) for a in range(4)]) / hx
    wdy = np.stack([dby[b] * bx[a] for b in range(4) for a in range(4)]) / hy
    fxx = 1.0 + (wdx * cx_v).sum(axis=0).reshape(shape)  # 1 + ∂Δx/∂u_x
    fxy = (wdy * cx_v).sum(axis=0).reshape(shape)
    fyx = (wdx * cy_v).sum(axis=0).reshape(shape)
    fyy = 1.0 + (wdy * cy_v).sum(axis=0).reshape(shape)
    return (xd, yd, fxx * s00 + fxy * s01, fxx * s01 + fxy * s11,
            fyx * s00 + fyy * s01, fyx * s01 + fyy * s11)


def undistortion_start(xd: np.ndarray, yd: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """Start of the Newton inversion, into ``x, y``: the inverse of (S1) without the field,
    ``(x, y) = 4 (x_d, y_d) / (4 − |·|²)`` (θ capped at 89°)."""
    r2 = np.minimum(xd * xd + yd * yd, 4.0 * np.tan(np.radians(89.0) / 2) ** 2)
    k = 4.0 / (4.0 - r2)
    np.multiply(xd, k, out=x)
    np.multiply(yd, k, out=y)


#: The widest distorted radius the stereographic core reaches: 2 tan(45°), a ray at 90°.
R_D_MAX = 2.0


# --------------------------------------------------------------------------------------
# The regularisation and the effective number of parameters
# --------------------------------------------------------------------------------------


def _centre_rows(g: SplineGrid) -> np.ndarray:
    """The field's value and its gradient × the knot spacing at ``u = 0`` as rows on one
    field's coefficients (3, Ny·Nx): held at 0, they leave the core's fx, fy, cx, cy the
    lens's pinhole at the axis (without them a constant or linear field trades with
    them)."""
    zero = np.zeros(1)
    ix, sx, hx = _segments(zero, g.half_x, g.nx)
    iy, sy, hy = _segments(zero, g.half_y, g.ny)
    bx, dbx = _basis(sx)
    by, dby = _basis(sy)
    rows = np.zeros((3, g.nx * g.ny))
    for b in range(4):
        for a in range(4):
            k = (iy[0] + b) * g.nx + ix[0] + a
            rows[0, k] = by[b][0] * bx[a][0]
            rows[1, k] = by[b][0] * dbx[a][0]  # ∂/∂u_x × hx
            rows[2, k] = dby[b][0] * bx[a][0]  # ∂/∂u_y × hy
    return rows


@functools.lru_cache(maxsize=16)
def _operator(lens: str) -> np.ndarray:
    """The regularisation's rows on one field's coefficients (Ny·Nx columns): the ridge
    λ₀ I, the axis's rows (:func:`_centre_rows`), then λ₂ × the second differences along x
    and along y."""
    g = grid_of(lens)
    n = g.nx * g.ny
    idx = np.arange(n).reshape(g.ny, g.nx)
    curvature = curvature_weight(lens)
    rows = [RIDGE_WEIGHT * np.eye(n), CENTRE_WEIGHT * _centre_rows(g)]
    for a, b, c in ((idx[:, :-2], idx[:, 1:-1], idx[:, 2:]),
                    (idx[:-2], idx[1:-1], idx[2:])):
        D = np.zeros((a.size, n))
        k = np.arange(a.size)
        D[k, a.ravel()] = 1.0
        D[k, b.ravel()] = -2.0
        D[k, c.ravel()] = 1.0
        rows.append(curvature * D)
    return np.vstack(rows)


def regularization_rows(params: np.ndarray, lens: str):
    """The regularisation's residuals (pixels) and their Jacobian on all intrinsics.

    ``ρ = [fx L C_x; fy L C_y]`` with L of :func:`_operator`.

    Parameters
    ----------
    params : array, shape (5 + 2 Nx Ny,)
        Ordered as :func:`calibration.camera.intrinsic_names` of the lens.

    Returns
    -------
    r : array, shape (K,)
    J : array, shape (K, 5 + 2 Nx Ny)
    """
    L = _operator(lens)
    nc = L.shape[1]
    p = np.asarray(params, dtype=float)
    cx, cy = p[5:5 + nc], p[5 + nc:]
    lx, ly = L @ cx, L @ cy
    k = len(lx)
    J = np.zeros((2 * k, len(p)))
    J[:k, 0] = lx
    J[k:, 1] = ly
    J[:k, 5:5 + nc] = p[0] * L
    J[k:, 5 + nc:] = p[1] * L
    return np.concatenate([p[0] * lx, p[1] * ly]), J


def prior_blocks(params: np.ndarray, lens: str, free: np.ndarray):
    """The regularisation's share of the normal equations on the free intrinsics:
    ``(½ |ρ|², JᵀJ (m, m), Jᵀρ (m,))``; zeros for a lens that is not splined."""
    free = np.asarray(free, bool)
    m = int(free.sum())
    if not is_splined(lens):
        return 0.0, np.zeros((m, m)), np.zeros(m)
    # JᵀJ and Jᵀρ of regularization_rows in closed form (its rows are linear in C, with
    # the focal length as a factor): the hot path of a splined solve's every step
    LtL = _gram(lens)
    p = np.asarray(params, dtype=float)
    nc = LtL.shape[0]
    n = len(p)
    A = np.zeros((n, n))
    g = np.zeros(n)
    cost = 0.0
    for k, sl in ((0, slice(5, 5 + nc)), (1, slice(5 + nc, 5 + 2 * nc))):
        f, c = p[k], p[sl]
        Gc = LtL @ c
        q = float(c @ Gc)  # |L c|²
        cost += 0.5 * f * f * q
        A[k, k] = q
        A[k, sl] = A[sl, k] = f * Gc  # ∂ρ/∂f = L c, ∂ρ/∂C = f L: (L c)ᵀ f L
        A[sl, sl] = f * f * LtL
        g[k] = f * q
        g[sl] = f * f * Gc
    return cost, A[np.ix_(free, free)], g[free]


@functools.lru_cache(maxsize=16)
def _gram(lens: str) -> np.ndarray:
    """``LᵀL`` of :func:`_operator`."""
    L = _operator(lens)
    return L.T @ L


def effective_parameters(n_total: int, cov_unit: np.ndarray, prior_normal: np.ndarray
                         ) -> float:
    """The parameters the data determine: the trace of the hat matrix,
    ``n − tr((JᵀJ + Λ)⁻¹ Λ)``, Λ the regularisation's normal matrix on the free intrinsics
    and ``cov_unit`` that block of ``(JᵀJ + Λ)⁻¹`` (the poses' are not regularised)."""
    return float(n_total - np.trace(cov_unit @ prior_normal))


__all__ = [
    "R_D_MAX",
    "SplineGrid",
    "coefficient_names",
    "curvature_weight",
    "default_knots",
    "effective_parameters",
    "grid_of",
    "has_weight",
    "is_complete",
    "is_splined",
    "knots_lens",
    "lens_for_image",
    "parse_knots",
    "prior_blocks",
    "regularization_rows",
    "splined_into",
    "stereographic",
    "undistortion_start",
    "with_weight",
]
