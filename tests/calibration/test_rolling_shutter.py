"""The line delay of a rolling shutter (calibration.rolling_shutter) against exact truth.

The truth (:func:`rig.synth.rolling_shutter.rolling_shutter_views`) solves each corner's
implicit row exactly, on a board that turns, moves and accelerates; the calibration fits the
first-order model of eq. (2) with velocities from the neighbouring frames.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import CameraModel, calibrate_camera
from calibration.errors import InvalidInputError
from calibration.refine import BundleProblem, Observations
from calibration.rolling_shutter import (
    LINE_DELAY_NAME,
    ImageVelocities,
    RollingShutter,
    velocity_field,
    view_velocities,
    view_velocity_noise,
)
from rig.synth.rolling_shutter import rolling_shutter_views

CAMERA = CameraModel(600, 600, 320, 240, dist=(-0.2, 0.05, 0.0, 0.0), image_size=(640, 480))
DELAY = 30e-6  # s per row: a 14 ms readout of 480 rows
FPS = 30.0


def _views(seed: int, line_delay: float, n_views: int = 12, noise: float = 0.1):
    """Object points, the views' corners, their velocities (px/s) and the true poses."""
    obj, frames, rv, tv = rolling_shutter_views(CAMERA, n_views, line_delay,
                                                np.random.default_rng(seed), fps=FPS,
                                                noise=noise)
    ids = np.arange(len(obj[0]))
    central = np.array([-0.5, 0.5]) * FPS  # eq. (3): the central difference
    vel = [view_velocities(ids, f[1], [(ids, f[0]), (ids, f[2])], central) for f in frames]
    return obj, [f[1] for f in frames], vel, (rv, tv)


def test_velocities_of_a_uniform_motion_are_exact_and_fill_missing_corners():
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 600, (30, 2))
    ids = np.arange(30)
    v_true = np.array([120.0, -45.0])  # px/s: a translation of the image
    before = (ids[:25], uv[:25] - v_true / FPS)  # the last 5 corners missing
    after = (ids, uv + v_true / FPS)
    np.testing.assert_allclose(view_velocities(ids, uv, [before, after], [-FPS / 2, FPS / 2]),
                               np.tile(v_true, (30, 1)), atol=1e-9)
    # the view and one neighbour: the one-sided difference
    np.testing.assert_allclose(view_velocities(ids, uv, [(ids, uv), after], [-FPS, FPS]),
                               np.tile(v_true, (30, 1)), atol=1e-9)
    # no corner seen in every frame: no motion known
    assert not view_velocities(ids, uv, [(ids[:0], uv[:0]), after], [-FPS, FPS]).any()
    # the field is quadratic: an affine velocity field is reproduced exactly elsewhere
    A = np.array([[0.1, -0.05], [0.02, 0.3]])
    field = uv @ A.T + v_true
    q = rng.uniform(0, 600, (5, 2))
    np.testing.assert_allclose(velocity_field(uv, field, np.ones(30, bool), q),
                               q @ A.T + v_true, atol=1e-8)


def test_the_line_delay_column_matches_finite_differences():
    obj, img, vel, (rv, tv) = _views(1, DELAY, n_views=3)
    obs = Observations.from_lists(obj, img)
    rng = np.random.default_rng(4)  # with accelerations (px/s²), eq. (6)
    vel = ImageVelocities(vel, acceleration=[rng.normal(0, 900, v.shape) for v in vel])
    rolling = RollingShutter.of(obs.uv, vel, CAMERA.image_size[1])
    free = np.array([True] * 4 + [False] + [True] * 4)
    problem = BundleProblem(obs, CAMERA.params, free, rolling=rolling)
    x = problem.pack(CAMERA.params, rv, tv, line_delay=27.0)
    k = problem.k_rs
    h = 1e-4
    xp, xm = x.copy(), x.copy()
    xp[k] += h
    xm[k] -= h
    numeric = (problem.residuals(xp) - problem.residuals(xm)) / (2 * h)
    np.testing.assert_allclose(problem.dense_jacobian(x)[:, k], numeric, atol=1e-9)
    _, J = problem.jacobian_rows(x)  # the Schur solver's rows carry the same column
    np.testing.assert_allclose(J[:, k].transpose(0, 2, 1)[obs.mask].reshape(-1), numeric,
                               atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_line_delay_is_found_within_5_percent_and_3_sigma(seed):
    obj, img, vel, _ = _views(seed, DELAY)
    res = calibrate_camera(obj, img, CAMERA.image_size, image_velocities=vel)
    rs = res.rolling_shutter
    truth = 1e6 * DELAY
    assert abs(rs.line_delay - truth) < 0.05 * truth
    assert abs(rs.line_delay - truth) < 3 * rs.std
    assert 0 < rs.std < 0.05 * truth  # the views do determine it
    assert LINE_DELAY_NAME in res.shared_names
    assert abs(rs.readout - DELAY * 479) < 0.05 * DELAY * 479
    assert "rolling shutter: line delay" in res.summary()
    assert res.to_dict()["rolling_shutter"]["unit"] == "us/row"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_global_shutter_gives_a_delay_within_3_sigma_of_zero(seed):
    obj, img, vel, _ = _views(seed, 0.0)
    rs = calibrate_camera(obj, img, CAMERA.image_size, image_velocities=vel).rolling_shutter
    assert abs(rs.line_delay) < 3 * rs.std


def test_the_sigma_of_the_line_delay_matches_its_spread():
    """z = (d − truth) / σ over 16 draws: mean near 0, spread near 1."""
    z = []
    for seed in range(16):
        obj, img, vel, _ = _views(100 + seed, DELAY, n_views=8)
        rs = calibrate_camera(obj, img, CAMERA.image_size, image_velocities=vel,
                              flat_board=True).rolling_shutter
        z.append((rs.line_delay - 1e6 * DELAY) / rs.std)
    assert abs(np.mean(z)) < 0.8
    assert 0.6 < np.std(z) < 1.6


def test_intrinsics_with_the_model_as_accurate_as_a_global_shutter_and_worse_without():
    """Same poses and motion, rendered on a rolling and on a global shutter."""
    err = {"rolling, modelled": [], "global": [], "rolling, unmodelled": []}
    for seed in range(5):
        obj, img, vel, _ = _views(seed, DELAY)
        rs = calibrate_camera(obj, img, CAMERA.image_size, image_velocities=vel)
        assert abs(rs.camera.fx - CAMERA.fx) < 3 * rs.std["fx"]
        err["rolling, modelled"].append(abs(rs.camera.fx - CAMERA.fx))
        err["rolling, unmodelled"].append(
            abs(calibrate_camera(obj, img, CAMERA.image_size).camera.fx - CAMERA.fx))
        obj, img, _, _ = _views(seed, 0.0)
        err["global"].append(abs(calibrate_camera(obj, img, CAMERA.image_size).camera.fx
                                 - CAMERA.fx))
    med = {k: float(np.median(v)) for k, v in err.items()}
    assert med["rolling, modelled"] < 1.5 * med["global"] + 0.1, med
    assert med["rolling, unmodelled"] > 4 * med["rolling, modelled"], med


def test_velocities_are_checked_against_the_views():
    obj, img, vel, _ = _views(0, DELAY, n_views=3)
    with pytest.raises(InvalidInputError, match="view 1"):
        calibrate_camera(obj, img, CAMERA.image_size,
                         image_velocities=[vel[0], vel[1][:5], vel[2]])
    with pytest.raises(InvalidInputError, match="2 views of image velocities"):
        calibrate_camera(obj, img, CAMERA.image_size, image_velocities=vel[:2])


RIGHT = CameraModel(610, 605, 325, 236, dist=(-0.18, 0.04, 0, 0), image_size=(640, 480))
T_RIGHT_LEFT = np.eye(4)
T_RIGHT_LEFT[:3, 3] = [-0.05, 0.0, 0.0]
RIGHT_DELAY = 20e-6


def _rig_views(seed: int, n_views: int = 12, noise: float = 0.1):
    """A synchronized rig's views (both cameras start their frames together), each camera
    on its own rolling shutter; the views whose corners all fall inside both images."""
    obj, fl, _, _, fr = rolling_shutter_views(CAMERA, n_views + 6, DELAY,
                                              np.random.default_rng(seed), noise=noise,
                                              right=(RIGHT, T_RIGHT_LEFT, RIGHT_DELAY))
    inside = [k for k in range(len(obj)) if all(
        np.all((f[1] > 0) & (f[1] < np.array(cam.image_size) - 1))
        for f, cam in ((fl[k], CAMERA), (fr[k], RIGHT)))][:n_views]
    ids = np.arange(len(obj[0]))
    central = np.array([-0.5, 0.5]) * FPS

    def vel(frames):
        return [view_velocities(ids, frames[k][1], [(ids, frames[k][0]), (ids, frames[k][2])],
                                central) for k in inside]
    return ([obj[k] for k in inside], [fl[k][1] for k in inside],
            [fr[k][1] for k in inside], (vel(fl), vel(fr)))


def test_the_rigs_line_delay_columns_match_finite_differences():
    from calibration.stereo import StereoProblem

    obj, left, right, (vl, vr) = _rig_views(2, n_views=3)
    obs = Observations.from_lists(obj, left)
    uv_r = Observations.from_lists(obj, right).uv
    rng = np.random.default_rng(5)  # with accelerations (px/s²), eq. (6)
    vl, vr = (ImageVelocities(v, acceleration=[rng.normal(0, 900, w.shape) for w in v])
              for v in (vl, vr))
    rolling = (RollingShutter.of(obs.uv, vl, 480), RollingShutter.of(uv_r, vr, 480))
    free = np.array([True] * 4 + [False] + [True] * 4)
    problem = StereoProblem(obs, uv_r, CAMERA.params, RIGHT.params, free, free,
                            rolling=rolling)
    rng = np.random.default_rng(0)
    x = problem.pack(CAMERA.params, RIGHT.params, np.zeros(3), T_RIGHT_LEFT[:3, 3],
                     rng.normal(0, 0.3, (3, 3)), np.tile([0.0, 0.0, 0.5], (3, 1)),
                     line_delays=[27.0, 22.0])
    _, J = problem.jacobian_rows(x)  # (V, K, 4, N)
    k = problem.ml + problem.mr
    for col in (k, k + 1):
        xp, xm = x.copy(), x.copy()
        xp[col] += 1e-4
        xm[col] -= 1e-4
        gp, gm = problem.residual_grids(xp), problem.residual_grids(xm)
        numeric = -np.concatenate([gp[0] - gm[0], gp[1] - gm[1]], axis=-1) / 2e-4
        np.testing.assert_allclose(J[:, col].transpose(0, 2, 1), numeric, atol=1e-8)


def test_a_rigs_two_line_delays_are_found_in_the_joint_solve():
    from calibration import calibrate_stereo

    obj, left, right, velocities = _rig_views(0)
    res = calibrate_stereo(obj, left, right, CAMERA.image_size, image_velocities=velocities)
    without = calibrate_stereo(obj, left, right, CAMERA.image_size)
    for est, truth in ((res.rolling_shutter_left, DELAY), (res.rolling_shutter_right,
                                                           RIGHT_DELAY)):
        assert abs(est.line_delay - 1e6 * truth) < min(0.05e6 * truth, 3 * est.std)
    assert f"left.{LINE_DELAY_NAME}" in res.covariance_names
    assert "left rolling shutter: line delay" in res.summary()
    # the model matters for the rig too: the baseline and fx
    assert abs(res.baseline - 0.05) < 3 * np.linalg.norm(res.std["T"])
    assert abs(without.baseline - 0.05) > 3 * abs(res.baseline - 0.05)
    assert abs(without.left.fx - CAMERA.fx) > 3 * abs(res.left.fx - CAMERA.fx)


def test_the_velocity_noise_map_predicts_the_velocities_spread():
    """Eq. (5) against Monte Carlo: the five-point velocities of a view whose neighbouring
    frames carry independent noise of 0.1 px spread as σ² A Aᵀ says (some corners unseen in
    one frame, so the field fills them)."""
    rng = np.random.default_rng(3)
    uv = np.stack(np.meshgrid(np.linspace(50, 550, 9), np.linspace(40, 400, 6)),
                  -1).reshape(-1, 2)
    ids = np.arange(len(uv))
    h, sigma = 1 / 30, 0.1
    w = np.array([1, -8, 0, 8, -1]) / (12 * h)
    motion = np.array([150.0, -60.0])
    seen = [ids, ids[4:], ids, ids, ids]
    truth = [uv + (f - 2) * h * motion for f in range(5)]
    draws = np.array([view_velocities(ids, uv, [(s, (t + rng.normal(0, sigma, t.shape))[s])
                                                for s, t in zip(seen, truth, strict=True)], w)
                      for _ in range(3000)])
    A = view_velocity_noise(ids, uv, [(s, truth[f][s]) for f, s in enumerate(seen)], w)
    predicted = sigma**2 * A @ A.T
    np.testing.assert_allclose(draws.mean(axis=0), np.tile(motion, (len(uv), 1)), atol=0.3)
    for c in (0, 1):
        np.testing.assert_allclose(np.cov(draws[:, :, c].T), predicted,
                                   atol=0.08 * predicted.max())
    assert not A[:, :4].any()  # corners a frame lacks carry no measured velocity
    kept = ImageVelocities([np.zeros((3, 2))] * 4, [np.eye(3) * k for k in range(4)])[1::2]
    assert isinstance(kept, ImageVelocities) and [a[0, 0] for a in kept.noise] == [1, 3]


def test_the_line_delays_sigma_holds_where_the_velocities_noise_counts():
    """At 240 fps (the same board motion, 1.25 px per frame) the neighbouring frames are 4 ms
    apart: the velocities' own noise is a part of the delay's error, which its σ takes in
    (eq. (5)): z over 24 draws spreads as 1."""
    fps, z, grew = 240.0, [], []
    for seed in range(24):
        obj, frames, _, _ = rolling_shutter_views(CAMERA, 8, DELAY,
                                                  np.random.default_rng(500 + seed),
                                                  fps=fps, speed_px=300 / fps,
                                                  acceleration=3.0)
        ids, w = np.arange(len(obj[0])), np.array([-0.5, 0.5]) * fps
        around = [[(ids, f[0]), (ids, f[2])] for f in frames]
        vel = [view_velocities(ids, f[1], a, w) for f, a in zip(frames, around, strict=True)]
        noisy = ImageVelocities(vel, [view_velocity_noise(ids, f[1], a, w)
                                      for f, a in zip(frames, around, strict=True)])
        img = [f[1] for f in frames]
        rs, exact = (calibrate_camera(obj, img, CAMERA.image_size, image_velocities=v,
                                      flat_board=True).rolling_shutter for v in (noisy, vel))
        z.append((rs.line_delay - 1e6 * DELAY) / rs.std)
        grew.append(rs.std / exact.std)
        assert rs.line_delay == pytest.approx(exact.line_delay)  # the estimate is unchanged
    assert 0.7 < np.sqrt(np.mean(np.square(z))) < 1.3, z
    assert 1.03 < np.median(grew) < 1.3, grew


@pytest.mark.slow
def test_a_splined_lens_with_a_rolling_shutter_chooses_its_curvature_weight():
    """The weight's leave-one-view-out choice and its re-solve carry the line delay: the
    weight is the views' (not the default's kept), the delay within 3σ of the truth."""
    obj, frames, _, _ = rolling_shutter_views(CAMERA, 20, DELAY, np.random.default_rng(1),
                                              fps=FPS, noise=0.1)
    ids, w = np.arange(len(obj[0])), np.array([-0.5, 0.5]) * FPS
    vel = [view_velocities(ids, f[1], [(ids, f[0]), (ids, f[2])], w) for f in frames]
    res = calibrate_camera(obj, [f[1] for f in frames], CAMERA.image_size, lens="splined",
                           image_velocities=vel)
    assert res.spline_weight is not None and "-curv" in res.camera.lens
    rs = res.rolling_shutter
    assert abs(rs.line_delay - 1e6 * DELAY) < 3 * rs.std
    assert abs(res.camera.fx - CAMERA.fx) < 3 * res.std["fx"] + 0.5
