"""Rendered warped boards: the renderer bends the board as :mod:`calibration.board_warp`
models it, the detector finds its corners where the camera projects the bent board, and the
calibration recovers the warp within its σ with unbiased intrinsics, where a flat-board fit
is biased; ``rig calibrate --images``'s path reports the warp in mm in its summary and file.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration import calibrate_camera
from calibration.board_warp import board_extent, warp_basis
from rig.monocular import calibrate_camera_images
from rig.synth.render import default_rig, random_board_poses, render_board
from rig.targets.boards import parse_board
from rig.targets.detector import detect

BOARD = parse_board("chessboard:9x6:0.03")
#: 1.0 mm and −0.7 mm on the 240 × 150 mm corner grid (metres).
WARP = np.array([1.0e-3, -0.7e-3])
INTRINSICS = ("fx", "fy", "cx", "cy")


def _bent_corners(camera, M, ids):
    X = BOARD.object_points()
    X = X + np.column_stack([np.zeros((len(X), 2)), warp_basis(X, board_extent(X)) @ WARP])
    return camera.project(X[ids] @ M[:3, :3].T + M[:3, 3])


@pytest.fixture(scope="module")
def rendered():
    """12 rendered views of the warped board (2 × 2 samples a pixel): (camera, poses,
    images, detections)."""
    cam = default_rig().left
    poses = random_board_poses(default_rig(), BOARD, 12, seed=3)
    images = [render_board(cam, M, BOARD, 2, warp=WARP, noise_sigma=1.0, rng=k)
              for k, M in enumerate(poses)]
    dets = [detect(img, BOARD) for img in images]
    assert all(d.found for d in dets)
    return cam, poses, images, dets


def test_the_detected_corners_are_the_bent_boards(rendered):
    cam, poses, _, dets = rendered
    err = np.concatenate([d.corners - _bent_corners(cam, M, d.ids)
                          for d, M in zip(dets, poses, strict=True)])
    flat = np.concatenate([d.corners - cam.project(BOARD.object_points()[d.ids] @ M[:3, :3].T
                                                   + M[:3, 3])
                           for d, M in zip(dets, poses, strict=True)])
    assert np.sqrt((err**2).mean()) < 0.06
    # the warp moves the corners far more than the renderer's and detector's error
    assert np.sqrt((flat**2).mean()) > 4 * np.sqrt((err**2).mean())


def test_the_warp_is_recovered_and_the_intrinsics_unbiased(rendered):
    cam, _, _, dets = rendered
    obj = [BOARD.object_points()[d.ids] for d in dets]
    img = [d.corners for d in dets]
    r = calibrate_camera(obj, img, cam.image_size)
    f = calibrate_camera(obj, img, cam.image_size, flat_board=True)
    w = r.board_warp
    z = (w.coefficients - WARP) / w.std
    assert np.all(np.abs(z) < 3), (w.coefficients, w.std)
    z_warp = [(r.camera.params[k] - cam.params[k]) / r.std[n] for k, n in enumerate(INTRINSICS)]
    # the flat fit's error in the warp fit's σ (its own σ grows with the correlated residuals
    # the unmodelled warp leaves: the noise model is honest about a wrong model)
    z_flat = [(f.camera.params[k] - cam.params[k]) / r.std[n] for k, n in enumerate(INTRINSICS)]
    assert np.abs(z_warp).max() < 3, z_warp
    assert np.abs(z_flat).max() > 5, z_flat
    assert r.rms < 0.8 * f.rms


def test_the_camera_command_reports_the_warp_in_mm(rendered, tmp_path):
    cam, _, images, _ = rendered
    for k, img in enumerate(images):
        cv2.imwrite(str(tmp_path / f"view{k:02d}.png"), img)
    cc = calibrate_camera_images(tmp_path, BOARD, progress=False, cache=False, halves=False)
    d = cc.uncertainty["board_warp"]
    assert d["unit"] == "mm"
    c, s = np.array(d["coefficients"]), np.array(d["std"])
    assert np.all(np.abs(c - 1000 * WARP) < 3 * s), (c, s)
    assert "board warp (mm): c_x +" in cc.summary()
    flat = calibrate_camera_images(tmp_path, BOARD, progress=False, cache=False, halves=False,
                                   flat_board=True)
    assert flat.uncertainty["board_warp"] is None and "board warp" not in flat.summary()
