"""Shaded capsules in the synthetic scenes (the arm's links): ray hits against a brute-force
march along each ray, silhouettes against the closed form, occlusion of the planes."""

import numpy as np
import pytest

from calibration import CameraModel
from rig.synth.scene import capsule_hits, render_planes
from rig.targets.sheets import TargetLayout


def _segment_distance(P, a, b):
    """Distance of points P (N, 3) to the segment a–b."""
    ba = b - a
    s = np.clip((P - a) @ ba / (ba @ ba), 0.0, 1.0) if ba @ ba > 0 else np.zeros(len(P))
    return np.linalg.norm(P - (a + s[:, None] * ba), axis=1)


@pytest.mark.parametrize("b_offset", [np.array([0.3, -0.1, 0.2]), np.zeros(3)])
def test_capsule_hits_match_a_march_along_each_ray(b_offset):
    rng = np.random.default_rng(3)
    a = np.array([0.05, -0.02, 1.2])
    b = a + b_offset  # also a sphere (a == b)
    r = 0.06
    xy = rng.uniform(-0.15, 0.35, size=(400, 2))
    depth, shade = capsule_hits(xy[:, 0], xy[:, 1], a, b, r)
    lam = np.linspace(0.5, 2.5, 20001)  # z along each ray, 0.1 mm steps
    for (x, y), d in zip(xy, depth, strict=True):
        P = lam[:, None] * np.array([x, y, 1.0])
        inside = _segment_distance(P, a, b) <= r
        if not inside.any():
            assert np.isinf(d)
            continue
        assert d == pytest.approx(lam[np.argmax(inside)], abs=2e-4)
    hit = np.isfinite(depth)
    assert hit.sum() > 10 and np.all((shade[hit] >= 0.15) & (shade[hit] <= 0.75 + 1e-6))


def test_silhouette_width_and_occlusion():
    cam = CameraModel(800.0, 800.0, 319.5, 239.5, image_size=(640, 480))
    z, r = 1.5, 0.05
    caps = (np.array([[-0.4, 0.0, z]]), np.array([[0.4, 0.0, z]]), np.array([r]))
    white = (np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 3.0], [0, 0, 0, 1]]),
             lambda xy: np.ones(len(xy)))
    img = render_planes(cam, [white], supersample=5, capsules=caps).astype(float)
    # the silhouette of a cylinder across the optical axis: 2 f r / √(z² − r²) pixels tall
    col = img[:, 320]
    covered = int(np.sum(col < 254.5))  # the two edge pixels may be covered in part
    width = 2 * 800 * r / np.sqrt(z**2 - r**2)
    assert width - 1 <= covered <= width + 2
    assert col[240] == pytest.approx(255 * (0.15 + 0.6), abs=1.0)  # faces the camera
    assert img[40, 320] == 255.0  # the plane behind, where the capsule is not


def test_outline_window_renders_the_same_pixels():
    cam = CameraModel(425.0, 400.0, 160.0, 120.0, dist=(0.2, 0.1, 0.001, 0.002),
                      image_size=(320, 240))
    layout = TargetLayout()
    T = np.eye(4)
    T[:3, 3] = [0.05, 0.02, 1.0]
    T[:3, :3] = np.array([[np.cos(0.3), 0, np.sin(0.3)], [0, 1, 0],
                          [-np.sin(0.3), 0, np.cos(0.3)]])
    full = render_planes(cam, [(T, layout.texture(3))])
    windowed = render_planes(cam, [(T, layout.texture(3), layout.outline()[:, :2])])
    assert np.array_equal(full, windowed) and (full != full[0, 0]).sum() > 1000
