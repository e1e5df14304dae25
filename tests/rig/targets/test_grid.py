"""Our own chessboard grid finder (rig.targets.grid) against the renderer's truth: the grid
it returns is the board's lattice (no row, column or ordering mistake), through strong
barrel distortion, steep tilt and a fisheye lens; it returns nothing rather than a wrong
grid for a board of another size or one cut off by the image edge."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.camera import CameraModel
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.synth.hard_views import HARD_BOARD, hard_chessboard_views
from rig.synth.render import BACKGROUND, default_rig, random_board_poses, render_board
from rig.targets import DetectorSettings, detect
from rig.targets.boards import parse_board
from rig.targets.grid import find_chessboard_grid, saddle_candidates

#: A fisheye (Kannala–Brandt) camera: 768 × 576, about 150° across.
FISHEYE = CameraModel(300.0, 300.6, 380.0, 290.0, dist=(0.05, -0.01, 0.003, -0.001),
                      image_size=(768, 576), lens="fisheye")


@pytest.fixture(scope="module")
def hard_views():
    return hard_chessboard_views(6, seed=5, supersample=3)


def _lattice_errors(grid: np.ndarray, uv_true: np.ndarray, rows: int, cols: int):
    """Errors (rows·cols,) of a grid under the re-ordering of its axes that fits the truth.

    The finder does not fix corner 0, so any flip of either axis is allowed; a grid with a
    shifted or mixed-up row or column has large errors under every one.
    """
    truth = uv_true.reshape(rows, cols, 2)
    cands = [grid, grid[::-1], grid[:, ::-1], grid[::-1, ::-1]]
    return min((np.linalg.norm(g - truth, axis=-1).ravel() for g in cands), key=np.median)


def test_saddle_candidates_find_the_corners(hard_views):
    board = parse_board(HARD_BOARD)
    hits = []
    for v in hard_views:
        pts, dirs, _, _ = saddle_candidates(v.image, board.n_points)
        d = np.linalg.norm(v.uv_true[:, None] - pts[None], axis=-1).min(axis=1)
        hits.append(np.mean(d < 1.0))
        # The edge directions are unit vectors, two distinct ones per candidate.
        np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, atol=1e-6)
        assert np.all(np.abs(np.sum(dirs[:, 0] * dirs[:, 1], axis=-1)) < 0.999)
    assert min(hits) >= 0.85, hits


def test_grid_is_the_board_lattice_on_hard_views(hard_views):
    board = parse_board(HARD_BOARD)
    n_found = 0
    for v in hard_views:
        grid, why = find_chessboard_grid(v.image, board.cols, board.rows)
        if grid is None:
            continue
        n_found += 1
        assert grid.shape == (board.rows, board.cols, 2)
        e = _lattice_errors(grid, v.uv_true, board.rows, board.cols)
        # Rough corners (the candidates' saddle points; holes filled by prediction).
        assert np.median(e) < 0.3 and np.mean(e < 1.0) >= 0.95, (np.median(e), e.max())
    assert n_found >= 5
    # Through the refinement and checks, corner ids match the truth's.
    for v in hard_views[:3]:
        d = detect(v.image, board, chessboard_method="grid")
        assert d.found, d.reason
        assert np.linalg.norm(d.corners - v.uv_true[d.ids], axis=1).max() <= 0.5


def _fisheye_view(k: int, offset, tilt_deg: float, roll_deg: float, depth: float, board):
    R = rotation_from_rvec(np.deg2rad(tilt_deg) * np.array([np.cos(k), np.sin(k), 0.0])) \
        @ rotation_from_rvec(np.array([0.0, 0.0, np.deg2rad(roll_deg)]))
    x0, x1, y0, y1 = board.extent()
    t = np.array([offset[0], offset[1], depth]) - R @ np.array([(x0 + x1) / 2,
                                                                 (y0 + y1) / 2, 0.0])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    img = render_board(FISHEYE, M, board, supersample=3, blur_sigma=0.8, noise_sigma=2.0,
                       rng=k)
    return img, FISHEYE.project_points(board.object_points(), rvec_from_rotation(R), t)


@pytest.mark.parametrize("k, offset, tilt, roll, depth", [
    (0, (0.12, 0.05), 45.0, 20.0, 0.35),     # off-axis: curved rows
    (2, (0.20, -0.10), 35.0, 100.0, 0.28),   # near the image's edge, turned
    (3, (-0.05, 0.15), 60.0, 160.0, 0.33),   # steep, upside down
])
def test_fisheye_views_ids_match_truth(k, offset, tilt, roll, depth):
    board = parse_board("chessboard:9x6:0.03")
    img, uv = _fisheye_view(k, offset, tilt, roll, depth, board)
    grid, why = find_chessboard_grid(img, board.cols, board.rows)
    assert grid is not None, why
    assert np.median(_lattice_errors(grid, uv, board.rows, board.cols)) < 0.3
    d = detect(img, board)
    assert d.found, d.reason
    e = np.linalg.norm(d.corners - uv[d.ids], axis=1)
    assert len(d.ids) >= 50 and e.max() <= 0.5 and np.median(e) <= 0.05


def test_other_board_sizes_and_cut_off_boards_give_no_grid(hard_views):
    board = parse_board(HARD_BOARD)
    v = next(v for v in hard_views
             if find_chessboard_grid(v.image, board.cols, board.rows)[0] is not None)
    # A board with one row or column fewer than the one in view: the grid is too big.
    for cols, rows in ((board.cols - 1, board.rows), (board.cols, board.rows - 1)):
        grid, why = find_chessboard_grid(v.image, cols, rows)
        assert grid is None and "spans" in why
    # One with more corners than there are.
    assert find_chessboard_grid(v.image, board.cols + 1, board.rows)[0] is None
    # The same board with its last row of inner corners hidden: a partial grid, whose
    # identity a plain chessboard does not tell, is not returned.
    grid_rows = v.uv_true.reshape(board.rows, board.cols, 2)
    img = v.image.copy()
    edge = grid_rows[-1]
    inner = grid_rows[-2]
    # Cover everything beyond the middle of the last two rows (a straight cut, as an
    # image border would make, along the line through their midpoints).
    mid = 0.5 * (edge + inner)
    a, b = mid[0], mid[-1]
    n = np.array([-(b - a)[1], (b - a)[0]])
    n *= np.sign(np.dot(edge.mean(axis=0) - a, n))
    yy, xx = np.mgrid[:img.shape[0], :img.shape[1]]
    img[((xx - a[0]) * n[0] + (yy - a[1]) * n[1]) > 0] = int(255 * BACKGROUND)
    grid, why = find_chessboard_grid(img, board.cols, board.rows)
    r, c = board.rows - 1, board.cols  # the grid grown is the visible part, either way round
    assert grid is None and (f"spans {r} × {c}" in why or f"spans {c} × {r}" in why), why
    assert not detect(img, board).found


@pytest.mark.parametrize("method", ["auto", "grid", "classic", "sb"])
def test_every_chessboard_method_gives_the_truth(method):
    rig = default_rig()
    board = parse_board("chessboard:9x6:0.035")
    M = random_board_poses(rig, board, 1, seed=6)[0]
    img = render_board(rig.left, M, board, noise_sigma=1.0, rng=0)
    uv = rig.left.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]),
                                 M[:3, 3])
    d = detect(img, board, settings=DetectorSettings(chessboard_method=method,
                                                     blur_threshold=None))
    assert d.found, d.reason
    assert len(d.ids) == board.n_points
    assert np.linalg.norm(d.corners - uv[d.ids], axis=1).max() < 0.3
    with pytest.raises(ValueError, match="chessboard_method"):
        DetectorSettings(chessboard_method="fast")


def test_partial_view_is_a_placement_of_the_visible_part(hard_views):
    """Opt-in (one camera only): a board cut by the image edge gets ids that put the
    visible corners on the board's lattice by a rotation and a shift (never a mirror),
    each corner at its truth."""
    board = parse_board(HARD_BOARD)
    obj = board.object_points()[:, :2]
    n_partial = 0
    for v in hard_views:
        img = v.image.copy()
        cut = int(np.median(v.uv_true[:, 0]))
        img[:, cut:] = int(255 * BACKGROUND)  # a vertical image edge across the board
        assert not detect(img, board).found  # not by default
        d = detect(img, board, partial_chessboard=True)
        if not d.found:
            continue
        n_partial += 1
        assert 8 <= len(d.ids) < board.n_points and len(np.unique(d.ids)) == len(d.ids)
        truth_ids = np.argmin(np.linalg.norm(v.uv_true[None] - d.corners[:, None], axis=-1),
                              axis=1)
        assert np.linalg.norm(d.corners - v.uv_true[truth_ids], axis=1).max() <= 0.5
        # The board points of our ids map onto those of the truth's by a proper rigid
        # motion of the lattice.
        p, q = obj[d.ids] - obj[d.ids].mean(axis=0), obj[truth_ids] - obj[truth_ids].mean(axis=0)
        u, _, vt = np.linalg.svd(p.T @ q)
        rot = (u @ vt).T
        assert np.linalg.det(rot) > 0
        np.testing.assert_allclose(p @ rot.T, q, atol=1e-9)
    assert n_partial >= 3


def test_many_candidates_are_sampled():
    # A busy image (thousands of saddles: more ring samples than cv2.remap takes in one
    # row) gives candidates, not an OpenCV error, and no board.
    rng = np.random.default_rng(0)
    img = (rng.random((480, 640)) * 255).astype(np.uint8)
    pts, _, _, _ = saddle_candidates(img, 54)
    assert len(pts) > 0
    assert find_chessboard_grid(img, 9, 6)[0] is None


def _fronto_view(board, texture=None):
    """A 9×6 board in the lower right of the default left camera, and its true corners."""
    rig = default_rig()
    M = np.eye(4)
    M[:3, :3] = rotation_from_rvec(np.array([0.15, -0.2, 0.05]))
    M[:3, 3] = (-0.014, 0.026, 0.7)
    img = render_board(rig.left, M, board, texture=texture, noise_sigma=1.0, rng=3)
    uv = rig.left.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]),
                                 M[:3, 3])
    return img, uv


def test_a_stray_x_junction_past_the_border_does_not_hide_the_board():
    # Real boards often have an X-like junction or two just past their outer corners (the
    # outer squares against a dark background or a hand): on OpenCV's sample pairs one grew
    # 6 of 26 grids a row too large, and growth that stopped at the board's size then
    # missed the rest of the board.  Here two squares continue the pattern past the top
    # border, which makes one X one step beyond the first row.
    board = parse_board("chessboard:9x6:0.035")
    s = board.square

    def texture(xy):
        out = board.texture(xy)
        x, y = xy[..., 0], xy[..., 1]
        patch = (x >= 3 * s) & (x < 5 * s) & (y >= -2 * s) & (y < -s)
        dark = ((np.floor(x / s) + np.floor(y / s)).astype(int) & 1) == 0
        return np.where(patch, np.where(dark, 0.1, 0.9), out).astype(np.float32)

    img, uv = _fronto_view(board, texture)
    pts, _, _, _ = saddle_candidates(img, board.n_points)
    stray = uv[4] + (uv[4] - uv[board.cols + 4])  # one row beyond corner (0, 4)
    assert np.linalg.norm(pts - stray, axis=1).min() < 1.5  # the stray X is a candidate
    grid, why = find_chessboard_grid(img, board.cols, board.rows)
    assert grid is not None, why
    assert np.median(_lattice_errors(grid, uv, board.rows, board.cols)) < 1.0
    d = detect(img, board)
    assert d.found and len(d.ids) == board.n_points
    assert np.linalg.norm(d.corners - uv[d.ids], axis=1).max() < 0.3


def test_a_smaller_copy_of_the_board_in_view_is_not_taken():
    # A monitor showing the camera's own live view (as in OpenCV's sample left04.jpg): a
    # small, sharp copy of the board whose corners respond more strongly than the real one.
    board = parse_board("chessboard:9x6:0.035")
    img, uv = _fronto_view(board)
    small = cv2.resize(img, None, fx=1 / 3, fy=1 / 3, interpolation=cv2.INTER_AREA)
    img[:small.shape[0], :small.shape[1]] = small
    d = detect(img, board)
    assert d.found, d.reason
    assert len(d.ids) >= board.n_points - 2
    assert np.linalg.norm(d.corners - uv[d.ids], axis=1).max() < 0.3


def test_a_larger_pattern_is_not_cropped_to_the_board():
    # Cropping a grown grid to the board's window is only for a few stray candidates: a
    # pattern one full row larger is another board, not this one with a stray row.
    board = parse_board("chessboard:9x6:0.035")
    img, _ = _fronto_view(board)
    assert find_chessboard_grid(img, board.cols, board.rows - 1)[0] is None
    assert find_chessboard_grid(img, board.cols - 1, board.rows)[0] is None
    assert not detect(img, parse_board("chessboard:9x5:0.035")).found


@pytest.mark.parametrize("t", [(-0.14, -0.09, 0.8),  # large squares
                               (-0.2, -0.1, 6.5)])  # squares too small at half size
def test_coarse_first_finds_the_same_corners(t):
    """``coarse_first`` (the long-recording pre-screening) looks for the grid at half size
    first on wide images: the same corners, to the truth, as the full-size path; a board
    too small for the half-size image falls back to the full size."""
    cam = CameraModel(1000.0, 1000.0, 640.0, 480.0, dist=(-0.1, 0.02, 0.0, 0.0),
                      image_size=(1280, 960))
    board = parse_board("chessboard:9x6:0.035")
    M = np.eye(4)
    M[:3, :3] = rotation_from_rvec(np.array([0.3, -0.25, 0.05]))
    M[:3, 3] = t
    img = render_board(cam, M, board, noise_sigma=1.0, rng=4)
    uv = cam.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]), M[:3, 3])
    small = cv2.pyrDown(img)
    found_small = find_chessboard_grid(small, board.cols, board.rows)[0] is not None
    assert found_small == (t[2] < 1.0)  # the far board is not found at half size
    full = detect(img, board, settings=DetectorSettings(blur_threshold=None))
    coarse = detect(img, board, settings=DetectorSettings(blur_threshold=None,
                                                          coarse_first=True))
    for d in (full, coarse):
        assert d.found, d.reason
        assert len(d.ids) >= board.n_points - 2
        assert np.linalg.norm(d.corners - uv[d.ids], axis=1).max() < 0.2
    assert DetectorSettings(coarse_first=True).key() != DetectorSettings().key()


def test_half_size_grid_only_when_whole():
    """The default search looks at half size first and takes that grid only when every
    corner of the board is a candidate there (``whole=True``): with one corner blotted out
    the half-size grid is refused (``coarse_first``'s search would take it, the hole filled
    with its prediction); and from the half-size grid the verified corners are those from
    the full-size grid, to the refinement's tolerance."""
    cam = CameraModel(1000.0, 1000.0, 640.0, 480.0, dist=(-0.1, 0.02, 0.0, 0.0),
                      image_size=(1280, 960))
    board = parse_board("chessboard:9x6:0.035")
    M = np.eye(4)
    M[:3, :3] = rotation_from_rvec(np.array([0.3, -0.25, 0.05]))
    M[:3, 3] = (-0.14, -0.09, 0.8)
    img = render_board(cam, M, board, noise_sigma=1.0, rng=4)
    uv = cam.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]), M[:3, 3])
    small = cv2.pyrDown(img)
    assert find_chessboard_grid(small, board.cols, board.rows, whole=True)[0] is not None
    blotted = small.copy()  # corner 20 painted over with a grey disc
    u, v = uv[20] / 2
    cv2.circle(blotted, (int(round(u)), int(round(v))), 3, int(blotted[int(v), int(u)]), -1)
    assert find_chessboard_grid(blotted, board.cols, board.rows, whole=True)[0] is None
    assert find_chessboard_grid(blotted, board.cols, board.rows)[0] is not None  # filled
    settings = DetectorSettings(blur_threshold=None)
    d = detect(img, board, settings=settings)
    assert d.found and len(d.ids) == board.n_points
    full, _ = find_chessboard_grid(img, board.cols, board.rows)
    assert full is not None
    from rig.targets.chessboard import _canonical_order
    start = full.reshape(-1, 2)[_canonical_order(full, img, board)]
    ref = detect(img, board, settings=settings, start=start)
    assert np.array_equal(ref.ids, d.ids)
    assert np.abs(ref.corners - d.corners).max() < 3e-3
    assert np.linalg.norm(d.corners - uv[d.ids], axis=1).max() < 0.2
