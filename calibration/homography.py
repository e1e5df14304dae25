"""Plane-to-image homographies on Hartley-normalized data (paper §3.1.1, eq. (11))."""

from __future__ import annotations

import numpy as np

from .errors import DegenerateViewError


def hartley_normalization(p: np.ndarray) -> np.ndarray:
    """Similarity that moves points to zero mean and mean distance √2 (Hartley 1995).

    Parameters
    ----------
    p : array, shape (N, 2)

    Returns
    -------
    T : array, shape (3, 3)
        ``T @ [p, 1]`` are the normalized points.
    """
    c = p.mean(axis=0)
    d = np.sqrt(((p - c) ** 2).sum(axis=1)).mean()
    s = np.sqrt(2.0) / d if d > 0 else 1.0
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def check_view_geometry(xy_board: np.ndarray, view: int | None = None) -> None:
    """Raise :class:`DegenerateViewError` for fewer than 4 points or collinear points.

    Parameters
    ----------
    xy_board : array, shape (N, 2)
        Board coordinates (z = 0) of one view.
    """
    n = len(xy_board)
    where = f"view {view}" if view is not None else "the view"
    if n < 4:
        raise DegenerateViewError(
            f"{where} has {n} points; a homography needs at least 4 non-collinear points — "
            "drop the view or detect more corners", view=view)
    c = xy_board - xy_board.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    if s[0] == 0 or s[1] / s[0] < 1e-6:
        raise DegenerateViewError(
            f"the points of {where} are collinear on the board; a homography needs a 2-D "
            "spread of points — drop the view", view=view)


def fit_homography(xy_board: np.ndarray, uv: np.ndarray, view: int | None = None) -> np.ndarray:
    """Homography ``H`` with ``s [u, v, 1]ᵀ = H [x, y, 1]ᵀ``, normalized to ``H[2, 2] = 1``.

    Solves the inhomogeneous linear system of eq. (11) (unknowns a1..a8, a9 = 1) by least
    squares after Hartley normalization of both point sets, which the paper requires because
    the raw system is badly conditioned.  In normalized coordinates the board centroid sits
    at the origin, so a9 (the image of that centroid's homogeneous weight) is far from 0 and
    fixing it to 1 is safe.

    Parameters
    ----------
    xy_board : array, shape (N, 2)
        Board coordinates of the points (z = 0).
    uv : array, shape (N, 2)
        Their image coordinates (pixels, or pixels minus the principal point as in eq. (8)).

    Returns
    -------
    H : array, shape (3, 3)
    """
    check_view_geometry(xy_board, view)
    Tb = hartley_normalization(xy_board)
    Ti = hartley_normalization(uv)
    x = xy_board * Tb[0, 0] + Tb[:2, 2]
    u = uv * Ti[0, 0] + Ti[:2, 2]
    n = len(x)
    M = np.zeros((2 * n, 8))
    b = np.empty(2 * n)
    # eq. (11) rewritten with a positive sign: [x y 1 0 0 0 -x u -y u] a = u, etc.
    M[0::2, 0] = x[:, 0]
    M[0::2, 1] = x[:, 1]
    M[0::2, 2] = 1.0
    M[0::2, 6] = -x[:, 0] * u[:, 0]
    M[0::2, 7] = -x[:, 1] * u[:, 0]
    M[1::2, 3] = x[:, 0]
    M[1::2, 4] = x[:, 1]
    M[1::2, 5] = 1.0
    M[1::2, 6] = -x[:, 0] * u[:, 1]
    M[1::2, 7] = -x[:, 1] * u[:, 1]
    b[0::2] = u[:, 0]
    b[1::2] = u[:, 1]
    a, *_ = np.linalg.lstsq(M, b, rcond=None)
    Hn = np.append(a, 1.0).reshape(3, 3)
    H = np.linalg.solve(Ti, Hn @ Tb)
    if abs(H[2, 2]) < 1e-12 * np.abs(H).max():
        raise DegenerateViewError(f"the homography of view {view} is degenerate", view=view)
    return H / H[2, 2]


def fit_homographies(xy_board: np.ndarray, uv: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """:func:`fit_homography` for V views at once (eq. (11) on Hartley-normalized data).

    Parameters
    ----------
    xy_board : array, shape (V, N, 2)
    uv : array, shape (V, N, 2)
    mask : array of bool, shape (V, N)
        The points each view uses.

    Returns
    -------
    H : array, shape (V, 3, 3)
        ``H[:, 2, 2] = 1``.
    """
    w = mask.astype(float)
    n = w.sum(axis=1)
    for v in np.nonzero(n < 4)[0]:
        check_view_geometry(xy_board[v][mask[v]], view=int(v))

    def normalization(p):
        c = (p * w[..., None]).sum(axis=1) / n[:, None]
        d = (np.linalg.norm(p - c[:, None], axis=-1) * w).sum(axis=1) / n
        s = np.sqrt(2.0) / np.where(d > 0, d, 1.0)
        T = np.zeros((len(p), 3, 3))
        T[:, 0, 0] = T[:, 1, 1] = s
        T[:, :2, 2] = -s[:, None] * c
        T[:, 2, 2] = 1.0
        return T, (p - c[:, None]) * s[:, None, None]

    Tb, x = normalization(xy_board)
    Ti, u = normalization(uv)
    # collinearity of the selected board points
    C = np.einsum("vni,vnj->vij", x * w[..., None], x)
    ev = np.linalg.eigvalsh(C)
    for v in np.nonzero(ev[:, 0] < 1e-12 * ev[:, 1])[0]:
        check_view_geometry(xy_board[v][mask[v]], view=int(v))
    V, N = mask.shape
    M = np.zeros((V, N, 2, 8))
    M[..., 0, 0] = x[..., 0]
    M[..., 0, 1] = x[..., 1]
    M[..., 0, 2] = 1.0
    M[..., 0, 6] = -x[..., 0] * u[..., 0]
    M[..., 0, 7] = -x[..., 1] * u[..., 0]
    M[..., 1, 3] = x[..., 0]
    M[..., 1, 4] = x[..., 1]
    M[..., 1, 5] = 1.0
    M[..., 1, 6] = -x[..., 0] * u[..., 1]
    M[..., 1, 7] = -x[..., 1] * u[..., 1]
    M *= w[..., None, None]
    M = M.reshape(V, 2 * N, 8)
    b = (u * w[..., None]).reshape(V, 2 * N)
    MtM = M.transpose(0, 2, 1) @ M
    a = np.linalg.solve(MtM, (M.transpose(0, 2, 1) @ b[..., None]))[..., 0]
    Hn = np.concatenate([a, np.ones((V, 1))], axis=1).reshape(V, 3, 3)
    H = np.linalg.solve(Ti, Hn @ Tb)
    return H / H[:, 2:3, 2:3]
