"""Boards and detection against independent truths: Zhang's own data files and synthetic
renders whose corners are known from the camera model."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.synth.render import default_rig, random_board_poses, render_board
from rig.targets import DEFAULT_BLUR_THRESHOLD, detect, sharpness
from rig.targets.boards import BoardSpecError, CharucoBoard, ChessBoard, ZhangBoard, parse_board

SHARED = Path(__file__).resolve().parents[3] / ".." / "shared"
ZHANG = SHARED / "data" / "zhang2000"
ZHANG_SPEC = "zhang:8x8:0.5:0.388889"  # Model.txt is in inches: side 0.5, pitch 0.888889


def _zhang_file(name: str) -> Path:
    p = ZHANG / name
    if not p.is_file():
        pytest.skip(f"Zhang's data set is not at {ZHANG} (needs ../shared/data/zhang2000/{name})")
    return p


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _truth(camera, M, board, ids):
    uv = camera.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]), M[:3, 3])
    return uv[ids]


# -- boards ----------------------------------------------------------------------------


def test_zhang_board_is_model_txt():
    model = np.loadtxt(_zhang_file("Model.txt")).reshape(-1, 2)
    b = parse_board(ZHANG_SPEC)
    assert isinstance(b, ZhangBoard) and b.n_points == 256
    pts = b.object_points()
    assert np.all(pts[:, 2] == 0)
    np.testing.assert_allclose(pts[:, :2], model, atol=1e-5)


def test_chessboard_and_charuco_points():
    b = parse_board("chessboard:9x6:0.025")
    assert isinstance(b, ChessBoard) and b.n_points == 54
    pts = b.object_points()
    np.testing.assert_allclose(pts[1] - pts[0], [0.025, 0, 0])
    np.testing.assert_allclose(pts[9] - pts[0], [0, 0.025, 0])
    np.testing.assert_allclose(pts[-1], [8 * 0.025, 5 * 0.025, 0])
    c = parse_board("charuco:8x6:0.03:0.022:DICT_5X5_100")
    assert isinstance(c, CharucoBoard) and c.object_points().shape == (35, 3)
    np.testing.assert_allclose(c.object_points()[0], [0.03, 0.03, 0])
    assert parse_board("charuco:8x6:0.03:0.022").dictionary == "DICT_5X5_100"
    assert parse_board(b.spec) == b and parse_board(c.spec) == c


def test_board_from_toml(tmp_path):
    f = tmp_path / "board.toml"
    f.write_text('[board]\ntype = "chessboard"\ncols = 7\nrows = 5\nsquare = 0.03\n')
    assert parse_board(f).spec == "chessboard:7x5:0.03"
    g = tmp_path / "b2.toml"
    g.write_text('[board]\nspec = "zhang:8x8:0.02:0.01"\n')
    assert parse_board(str(g)).n_points == 256
    h = tmp_path / "b3.toml"
    h.write_text("[camera]\nfx = 1\n")
    with pytest.raises(BoardSpecError, match=r"no \[board\] table"):
        parse_board(h)
    with pytest.raises(BoardSpecError, match="does not exist"):
        parse_board(tmp_path / "missing.toml")


@pytest.mark.parametrize("spec, match", [
    ("chessboard:9x6", "needs 3 fields"),
    ("chessboard:9by6:0.02", "is not COLSxROWS"),
    ("chessboard:9x6:-1", "must be positive"),
    ("chessboard:9x6:abc", "is not a number"),
    ("charuco:8x6:0.03:0.04", "marker side"),
    ("charuco:8x6:0.03:0.02:DICT_NOPE", "unknown ArUco dictionary"),
    ("charuco:20x20:0.03:0.02:DICT_4X4_50", "has only 50"),
    ("zhang:8x8:0.5", "needs 4 fields"),
    ("hexagon:3x3:1", "unknown board spec"),
    ("chessboard:1x6:0.02", "at least 2×2"),
])
def test_bad_specs(spec, match):
    with pytest.raises(BoardSpecError, match=match):
        parse_board(spec)


@pytest.mark.parametrize("body, match", [
    ('type = "chessboard"\ncols = [9, 6]\nrows = 6\nsquare = 0.03', "cols must be an integer"),
    ('type = "chessboard"\ncols = 9\nrows = 6\nsquare = {a = 1}', "square must be a number"),
    ('type = "chessboard"\ncols = 9\nrows = true\nsquare = 0.03', "rows must be an integer"),
    ('type = "chessboard"\ncols = 9.5\nrows = 6\nsquare = 0.03', "cols must be an integer"),
    ('type = ["chessboard"]\ncols = 9\nrows = 6\nsquare = 0.03', "type must be a string"),
    ('type = "charuco"\ncols = 8\nrows = 6\nsquare = 0.03\nmarker = 0.02\n'
     'dictionary = {x = 1}', "dictionary must be a string"),
    ('type = "zhang"\ncols = 8\nrows = 8\ngap = 0.01', "lacks the key 'square'"),
    ('type = "chessboard"\ncols = 9\nrows = 6\nsquare = 0.03\nmargin = nan',
     "margin must be a length"),
    ('spec = ["chessboard:9x6:0.03"]', "spec must be a string"),
    ('type = "chessboard"\ncols = 100000\nrows = 100000\nsquare = 0.03', "at most 500"),
])
def test_bad_board_tomls_are_named_errors(tmp_path, body, match):
    # before: TypeError tracebacks (lists, tables), or NaN margins and 9.5 columns let through
    f = tmp_path / "board.toml"
    f.write_text("[board]\n" + body + "\n")
    with pytest.raises(BoardSpecError, match=match):
        parse_board(f)


def test_a_toml_naming_itself_is_an_error(tmp_path):
    # before: RecursionError
    f = tmp_path / "board.toml"
    f.write_text(f'[board]\nspec = "{f}"\n')
    with pytest.raises(BoardSpecError, match="not another TOML file"):
        parse_board(f)
    f.write_bytes(b"[board]\nspec = '\xff\xfe'\n")
    with pytest.raises(BoardSpecError, match="cannot be read as text"):
        parse_board(f)


def test_huge_grids_are_refused_before_allocation():
    # before: chessboard:100000x100000 allocated 74.5 GiB of corners
    with pytest.raises(BoardSpecError, match="at most 500 per side"):
        parse_board("chessboard:100000x100000:0.01")
    with pytest.raises(BoardSpecError, match="at most 500 per side"):
        parse_board("zhang:3x100000:0.01:0.01")
    assert parse_board("chessboard:500x3:0.01").n_points == 1500


def test_specs_identify_boards_exactly_and_lengths_are_bounded():
    # found by tests/fuzz: ':g' wrote 1000000 and 1000001 alike, so two boards shared a spec
    # (and a detection cache key); a square of 1e308 overflowed the corner coordinates
    b = parse_board("chessboard:9x6:1000.0")
    assert b.spec == "chessboard:9x6:1000" and parse_board(b.spec) == b
    for spec in ("chessboard:9x6:0.0250001", "zhang:8x8:0.5:0.38888888888888884",
                 "charuco:8x6:0.03:0.0220000001"):
        assert parse_board(parse_board(spec).spec) == parse_board(spec)
    assert parse_board("chessboard:9x6:0.025").spec == "chessboard:9x6:0.025"
    for spec in ("chessboard:9x6:1e308", "chessboard:9x6:1000001", "zhang:8x8:0.5:1e-9"):
        with pytest.raises(BoardSpecError, match=r"in \[1e-06, 1000\]"):
            parse_board(spec)


# -- Zhang's real images ---------------------------------------------------------------


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_zhang_images_match_his_data(k):
    img = cv2.imread(str(_zhang_file(f"CalibIm{k}.png")), cv2.IMREAD_GRAYSCALE)
    ref = np.loadtxt(_zhang_file(f"data{k}.txt")).reshape(-1, 2)
    d = detect(img, ZHANG_SPEC)
    assert d.found, d.reason
    assert d.corners.shape == (256, 2)
    np.testing.assert_array_equal(d.ids, np.arange(256))
    rms = _rms(d.corners, ref)
    print(f"CalibIm{k}: RMS vs data{k}.txt = {rms:.3f} px")
    assert rms < 0.25
    # Same order: every corner is nearest to its own reference point.
    nearest = np.argmin(np.linalg.norm(d.corners[:, None] - ref[None], axis=-1), axis=1)
    np.testing.assert_array_equal(nearest, np.arange(256))


def test_zhang_missing_squares_reason():
    img = cv2.imread(str(_zhang_file("CalibIm1.png")), cv2.IMREAD_GRAYSCALE)
    img[:, : img.shape[1] // 2] = 255
    d = detect(img, ZHANG_SPEC)
    assert not d.found and "squares" in d.reason


# -- synthetic truth --------------------------------------------------------------------


@pytest.fixture(scope="module")
def rig():
    return default_rig()


@pytest.mark.parametrize("spec, tol", [
    ("chessboard:9x6:0.035", 0.1),
    ("chessboard:7x7:0.04", 0.1),
    ("zhang:8x8:0.04:0.03", 0.1),
    ("charuco:8x6:0.05:0.037:DICT_5X5_100", 0.15),
])
def test_synthetic_detection_matches_projection(rig, spec, tol):
    board = parse_board(spec)
    poses = random_board_poses(rig, board, 3, seed=11)
    rms_all = []
    for k, M in enumerate(poses):
        img = render_board(rig.left, M, board, noise_sigma=1.0, rng=k)
        d = detect(img, board)
        assert d.found, d.reason
        rms_all.append(_rms(d.corners, _truth(rig.left, M, board, d.ids)))
    rms = float(np.sqrt(np.mean(np.square(rms_all))))
    print(f"{spec}: renderer+detector RMS {rms:.3f} px (per view {np.round(rms_all, 3)})")
    assert rms < tol


@pytest.mark.parametrize("roll_deg", [0.0, 100.0, 180.0, -150.0])
def test_chessboard_canonical_order_any_roll(rig, roll_deg):
    """9×6 (cols + rows odd): the corner colours fix corner 0 whatever the roll, and the
    left and right views agree."""
    board = parse_board("chessboard:9x6:0.035")
    R = rotation_from_rvec(np.array([0.2, -0.15, 0.0])) @ rotation_from_rvec(
        np.array([0.0, 0.0, np.deg2rad(roll_deg)]))
    x0, x1, y0, y1 = board.extent()
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = np.array([0.06, 0.0, 1.1]) - R @ c
    Mr = np.eye(4)
    Mr[:3, :3] = rig.R @ R
    Mr[:3, 3] = rig.R @ M[:3, 3] + rig.T
    for cam, pose in ((rig.left, M), (rig.right, Mr)):
        d = detect(render_board(cam, pose, board), board)
        assert d.found, d.reason
        assert _rms(d.corners, _truth(cam, pose, board, d.ids)) < 0.1


def test_charuco_partial_view(rig):
    board = parse_board("charuco:8x6:0.05:0.037:DICT_5X5_100")
    M = random_board_poses(rig, board, 1, seed=3)[0]
    img = render_board(rig.left, M, board)
    uv = _truth(rig.left, M, board, np.arange(board.n_points))
    cut = int(np.median(uv[:, 0]))
    img[:, cut:] = 115
    d = detect(img, board)
    assert d.found, d.reason
    assert 6 <= len(d.ids) < board.n_points
    assert np.all(uv[d.ids, 0] < cut)
    assert _rms(d.corners, uv[d.ids]) < 0.15


def test_mirror_and_missing(rig):
    board = parse_board("chessboard:9x6:0.035")
    M = random_board_poses(rig, board, 1, seed=4)[0]
    img = render_board(rig.left, M, board)
    d = detect(img, "chessboard:8x6:0.035")
    assert not d.found and "8×6" in d.reason
    blank = np.full((576, 768), 120, np.uint8)
    assert not detect(blank, board).found


def test_blur_measure_and_rejection(rig):
    board = parse_board("chessboard:9x6:0.035")
    M = random_board_poses(rig, board, 1, seed=5)[0]
    sharp = render_board(rig.left, M, board, noise_sigma=1.0, rng=0)
    blurred = render_board(rig.left, M, board, blur_sigma=2.5, noise_sigma=1.0, rng=0)
    d_sharp = detect(sharp, board, blur_threshold=DEFAULT_BLUR_THRESHOLD)
    d_blur = detect(blurred, board, blur_threshold=DEFAULT_BLUR_THRESHOLD)
    assert d_sharp.found and d_sharp.sharpness > 10 * DEFAULT_BLUR_THRESHOLD
    assert not d_blur.found and d_blur.reason.startswith("blurred")
    assert d_blur.sharpness < DEFAULT_BLUR_THRESHOLD
    assert sharpness(blurred) < sharpness(sharp)
    # Without a threshold the blurred board is still found.
    assert detect(blurred, board).found
