"""The target sheets' saddles (rig.targets.sheets.detect_targets) against their true projections:
the closed loop's gap is the difference of two such sheets, triangulated, so their corner
bias is what limits it (issue 11)."""

import numpy as np
import pytest

from calibration import CameraModel
from calibration.poses import rotation_from_rvec
from rig.synth.scene import render_planes
from rig.targets.sheets import TargetLayout, detect_targets

# the demo's left camera (configs/demo.toml) and its sheets at the depth of its targets
CAM = CameraModel(850.0, 800.0, 380.0, 280.0, dist=[0.2, 0.1, 0.001, 0.002],
                  image_size=(768, 576))
LAYOUT = TargetLayout()


def _sheet(centre, rvec):
    T = np.eye(4)
    T[:3, :3] = rotation_from_rvec(np.asarray(rvec, float))
    T[:3, 3] = centre
    return T


POSES = {  # id: sheet pose in the camera frame, facing it or tilted up to 35°
    10: _sheet([-0.25, -0.12, 1.45], [0.0, 0.0, 0.2]),
    11: _sheet([0.05, -0.10, 1.40], [0.45, -0.3, 0.0]),
    12: _sheet([0.30, 0.05, 1.50], [-0.2, 0.55, -0.3]),
    13: _sheet([-0.10, 0.20, 1.35], [0.3, 0.35, 0.6]),
}


def _true_saddles(T):
    S = LAYOUT.saddles()
    return CAM.project(np.column_stack([S, np.zeros(len(S))]) @ T[:3, :3].T + T[:3, 3])


@pytest.fixture(scope="module")
def image():
    planes = [(T, LAYOUT.texture(k), LAYOUT.outline()[:, :2]) for k, T in POSES.items()]
    return render_planes(CAM, planes, noise_sigma=1.0, rng=5)


def test_saddles_within_hundredths_of_a_pixel(image):
    found = detect_targets(image, LAYOUT)
    assert set(found) == set(POSES)
    rms = [np.sqrt(np.mean(np.sum((found[k] - _true_saddles(T)) ** 2, axis=1)))
           for k, T in POSES.items()]
    # point symmetry: 0.01-0.03 px; cv2.cornerSubPix (window 0.4 square) left 0.05-0.11
    assert np.median(rms) < 0.03 and max(rms) < 0.05, rms
    # the sheet's centre, the mean of its 9 saddles, is what the loop triangulates
    for k, T in POSES.items():
        off = np.linalg.norm((found[k] - _true_saddles(T)).mean(axis=0))
        assert off < 0.02, (k, off)


def test_a_sheet_crossed_by_the_arm_is_dropped_not_misplaced():
    T = POSES[11]
    # a 1 cm thick link 5 cm in front of the sheet, across its middle row of saddles
    X = np.array([[-0.06, 0.0, 0.0], [0.06, 0.0, 0.0]]) @ T[:3, :3].T + T[:3, 3]
    X[:, 2] -= 0.05
    img = render_planes(CAM, [(T, LAYOUT.texture(11), LAYOUT.outline()[:, :2])],
                        noise_sigma=1.0, rng=6, capsules=(X[:1], X[1:], np.array([0.005])))
    found = detect_targets(img, LAYOUT)
    if 11 in found:  # only if every saddle is still a clean saddle
        assert np.abs(found[11] - _true_saddles(T)).max() < 0.1
    clean = detect_targets(render_planes(CAM, [(T, LAYOUT.texture(11),
                                                LAYOUT.outline()[:, :2])], rng=6), LAYOUT)
    assert 11 in clean
