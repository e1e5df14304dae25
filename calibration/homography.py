"""Plane-to-image homographies on Hartley-normalized data (paper §3.1.1, eq. (11))."""

from __future__ import annotations

import numpy as np

from .errors import DegenerateViewError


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

    One view of :func:`fit_homographies`.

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
    return fit_homographies(xy_board[None], uv[None], np.ones((1, len(xy_board)), bool),
                            views=[view])[0]


def fit_homographies(xy_board: np.ndarray, uv: np.ndarray, mask: np.ndarray,
                     views=None) -> np.ndarray:
    """Homographies of V views at once: eq. (11) on Hartley-normalized data.

    Solves the inhomogeneous linear system of eq. (11) (unknowns a1..a8, a9 = 1) by least
    squares after Hartley normalization (zero mean, mean distance √2) of both point sets,
    which the paper requires because the raw system is badly conditioned.  In normalized
    coordinates the board centroid sits at the origin, so a9 is far from 0 and fixing it to
    1 is safe.  The normal equations are well conditioned after the normalization.

    Parameters
    ----------
    xy_board : array, shape (V, N, 2)
    uv : array, shape (V, N, 2)
    mask : array of bool, shape (V, N)
        The points each view uses.
    views : list of int, optional
        Names of the views in error messages (default 0..V−1).

    Returns
    -------
    H : array, shape (V, 3, 3)
        ``H[:, 2, 2] = 1``.
    """
    names = list(range(len(mask))) if views is None else list(views)
    w = mask.astype(float)
    n = w.sum(axis=1)
    for v in np.nonzero(n < 4)[0]:
        check_view_geometry(xy_board[v][mask[v]], view=names[v])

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
        check_view_geometry(xy_board[v][mask[v]], view=names[v])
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
    for v in np.nonzero(np.abs(H[:, 2, 2]) < 1e-12 * np.abs(H).max(axis=(1, 2)))[0]:
        raise DegenerateViewError(f"the homography of view {names[v]} is degenerate (the "
                                  "board's centre maps to infinity)", view=names[v])
    return H / H[:, 2:3, 2:3]
