"""The principal point's line (rig.quality.principal_point): silent for well-spread views,
naming the part of the image without views when they all lie in one part of it.

The views are the projections of a 9 × 6 board through the default synthetic camera (768 × 576)
with 0.2 px of Gaussian noise, the same poses' distribution (distance, tilt) in both cases;
only where the boards lie in the image differs: a 4 × 4 grid over the image, or its left
third.  Measured (seeds 0–2): σ cx 1.97–2.35 px for the grid, 3.29–3.82 px for the left
third, against the limit of 2.88 px (0.3 % of the diagonal); the halves agree in both.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import calibrate_camera
from calibration.poses import rotation_from_rvec
from rig.quality.halves import camera_halves
from rig.quality.principal_point import (
    principal_point_check,
    principal_point_line,
    uncovered_regions,
)
from rig.synth.render import default_rig

BOARD = np.hstack([np.stack(np.meshgrid(np.arange(9), np.arange(6)), -1).reshape(-1, 2) * 0.04,
                   np.zeros((54, 1))])


def _views(cam, centres, rng, noise=0.2):
    """A board centred on each pixel of ``centres`` (0.9–1.2 m, tilted 20–45°), wholly in
    the image, its corners with ``noise`` px of noise."""
    w, h = cam.image_size
    objs, imgs = [], []
    for u, v in centres:
        while True:
            ray = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
            a = rng.normal(size=2)
            R = rotation_from_rvec(np.radians(rng.uniform(20, 45)) * np.append(
                a / np.linalg.norm(a), 0.0))
            uv = cam.project((BOARD - BOARD.mean(0)) @ R.T + rng.uniform(0.9, 1.2) * ray)
            if (uv.min(0) > 2).all() and (uv.max(0) < (w - 3, h - 3)).all():
                break
        objs.append(BOARD)
        imgs.append(uv + rng.normal(0.0, noise, uv.shape))
    return objs, imgs


def _line(objs, imgs, size):
    r = calibrate_camera(objs, imgs, size, loss="huber")
    doc = principal_point_check({"": (r.std["cx"], r.std["cy"], imgs, size)},
                                camera_halves(objs, imgs, size, loss="huber"))
    return r, doc, principal_point_line(doc)


def test_uncovered_regions_name_thirds_then_edges_and_corners():
    size = (900, 600)
    grid = [np.array([[x, y]]) for x in (150, 450, 750) for y in (100, 300, 500)] * 2
    assert uncovered_regions(grid, size) == []
    left = [g for g in grid if g[0, 0] < 300]
    assert uncovered_regions(left, size) == ["the right third", "the middle third (vertical)"]
    no_corner = [g for g in grid if not (g[0, 0] > 600 and g[0, 1] > 400)]
    assert uncovered_regions(no_corner, size) == ["the bottom-right corner"]
    one_view = grid[: len(grid) // 2]  # each cell seen by one view only: not covered
    assert len(uncovered_regions(one_view, size)) == 6


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_line_is_silent_for_spread_views_and_names_the_right_third_else(seed):
    cam = default_rig().left
    w, h = cam.image_size
    rng = np.random.default_rng(seed)
    g = np.linspace(0.2, 0.8, 4)
    spread = _views(cam, [(x * w, y * h) for x in g for y in g], rng)
    r, doc, line = _line(*spread, cam.image_size)
    assert line is None and not doc["uncertain"], line
    assert doc["cameras"][""]["lacking"] == []
    # the truth lies within 3σ of the estimate: the σ that stayed silent is honest
    assert abs(r.camera.cx - cam.cx) < 3 * r.std["cx"] + 0.5
    left = _views(cam, [(x * w, y * h) for x in (0.2, 0.23, 0.26) for y in g], rng)
    r, doc, line = _line(*left, cam.image_size)
    assert doc["uncertain"] and line is not None
    assert "no board covers the right third" in line and "cx ±" in line, line
    assert r.std["cx"] > doc["cameras"][""]["sigma_limit_px"]
