"""Puma560 model: FK and Jacobian against the DH product written here, known flange poses."""

import numpy as np
import pytest
from dh_truth import HI, LO, fk_dh, jac_dh

from guidance import Puma560
from guidance.urdf import make_puma560_urdf


def test_fk_matches_dh_product_at_random_configurations(robot):
    rng = np.random.default_rng(1)
    for q in rng.uniform(-np.pi, np.pi, (50, 6)):
        assert np.abs(robot.fk(q) - fk_dh(q)).max() < 1e-12
        assert np.abs(robot.fk_flange(q) - fk_dh(q)).max() < 1e-12
    Q = rng.uniform(LO, HI, (200, 6))
    Tb = robot.fk_batch(Q)
    assert np.abs(Tb - np.array([fk_dh(q) for q in Q])).max() < 1e-12


def test_jacobian_matches_dh_product(robot):
    rng = np.random.default_rng(2)
    for q in rng.uniform(LO, HI, (30, 6)):
        assert np.abs(robot.jacobian(q) - jac_dh(q)).max() < 1e-12


@pytest.mark.parametrize(
    "name, xyz",
    [("qz", (0.4521, -0.15005, 1.10363)),
     ("qr", (0.0203, -0.15005, 1.53543)),
     ("qn", (0.5963, -0.15005, 0.65748))],
)
def test_known_flange_positions(robot, name, xyz):
    p = robot.fk(getattr(robot, name))[:3, 3]
    # The issue gives these to 5 decimals (qn: 0.59630315, 0.65747573).
    assert np.abs(p - xyz).max() < 5e-6


def test_named_poses_and_limits(robot):
    np.testing.assert_allclose(robot.qr, np.radians([0, 90, -90, 0, 0, 0]))
    np.testing.assert_allclose(robot.qs, np.radians([0, 0, -90, 0, 0, 0]))
    np.testing.assert_allclose(robot.qn, np.radians([0, 45, -180, 0, 45, 0]))
    np.testing.assert_allclose(robot.model.lowerPositionLimit, LO)
    np.testing.assert_allclose(robot.model.upperPositionLimit, HI)
    assert np.all(np.isfinite(robot.model.upperPositionLimit))


def test_tool_frame_on_flange():
    T_tool = np.eye(4)
    T_tool[:3, 3] = (0.01, -0.02, 0.15)
    c, s = np.cos(0.3), np.sin(0.3)
    T_tool[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    robot = Puma560(tool=T_tool)
    q = np.array([0.1, 0.5, -1.0, 0.3, 0.7, -0.2])
    assert np.abs(robot.fk(q) - fk_dh(q) @ T_tool).max() < 1e-12
    # Tool Jacobian: v_tool = v_flange + w x (p_tool - p_flange).
    J = jac_dh(q)
    r = (fk_dh(q) @ T_tool)[:3, 3] - fk_dh(q)[:3, 3]
    Jt = J.copy()
    Jt[:3] = J[:3] - np.cross(r, J[3:].T).T
    assert np.abs(robot.jacobian(q) - Jt).max() < 1e-12


def test_urdf_in_repo_is_the_generated_one(tmp_path):
    from guidance.robot import DEFAULT_URDF

    assert DEFAULT_URDF.read_text() == make_puma560_urdf()
    # A URDF generated with a tool puts the tool there.
    path = tmp_path / "tool.urdf"
    path.write_text(make_puma560_urdf(tool_xyz=(0, 0, 0.1)))
    robot = Puma560(urdf_path=path)
    q = np.array([0.2, 0.4, -0.8, 0.1, 0.9, 0.3])
    expected = fk_dh(q) @ np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1.0]])
    assert np.abs(robot.fk(q) - expected).max() < 1e-12


def test_urdf_has_masses_inertias_and_visuals(robot):
    masses = [robot.model.inertias[i].mass for i in range(1, 7)]
    np.testing.assert_allclose(masses[1:], [17.4, 4.8, 0.82, 0.34, 0.09])
    text = make_puma560_urdf()
    assert text.count("<visual") >= 7 and "<cylinder" in text and "<box" in text


def test_bad_joint_vector_is_rejected(robot):
    with pytest.raises(ValueError, match="q must have shape"):
        robot.fk([0.0, 1.0])
    with pytest.raises(ValueError, match="NaN"):
        robot.fk([0, 0, np.nan, 0, 0, 0])
