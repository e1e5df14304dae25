"""calibration.poses against OpenCV / numpy oracles, and the one rigid-transform rule."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.errors import InvalidInputError
from calibration.poses import (
    RIGID_TOLERANCE,
    check_rotation,
    check_transform,
    invert_transform,
    look_at,
    nearest_rotation,
    rotation_from_rvec,
    skew_matrix,
    stereo_right_pose,
    transform_from_rvec,
)


def _random_transforms(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rv = rng.normal(size=(n, 3))
    return transform_from_rvec(rv, rng.normal(size=(n, 3)))


def test_transform_from_rvec_and_inverse_match_opencv_and_numpy():
    T = _random_transforms(20)
    rv = np.array([cv2.Rodrigues(M[:3, :3])[0].ravel() for M in T])
    np.testing.assert_allclose(T[:, :3, :3], [cv2.Rodrigues(v)[0] for v in rv], atol=1e-12)
    np.testing.assert_allclose(T[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (20, 1)), atol=0)
    np.testing.assert_allclose(invert_transform(T), np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(invert_transform(T[0]) @ T[0], np.eye(4), atol=1e-12)


def test_skew_matrix_is_the_cross_product():
    rng = np.random.default_rng(1)
    v, w = rng.normal(size=(2, 7, 3))
    np.testing.assert_allclose((skew_matrix(v) @ w[..., None])[..., 0], np.cross(v, w),
                               atol=1e-15)


def test_nearest_rotation_undoes_a_perturbation_and_a_scale():
    R = rotation_from_rvec([0.3, -0.2, 0.9])
    np.testing.assert_allclose(nearest_rotation(2.5 * R), R, atol=1e-12)
    noisy = R + 1e-4 * np.random.default_rng(2).normal(size=(3, 3))
    Rn = nearest_rotation(noisy)
    np.testing.assert_allclose(Rn.T @ Rn, np.eye(3), atol=1e-12)
    assert np.linalg.det(Rn) > 0 and np.abs(Rn - R).max() < 1e-3


def test_look_at_points_the_optical_axis_and_keeps_the_image_upright():
    p, target = np.array([0.1, -0.4, 1.2]), np.array([0.5, 0.2, 0.3])
    T = look_at(p, target)
    check_transform(T, name="look_at")
    z = (target - p) / np.linalg.norm(target - p)
    np.testing.assert_allclose(T[:3, 2], z, atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], p, atol=0)
    assert abs(T[2, 0]) < 1e-15  # x horizontal in the Z-up world
    assert T[2, 1] < 0  # image y (down) points downward in the world
    X_cam = invert_transform(T) @ np.append(target, 1.0)
    np.testing.assert_allclose(X_cam[:2], 0.0, atol=1e-12)


def test_stereo_right_pose():
    T_world_left = transform_from_rvec(np.array([0.1, -0.2, 0.05]), np.array([0.3, -0.1, 1.2]))
    R = rotation_from_rvec([0.01, 0.2, -0.03])
    T = np.array([-0.12, 0.001, 0.004])
    T_world_right = stereo_right_pose(T_world_left, R, T)
    X_left = np.array([0.2, -0.1, 1.5])
    X_right = R @ X_left + T
    to_world = lambda Tw, X: Tw[:3, :3] @ X + Tw[:3, 3]  # noqa: E731
    np.testing.assert_allclose(to_world(T_world_right, X_right), to_world(T_world_left, X_left),
                               atol=1e-12)
    with pytest.raises(InvalidInputError, match=r"\[R \| T\].*reflection"):
        stereo_right_pose(T_world_left, -R, T)


def _with(R=None, t=(0.6, 0.1, 0.6), last=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.eye(3) if R is None else R
    T[:3, 3] = t
    T[3] = last
    return T


#: (transform, words the message must hold); every one must be refused.
BAD_TRANSFORMS = {
    "scale 2": (_with(2 * np.eye(3)), "scaled by 2"),
    "zero rotation": (_with(np.zeros((3, 3))), "zero rotation"),
    "reflection": (_with(np.diag([1.0, 1.0, -1.0])), "reflection"),
    "scaled reflection": (_with(np.diag([2.0, 2.0, -2.0])), "scaled by 2 and a reflection"),
    "shear": (_with(np.array([[1, 0.1, 0], [0, 1, 0], [0, 0, 1.0]])), "not orthonormal"),
    "off by 2 tol": (_with(rotation_from_rvec([0.2, 0.1, 0.3]) * (1 + 2 * RIGID_TOLERANCE)),
                     "scaled by"),
    "projective row": (_with(last=(0.0, 0.0, 0.1, 1.0)), "last row"),
    "homogeneous scale": (_with(last=(0.0, 0.0, 0.0, 2.0)), "last row"),
    "nan": (_with(t=(np.nan, 0, 0)), "NaN"),
    "3x3": (np.eye(3), "4x4"),
}


@pytest.mark.parametrize("case", sorted(BAD_TRANSFORMS))
def test_check_transform_refuses_with_one_named_line(case):
    T, words = BAD_TRANSFORMS[case]
    with pytest.raises(InvalidInputError) as info:
        check_transform(T, name="R.json: T_base_cam", fix="re-run the registration")
    msg = str(info.value)
    assert msg.startswith("R.json: T_base_cam") and words in msg, msg
    assert msg.endswith("re-run the registration") and "\n" not in msg


def test_check_transform_accepts_rigid_transforms_up_to_the_stated_tolerance():
    for T in _random_transforms(50, seed=3):
        out = check_transform(T.tolist(), name="T")
        assert out.dtype == float and np.array_equal(out, T)
    R = rotation_from_rvec([0.2, 0.1, 0.3])
    check_transform(_with(R * (1 + 0.4 * RIGID_TOLERANCE)))  # |RᵀR − I| ≈ 0.8 tol
    with pytest.raises(InvalidInputError):
        check_transform(_with(R * (1 + 0.6 * RIGID_TOLERANCE)))  # ≈ 1.2 tol
    with pytest.raises(InvalidInputError, match="tol-test"):
        check_transform(_with(R * (1 + 1e-3)), name="tol-test")
    check_transform(_with(R * (1 + 1e-3)), tol=3e-3)
    with pytest.raises(InvalidInputError, match="not a 4x4 array of numbers"):
        check_transform([["a"] * 4] * 4)


def test_check_rotation():
    R = rotation_from_rvec([0.0, 0.0, 1e-3])
    np.testing.assert_array_equal(check_rotation(R), R)
    for M, words in ((2 * R, "scaled by 2"), (-R, "reflection"), (np.zeros((3, 3)), "zero"),
                     (np.eye(4), "3×3"), (np.full((3, 3), np.inf), "NaN or inf")):
        with pytest.raises(InvalidInputError, match=words) as info:
            check_rotation(M, name="left.yaml: rectification_matrix")
        assert str(info.value).startswith("left.yaml: rectification_matrix")
        assert "nearest_rotation" in str(info.value)
