"""The time offset's σ in the rig's covariance, against a recalibration with shifted corners.

Corners are exact projections of a smooth board path (rig.synth.motion) plus noise; their
true velocities are finite differences of the path's projections.  Moving every right
corner by ``v ε`` (what an offset error ε does to interpolated corners) and calibrating
again must move the rig by ``g ε`` (:func:`offset_gradient`, first order).
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import calibrate_stereo
from calibration.poses import rvec_from_rotation
from rig.stereo.offset_covariance import offset_gradient, with_offset_uncertainty
from rig.synth.motion import projected_track, smooth_board_path
from rig.synth.render import default_rig
from rig.targets.boards import parse_board

BOARD = parse_board("chessboard:9x6:0.035")
RIG = default_rig()


@pytest.fixture(scope="module")
def views():
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = RIG.R, RIG.T
    path = smooth_board_path(RIG, BOARD, -1.0, 5.0, 30.0, 10.0, seed=1)
    rng = np.random.default_rng(0)
    s = np.arange(0, 4, 1 / 30)[::4]
    left = projected_track(path, BOARD, RIG.left, np.eye(4), s, s, 0.05, rng)
    right = projected_track(path, BOARD, RIG.right, T, s, s, 0.05, rng)
    dt = 1e-5
    ahead = projected_track(path, BOARD, RIG.right, T, s + dt, s, 0.0, rng)
    exact = projected_track(path, BOARD, RIG.right, T, s, s, 0.0, rng)
    ks = [k for k in range(len(s)) if len(left.ids[k]) and len(right.ids[k])
          and len(ahead.ids[k])]
    X = BOARD.object_points()
    return ([X] * len(ks), [left.corners[k] for k in ks], [right.corners[k] for k in ks],
            [(ahead.corners[k] - exact.corners[k]) / dt for k in ks])


def test_offset_gradient_is_what_a_recalibration_moves(views):
    obj, uv_l, uv_r, vel = views
    res = calibrate_stereo(obj, uv_l, uv_r, RIG.left.image_size)
    g = offset_gradient(res, obj, uv_l, uv_r, vel)
    eps = 5e-4  # s: 0.015 frame, corners moved by about 0.15 px
    moved = calibrate_stereo(obj, uv_l, [u + v * eps for u, v in zip(uv_r, vel, strict=True)],
                             RIG.left.image_size)
    fd = np.r_[rvec_from_rotation(moved.R @ res.R.T), moved.T - res.T] / eps
    got = g[-6:]
    assert np.linalg.norm(got - fd) <= 0.15 * np.linalg.norm(fd)
    names = list(res.covariance_names)
    i = names.index("left.fx")
    assert g[i] == pytest.approx((moved.left.fx - res.left.fx) / eps, rel=0.15)


def test_the_offset_widens_the_covariance_by_its_own_share(views):
    obj, uv_l, uv_r, vel = views
    res = calibrate_stereo(obj, uv_l, uv_r, RIG.left.image_size)
    g = offset_gradient(res, obj, uv_l, uv_r, vel)
    std_s = 0.01 / 30
    wide, added = with_offset_uncertainty(res, obj, uv_l, uv_r, vel, std_s)
    # variances add: σ² = σ_noise² + (σ_δ g)²
    np.testing.assert_allclose(wide.std["T"] ** 2, res.std["T"] ** 2 + (std_s * g[-3:]) ** 2,
                               rtol=1e-9)
    assert np.all(wide.std["rvec"] >= res.std["rvec"])
    assert added["rotation_deg"] == pytest.approx(
        np.degrees(np.linalg.norm(std_s * g[-6:-3])), rel=1e-9)
    # no offset uncertainty adds nothing
    same, _ = with_offset_uncertainty(res, obj, uv_l, uv_r, vel, 0.0)
    np.testing.assert_allclose(same.covariance, res.covariance)
