"""Board warp: the calibration board's deviation from a plane, as mrcal models it.

A printed board glued on a sheet of wood or foam is rarely flat to a tenth of a millimetre;
a fraction of a millimetre of bow moves the principal point by pixels.  The board is modelled
as mrcal's two-parameter paraboloid, shared by every view of the calibration::

    z(x, y) = c_x (1 − x̂²) + c_y (1 − ŷ²),   x̂ = 2 (x − x_min) / (x_max − x_min) − 1

with ``x̂, ŷ ∈ [−1, 1]`` the board coordinates normalised over the extent of every corner
the views saw (the board's corner grid), so that ``c_x`` (``c_y``) is the height of the
board's middle line above its left and right (top and bottom) edges.

Conventions: board frame as the object points' (x, y on the board, z its normal, right-
handed); ``z`` and ``c`` in board units (metres for the project's boards).  Positive ``c``
moves the middle of the board along the board frame's +z: away from a camera that sees the
board's front in OpenCV's chessboard convention (x along the rows, y down the columns).

The warp enters a bundle as two extra shared parameters (:data:`WARP_NAMES`) after the
intrinsics: ``∂uv/∂c_k = ∂uv/∂X_cam · R_v e_z · (1 − x̂_k²)``, the tvec columns of the
projection's Jacobian turned into the board's normal, so the arrowhead structure of
:mod:`calibration.refine` stays as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Names of the warp's two parameters in a bundle's shared block (after the intrinsics).
WARP_NAMES = ("warp.x", "warp.y")

__all__ = ["BoardWarp", "WARP_NAMES", "WarpEstimate", "board_extent", "warp_basis",
           "warp_height", "warp_start"]


def board_extent(xy: np.ndarray) -> np.ndarray:
    """``x_min, x_max, y_min, y_max`` (4,) of board points ``xy`` (N, ≥ 2)."""
    xy = np.asarray(xy, float).reshape(-1, np.shape(xy)[-1])[:, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return np.array([lo[0], hi[0], lo[1], hi[1]])


def _bump(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``1 − x̂²`` of coordinates ``x`` normalised from [lo, hi] to [−1, 1] (0 when the
    interval is empty), in ``x``'s dtype."""
    if not hi > lo:
        return np.zeros_like(x)
    xn = (x - x.dtype.type(0.5 * (lo + hi))) * x.dtype.type(2.0 / (hi - lo))
    return 1 - xn * xn


def warp_basis(xy: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """``(1 − x̂², 1 − ŷ²)`` (…, 2) of board points ``xy`` (…, ≥ 2) normalised over
    ``extent`` (:func:`board_extent`); 0 along an axis the extent does not span."""
    xy = np.asarray(xy, float)
    return np.stack([_bump(xy[..., 0], extent[0], extent[1]),
                     _bump(xy[..., 1], extent[2], extent[3])], axis=-1)


def warp_height(x: np.ndarray, y: np.ndarray, c, extent: np.ndarray) -> np.ndarray:
    """The warp's height z at board coordinates ``x``, ``y`` (same shape, their dtype) for
    coefficients ``c`` (2,) over ``extent``."""
    return (x.dtype.type(c[0]) * _bump(x, extent[0], extent[1])
            + y.dtype.type(c[1]) * _bump(y, extent[2], extent[3]))


@dataclass
class BoardWarp:
    """The paraboloid's basis at every observed board point of a bundle.

    Attributes
    ----------
    extent : array, shape (4,)
        ``x_min, x_max, y_min, y_max`` of the board points (board units).
    basis : array, shape (V, N, 2)
        ``(1 − x̂², 1 − ŷ²)`` of each (padded) point.
    """

    extent: np.ndarray
    basis: np.ndarray

    n = len(WARP_NAMES)

    @classmethod
    def of(cls, X: np.ndarray, mask: np.ndarray) -> BoardWarp:
        """The basis over board points ``X`` (V, N, 3), normalised over those in ``mask``.

        A board whose points span no length along an axis (a single row) gets a zero basis
        there: that coefficient is not observable and the caller should not free it.
        """
        extent = board_extent(X[mask] if mask.any() else X)
        return cls(extent, warp_basis(X, extent))

    def height(self, c: np.ndarray) -> np.ndarray:
        """The warp's height z (V, N) at every point for coefficients ``c`` (2,)."""
        return self.basis @ np.asarray(c, float)

    def points(self, X: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Board points (V, N, 3) moved along their normal by the warp ``c``."""
        Xw = np.array(X, dtype=float, copy=True)
        Xw[..., 2] += self.height(c)
        return Xw

    def row_columns(self, J_X: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The warp's Jacobian columns in :func:`calibration.camera.projection_rows`' layout.

        Parameters
        ----------
        J_X : array, shape (V, 3, 2, N)
            ``∂uv/∂X_cam`` (the tvec columns).
        R : array, shape (V, 3, 3)
            ``R_cam_board`` of each view.

        Returns
        -------
        array, shape (V, 2, 2, N)
            ``∂(u, v)/∂(c_x, c_y)``.
        """
        dz = np.einsum("vi,vikn->vkn", R[:, :, 2], J_X)  # ∂uv along the board's normal
        return dz[:, None] * self.basis.transpose(0, 2, 1)[:, :, None, :]

    def point_columns(self, J_X: np.ndarray, R: np.ndarray) -> np.ndarray:
        """As :meth:`row_columns` for ``J_X`` (V, N, 2, 3) (``project_views``' layout);
        returns (V, N, 2, 2), the last axis ``(c_x, c_y)``."""
        dz = np.einsum("vnki,vi->vnk", J_X, R[:, :, 2])
        return dz[..., None] * self.basis[:, :, None, :]

    def with_row_columns(self, J: np.ndarray, R: np.ndarray, m: int) -> np.ndarray:
        """``J`` (V, m + 6, 2, N) of ``projection_rows`` with the warp's two columns
        inserted after its ``m`` intrinsics: (V, m + 8, 2, N)."""
        Jw = np.empty((J.shape[0], J.shape[1] + self.n) + J.shape[2:])
        Jw[:, :m] = J[:, :m]
        Jw[:, m + self.n:] = J[:, m:]
        Jw[:, m:m + self.n] = self.row_columns(J[:, m + 3:m + 6], R)
        return Jw


@dataclass
class WarpEstimate:
    """The board warp a calibration found.

    Attributes
    ----------
    coefficients : array, shape (2,)
        ``(c_x, c_y)``, board units (see the module).
    std : array, shape (2,)
        Their 1σ.
    covariance : array, shape (2, 2)
    extent : array, shape (4,)
        ``x_min, x_max, y_min, y_max`` over which x̂, ŷ are normalised.
    """

    coefficients: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    extent: np.ndarray

    def to_dict(self, scale: float = 1.0, unit: str = "board units") -> dict:
        """JSON-ready: the coefficients and 1σ times ``scale`` (e.g. 1000: metres to mm)."""
        return {"model": "mrcal paraboloid z = c_x (1 - x^2) + c_y (1 - y^2), x, y in [-1, 1]",
                "unit": unit, "names": list(WARP_NAMES),
                "coefficients": [float(scale * v) for v in self.coefficients],
                "std": [float(scale * v) for v in self.std],
                "correlation": float(self.covariance[0, 1]
                                     / max(self.std[0] * self.std[1], 1e-300)),
                "extent": [float(v) for v in self.extent]}

    def bend(self, X: np.ndarray) -> np.ndarray:
        """Board points ``X`` (N, 3) on the warped board (z moved by the warp)."""
        Xw = np.array(X, dtype=float, copy=True)
        Xw[:, 2] += warp_basis(Xw, self.extent) @ self.coefficients
        return Xw

    def line(self, scale: float = 1.0, unit: str = "board units") -> str:
        """One summary line: both coefficients with their 1σ, and their significance."""
        c, s = scale * self.coefficients, scale * self.std
        z = np.abs(self.coefficients) / np.maximum(self.std, 1e-300)
        return (f"board warp ({unit}): c_x {c[0]:+.4g} ± {s[0]:.2g}, c_y {c[1]:+.4g} ± "
                f"{s[1]:.2g} ({z[0]:.1f}σ, {z[1]:.1f}σ from flat; --flat-board turns it off)")


def warp_start(*estimates) -> np.ndarray:
    """The mean of the given :class:`WarpEstimate` s' coefficients (0 without any)."""
    cs = [e.coefficients for e in estimates if e is not None]
    return np.mean(cs, axis=0) if cs else np.zeros(len(WARP_NAMES))


def warp_estimate(warp: BoardWarp | None, c: np.ndarray | None, cov: np.ndarray,
                  k: int) -> WarpEstimate | None:
    """The :class:`WarpEstimate` of coefficients ``c`` whose covariance is ``cov[k:k+2,
    k:k+2]`` of a bundle's shared covariance (None without a warp)."""
    if warp is None:
        return None
    block = np.array(cov[k:k + BoardWarp.n, k:k + BoardWarp.n], float)
    return WarpEstimate(np.asarray(c, float).copy(), np.sqrt(np.maximum(np.diag(block), 0)),
                        block, warp.extent.copy())
