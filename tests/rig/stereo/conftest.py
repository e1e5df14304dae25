"""Stereo rigs with known geometry for the tests of :mod:`rig.stereo`."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.camera import CameraModel
from calibration.poses import rotation_from_rvec
from rig.stereo.rig import StereoRig

SIZE = (640, 480)


def make_rig(skew_left: float = 0.0, vertical: bool = False) -> StereoRig:
    left = CameraModel(800.0, 790.0, 330.0, 245.0, dist=(-0.25, 0.08, 0.001, -0.0008),
                       skew=skew_left, image_size=SIZE)
    right = CameraModel(810.0, 805.0, 315.0, 235.0, dist=(-0.22, 0.06, -0.0005, 0.0007),
                        image_size=SIZE)
    R = rotation_from_rvec([0.01, -0.05, 0.003])
    T = np.array([0.002, -0.12, 0.001]) if vertical else np.array([-0.12, 0.002, 0.001])
    return StereoRig(left, right, R, T)


def points_in_view(rig: StereoRig, n: int, z_range=(0.5, 2.0), seed: int = 0) -> np.ndarray:
    """Random left-frame points at depths z_range seen inside both images (margin 20 px)."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < n:
        z = rng.uniform(*z_range, 4 * n)
        X = np.c_[rng.uniform(-0.4, 0.4, 4 * n) * z, rng.uniform(-0.3, 0.3, 4 * n) * z, z]
        ul, ur = rig.project(X)
        inside = np.ones(len(X), bool)
        for uv in (ul, ur):
            inside &= (uv[:, 0] > 20) & (uv[:, 0] < SIZE[0] - 20)
            inside &= (uv[:, 1] > 20) & (uv[:, 1] < SIZE[1] - 20)
        out.append(X[inside])
    return np.concatenate(out)[:n]


@pytest.fixture(scope="module")
def rig() -> StereoRig:
    return make_rig()
