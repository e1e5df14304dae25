"""The noise interpolated views share, against a Monte Carlo of the refinement's response.

A synthetic rig's free-running tracks (rig.synth.motion, 0.02 px noise, the right camera
7.4 frames after the left) are paired from both cameras' frames; twelve consecutive pairs
share most of their frames.  Frame noise is drawn, carried into the views' corners by the
pairs' own weights, and the shared parameters' Gauss–Newton response to it is computed by
the refinement's own normal equations (the gradient's change, solved with the arrowhead
blocks) — independent of the sandwich the module builds from the Jacobian rows.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import calibrate_stereo
from rig.detection.cross_interpolation import pair_cross
from rig.stereo.interpolation_covariance import (
    interpolation_covariance,
    with_interpolation_noise,
)
from rig.stereo.stereo_response import solve_arrowhead, stereo_problem
from rig.synth.render import default_rig
from rig.targets.boards import parse_board
from tests.rig.detection.test_offset_refine import free_running_tracks

BOARD = parse_board("chessboard:9x6:0.035")
RIG = default_rig()
FPS = 30.0
NOISE = 0.02


class _Rig:
    left, right, R, T = RIG.left, RIG.right, RIG.R, np.asarray(RIG.T, float)


@pytest.fixture(scope="module")
def views():
    left, right = free_running_tracks(3, 5, 60, NOISE)
    pairs, _, info = pair_cross(left, right, 7.4 / FPS, 0.0, BOARD.object_points(),
                                RIG.left.image_size, stereo=_Rig(), iterations=1)
    sel = [p for p in pairs if info.cross.weights.get(p[0]) is not None][5:17]
    X = BOARD.object_points()
    args = ([X[p[1]] for p in sel], [p[2] for p in sel], [p[3] for p in sel])
    result = calibrate_stereo(*args, RIG.left.image_size, flat_board=True)
    return result, args, [p[1] for p in sel], [info.cross.weights[p[0]] for p in sel]


def _monte_carlo(result, args, ids, weights, n_draws, rng):
    """Sample covariance of the shared parameters' response to drawn frame noise."""
    problem, x = stereo_problem(result, *args)
    _, A, B, C, g_i, g_p = problem.normal_blocks(x)
    uv_l0, uv_r0 = problem.obs.uv.copy(), problem.uv_r.copy()
    n_frames = 1 + max(int(f) for w in weights for side in w for f in side[0])
    steps = []
    for _ in range(n_draws):
        noise = rng.normal(0.0, NOISE, (2, n_frames, len(BOARD.object_points()), 2))
        d_l, d_r = np.zeros_like(uv_l0), np.zeros_like(uv_r0)
        for v, (w, i) in enumerate(zip(weights, ids, strict=True)):
            d_l[v, :len(i)] = np.einsum("f,fnd->nd", w[0][1], noise[0][w[0][0]][:, i])
            d_r[v, :len(i)] = np.einsum("f,fnd->nd", w[1][1], noise[1][w[1][0]][:, i])
        problem.obs.uv, problem.uv_r = uv_l0 + d_l, uv_r0 + d_r
        _, _, _, _, h_i, h_p = problem.normal_blocks(x)
        steps.append(solve_arrowhead((A, B, C), h_i - g_i, h_p - g_p)[0])
    problem.obs.uv, problem.uv_r = uv_l0, uv_r0
    return np.cov(np.array(steps).T)


def test_the_sandwich_is_the_spread_of_the_refinements_response(views):
    result, args, ids, weights = views
    corr, indep = interpolation_covariance(result, *args, ids, weights, (NOISE, NOISE))
    mc = _monte_carlo(result, args, ids, weights, 400, np.random.default_rng(0))
    for block in (slice(-6, -3), slice(-3, None)):  # rvec, T
        got, want = np.trace(corr[block, block]), np.trace(mc[block, block])
        assert got == pytest.approx(want, rel=0.15)  # measured 5 %, 0.3 %
    # the shared frames matter: the views taken as independent miss half the variance
    assert np.trace(indep[-6:-3, -6:-3]) < 0.7 * np.trace(corr[-6:-3, -6:-3])


def test_views_of_their_own_frames_leave_the_covariance_as_it_was(views):
    result, args, ids, weights = views
    own = [((np.array([10 * v]), np.array([1.0])), (np.array([10 * v]), np.array([1.0])))
           for v in range(len(ids))]
    corr, indep = interpolation_covariance(result, *args, ids, own, (NOISE, NOISE))
    assert np.allclose(corr, indep, rtol=1e-9, atol=1e-12 * np.abs(indep).max())
    widened, info = with_interpolation_noise(result, *args, ids, own, (NOISE, NOISE),
                                             residuals=False)
    assert np.allclose(widened.covariance, result.covariance, rtol=1e-6,
                       atol=1e-9 * np.abs(result.covariance).max())
    assert info["rotation_deg_after"] == pytest.approx(info["rotation_deg"], rel=1e-6)
    # the residuals' part only ever raises it
    raised, info = with_interpolation_noise(result, *args, ids, own, (NOISE, NOISE))
    gap = np.asarray(raised.covariance) - np.asarray(result.covariance)
    assert np.linalg.eigvalsh(0.5 * (gap + gap.T)).min() > -1e-9 * np.abs(gap).max()
    assert info["baseline_std_after"] >= info["baseline_std_before"]
