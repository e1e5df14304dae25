"""The synthetic renderer against its own ground truth (camera model projections)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calibration.poses import rvec_from_rotation
from rig.detection.stereo_pass import detect_stereo_sequence
from rig.io.frames import open_stereo
from rig.synth.render import (
    DEFAULT_BOARD,
    default_rig,
    make_stereo_sequence,
    pixel_sample_grid,
    random_board_poses,
    render_board,
    rig_from_truth_dict,
    sample_offsets,
)
from rig.targets import detect
from rig.targets.boards import parse_board


@pytest.fixture(scope="module")
def rig():
    return default_rig()


def _project(cam, M, board):
    return cam.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]), M[:3, 3])


def test_default_rig_geometry(rig):
    assert rig.left.image_size == (768, 576)
    assert (rig.left.fx, rig.left.fy, rig.left.cx, rig.left.cy) == (850, 800, 380, 280)
    np.testing.assert_allclose(rig.left.dist, [0.2, 0.1, 0.001, 0.002])
    C_right = -rig.R.T @ rig.T
    np.testing.assert_allclose(C_right, [0.12, 0, 0], atol=1e-12)
    angle = np.degrees(np.linalg.norm(rvec_from_rotation(rig.R)))
    assert 1.0 <= angle <= 2.0


def test_sample_grid_is_the_camera_model(rig):
    grid = pixel_sample_grid(rig.left, 3)
    offs = sample_offsets(3)
    assert grid.shape == (576, 768, 9, 2)
    rows, cols, k = np.array([0, 575, 300, 17]), np.array([0, 767, 400, 700]), np.array(
        [0, 8, 4, 2])
    uv = np.stack([cols + offs[k, 0], rows + offs[k, 1]], axis=-1)
    np.testing.assert_allclose(grid[rows, cols, k], rig.left.undistort_normalized(uv),
                               atol=2e-7)


def test_render_shape_and_background(rig):
    board = parse_board(DEFAULT_BOARD)
    M = random_board_poses(rig, board, 1, seed=0)[0]
    render_board(rig.left, M, board)  # warm the per-camera sample cache
    img = render_board(rig.left, M, board)  # its speed: tests/bench/bench_demo.py
    assert img.shape == (576, 768) and img.dtype == np.uint8
    assert img[0, 0] == round(0.45 * 255)  # background, off the board
    # Texture callback: a constant board.
    flat = render_board(rig.left, M, texture=lambda xy: np.full(len(xy), 0.2, np.float32))
    assert set(np.unique(flat)) == {round(0.2 * 255)}


def test_poses_visible_and_plausible(rig):
    board = parse_board(DEFAULT_BOARD)
    poses = random_board_poses(rig, board, 30, seed=2)
    tilts, depths = [], []
    for M in poses:
        R, t = M[:3, :3], M[:3, 3]
        tilts.append(np.degrees(np.arccos(R[2, 2])))
        depths.append(t[2])
        for cam, (Rc, tc) in ((rig.left, (R, t)), (rig.right, (rig.R @ R, rig.R @ t + rig.T))):
            uv = cam.project(board.outline() @ Rc.T + tc)
            assert np.all(uv >= 0) and np.all(uv <= [767, 575])
    assert max(tilts) <= 45.0 + 1e-9 and max(tilts) > 25
    assert min(depths) > 0.4 and max(depths) - min(depths) > 0.4


def test_png_sequence_round_trip(tmp_path, rig):
    gt = make_stereo_sequence(tmp_path / "seq", n_frames=6, seed=4, noise=1.0, progress=False)
    saved = json.loads((tmp_path / "seq" / "ground_truth.json").read_text())
    assert saved["board"] == gt["board"] == DEFAULT_BOARD and len(saved["frames"]) == 6
    truth_rig = rig_from_truth_dict(saved["rig"])
    np.testing.assert_allclose(truth_rig.T, rig.T)
    res = detect_stereo_sequence(open_stereo(tmp_path / "seq" / "left", tmp_path / "seq" / "right"),
                                 parse_board(saved["board"]), progress=False, workers=1)
    assert len(res.views) == 6 and not res.rejected and not res.unpaired
    board = parse_board(saved["board"])
    errs = []
    for v in res.views:
        M = np.asarray(saved["frames"][v.frame]["T_leftcam_board"])
        Mr = np.eye(4)
        Mr[:3, :3] = truth_rig.R @ M[:3, :3]
        Mr[:3, 3] = truth_rig.R @ M[:3, 3] + truth_rig.T
        errs.append(v.left - _project(truth_rig.left, M, board)[v.ids])
        errs.append(v.right - _project(truth_rig.right, Mr, board)[v.ids])
    rms = float(np.sqrt(np.mean(np.sum(np.concatenate(errs) ** 2, axis=1))))
    print(f"png round trip: corners vs ground truth RMS {rms:.3f} px (both cameras)")
    assert rms < 0.1


@pytest.mark.parametrize("fmt, sbs", [("mp4", False), ("avi", False), ("avi", True)])
def test_videos_read_back(tmp_path, fmt, sbs):
    gt = make_stereo_sequence(tmp_path, n_frames=3, seed=1, fmt=fmt, side_by_side=sbs,
                              progress=False)
    for name in gt["files"].values():
        cap = cv2.VideoCapture(str(tmp_path / name))
        assert cap.isOpened()
        n = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            assert frame.shape[:2] == (576, 768 * (2 if sbs else 1))
            n += 1
        assert n == 3
    if sbs:
        res = detect_stereo_sequence(open_stereo(tmp_path / gt["files"]["stereo"],
                                                 side_by_side=True),
                                     parse_board(gt["board"]), progress=False, workers=1)
        assert len(res.views) == 3
        assert res.image_size_left == res.image_size_right == (768, 576)


def test_render_detect_blur_noise(rig):
    board = parse_board(DEFAULT_BOARD)
    M = random_board_poses(rig, board, 1, seed=9)[0]
    img = render_board(rig.left, M, board, blur_sigma=0.8, noise_sigma=2.0, lighting=(0.3, -0.2),
                       rng=1)
    d = detect(img, board)
    assert d.found
    e = d.corners - _project(rig.left, M, board)[d.ids]
    assert np.sqrt(np.mean(np.sum(e ** 2, axis=1))) < 0.15
