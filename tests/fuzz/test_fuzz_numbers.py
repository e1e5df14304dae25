"""Fuzz: numbers the library consumes: calibration's ``f_scale`` and the scale of the board's
points, triangulation's ``pixel_sigma``, and pixels anywhere within an image size of a
strongly distorted fisheye or rational rig's images (a point "in front" must be a point:
finite, with its covariance, reprojecting onto its pixels)."""

import numpy as np
import pytest
from hypothesis import strategies as st

from calibration import calibrate_camera
from calibration.camera import CameraModel
from calibration.lenses import lens_limits
from rig.stereo.rig import StereoRig
from rig.synth.paper_sim import PAPER_CAMERA, simulate_views
from tests.fuzz.fuzzing import BUDGETS, check_parser, is_finite

SIZE = (640, 480)
_floats = st.one_of(st.sampled_from([0.0, -1.0, 1e-300, 1e-9, 0.5, 1.0, 3.0, 1e6, 1e7, 1e200,
                                     1e300, float("inf"), float("-inf"), float("nan")]),
                    st.floats(allow_nan=True, allow_infinity=True))
_scales = st.sampled_from([1e-300, 1e-200, 1e-12, 1e-9, 1e-3, 1.0, 1e3, 1e9, 1e12, 1e200,
                           1e300])


@pytest.fixture(scope="module")
def views():
    obj, img, *_ = simulate_views(PAPER_CAMERA, 4, 0.2, np.random.default_rng(11))
    return obj, img


@pytest.mark.parametrize("profile", BUDGETS)
def test_calibration_scales(profile, views):
    obj, img = views

    def parse(args):
        scale, f_scale = args
        return calibrate_camera([X * scale for X in obj], img, PAPER_CAMERA.image_size,
                                loss="huber", f_scale=f_scale)

    def valid(result):
        assert is_finite(result.camera.K, result.camera.dist) and result.camera.fx > 0

    # a calibration per example: 30 in the default run
    check_parser(profile, st.tuples(_scales, _floats), parse, valid, max_examples=30)


@st.composite
def wide_rigs(draw):
    lens = draw(st.sampled_from(["fisheye", "rational"]))
    c = st.floats(-0.6, 0.6)
    dist = ([draw(c) for _ in range(4)] if lens == "fisheye" else
            [draw(c), draw(c), 0.0, 0.0, draw(c), draw(c), draw(c), draw(c)])
    cam = CameraModel(400.0, 400.0, 320.0, 240.0, dist=dist, lens=lens, image_size=SIZE)
    return StereoRig(cam, cam, np.eye(3), np.array([-0.1, 0.0, 0.0]))


@pytest.mark.parametrize("profile", BUDGETS)
def test_pixels_around_wide_lenses(profile):
    pixels = st.lists(st.tuples(st.floats(-640, 1280), st.floats(-480, 960),
                                st.floats(-60, 60), st.floats(-3, 3)), min_size=1, max_size=8)

    def parse(args):
        rig, rows = args
        rows = np.asarray(rows)
        uv_l = rows[:, :2]
        uv_r = uv_l - rows[:, 2:]
        return rig, uv_l, uv_r, rig.triangulate(uv_l, uv_r, pixel_sigma=0.5)

    def valid(result):
        rig, uv_l, uv_r, tri = result
        front = tri.in_front
        assert not (front & ~tri.in_lens).any()
        assert np.isnan(tri.X_left[~tri.in_lens]).all()
        # both pixels of a point in front have a ray (parallel rays, zero disparity, may
        # still put it far away, with a singular covariance: converged is False then)
        _, r_d_max = lens_limits(rig.left.dist, rig.left.lens)
        for uv in (uv_l, uv_r):
            assert np.all(np.hypot(*((uv[front] - [320.0, 240.0]) / 400.0).T) < r_d_max)
        good = front & tri.converged
        assert is_finite(tri.X_left[good], tri.cov_left[good])

    check_parser(profile, st.tuples(wide_rigs(), pixels), parse, valid)


@pytest.mark.parametrize("profile", BUDGETS)
def test_pixel_sigma(profile):
    rig = StereoRig(PAPER_CAMERA, PAPER_CAMERA, np.eye(3), np.array([-0.1, 0.0, 0.0]))
    uv = np.array([[400.0, 300.0], [200.0, 100.0]])

    def parse(sigma):
        return rig.triangulate(uv, uv - [30.0, 0.0], pixel_sigma=sigma)

    def valid(tri):
        assert is_finite(tri.cov_left) and tri.pixel_sigma <= 1e6

    check_parser(profile, _floats, parse, valid)
