"""One rule for rigid transforms: calibration.poses.check_transform (every transform the
application loads) and guidance's own check of goal and tool transforms (guidance may not
import calibration) give the same verdict on the same inputs."""

from __future__ import annotations

import numpy as np
import pytest

import guidance.robot
from calibration.errors import InvalidInputError
from calibration.poses import RIGID_TOLERANCE, check_transform, rotation_from_rvec
from guidance import InvalidGoal, Puma560


def _T(R=None, t=(0.05, 0.01, 0.1), last=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.eye(3) if R is None else R
    T[:3, 3] = t
    T[3] = last
    return T


R0 = rotation_from_rvec([0.2, -0.4, 0.7])
CASES = {
    "identity": (_T(), True),
    "rotation": (_T(R0), True),
    "0.8 tol scale": (_T(R0 * (1 + 0.4 * RIGID_TOLERANCE)), True),
    "1.2 tol scale": (_T(R0 * (1 + 0.6 * RIGID_TOLERANCE)), False),
    "scale 2": (_T(2 * R0), False),
    "zero rotation": (_T(np.zeros((3, 3))), False),
    "reflection": (_T(R0 @ np.diag([1.0, -1.0, 1.0])), False),
    "point reflection": (_T(-np.eye(3)), False),
    "shear": (_T(np.array([[1.0, 1e-3, 0], [0, 1, 0], [0, 0, 1]])), False),
    "projective row": (_T(last=(0.0, 1e-12, 0.0, 1.0)), False),
    "homogeneous scale": (_T(last=(0.0, 0.0, 0.0, 0.5)), False),
    "inf": (_T(t=(np.inf, 0.0, 0.0)), False),
    "3x4": (_T()[:3], False),
}


def _calibration_verdict(T) -> bool:
    try:
        check_transform(T, name="T")
    except InvalidInputError:
        return False
    return True


def _guidance_verdict(robot: Puma560, T) -> bool:
    try:
        robot.set_tool(T)
    except InvalidGoal:
        return False
    return True


def test_the_two_checks_share_the_tolerance():
    assert guidance.robot.RIGID_TOLERANCE == RIGID_TOLERANCE == 1e-6


@pytest.mark.parametrize("case", list(CASES))
def test_same_verdict_from_calibration_and_guidance(case):
    T, expected = CASES[case]
    robot = Puma560()
    assert _calibration_verdict(T) is expected
    assert _guidance_verdict(robot, T) is expected
    if not expected:  # the goal check is the same function as the tool check: same verdict
        with pytest.raises(InvalidGoal):
            robot.ik(T)
        np.testing.assert_array_equal(robot.tool, np.eye(4))  # a refused tool changes nothing


def test_same_verdicts_on_random_near_rigid_transforms():
    """Perturbations straddling the tolerance: the two checks agree on every one."""
    rng = np.random.default_rng(7)
    robot = Puma560()
    verdicts = []
    for k in range(200):
        M = rotation_from_rvec(rng.normal(size=3)) + rng.normal(size=(3, 3)) * 10 ** rng.uniform(
            -8, -5)
        if k % 5 == 0:
            M = M @ np.diag([1.0, 1.0, -1.0])
        T = _T(M, t=rng.normal(size=3))
        a, b = _calibration_verdict(T), _guidance_verdict(robot, T)
        assert a is b, (k, np.abs(M.T @ M - np.eye(3)).max())
        verdicts.append(a)
    assert 20 < sum(verdicts) < 180  # both verdicts occur
