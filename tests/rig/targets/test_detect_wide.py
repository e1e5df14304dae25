"""The chessboard detector where the lens is strong: every corner of a board a 190° fisheye
shows far off-axis, the neighbour check's tolerance from the noise its prediction carries,
and, on the shared real sets, at least 99 % of the corners of every board OpenCV's classic
detector finds whole."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration.camera import CameraModel
from rig.synth.hard_views import hard_chessboard_views
from rig.targets import detect
from rig.targets.boards import parse_board
from rig.targets.saddles import INTERIOR_GAIN, local_grid_maps

ROOT = Path(__file__).resolve().parents[3]
DATA = next((p / "shared" / "data" for p in (ROOT.parent, ROOT.parent.parent)
             if (p / "shared" / "data").is_dir()), ROOT.parent / "shared" / "data")
BOARD = "chessboard:9x6:0.03"


def _fisheye_190() -> CameraModel:
    """640 × 512 Kannala–Brandt fisheye whose width spans 190°."""
    k = np.array([0.03, -0.006, 0.002, -0.0004])
    t = np.deg2rad(95.0)
    f = 320.0 / (t * (1 + k @ t ** np.array([2, 4, 6, 8])))
    return CameraModel(f, f, 320.5, 255.5, dist=tuple(k), image_size=(640, 512), lens="fisheye")


@pytest.fixture(scope="module")
def far_fisheye_views():
    # Boards 50–75° off-axis with squares of 12–23 px: their rows bend by several pixels
    # across the board.  A straight or a too-stiff local model dropped 2 to 27 of the 54
    # corners of some of these.
    return hard_chessboard_views(5, seed=5, board=BOARD, camera=_fisheye_190(),
                                 tilt_deg=(20.0, 50.0), area_fraction=(0.06, 0.12),
                                 off_axis_deg=(50.0, 75.0), max_ray_deg=88.0, supersample=3,
                                 blur_sigma=(0.5, 1.0), noise_sigma=1.0, jpeg_quality=0)


def test_every_corner_of_far_off_axis_fisheye_boards(far_fisheye_views):
    board = parse_board(BOARD)
    errors = []
    for v in far_fisheye_views:
        d = detect(v.image, board)
        assert d.found, d.reason
        assert len(d.ids) == board.n_points, list(zip(d.dropped_ids, d.dropped_reasons,
                                                              strict=True))
        e = np.linalg.norm(d.corners - v.uv_true[d.ids], axis=1)
        # The renderer's own error at 3 × 3 samples a pixel reaches ~0.15 px.
        assert e.max() <= 0.25, (v.off_axis_deg, int(d.ids[np.argmax(e)]), e.max())
        errors.append(e)
    assert np.median(np.concatenate(errors)) <= 0.03


def _smooth_grid(rows=8, cols=10):
    """A projective + barrel-distorted grid (pixels), every corner on its neighbours' map."""
    gy, gx = np.mgrid[0:rows, 0:cols].astype(float)
    X = np.stack([gx - cols / 2, gy - rows / 2, 30 + 0.5 * gx], axis=-1)
    xy = X[..., :2] / X[..., 2:]
    return 400 * xy * (1 - 0.25 * np.sum(xy ** 2, axis=-1, keepdims=True)) + [320, 240]


def test_gain_is_the_residual_noise_the_local_map_carries():
    # Monte Carlo: with independent noise σ on every corner, each corner's residual from
    # its neighbours' map has an RMS of σ × its gain (√2 of it per coordinate): 1.5 inside,
    # several times that at the outer corners (an extrapolation).
    grid = _smooth_grid()
    valid = np.ones(grid.shape[:2], bool)
    _, _, gain = local_grid_maps(grid, valid)
    assert gain[3, 4] == pytest.approx(INTERIOR_GAIN) and INTERIOR_GAIN == pytest.approx(1.5,
                                                                                        abs=0.01)
    assert gain[0, 0] > 3 * INTERIOR_GAIN
    rng = np.random.default_rng(3)
    sigma, trials = 0.1, 400
    sq = np.zeros(grid.shape[:2])
    for _ in range(trials):
        res, _, _ = local_grid_maps(grid + rng.normal(0, sigma, grid.shape), valid)
        sq += res ** 2
    rms = np.sqrt(sq / trials)
    # The map's own misfit of the noise-free grid is far below σ.
    assert np.nanmax(local_grid_maps(grid, valid)[0]) < 0.05 * sigma
    np.testing.assert_allclose(rms / (np.sqrt(2) * sigma), gain, rtol=0.12)


def _classic(img, board):
    ok, c = cv2.findChessboardCorners(
        img, (board.cols, board.rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH
        | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK)
    return ok


@pytest.mark.parametrize("pattern", ["udacity-camera-cal/calibration*.jpg",
                                     "fisheye-stereo-960x600/left*.jpg"])
def test_real_wide_lenses_keep_the_corners_of_opencv_boards(pattern):
    paths = sorted(DATA.glob(pattern))
    if not paths:
        pytest.skip(f"no {pattern} under {DATA}")
    board = parse_board("chessboard:9x6:1")
    kept = whole = 0
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        d = detect(img, board)
        if _classic(img, board):
            assert d.found, f"{p.name}: {d.reason}"
            whole += board.n_points
            kept += len(d.ids)
    assert whole >= 17 * board.n_points
    assert kept >= 0.99 * whole, f"kept {kept} of {whole}"
