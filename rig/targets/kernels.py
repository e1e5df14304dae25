"""The detector's per-corner loops, compiled (numba): the grid's growth and the saddle fits.

A chessboard has tens to hundreds of corners and each needs a short loop of its own (a
Gauss–Newton run over 128 window samples, a prediction from up to 28 grid neighbours, a
nearest-candidate search).  Written as numpy over all corners at once, each step is a few
dozen array operations on arrays of a few hundred elements, and the operations' overhead,
not the arithmetic, was most of a frame's time (``tests/bench/bench_detect_wide.py``).
Here each loop runs per corner in compiled code; the mathematics is that of the numpy
functions they serve, which document it:

- :func:`grow` is :func:`rig.targets.grid.grow_grid`'s growth (predictions as
  :func:`rig.targets.grid._predictions`, the same means in the same order; the nearest
  candidates by a sweep over the candidates sorted by u instead of a k-d tree).
- :func:`symmetry_fit` is :func:`rig.targets.saddles.symmetric_corners`' Gauss–Newton run.
- :func:`curvature_sums` are :func:`rig.targets.saddles.curvature_bias`' normal equations.

Samples are bilinear with the border replicated, as :func:`rig.targets.sampling.
bilinear_samples` (which the compiled loops cannot call), but at the exact position
(``cv2.remap`` rounds it to 1/32 px).

Compiled on first use and cached on disk (``cache=True``, in ``__pycache__``): the first
detection in a fresh install compiles them (16.6 s CPU measured on a loaded 2-core machine),
later processes load the cache (0.3 s CPU).  Inside, no numpy sort, partition or argsort:
those cost most of the compile time and are done by the numpy callers.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["curvature_sums", "grow", "predictions", "symmetry_fit"]

_JIT = dict(cache=True, nogil=True)


# ---------------------------------------------------------------------------------------
# Sampling


@numba.njit(**_JIT)
def _cell(h, w, x, y):
    """The four pixels around ``(x, y)`` in an (h, w) image, border replicated, and the
    bilinear weights' fractions: ``(x0, x1, y0, y1, ax, ay)``."""
    fx, fy = math.floor(x), math.floor(y)
    x0 = min(max(int(fx), 0), w - 1)
    x1 = min(max(int(fx) + 1, 0), w - 1)
    y0 = min(max(int(fy), 0), h - 1)
    y1 = min(max(int(fy) + 1, 0), h - 1)
    return x0, x1, y0, y1, x - fx, y - fy


@numba.njit(**_JIT)
def _bilinear3(planes, x, y):
    """Bilinear samples of the three channels of ``planes`` (h, w, 3) at ``(x, y)``."""
    x0, x1, y0, y1, ax, ay = _cell(planes.shape[0], planes.shape[1], x, y)
    w00, w01 = (1.0 - ax) * (1.0 - ay), ax * (1.0 - ay)
    w10, w11 = (1.0 - ax) * ay, ax * ay
    a = planes[y0, x0]
    b = planes[y0, x1]
    c = planes[y1, x0]
    d = planes[y1, x1]
    return (a[0] * w00 + b[0] * w01 + c[0] * w10 + d[0] * w11,
            a[1] * w00 + b[1] * w01 + c[1] * w10 + d[1] * w11,
            a[2] * w00 + b[2] * w01 + c[2] * w10 + d[2] * w11)


# ---------------------------------------------------------------------------------------
# Saddle refinement


@numba.njit(**_JIT)
def symmetry_fit(planes, uv0, radius, disc, iterations):
    """Centres of point symmetry by Gauss–Newton (:func:`rig.targets.saddles.
    symmetric_corners`, which documents it).

    Parameters
    ----------
    planes : array, shape (h, w, 3), float32
        ``I, ∂I/∂x, ∂I/∂y`` of the windows' box.
    uv0 : array, shape (N, 2)
        Starting pixels in the box.
    radius : array, shape (N,)
    disc : array, shape (K, 2)
        Offsets of the unit half disc.
    iterations : int

    Returns
    -------
    uv, last_step, asymmetry, contrast : arrays, shapes (N, 2), (N,), (N,), (N,)
    """
    n, k = uv0.shape[0], disc.shape[0]
    uv = uv0.copy()
    last = np.full(n, np.inf)
    asym = np.empty(n)
    contrast = np.empty(n)
    for i in range(n):
        cx, cy, r = uv[i, 0], uv[i, 1], radius[i]
        for _ in range(iterations):
            axx = axy = ayy = bx = by = 0.0
            for q in range(k):
                px, py = disc[q, 0] * r, disc[q, 1] * r
                ia, xa, ya = _bilinear3(planes, cx + px, cy + py)
                ib, xb, yb = _bilinear3(planes, cx - px, cy - py)
                res, jx, jy = ia - ib, xa - xb, ya - yb
                axx += jx * jx
                axy += jx * jy
                ayy += jy * jy
                bx += jx * res
                by += jy * res
            det = max(axx * ayy - axy * axy, 1e-9)
            sx = -(ayy * bx - axy * by) / det
            sy = -(axx * by - axy * bx) / det
            step = math.sqrt(sx * sx + sy * sy)
            last[i] = step
            # A step longer than a quarter window is a jump, not a refinement: clamp it.
            scale = min(1.0, 0.25 * r / max(step, 1e-12))
            cx += sx * scale
            cy += sy * scale
            if step < 1e-3:
                break
        uv[i, 0], uv[i, 1] = cx, cy
        s = ss = d2 = 0.0
        for q in range(k):
            px, py = disc[q, 0] * r, disc[q, 1] * r
            a = _bilinear3(planes, cx + px, cy + py)[0]
            b = _bilinear3(planes, cx - px, cy - py)[0]
            s += a + b
            ss += a * a + b * b
            d2 += (a - b) * (a - b)
        mean = s / (2 * k)
        contrast[i] = math.sqrt(max(ss / (2 * k) - mean * mean, 0.0))
        asym[i] = math.sqrt(d2 / k) / max(contrast[i], 1e-9)
    return uv, last, asym, contrast


@numba.njit(**_JIT)
def curvature_sums(planes, uv, radius, form, disc):
    """The normal equations of :func:`rig.targets.saddles.curvature_bias`, solved.

    ``form`` (M, 2, 3): per image axis the coefficients of ``h(p)`` on ``(p₀², p₀ p₁,
    p₁²)``; ``planes`` as :func:`symmetry_fit`'s (the gradients are channels 1 and 2).
    Returns ``d`` (M, 2), NaN where the normal equations are singular.
    """
    m, k = uv.shape[0], disc.shape[0]
    d = np.empty((m, 2))
    for i in range(m):
        cx, cy, r = uv[i, 0], uv[i, 1], radius[i]
        n00 = 1e-9
        n01 = 0.0
        n11 = 1e-9
        b0 = b1 = 0.0
        for q in range(k):
            px, py = disc[q, 0] * r, disc[q, 1] * r
            _, xa, ya = _bilinear3(planes, cx + px, cy + py)
            _, xb, yb = _bilinear3(planes, cx - px, cy - py)
            j0, j1 = xa - xb, ya - yb
            p00, p01, p11 = px * px, px * py, py * py
            h0 = form[i, 0, 0] * p00 + form[i, 0, 1] * p01 + form[i, 0, 2] * p11
            h1 = form[i, 1, 0] * p00 + form[i, 1, 1] * p01 + form[i, 1, 2] * p11
            jh = j0 * h0 + j1 * h1
            n00 += j0 * j0
            n01 += j0 * j1
            n11 += j1 * j1
            b0 += j0 * jh
            b1 += j1 * jh
        det = n00 * n11 - n01 * n01
        if det == 0.0:
            d[i, 0] = d[i, 1] = np.nan
        else:
            d[i, 0] = (n11 * b0 - n01 * b1) / det
            d[i, 1] = (n00 * b1 - n01 * b0) / det
    return d


# ---------------------------------------------------------------------------------------
# Grid growth

#: Offsets (di, dj) of the lines :func:`_predict` looks back along and of its diagonals, as
#: :data:`rig.targets.grid._LINES` and ``_DIAGONALS``.
_LINES = np.array([(0, 1), (0, -1), (1, 0), (-1, 0)], dtype=np.int64)
_DIAGONALS = np.array([(1, 1), (1, -1), (-1, 1), (-1, -1)], dtype=np.int64)


@numba.njit(**_JIT)
def _at(z, i, j):
    """``z[i, j]``, NaN outside the grid."""
    if i < 0 or j < 0 or i >= z.shape[0] or j >= z.shape[1]:
        return complex(np.nan, np.nan)
    return z[i, j]


@numba.njit(**_JIT)
def _finite(v):
    return math.isfinite(v.real) and math.isfinite(v.imag)


@numba.njit(**_JIT)
def _predict(z, pi, pj):
    """``(prediction, e_j, e_i)`` at place ``(pi, pj)``: :func:`rig.targets.grid.
    _predictions` for one place (the same ways, their finite ones averaged in its order).

    Long because it is the 28-neighbour gather and the three means of that function
    written out for one place, in the order of its rows; split, the parts would hand a
    dozen partial sums back and forth.
    """
    nan = complex(np.nan, np.nan)
    along = other = ej = ei = complex(0.0, 0.0)
    n_along = n_other = n_ej = n_ei = 0
    z1s = np.empty(4, np.complex128)
    z2s = np.empty(4, np.complex128)
    d12s = np.empty(4, np.complex128)
    zos = np.empty(4, np.complex128)
    for li in range(4):
        di, dj = _LINES[li, 0], _LINES[li, 1]
        z1 = _at(z, pi - di, pj - dj)
        z2 = _at(z, pi - 2 * di, pj - 2 * dj)
        z3 = _at(z, pi - 3 * di, pj - 3 * dj)
        zos[li] = _at(z, pi + di, pj + dj)
        z1s[li] = z1
        z2s[li] = z2
        d12 = z1 - z2
        d12s[li] = d12
        den = z2 - z3
        if _finite(d12) and _finite(den) and (den.real != 0.0 or den.imag != 0.0):
            a = z1 + d12 * d12 / den
            if _finite(a):
                along += a
                n_along += 1
    # the 12 other ways in the order of grid._predictions' rows: per line 2 z1 − z2 then
    # the midpoint, then the four parallelograms
    za = np.empty(4, np.complex128)
    zb = np.empty(4, np.complex128)
    zc = np.empty(4, np.complex128)
    for di in range(4):
        qi, qj = _DIAGONALS[di, 0], _DIAGONALS[di, 1]
        za[di] = _at(z, pi - qi, pj)
        zb[di] = _at(z, pi, pj - qj)
        zc[di] = _at(z, pi - qi, pj - qj)
    for li in range(4):
        v = 2 * z1s[li] - z2s[li]
        if _finite(v):
            other += v
            n_other += 1
        v = 0.5 * (z1s[li] + zos[li])
        if _finite(v):
            other += v
            n_other += 1
    for di in range(4):
        v = za[di] + zb[di] - zc[di]
        if _finite(v):
            other += v
            n_other += 1
    # steps along j from the j-lines (0, 1), along i from the i-lines (2, 3): back, between
    for li in range(4):
        sign = _LINES[li, 0] + _LINES[li, 1]
        back = sign * d12s[li]
        between = (0.5 * sign) * (zos[li] - z1s[li])
        if li < 2:
            if _finite(back):
                ej += back
                n_ej += 1
            if _finite(between):
                ej += between
                n_ej += 1
        else:
            if _finite(back):
                ei += back
                n_ei += 1
            if _finite(between):
                ei += between
                n_ei += 1
    for di in range(4):
        v = _DIAGONALS[di, 1] * (za[di] - zc[di])
        if _finite(v):
            ej += v
            n_ej += 1
        v = _DIAGONALS[di, 0] * (zb[di] - zc[di])
        if _finite(v):
            ei += v
            n_ei += 1
    if n_along > 0:
        pred = along / n_along
    elif n_other > 0:
        pred = other / n_other
    else:
        pred = nan
    return (pred, ej / n_ej if n_ej > 0 else nan, ei / n_ei if n_ei > 0 else nan)


@numba.njit(**_JIT)
def predictions(z, pi, pj):
    """:func:`_predict` at places ``(pi, pj)`` (m,): ``(pred, e_j, e_i)``, (m,) complex each."""
    m = pi.shape[0]
    pred = np.empty(m, np.complex128)
    e_j = np.empty(m, np.complex128)
    e_i = np.empty(m, np.complex128)
    for t in range(m):
        pred[t], e_j[t], e_i[t] = _predict(z, pi[t], pj[t])
    return pred, e_j, e_i


@numba.njit(**_JIT)
def _polarity(bx, by, e_j, e_i):
    """:func:`rig.targets.grid._polarity` of one bright diagonal ``(bx, by)``."""
    uj = e_j / max(abs(e_j), 1e-12)
    ui = e_i / max(abs(e_i), 1e-12)
    plus, minus = uj + ui, uj - ui
    cp = abs(bx * plus.real + by * plus.imag) / max(abs(plus), 1e-12)
    cm = abs(bx * minus.real + by * minus.imag) / max(abs(minus), 1e-12)
    return 1 if cp > cm else 0


@numba.njit(**_JIT)
def _along(dirs, q, step, cos_arm):
    """:func:`rig.targets.grid._along_edges` of candidate ``q`` and one grid step."""
    a = max(abs(step), 1e-12)
    ux, uy = step.real / a, step.imag / a
    c0 = abs(dirs[q, 0, 0] * ux + dirs[q, 0, 1] * uy)
    c1 = abs(dirs[q, 1, 0] * ux + dirs[q, 1, 1] * uy)
    return max(c0, c1) >= cos_arm


@numba.njit(**_JIT)
def _nearest(xs, order, pts, qx, qy, k, out_idx):
    """Indices of the ``k`` candidates nearest ``(qx, qy)``, nearest first, into
    ``out_idx``: a sweep out from ``qx`` over the candidates sorted by u (``xs`` sorted,
    ``order`` their indices)."""
    n = xs.shape[0]
    best_d = np.full(k, np.inf)
    for t in range(k):
        out_idx[t] = -1
    hi = np.searchsorted(xs, qx)
    lo = hi - 1
    while lo >= 0 or hi < n:
        # the side whose next candidate is closer in u
        if hi >= n or (lo >= 0 and qx - xs[lo] <= xs[hi] - qx):
            t, lo = lo, lo - 1
        else:
            t, hi = hi, hi + 1
        dx = xs[t] - qx
        if dx * dx > best_d[k - 1]:
            break  # every later candidate is farther in u alone
        c = order[t]
        dy = pts[c, 1] - qy
        d = dx * dx + dy * dy
        if d < best_d[k - 1]:
            s = k - 1
            while s > 0 and best_d[s - 1] > d:
                best_d[s] = best_d[s - 1]
                out_idx[s] = out_idx[s - 1]
                s -= 1
            best_d[s] = d
            out_idx[s] = c


@numba.njit(**_JIT)
def _best_candidate(pts, dirs, bright, used, near, p, bj, bi, want, tolerance, cos_arm):
    """``(index, offset)`` of the candidate among ``near`` taken for a place predicted at
    ``p`` with grid steps ``bj, bi`` and polarity ``want`` (:func:`rig.targets.grid.
    grow_grid`'s rule), ``(-1, inf)`` when none qualifies."""
    det = bj.real * bi.imag - bj.imag * bi.real
    best, best_off = -1, np.inf
    if det == 0.0:
        return best, best_off
    for t in range(near.shape[0]):
        q = near[t]
        if q < 0 or used[q]:
            continue
        dzr, dzi = pts[q, 0] - p.real, pts[q, 1] - p.imag
        # the offset in grid steps: δ = x e_j + y e_i
        x = (dzr * bi.imag - dzi * bi.real) / det
        y = (bj.real * dzi - bj.imag * dzr) / det
        off = max(abs(x), abs(y))
        if not off <= tolerance or off >= best_off:
            continue
        if _polarity(bright[q, 0], bright[q, 1], bj, bi) != want:
            continue
        if not (_along(dirs, q, bj, cos_arm) and _along(dirs, q, bi, cos_arm)):
            continue
        best, best_off = q, off
    return best, best_off


@numba.njit(**_JIT)
def grow(pts, order, dirs, bright, seed_i, seed_j, seed_k, size, max_big, max_small,
         tolerance, cos_arm):
    """The grown grid ``(ids (size, size), z (size, size) complex)`` of
    :func:`rig.targets.grid.grow_grid` (which documents it), from seed places ``(seed_i,
    seed_j)`` relative to the centre holding candidates ``seed_k`` (the first is (0, 0));
    ``order`` sorts ``pts`` by u."""
    n = pts.shape[0]
    z = np.full((size, size), complex(np.nan, np.nan))
    ids = np.full((size, size), -1, np.int64)
    used = np.zeros(n, np.bool_)
    c = size // 2
    r_lo = r_hi = c_lo = c_hi = c
    for s in range(seed_i.shape[0]):
        i, j = c + seed_i[s], c + seed_j[s]
        z[i, j] = complex(pts[seed_k[s], 0], pts[seed_k[s], 1])
        ids[i, j] = seed_k[s]
        used[seed_k[s]] = True
        r_lo, r_hi, c_lo, c_hi = min(r_lo, i), max(r_hi, i), min(c_lo, j), max(c_hi, j)
    _, ej0, ei0 = _predict(z, c, c)
    pol0 = _polarity(bright[seed_k[0], 0], bright[seed_k[0], 1], ej0, ei0)
    n_near = min(4, n)
    xs = pts[order, 0].copy()
    near = np.empty(n_near, np.int64)
    m_max = size * size
    fi = np.empty(m_max, np.int64)
    fj = np.empty(m_max, np.int64)
    fk = np.empty(m_max, np.int64)
    frel = np.empty(m_max)
    claimed = np.zeros(n, np.bool_)
    for _ in range(4 * size):
        # the frontier: empty places with a found 8-neighbour, row by row
        m = 0
        any_front = False
        for i in range(size):
            for j in range(size):
                if ids[i, j] >= 0:
                    continue
                hit = False
                for a in range(max(i - 1, 0), min(i + 2, size)):
                    for b in range(max(j - 1, 0), min(j + 2, size)):
                        if ids[a, b] >= 0:
                            hit = True
                if not hit:
                    continue
                any_front = True
                p, bj, bi = _predict(z, i, j)
                if not (_finite(p) and _finite(bj) and _finite(bi)):
                    continue
                _nearest(xs, order, pts, p.real, p.imag, n_near, near)
                want = (pol0 + i + j) % 2  # pol0 at (c, c): i − c + j − c has i + j's parity
                best, best_off = _best_candidate(pts, dirs, bright, used, near, p, bj, bi,
                                                 want, tolerance, cos_arm)
                if best >= 0:
                    fi[m], fj[m], fk[m], frel[m] = i, j, best, best_off
                    m += 1
        if not any_front or m == 0:
            break
        # one candidate for one place: the closest claim wins
        sel = np.arange(m)
        for t in range(1, m):  # a stable insertion sort by the offset (m is a wavefront)
            s, u = sel[t], t
            while u > 0 and frel[sel[u - 1]] > frel[s]:
                sel[u] = sel[u - 1]
                u -= 1
            sel[u] = s
        for t in range(m):
            s = sel[t]
            q = fk[s]
            if claimed[q]:
                continue
            claimed[q] = True
            i, j = fi[s], fj[s]
            ids[i, j] = q
            z[i, j] = complex(pts[q, 0], pts[q, 1])
            used[q] = True
            r_lo, r_hi, c_lo, c_hi = min(r_lo, i), max(r_hi, i), min(c_lo, j), max(c_hi, j)
        for t in range(m):
            claimed[fk[t]] = False
        a, b = r_hi - r_lo + 1, c_hi - c_lo + 1
        if max(a, b) > max_big or min(a, b) > max_small:
            break
    return ids, z


# ---------------------------------------------------------------------------------------
# Local grid maps


@numba.njit(**_JIT)
def _eig_range(N, work):
    """Smallest and largest eigenvalue of the symmetric matrix ``N`` (p, p) by cyclic Jacobi
    rotations (``work`` (p, p) is overwritten): LAPACK's call overhead, per corner, was
    most of the local maps' time."""
    p = N.shape[0]
    a = work
    a[:, :] = N
    for _ in range(50):
        off = 0.0
        for i in range(p):
            for j in range(i + 1, p):
                off += a[i, j] * a[i, j]
        scale = 0.0
        for i in range(p):
            scale += a[i, i] * a[i, i]
        if off <= 1e-30 * scale:
            break
        for i in range(p):
            for j in range(i + 1, p):
                if a[i, j] == 0.0:
                    continue
                theta = (a[j, j] - a[i, i]) / (2.0 * a[i, j])
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for q in range(p):  # columns i and j
                    aqi, aqj = a[q, i], a[q, j]
                    a[q, i], a[q, j] = c * aqi - s * aqj, s * aqi + c * aqj
                for q in range(p):  # rows i and j
                    aiq, ajq = a[i, q], a[j, q]
                    a[i, q], a[j, q] = c * aiq - s * ajq, s * aiq + c * ajq
    lo = hi = a[0, 0]
    for i in range(1, p):
        lo, hi = min(lo, a[i, i]), max(hi, a[i, i])
    return lo, hi


@numba.njit(**_JIT)
def _spd_solve(N, rhs, work):
    """``N⁻¹ rhs`` for a symmetric positive definite ``N`` (p, p) by Cholesky (``work``
    (p, p) is overwritten with the factor)."""
    p, m = rhs.shape
    L = work
    for i in range(p):
        for j in range(i + 1):
            s = N[i, j]
            for q in range(j):
                s -= L[i, q] * L[j, q]
            L[i, j] = math.sqrt(s) if i == j else s / L[j, j]
    x = rhs.copy()
    for c in range(m):
        for i in range(p):  # L y = b
            s = x[i, c]
            for q in range(i):
                s -= L[i, q] * x[q, c]
            x[i, c] = s / L[i, i]
        for i in range(p - 1, -1, -1):  # Lᵀ x = y
            s = x[i, c]
            for q in range(i + 1, p):
                s -= L[q, i] * x[q, c]
            x[i, c] = s / L[i, i]
    return x


@numba.njit(**_JIT)
def local_map_level(grid, valid, offs, A, wk, ridge, need, deriv_idx, deriv_scale,
                    out, deriv, gain):
    """One level of :func:`rig.targets.saddles.local_grid_maps` (which documents it), at
    the corners whose ``out`` is still NaN: fills ``out``, ``deriv`` and ``gain`` in place.

    ``offs`` (K, 2) the neighbours' grid offsets (dr, dc), ``A`` (K, P) the polynomial's
    design matrix at them, ``wk`` (K,) their weights, ``ridge`` (P,) the ridge's diagonal,
    ``need`` the fewest valid neighbours, ``deriv_idx``/``deriv_scale`` (5,) the
    coefficients and factors of ``u_x, u_y, u_xx, u_xy, u_yy``.
    """
    rows, cols = grid.shape[0], grid.shape[1]
    k, p = A.shape
    N = np.empty((p, p))
    work = np.empty((p, p))
    rhs = np.empty((p, 3))
    w = np.empty(k)
    rel = np.empty((k, 2))
    for r in range(rows):
        for c in range(cols):
            if not math.isnan(out[r, c]):
                continue
            n_ok = 0
            for q in range(k):
                rr, cc = r + offs[q, 0], c + offs[q, 1]
                if 0 <= rr < rows and 0 <= cc < cols and valid[rr, cc] \
                        and math.isfinite(grid[rr, cc, 0]) and math.isfinite(grid[rr, cc, 1]):
                    w[q] = wk[q]
                    rel[q, 0] = grid[rr, cc, 0] - grid[r, c, 0]
                    rel[q, 1] = grid[rr, cc, 1] - grid[r, c, 1]
                    n_ok += 1
                else:
                    w[q] = 0.0
                    rel[q, 0] = rel[q, 1] = 0.0
            if n_ok < need:
                continue
            for a in range(p):
                for b in range(p):
                    s = 0.0
                    for q in range(k):
                        s += w[q] * A[q, a] * A[q, b]
                    N[a, b] = s
                N[a, a] += ridge[a]
                s0 = s1 = 0.0
                for q in range(k):
                    s0 += A[q, a] * w[q] * rel[q, 0]
                    s1 += A[q, a] * w[q] * rel[q, 1]
                rhs[a, 0], rhs[a, 1], rhs[a, 2] = s0, s1, 1.0 if a == 0 else 0.0
            lo, hi = _eig_range(N, work)
            if not lo > 1e-8 * hi:  # neighbours all on one line
                continue
            sol = _spd_solve(N, rhs, work)
            out[r, c] = math.hypot(sol[0, 0], sol[0, 1])
            g = 1.0
            for q in range(k):
                cq = 0.0
                for a in range(p):
                    cq += sol[a, 2] * A[q, a]
                cq *= w[q]
                g += cq * cq
            gain[r, c] = math.sqrt(g)
            for t in range(5):
                deriv[r, c, t, 0] = deriv_scale[t] * sol[deriv_idx[t], 0]
                deriv[r, c, t, 1] = deriv_scale[t] * sol[deriv_idx[t], 1]


# ---------------------------------------------------------------------------------------
# X-corner candidates


@numba.njit(**_JIT)
def _bilinear2(img, x, y):
    """Bilinear sample of a (h, w) image at ``(x, y)``, border replicated."""
    x0, x1, y0, y1, ax, ay = _cell(img.shape[0], img.shape[1], x, y)
    top = img[y0, x0] * (1.0 - ax) + img[y0, x1] * ax
    bottom = img[y1, x0] * (1.0 - ax) + img[y1, x1] * ax
    return top * (1.0 - ay) + bottom * ay


@numba.njit(**_JIT)
def _sign(v):
    return 1 if v > 0 else (-1 if v < 0 else 0)


@numba.njit(**_JIT)
def x_candidates(g, ixx, ixy, iyy, xs, ys, r, ring_radius, ring_samples, min_symmetry):
    """X-junction candidates among the response's peaks ``(xs, ys)``:
    :func:`rig.targets.grid.saddle_candidates` (which documents it) after its filters.

    ``g`` the smoothed image, ``ixx, ixy, iyy`` its Sobel second derivatives (all (H, W)
    float32), ``r`` the peaks' response.  Per peak, the saddle point of the local quadratic,
    the ring test and the edges from its 4 zero crossings.

    Returns
    -------
    pts (n, 2), dirs (n, 2, 2), response (n,), bright (n, 2)
    """
    m = xs.shape[0]
    pts = np.empty((m, 2))
    dirs = np.empty((m, 2, 2))
    resp_out = np.empty(m)
    bright = np.empty((m, 2))
    v = np.empty(ring_samples)
    ang = np.empty(ring_samples)
    ring_x = np.empty(ring_samples)
    ring_y = np.empty(ring_samples)
    for q in range(ring_samples):
        ang[q] = 2 * np.pi * q / ring_samples
        ring_x[q] = ring_radius * math.cos(ang[q])
        ring_y[q] = ring_radius * math.sin(ang[q])
    step = 2 * np.pi / ring_samples
    theta = np.empty(4)
    half_turn = ring_samples // 2
    n_ok = 0
    for t in range(m):
        x, y = xs[t], ys[t]
        a, b, c = ixx[y, x] / 4, ixy[y, x] / 4, iyy[y, x] / 4
        gx = 0.5 * (g[y, x + 1] - g[y, x - 1])
        gy = 0.5 * (g[y + 1, x] - g[y - 1, x])
        det = a * c - b * b  # < 0
        ox = min(max(-(c * gx - b * gy) / det, -1.0), 1.0)
        oy = min(max(-(a * gy - b * gx) / det, -1.0), 1.0)
        px, py = x + ox, y + oy
        # the X check on a ring of the smoothed image
        mean = 0.0
        for q in range(ring_samples):
            v[q] = _bilinear2(g, px + ring_x[q], py + ring_y[q])
            mean += v[q]
        mean /= ring_samples
        for q in range(ring_samples):
            v[q] -= mean
        changes = 0
        num = den = 0.0
        for q in range(ring_samples):
            if _sign(v[q]) != _sign(v[q - 1]):
                changes += 1
            num += v[q] * v[(q + half_turn) % ring_samples]
            den += v[q] * v[q]
        if changes != 4 or not num / max(den, 1e-9) >= min_symmetry:
            continue
        e = 0
        for q in range(ring_samples):
            if _sign(v[q]) != _sign(v[q - 1]):
                pa, pb = v[q - 1], v[q]
                frac = pa / (pa - pb if pa - pb != 0 else 1.0)
                theta[e] = ang[q] - step + frac * step
                e += 1
        for f in range(2):
            zr = math.cos(2 * theta[f]) + math.cos(2 * theta[f + 2])
            zi = math.sin(2 * theta[f]) + math.sin(2 * theta[f + 2])
            half = 0.5 * math.atan2(zi, zr)
            dirs[n_ok, f, 0], dirs[n_ok, f, 1] = math.cos(half), math.sin(half)
        th = 0.5 * math.atan2(2 * b, a - c)  # the direction of H's positive eigenvalue
        bright[n_ok, 0], bright[n_ok, 1] = math.cos(th), math.sin(th)
        pts[n_ok, 0], pts[n_ok, 1] = px, py
        resp_out[n_ok] = r[t]
        n_ok += 1
    return pts[:n_ok].copy(), dirs[:n_ok].copy(), resp_out[:n_ok].copy(), bright[:n_ok].copy()


@numba.njit(**_JIT)
def arms(pts, order, dirs, k, cos_lim):
    """Nearest neighbour of each candidate on each side of each edge direction, among its
    ``k − 1`` nearest others (:func:`rig.targets.grid._arms`, which documents it): (n, 4)
    indices along ``+d1, −d1, +d2, −d2``, −1 where none.  ``order`` sorts ``pts`` by u."""
    n = pts.shape[0]
    k = min(k, n)
    out = np.full((n, 4), -1, np.int64)
    xs = pts[order, 0].copy()
    near = np.empty(k, np.int64)
    for i in range(n):
        _nearest(xs, order, pts, pts[i, 0], pts[i, 1], k, near)
        best = np.full(4, np.inf)
        for t in range(k):
            j = near[t]
            if j == i or j < 0:
                continue
            vx, vy = pts[j, 0] - pts[i, 0], pts[j, 1] - pts[i, 1]
            dist = math.sqrt(vx * vx + vy * vy) + 1e-12
            for e in range(2):
                cos = (vx * dirs[i, e, 0] + vy * dirs[i, e, 1]) / dist
                for s in range(2):
                    if (cos if s == 0 else -cos) >= cos_lim and dist < best[2 * e + s]:
                        best[2 * e + s] = dist
                        out[i, 2 * e + s] = j
    return out
