"""The fisheye start on its hardest views: 175–190° lenses, every board 55–89° off-axis.

Oracle: the refinement started at the truth (poses from the true rays); from stage 1 the
calibration must reach its optimum or one the data cannot tell from it: a cost no more than
Δχ² = 1 above it (½ σ² px² for corners of noise σ) and fx within its 1σ (with 3–6 views
of boards this far off-axis the cost has such neighbouring minima: 175°, seed 1002, fx
388.58 against 386.14 ± 6.0 px, cost 28.083 against 28.065 px², from every start tried).
``tests/bench/bench_fisheye_start.py`` runs the same experiment over more seeds and against
``cv2.fisheye.calibrate``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from calibration import CameraModel, calibrate_camera
from calibration.calibrate import free_parameters
from calibration.refine import Observations, refine
from calibration.stage1 import poses_from_rays
from rig.synth.paper_sim import off_axis_views

SIZE = (1280, 1024)
DIST = (0.03, -0.006, 0.002, -0.0004)
NOISE = 0.3


def _camera(fov_deg: float) -> CameraModel:
    """A fisheye whose image width spans ``fov_deg``."""
    half = np.deg2rad(fov_deg / 2)
    theta_d = half * (1 + sum(k * half ** (2 * i + 2) for i, k in enumerate(DIST)))
    f = (SIZE[0] / 2) / theta_d
    return CameraModel(f, f * 1.002, 641.0, 509.0, dist=DIST, image_size=SIZE, lens="fisheye")


def _views(cam, seed: int):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 7))
    obj, img = off_axis_views(cam, rng, n, 89.0, 55.0, (0.5, 1.2), 50.0)
    return obj, [u + rng.normal(0, NOISE, u.shape) for u in img]


def _from_truth(cam, obj, img):
    obs = Observations.from_lists(obj, img)
    rays = cam.rays(obs.uv.reshape(-1, 2)).reshape(obs.X.shape)
    rv, tv = poses_from_rays(obs.X, rays, obs.mask)
    return refine(obs, cam.params, rv, tv, free_parameters("mao2004", "fisheye"),
                  lens="fisheye")


@pytest.mark.parametrize("fov", [175.0, 190.0])
def test_boards_near_90_degrees_off_axis_reach_the_optimum(fov):
    """Seed 1002 (5 views): the centre points' refinement carried a board behind the camera
    (ConvergenceError) before stage 1 fell back to all points.  Measured over 40 seeds per
    lens (the bench, 3–6 views): 160° 39/39, 175° 37/37, 190° 36/37 (the miss a neighbouring
    minimum at Δχ² 1.5, fx 0.6σ away), cv2.fisheye 8, 2 and 2."""
    cam = _camera(fov)
    for seed in (1002, 1000, 1001, 1003):
        obj, img = _views(cam, seed)
        ref = _from_truth(cam, obj, img)
        r = calibrate_camera(obj, img, SIZE, lens="fisheye", flat_board=True)
        cost = 0.5 * r.rms**2 * r.n_points  # ½ Σ r², as refine's
        assert cost <= ref.cost + 0.5 * NOISE**2, (seed, cost, ref.cost)
        assert abs(r.camera.fx - ref.params[0]) < r.std["fx"], (seed, r.camera.fx, ref.params[0])


def test_the_focal_search_has_no_nan_where_a_focal_length_puts_a_board_behind():
    """A 160° lens, 7 views 40–89° off-axis (seed 1012): a focal length of the search turned
    a board behind the camera (cost inf) and Brent's step through it was NaN, a
    RuntimeWarning; the start must still reach
    the optimum."""
    cam = _camera(160.0)
    rng = np.random.default_rng(1012)
    n = int(rng.integers(4, 9))
    obj, img = off_axis_views(cam, rng, n, 89.0, 40.0, (0.3, 0.8), 45.0)
    img = [u + rng.normal(0, NOISE, u.shape) for u in img]
    ref = _from_truth(cam, obj, img)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # scipy's too, not only ours
        r = calibrate_camera(obj, img, SIZE, lens="fisheye", flat_board=True)
    assert abs(r.camera.fx - ref.params[0]) < r.std["fx"]
