"""Diverse subsets of views: the greedy farthest-point order, and cross-validation folds.

The view selection of ``rig calibrate`` (:func:`rig.detection.selection.select_views`) keeps the
first views of :func:`farthest_point_order` in the space of the board's X, Y, size and skew
in the image (ROS ``camera_calibration``'s measures).  The same order deals the views into
cross-validation folds (:func:`diversity_folds`): rank j goes to fold j mod K, so each fold
is itself a spread-out sample of the views and each training set (the other folds) still
covers what the views cover — no fold holds out, say, every board near the image corners.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidInputError


def farthest_point_order(features: np.ndarray, n: int | None = None) -> np.ndarray:
    """Greedy farthest-point order of the views.

    The first is the view farthest from the mean; each next one is the view farthest from
    all chosen so far (the largest distance to its nearest chosen view).

    Parameters
    ----------
    features : array, shape (V, F)
        Already scaled (e.g. by ROS's ranges).
    n : int, optional
        How many to order (default all V).

    Returns
    -------
    order : array of int, shape (min(V, n),)
        View indices, in the order chosen.
    """
    features = np.asarray(features, dtype=float)
    V = len(features)
    n = V if n is None else min(int(n), V)
    if n <= 0:
        return np.zeros(0, dtype=int)
    chosen = [int(np.argmax(np.linalg.norm(features - features.mean(0), axis=1)))]
    d = np.linalg.norm(features - features[chosen[0]], axis=1)
    while len(chosen) < n:
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(features - features[k], axis=1))
    return np.asarray(chosen, dtype=int)


def diversity_folds(features: np.ndarray, n_folds: int) -> np.ndarray:
    """Assign V views to ``n_folds`` folds by their rank in :func:`farthest_point_order`.

    Parameters
    ----------
    features : array, shape (V, F)
    n_folds : int
        2 ≤ n_folds ≤ V.

    Returns
    -------
    fold : array of int, shape (V,)
        The fold (0 … n_folds − 1) of each view; fold sizes differ by at most one.
    """
    V = len(features)
    if not 2 <= n_folds <= V:
        raise InvalidInputError(f"n_folds must be between 2 and the number of views ({V}), "
                                f"got {n_folds}")
    fold = np.empty(V, dtype=int)
    fold[farthest_point_order(features)] = np.arange(V) % n_folds
    return fold


def point_features(image_points, image_size) -> np.ndarray:
    """ROS's X, Y and size of each view, from the moments of its image points.

    X, Y: the points' centroid over the image width and height; size: the square root of
    the area over the image area, the area taken as 12 √det(cov) (exact for points spread
    uniformly over a rectangle).  The fold rule's features when the caller has no board
    (``rig`` passes the measures of its view selection instead).

    Parameters
    ----------
    image_points : list of arrays, shape (N_i, 2)
    image_size : (width, height)

    Returns
    -------
    features : array, shape (V, 3)
    """
    w, h = image_size
    out = []
    for uv in image_points:
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        cov = np.cov(uv.T) if len(uv) > 2 else np.zeros((2, 2))
        area = 12.0 * np.sqrt(max(float(np.linalg.det(cov)), 0.0))
        out.append([uv[:, 0].mean() / w, uv[:, 1].mean() / h, np.sqrt(area / (w * h))])
    return np.array(out)


def within_reach(image_points, folds: np.ndarray, image_size) -> list:
    """Which held-out points lie within the reach of their fold's training views.

    A held-out point farther from the image centre than every training point of its fold
    would score the trained lens where it was never fitted: an extrapolation (a rational
    lens's denominator can reach a root there — measured: a view reaching 62° off-axis
    held out from views reaching 55° scored 8 px), not the lens the final calibration,
    fitted to every view, has.  Those points are left out of the held-out error, for every
    candidate alike.

    Parameters
    ----------
    image_points : list of arrays, shape (N_i, 2)
    folds : array of int, shape (V,)
    image_size : (width, height)

    Returns
    -------
    masks : list of bool arrays, shape (N_i,)
    """
    w, h = image_size
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    radius = [np.linalg.norm(np.asarray(uv) - centre, axis=1) for uv in image_points]
    reach = {k: max(radius[i].max() for i in np.nonzero(folds != k)[0])
             for k in range(int(folds.max()) + 1)}
    return [r <= reach[int(k)] for r, k in zip(radius, folds, strict=True)]
