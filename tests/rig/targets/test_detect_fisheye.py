"""The chessboard detector on a ~180° fisheye: boards centred up to 80° off-axis, where their
rows and columns are strongly curved, give every returned corner within 0.5 px of the
renderer's truth and under its own id; and the bias of the point-symmetry fit on a curved
grid is the one :func:`rig.targets.saddles.curvature_bias` predicts."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rig.synth.hard_views import FISHEYE_BANDS, HARD_BOARD, hard_fisheye_views
from rig.targets import detect
from rig.targets.boards import parse_board
from rig.targets.saddles import curvature_bias, symmetric_corners


@pytest.fixture(scope="module")
def fisheye_views():
    # Two boards in each band (centre, mid, edge): view i is in band i mod 3.
    return hard_fisheye_views(6, seed=11)


def test_fisheye_views_every_corner_right(fisheye_views):
    board = parse_board(HARD_BOARD)
    errors, found = [], np.zeros(len(fisheye_views), bool)
    for i, v in enumerate(fisheye_views):
        d = detect(v.image, board)
        if not d.found:
            continue
        found[i] = True
        assert len(np.unique(d.ids)) == len(d.ids)
        assert len(d.ids) + len(d.dropped_ids) == board.n_points
        # Ids right: each corner is nearest to the truth of its own id.
        nearest = np.argmin(np.linalg.norm(d.corners[:, None] - v.uv_true[None], axis=-1),
                            axis=1)
        np.testing.assert_array_equal(nearest, d.ids)
        errors.append(np.linalg.norm(d.corners - v.uv_true[d.ids], axis=1))
    e = np.concatenate(errors)
    edge = [i for i, v in enumerate(fisheye_views) if v.off_axis_deg >= FISHEYE_BANDS[-1][0]]
    print(f"found {found.sum()} of {len(fisheye_views)} (edge {found[edge].sum()} of "
          f"{len(edge)}); {len(e)} corners: median {np.median(e):.4f} px, max {e.max():.3f}")
    assert len(edge) == 2 and found[edge].all() and found.sum() >= 5
    assert e.max() <= 0.5
    # ≥ 700 corners: the median is known to about ±0.002 px (the bench's 0.015), so the
    # pinhole set's goal is the bound.
    assert len(e) >= 700 and np.median(e) <= 0.03


def _curved_corner_image(c, F, Q, size=61, supersample=8, blur=1.0):
    """A chessboard X-junction at pixel ``c`` seen through the quadratic map
    ``u(a) = c + F a + ½ Q(a)`` of grid coordinates ``a`` (one square per unit)."""
    off = (np.arange(supersample) + 0.5) / supersample - 0.5
    v, u = np.mgrid[0:size, 0:size].astype(float)
    uv = np.stack(np.broadcast_arrays(u[..., None, None] + off[None, None, None, :],
                                      v[..., None, None] + off[None, None, :, None]), axis=-1)
    Fi = np.linalg.inv(F)
    a = (uv - c) @ Fi.T
    for _ in range(8):  # Newton: F a + ½ Q(a) = uv − c (quadratic convergence)
        quad = 0.5 * (Q[0] * a[..., :1] ** 2 + 2 * Q[1] * a[..., :1] * a[..., 1:]
                      + Q[2] * a[..., 1:] ** 2)
        r = c + a @ F.T + quad - uv
        J = F + np.stack([Q[0] * a[..., :1] + Q[1] * a[..., 1:],
                          Q[1] * a[..., :1] + Q[2] * a[..., 1:]], axis=-1)
        a = a - np.linalg.solve(J, r[..., None])[..., 0]
    dark = (np.floor(a[..., 0]) + np.floor(a[..., 1])) % 2 == 0
    img = np.where(dark, 30.0, 220.0).mean(axis=(2, 3))
    return np.clip(np.rint(cv2.GaussianBlur(img, (0, 0), blur)), 0, 255).astype(np.uint8)


def test_curvature_bias_matches_the_fit_on_a_curved_grid():
    c = np.array([30.3, 29.8])
    F = np.array([[20.0, 3.0], [-2.0, 18.0]])  # columns u_x, u_y: squares of ~20 px
    Q = np.array([[0.0, 2.0], [0.5, 0.3], [1.5, 0.0]])  # u_xx, u_xy, u_yy (pixels)
    img = _curved_corner_image(c, F, Q)
    radius = np.array([9.0])  # ½ the neighbour distance, as the detector's window
    uv, last, _, _ = symmetric_corners(img, c[None] + 0.3, radius)
    assert last[0] < 1e-2
    derivatives = np.concatenate([F.T, Q])[None]  # u_x, u_y, u_xx, u_xy, u_yy
    d = curvature_bias(img, uv, radius, derivatives)
    # The curved edges move the centre of symmetry by about a third of their sagitta at the
    # window's radius; the prediction takes it back.
    assert np.linalg.norm(uv[0] - c) > 0.04
    assert np.linalg.norm(uv[0] - d[0] - c) < 0.2 * np.linalg.norm(uv[0] - c)
    # A straight grid (Q = 0) has no bias to take back.
    flat = _curved_corner_image(c, F, np.zeros((3, 2)))
    uv0, _, _, _ = symmetric_corners(flat, c[None] + 0.3, radius)
    assert np.linalg.norm(uv0[0] - c) < 0.02
    np.testing.assert_allclose(curvature_bias(flat, uv0, radius,
                                              np.concatenate([F.T, np.zeros((3, 2))])[None]),
                               0.0, atol=1e-12)
