"""Lens distortion on normalized coordinates: one kernel per lens model, its inverse, and
the region where each lens can be inverted.

The models (:data:`calibration.camera.LENSES`, coefficients in OpenCV's order,
:data:`calibration.camera.LENS_DISTORTION_NAMES`):

- ``"k1k2p1p2"`` (Mao, Zou & Zhu's eq. (5), Bouguet's and OpenCV's order):
  ``x_d = x (1 + k1 r² + k2 r⁴) + 2 p1 x y + p2 (r² + 2 x²)``,
  ``y_d = y (1 + k1 r² + k2 r⁴) + p1 (r² + 2 y²) + 2 p2 x y``;
- ``"k1k2p1p2k3"`` adds k3 r⁶ to the radial factor; ``"rational"`` divides it by
  ``1 + k4 r² + k5 r⁴ + k6 r⁶``;
- ``"fisheye"``: Kannala–Brandt as ``cv2.fisheye``, θ = atan r,
  ``θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)``, ``(x_d, y_d) = (θ_d / r) (x, y)``.

Each lens's distortion and its derivatives are written once, in the kernel that
:func:`distortion_into` chooses by the lens (in place, on the caller's scratch rows);
:func:`distort`, :func:`undistort_into`, :func:`calibration.camera.projection_rows`, the
stereo triangulation and the renderer all call it.
"""

from __future__ import annotations

import functools

import numpy as np

from . import splined

# --------------------------------------------------------------------------------------
# Distortion on normalized coordinates: one kernel per lens model
# --------------------------------------------------------------------------------------

#: Scratch rows that :func:`distortion_into` needs (the most any lens's kernel uses).
DISTORT_SCRATCH = 10
#: Scratch rows that :func:`undistort_into` needs.
UNDISTORT_SCRATCH = DISTORT_SCRATCH + 4


def rational_denominator_into(r2: np.ndarray, dist, out: np.ndarray) -> np.ndarray:
    """The rational lens's denominator ``1 + k4 r² + k5 r⁴ + k6 r⁶``, into ``out`` (shape S).

    Parameters
    ----------
    r2 : array, shape S
        Squared radius of ideal normalized coordinates.
    dist : sequence of 8 float
        ``(k1, k2, p1, p2, k3, k4, k5, k6)``.
    out : array, shape S

    Returns
    -------
    out
    """
    k4, k5, k6 = (float(v) for v in dist[5:8])
    np.multiply(r2, k6, out=out)
    out += k5
    out *= r2
    out += k4
    out *= r2
    out += 1.0
    return out


def _brown_into(x, y, dist, scratch, derivatives, d_dist):
    """Eq. (5) and OpenCV's extensions (k3; the rational k4–k6): see :func:`distortion_into`.

    One kernel for the three pinhole lenses: the 4-coefficient model runs exactly eq. (5),
    k3 adds r⁶ to the numerator, the rational model divides by its denominator.

    It is long because it is the hot path of every projection, written as one in-place
    numpy operation per line into the caller's scratch rows (no temporaries); splitting the
    value from its derivatives would recompute the shared terms (r², the radial factor and
    its denominator) in a second pass.
    """
    n = len(dist)
    k1, k2, p1, p2 = (float(v) for v in dist[:4])
    k3 = float(dist[4]) if n > 4 else 0.0
    rational = n > 5
    x2, y2, xy, r2, ra, tmp, xd, yd, inv_den, dden = scratch[:DISTORT_SCRATCH]
    np.multiply(x, x, out=x2)
    np.multiply(y, y, out=y2)
    np.multiply(x, y, out=xy)
    np.add(x2, y2, out=r2)
    # a = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶) (Horner, in ra)
    if n > 4:
        np.multiply(r2, k3, out=ra)
        ra += k2
        ra *= r2
    else:
        np.multiply(r2, k2, out=ra)
    ra += k1
    ra *= r2
    ra += 1.0
    if rational:
        k4, k5, k6 = (float(v) for v in dist[5:8])
        rational_denominator_into(r2, dist, inv_den)
        np.divide(1.0, inv_den, out=inv_den)
        ra *= inv_den
    if d_dist is not None:
        # ∂/∂k1, k2, k3 = (x, y) r^(2j) / D; ∂/∂k4, k5, k6 = −(x, y) a r^(2j) / D
        for out_k, c in ((d_dist[0], x), (d_dist[1], y)):
            np.multiply(c, r2, out=out_k[0])
            if rational:
                out_k[0] *= inv_den
            np.multiply(out_k[0], r2, out=out_k[1])
            if n > 4:
                np.multiply(out_k[1], r2, out=out_k[4])
            if rational:
                for j, src in ((5, 0), (6, 1), (7, 4)):
                    np.multiply(out_k[src], ra, out=out_k[j])
                    np.negative(out_k[j], out=out_k[j])
        dx_k, dy_k = d_dist[0], d_dist[1]
        np.multiply(xy, 2.0, out=dx_k[2])
        np.multiply(x2, 2.0, out=dx_k[3])
        dx_k[3] += r2
        np.multiply(y2, 2.0, out=dy_k[2])
        dy_k[2] += r2
        np.copyto(dy_k[3], dx_k[2])
    if derivatives and rational:
        # a · 2 D' with D' = dD/d(r²) = k4 + 2 k5 r² + 3 k6 r⁴, before ra gains the tangential
        np.multiply(r2, 6.0 * k6, out=dden)
        dden += 4.0 * k5
        dden *= r2
        dden += 2.0 * k4
        dden *= ra
    # ra = a + 2 p1 y + 2 p2 x, so that eq. (5) reads x_d = x ra + p2 r², y_d = y ra + p1 r²
    np.multiply(y, 2.0 * p1, out=tmp)
    ra += tmp
    np.multiply(x, 2.0 * p2, out=tmp)
    ra += tmp
    np.multiply(x, ra, out=xd)
    np.multiply(r2, p2, out=tmp)
    xd += tmp
    np.multiply(y, ra, out=yd)
    np.multiply(r2, p1, out=tmp)
    yd += tmp
    if not derivatives:
        return xd, yd
    # ∂a/∂x = x dr, ∂a/∂y = y dr with dr = 2 da/d(r²) = (2 N' − a 2 D') / D (in r²'s row),
    # N' = k1 + 2 k2 r² + 3 k3 r⁴; each derivative overwrites the term it is the last to read.
    dr = r2
    if n > 4:
        np.multiply(r2, r2, out=tmp)
        tmp *= 6.0 * k3
    dr *= 4.0 * k2
    dr += 2.0 * k1
    if n > 4:
        dr += tmp
    if rational:
        dr -= dden
        dr *= inv_den
    d00 = x2  # a + x² dr + 2 p1 y + 6 p2 x
    d00 *= dr
    d00 += ra
    np.multiply(x, 4.0 * p2, out=tmp)
    d00 += tmp
    d11 = y2  # a + y² dr + 6 p1 y + 2 p2 x
    d11 *= dr
    d11 += ra
    np.multiply(y, 4.0 * p1, out=tmp)
    d11 += tmp
    d01 = xy  # x y dr + 2 p1 x + 2 p2 y, also ∂y_d/∂x
    d01 *= dr
    np.multiply(x, 2.0 * p1, out=tmp)
    d01 += tmp
    np.multiply(y, 2.0 * p2, out=tmp)
    d01 += tmp
    return xd, yd, d00, d01, d01, d11


def _fisheye_into(x, y, dist, scratch, derivatives, d_dist):
    """Kannala–Brandt, as ``cv2.fisheye``: see :func:`distortion_into`.

    θ = atan(r), θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸), (x_d, y_d) = (θ_d / r) (x, y).
    """
    k1, k2, k3, k4 = (float(v) for v in dist)
    x2, y2, xy, r, th, th2, poly, s, xd, yd = scratch[:DISTORT_SCRATCH]
    np.multiply(x, x, out=x2)
    np.multiply(y, y, out=y2)
    np.multiply(x, y, out=xy)
    np.add(x2, y2, out=r)
    np.sqrt(r, out=r)
    # r = 0 (the axis) as r = 1e-100: θ_d / r → 1 and every derivative stays finite
    np.maximum(r, 1e-100, out=r)
    np.arctan(r, out=th)
    np.multiply(th, th, out=th2)
    np.multiply(th2, k4, out=poly)  # θ_d / θ, Horner in θ²
    for k in (k3, k2, k1):
        poly += k
        poly *= th2
    poly += 1.0
    np.multiply(th, poly, out=s)  # θ_d
    s /= r  # s = θ_d / r
    np.multiply(x, s, out=xd)
    np.multiply(y, s, out=yd)
    if d_dist is not None:
        # ∂(x_d, y_d)/∂k_i = (x, y) θ^(2i+1) / r
        for out_k, c in ((d_dist[0], x), (d_dist[1], y)):
            np.multiply(c, th, out=out_k[0])
            out_k[0] /= r
            out_k[0] *= th2
            for i in range(1, 4):
                np.multiply(out_k[i - 1], th2, out=out_k[i])
    if not derivatives:
        return xd, yd
    # ∂x_d/∂x = s + x² q, ∂x_d/∂y = x y q, q = s'(r) / r = (θ_d'(θ) / (1 + r²) − s) / r²;
    # the cancellation near the axis costs ε x² / r² ≤ ε in x² q
    dpoly = poly
    np.multiply(th2, 9.0 * k4, out=dpoly)  # θ_d'(θ) = 1 + 3 k1 θ² + … + 9 k4 θ⁸
    for k in (7.0 * k3, 5.0 * k2, 3.0 * k1):
        dpoly += k
        dpoly *= th2
    dpoly += 1.0
    r2 = th2  # θ² is not needed any more
    np.multiply(r, r, out=r2)
    np.add(r2, 1.0, out=th)
    dpoly /= th
    dpoly -= s
    dpoly /= r2
    q = dpoly
    d00 = x2
    d00 *= q
    d00 += s
    d11 = y2
    d11 *= q
    d11 += s
    d01 = xy
    d01 *= q
    return xd, yd, d00, d01, d01, d11


_KERNELS = {"k1k2p1p2": _brown_into, "k1k2p1p2k3": _brown_into, "rational": _brown_into,
            "fisheye": _fisheye_into}


def distortion_into(x: np.ndarray, y: np.ndarray, dist, scratch, derivatives: bool = False,
                    d_dist=None, lens: str = "k1k2p1p2") -> tuple[np.ndarray, ...]:
    """The lens's distortion and its derivatives on ideal normalized coordinates, in place.

    The one implementation of each lens model (:data:`calibration.camera.LENSES`): eq. (5)
    with OpenCV's k3 and rational extensions (one kernel), or Kannala–Brandt's fisheye.
    :func:`distort`, :func:`calibration.camera.projection_rows`, :func:`undistort_into`, the
    stereo triangulation and the renderer all call it, so that a coefficient is added here
    (and in :data:`calibration.camera.LENS_DISTORTION_NAMES`) only.  Every operation writes
    into the caller's scratch rows (no temporaries), so that loops over a few thousand
    points stay in the cache.

    Parameters
    ----------
    x, y : array, shape S
        Ideal normalized coordinates ``(X/Z, Y/Z)``; S has at least one dimension.
    dist : sequence of float
        The lens's coefficients in OpenCV's order
        (:data:`calibration.camera.LENS_DISTORTION_NAMES`).
    scratch : array, shape (DISTORT_SCRATCH,) + S, or a sequence of as many arrays of shape S
        Overwritten; it holds the results.
    derivatives : bool
        Also compute ``∂(x_d, y_d)/∂(x, y)``.
    d_dist : array, shape (2, n_dist) + S, optional
        Receives ``∂(x_d, y_d)/∂dist`` (``d_dist[i][k]``: output i, coefficient k).
    lens : str
        One of :data:`calibration.camera.LENSES`.

    Returns
    -------
    xd, yd : array, shape S
        Distorted normalized coordinates (rows of ``scratch``, the caller's to overwrite).
    d00, d01, d10, d11 : array, shape S
        Only with ``derivatives=True``: ``∂x_d/∂x, ∂x_d/∂y, ∂y_d/∂x, ∂y_d/∂y`` (rows of
        ``scratch``).  ``d01`` and ``d10`` are the same array (every lens's Jacobian is
        symmetric); do not write into them.
    """
    kernel = _KERNELS.get(lens)
    if kernel is None:  # a splined lens's name carries its grid (calibration.splined)
        return splined.splined_into(x, y, dist, scratch, derivatives, d_dist, lens)
    return kernel(x, y, dist, scratch, derivatives, d_dist)


def distort(xy: np.ndarray, dist: np.ndarray, jacobian: bool = False,
            lens: str = "k1k2p1p2"):
    """Apply the lens's distortion (:func:`distortion_into`) to ideal normalized coordinates.

    Parameters
    ----------
    xy : array, shape (..., 2)
        Ideal normalized coordinates ``(X/Z, Y/Z)``.
    dist : array, shape (n_dist,)
        The lens's coefficients, OpenCV's order (:data:`calibration.camera.LENS_DISTORTION_NAMES`).
    jacobian : bool
        Also return the derivatives.
    lens : str
        One of :data:`calibration.camera.LENSES`.

    Returns
    -------
    xy_d : array, shape (..., 2)
        Distorted normalized coordinates.
    d_xy : array, shape (..., 2, 2)
        ``∂xy_d/∂xy`` (only with ``jacobian=True``).
    d_dist : array, shape (..., 2, n_dist)
        ``∂xy_d/∂dist`` (only with ``jacobian=True``).
    """
    xy = np.asarray(xy, dtype=float)
    shape = xy.shape[:-1]
    flat = xy.reshape(-1, 2)
    n = flat.shape[0]
    scratch = np.empty((DISTORT_SCRATCH, n))
    d_dist = np.empty((2, len(dist), n)) if jacobian else None
    rows = distortion_into(flat[:, 0], flat[:, 1], dist, scratch, jacobian, d_dist, lens)
    out = np.stack(rows[:2], axis=-1).reshape(shape + (2,))
    if not jacobian:
        return out
    d_xy = np.stack(rows[2:], axis=-1).reshape(shape + (2, 2))
    return out, d_xy, np.moveaxis(d_dist, -1, 0).reshape(shape + d_dist.shape[:2])


def undistort_into(xd: np.ndarray, yd: np.ndarray, dist, x: np.ndarray, y: np.ndarray,
                   scratch, iterations: int, tol: float | None = None,
                   lens: str = "k1k2p1p2") -> float:
    """Invert the lens's distortion by Newton's method, in place, from the point in ``x, y``.

    Steps longer than 0.5 (normalized) are shortened to 0.5 so that they do not leave the
    region where the polynomial is monotonic (for the fisheye, 0.5 × max(1, r): near 90°
    off-axis r = tan θ runs to tens); a near-singular Jacobian (|det| < 1e-12) is replaced
    by 1e-12.

    Parameters
    ----------
    xd, yd : array, shape S
        Distorted normalized coordinates.
    dist : sequence of float
        The lens's coefficients (:data:`calibration.camera.LENS_DISTORTION_NAMES`).
    x, y : array, shape S
        In: the starting point (:func:`undistortion_start_into`); out: ideal normalized
        coordinates.
    scratch : array, shape (UNDISTORT_SCRATCH,) + S
        Overwritten.
    iterations : int
        Newton steps at most.
    tol : float, optional
        Stop when ``max |distort(x, y) − (xd, yd)|`` is below it (checked before each step).
    lens : str
        One of :data:`calibration.camera.LENSES`.

    Returns
    -------
    residual : float
        That maximum at the last check (``nan`` without ``tol``): below ``tol`` if converged.
    """
    det, dx, dy, tmp = scratch[DISTORT_SCRATCH:UNDISTORT_SCRATCH]
    residual = float("nan")
    for _ in range(iterations):
        ex, ey, d00, d01, d10, d11 = distortion_into(x, y, dist, scratch[:DISTORT_SCRATCH],
                                                     derivatives=True, lens=lens)
        ex -= xd
        ey -= yd
        if tol is not None:
            residual = max(float(np.max(np.abs(ex), initial=0.0)),
                           float(np.max(np.abs(ey), initial=0.0)))
            if residual < tol:
                break
        np.multiply(d00, d11, out=det)
        np.multiply(d01, d10, out=tmp)
        det -= tmp
        np.abs(det, out=tmp)
        if not tmp.min(initial=np.inf) >= 1e-12:
            det[tmp < 1e-12] = 1e-12
        np.multiply(d11, ex, out=dx)
        np.multiply(d01, ey, out=tmp)
        dx -= tmp
        dx /= det
        np.multiply(d00, ey, out=dy)
        np.multiply(d10, ex, out=tmp)
        dy -= tmp
        dy /= det
        n2 = det
        np.multiply(dx, dx, out=n2)
        np.multiply(dy, dy, out=tmp)
        n2 += tmp
        if lens == "fisheye" or lens not in _KERNELS:
            np.hypot(x, y, out=tmp)
            np.maximum(tmp, 1.0, out=tmp)
            n2 /= tmp
            n2 /= tmp
        if (n2 > 0.25).any():
            scale = np.minimum(1.0, 0.5 / np.maximum(np.sqrt(n2), 1e-300))
            dx *= scale
            dy *= scale
        x -= dx
        y -= dy
    return residual


def undistortion_start_into(xd: np.ndarray, yd: np.ndarray, x: np.ndarray, y: np.ndarray,
                            lens: str = "k1k2p1p2") -> None:
    """Starting point of :func:`undistort_into`, written into ``x, y`` (shape S).

    The distorted point itself for the pinhole lenses; for the fisheye the equidistant
    ideal (θ = r_d, so r = tan r_d), with r_d capped at 1.55 rad so that points beyond
    89° start at a finite r.
    """
    if lens not in _KERNELS:
        splined.undistortion_start(xd, yd, x, y)
        return
    if lens != "fisheye":
        np.copyto(x, xd)
        np.copyto(y, yd)
        return
    np.hypot(xd, yd, out=x)
    np.clip(x, 1e-100, 1.55, out=y)
    np.tan(y, out=x)
    x /= y  # tan(r_d) / r_d
    np.multiply(yd, x, out=y)
    x *= xd


def undistort_normalized_points(
    xy_d: np.ndarray, dist: np.ndarray, iterations: int = 30, tol: float = 1e-14,
    lens: str = "k1k2p1p2",
) -> np.ndarray:
    """Invert :func:`distort` by Newton's method (:func:`undistort_into`), vectorized.

    Parameters
    ----------
    xy_d : array, shape (..., 2)
        Distorted normalized coordinates.
    dist : array, shape (n_dist,)
        The lens's coefficients (:data:`calibration.camera.LENS_DISTORTION_NAMES`).
    lens : str
        One of :data:`calibration.camera.LENSES`.

    Returns
    -------
    xy : array, shape (..., 2)
        Ideal normalized coordinates with ``distort(xy) == xy_d`` to ``tol``.
    """
    xy_d = np.asarray(xy_d, dtype=float)
    if lens != "fisheye" and lens in _KERNELS and not np.any(dist):
        return xy_d.copy()
    rows = np.ascontiguousarray(np.moveaxis(xy_d.reshape(-1, 2), -1, 0))  # (2, n)
    xy = np.empty_like(rows)
    undistortion_start_into(rows[0], rows[1], xy[0], xy[1], lens)
    scratch = np.empty((UNDISTORT_SCRATCH, rows.shape[1]))
    undistort_into(rows[0], rows[1], dist, xy[0], xy[1], scratch, iterations, tol, lens)
    return xy.T.reshape(xy_d.shape)


# --------------------------------------------------------------------------------------
# Where a lens can be inverted
# --------------------------------------------------------------------------------------

#: The fisheye's widest angle off the axis (rad): ideal coordinates X/Z reach 90° only at
#: infinity.
FISHEYE_MAX_THETA = 0.5 * np.pi


#: Squared ideal radii beyond this are no limit: a normalized radius of 10⁶ (89.99994° off
#: the axis) is where the triangulation clips anyway; roots beyond come of leading
#: coefficients that cancel to rounding.
_S_BEYOND = 1e12


def _first_positive_root(coefficients) -> float:
    """The smallest positive real root below :data:`_S_BEYOND` of a polynomial
    (coefficients lowest degree first), ``inf`` when it has none."""
    c = np.asarray(coefficients, dtype=float)
    scale = np.abs(c).max(initial=0.0)
    c = np.trim_zeros(np.where(np.abs(c) <= 1e-14 * scale, 0.0, c), "b")
    if len(c) < 2:
        return np.inf
    with np.errstate(all="ignore"):
        roots = np.polynomial.polynomial.polyroots(c)
    real = roots.real[np.isfinite(roots) & (np.abs(roots.imag) <= 1e-9 * np.abs(roots))
                      & (roots.real > 0) & (roots.real < _S_BEYOND)]
    return float(real.min()) if real.size else np.inf


def lens_limits(dist, lens: str = "k1k2p1p2") -> tuple[float, float]:
    """The lens's valid region: ``(r_max, r_d_max)``, the ideal and the distorted radius up
    to which the radial map ``r ↦ r_d`` increases from 0 (so that each distorted radius
    below ``r_d_max`` has one ideal radius below ``r_max``; beyond, the undistortion has no
    answer or a wrong one, on another branch of the polynomial).

    - Pinhole lenses (``r_d = r N(s) / D(s)``, ``s = r²``, N the radial numerator, D the
      rational denominator or 1): ``s`` stops at the first positive root of
      ``dr_d/dr · D² = (N + 2 s N') D − 2 s N D'`` (the map folds back) or of ``D`` (the
      rational model's pole), whichever comes first.
    - Fisheye (``r = tan θ``, ``r_d = θ_d``): θ stops at the first positive root of
      ``θ_d'(θ) = 1 + 3 k1 θ² + 5 k2 θ⁴ + 7 k3 θ⁶ + 9 k4 θ⁸``, and at
      :data:`FISHEYE_MAX_THETA` (90°) at most.

    The tangential terms (p1, p2) are left out: they shift the region's edge by their own
    size, a fraction of a pixel for a calibrated lens.

    Parameters
    ----------
    dist : sequence of float
        The lens's coefficients (:data:`calibration.camera.LENS_DISTORTION_NAMES`).
    lens : str
        One of :data:`calibration.camera.LENSES`.

    Returns
    -------
    r_max, r_d_max : float
        Normalized radii; ``inf`` for a lens invertible everywhere (r_d_max also at a pole,
        where r_d grows without bound).
    """
    return _lens_limits(tuple(float(v) for v in dist), lens)


@functools.lru_cache(maxsize=64)
def _lens_limits(d: tuple, lens: str) -> tuple[float, float]:
    """:func:`lens_limits` of the coefficients as a tuple: cached, since a lens's region is
    asked for at every call of the triangulation (a polynomial's roots, ~1 ms)."""
    if lens not in _KERNELS:  # splined: the stereographic core reaches 90° at r_d = 2
        return np.inf, splined.R_D_MAX
    if lens == "fisheye":
        k = d[:4]
        t_stop = _first_positive_root([1.0, 3 * k[0], 5 * k[1], 7 * k[2], 9 * k[3]])
        theta = min(np.sqrt(t_stop), FISHEYE_MAX_THETA)
        t = theta * theta
        theta_d = theta * (1 + t * (k[0] + t * (k[1] + t * (k[2] + t * k[3]))))
        return (np.inf if theta >= FISHEYE_MAX_THETA else float(np.tan(theta)),
                float(theta_d))
    P = np.polynomial.Polynomial
    k3 = d[4] if len(d) > 4 else 0.0
    N = P([1.0, d[0], d[1], k3])
    D = P([1.0, *d[5:8]]) if lens == "rational" else P([1.0])
    s = P([0.0, 1.0])
    slope = (N + 2 * s * N.deriv()) * D - 2 * s * N * D.deriv()
    s_fold = _first_positive_root(slope.coef)
    s_pole = _first_positive_root(D.coef)
    s_max = min(s_fold, s_pole)
    if not np.isfinite(s_max):
        return np.inf, np.inf
    r_max = float(np.sqrt(s_max))
    if s_pole <= s_fold:
        return r_max, np.inf
    with np.errstate(all="ignore"):
        r_d_max = float(r_max * N(s_max) / D(s_max))
    return r_max, r_d_max if np.isfinite(r_d_max) else np.inf


def undistortable(xd, yd, dist, lens: str = "k1k2p1p2") -> np.ndarray:
    """Which distorted normalized points lie inside the lens's valid region
    (:func:`lens_limits`): their distorted radius is below ``r_d_max``.

    Parameters
    ----------
    xd, yd : array, shape S
        Distorted normalized coordinates (pixels minus the principal point, over the focal
        lengths).
    dist, lens
        As :func:`lens_limits`.

    Returns
    -------
    array of bool, shape S
        False for a point with no ideal point inside the region (the rational model's pole
        region, where the radial map folds back, a fisheye angle beyond θ_d's increase or
        90°), and for a non-finite one.
    """
    _, r_d_max = lens_limits(dist, lens)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.hypot(xd, yd) < r_d_max


__all__ = [
    "FISHEYE_MAX_THETA",
    "lens_limits",
    "undistortable",
    "DISTORT_SCRATCH",
    "UNDISTORT_SCRATCH",
    "distort",
    "distortion_into",
    "rational_denominator_into",
    "undistort_into",
    "undistort_normalized_points",
    "undistortion_start_into",
]
