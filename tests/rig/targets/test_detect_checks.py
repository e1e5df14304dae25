"""The chessboard detector is right or silent, corner by corner: on hard synthetic views
(strong barrel distortion, 60–70° tilt, small squares, blur, JPEG 75) every returned corner
is within 0.5 px of the renderer's truth, and a corner spoiled in the image is dropped and
reported, not returned."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.poses import rvec_from_rotation
from rig.detection.stereo_pass import detect_stereo_sequence
from rig.io.frames import open_stereo
from rig.synth.hard_views import HARD_BOARD, hard_chessboard_views
from rig.synth.render import make_stereo_sequence, rig_from_truth_dict
from rig.targets import Detection, DetectorSettings, detect
from rig.targets.boards import parse_board
from rig.targets.saddles import neighbour_residuals


@pytest.fixture(scope="module")
def hard_views():
    # 3 × 3 samples a pixel (the bench renders 4 × 4): half the render time, same truth.
    return hard_chessboard_views(12, seed=7, supersample=3)


def _opencv_found(img, board) -> tuple[bool, bool]:
    size = (board.cols, board.rows)
    classic, _ = cv2.findChessboardCorners(
        img, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        | cv2.CALIB_CB_FAST_CHECK)
    sb, _ = cv2.findChessboardCornersSB(
        img, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY)
    return bool(classic), bool(sb)


def test_hard_views_every_corner_right(hard_views):
    board = parse_board(HARD_BOARD)
    errors, n_ours, n_classic, n_sb = [], 0, 0, 0
    for v in hard_views:
        d = detect(v.image, board)
        classic, sb = _opencv_found(v.image, board)
        n_classic += classic
        n_sb += sb
        if not d.found:
            continue
        n_ours += 1
        assert len(np.intersect1d(d.ids, d.dropped_ids)) == 0
        assert len(d.ids) + len(d.dropped_ids) == board.n_points
        errors.append(np.linalg.norm(d.corners - v.uv_true[d.ids], axis=1))
    e = np.concatenate(errors)
    print(f"found {n_ours} (classic {n_classic}, SB {n_sb}) of {len(hard_views)}; "
          f"{len(e)} corners: median {np.median(e):.4f} px, max {e.max():.3f} px")
    assert n_ours >= max(n_classic, n_sb) and len(e) >= 700
    assert e.max() <= 0.5
    # At least 700 corners (from 5 or more views): the median is estimated to ~±0.002 px
    # (the bench's 200 views give 0.014 px), so the goal itself is the bound.
    assert np.median(e) <= 0.03
    assert np.percentile(e, 99) <= 0.2


def test_spoiled_corner_is_dropped_with_reason(hard_views):
    board = parse_board(HARD_BOARD)
    d0, v = next((d, v) for v in hard_views if (d := detect(v.image, board)).found)
    # A grey blob beside one inner corner (dirt on the print, a glare spot): its saddle is
    # no longer point symmetric, and the corner must go.
    k = int(d0.ids[len(d0.ids) // 2])
    img = v.image.copy()
    u, w = np.rint(v.uv_true[k] + 2.5).astype(int)
    cv2.circle(img, (int(u), int(w)), 3, 128, -1)
    d = detect(img, board)
    assert d.found, d.reason
    assert k in d.dropped_ids and k not in d.ids
    reason = d.dropped_reasons[list(d.dropped_ids).index(k)]
    assert reason
    e = np.linalg.norm(d.corners - v.uv_true[d.ids], axis=1)
    assert e.max() <= 0.5


def test_neighbour_prediction_finds_a_moved_corner():
    # A smooth (projective + radial) grid: every corner sits on its neighbours' prediction;
    # move one by 0.4 px and only it stands out.
    gy, gx = np.mgrid[0:12, 0:13].astype(float)
    X = np.stack([gx - 6, gy - 5.5, 40 + 0.6 * gx], axis=-1)
    xy = X[..., :2] / X[..., 2:]
    r2 = np.sum(xy ** 2, axis=-1, keepdims=True)
    grid = 300 * xy * (1 - 0.3 * r2) + [320, 240]
    valid = np.ones((12, 13), bool)
    assert np.nanmax(neighbour_residuals(grid, valid)) < 0.02
    grid[4, 7] += [0.4, 0.0]
    res = neighbour_residuals(grid, valid)
    assert res[4, 7] > 0.3
    res[4, 7] = 0
    assert np.nanmax(res) < 0.25


def test_detection_dict_round_trip_and_cache_key():
    d = Detection(np.array([[1.0, 2.0]]), np.array([3]), True, "", 10.0, (640, 480),
                  np.array([4, 5]), ["a", "b"])
    e = Detection.from_dict(d.to_dict())
    np.testing.assert_array_equal(e.dropped_ids, [4, 5])
    assert e.dropped_reasons == ["a", "b"] and e.image_size == (640, 480)
    # The key names the detector's version, so a changed detector misses old cache entries.
    assert "v=1" not in DetectorSettings().key()


def test_partial_chessboard_view_goes_through_sequences(tmp_path):
    """A dropped corner leaves a partial view that the stereo pass pairs by ids."""
    gt = make_stereo_sequence(tmp_path, n_frames=3, seed=2, progress=False)
    rig, board = rig_from_truth_dict(gt["rig"]), parse_board(gt["board"])
    M = np.array(gt["frames"][0]["T_leftcam_board"])
    uv = rig.left.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]), M[:3, 3])
    k = 22  # an inner corner
    spacing = np.linalg.norm(uv[k + 1] - uv[k])
    path = tmp_path / "left" / "0000.png"
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    centre = np.rint(uv[k] + 0.25 * spacing).astype(int)
    cv2.circle(img, (int(centre[0]), int(centre[1])), int(0.3 * spacing), 255, -1)
    cv2.imwrite(str(path), img)
    res = detect_stereo_sequence(open_stereo(tmp_path / "left", tmp_path / "right"),
                                 parse_board(board), cache=False, progress=False, workers=1)
    view = next(v for v in res.views if v.frame == 0)
    assert k not in view.ids and len(view.ids) == board.n_points - 1
    np.testing.assert_array_equal(view.object_points, board.object_points()[view.ids])
    assert np.abs(view.left - uv[view.ids]).max() < 0.3


def test_corners_do_not_depend_on_where_the_finder_put_them(hard_views):
    # before: the symmetry windows were sized from the finder's grid, and a saddle's centre
    # of symmetry moves a little with its window: the same corner came out up to 0.03 px
    # apart from a search at full and at half size (rig.detection.prescreen); now the windows are
    # sized again from the refined grid
    from rig.targets import rough_detection

    board = parse_board(HARD_BOARD)
    rng = np.random.default_rng(3)
    worst, n = 0.0, 0
    for v in hard_views:
        rough = rough_detection(v.image, board)
        if not rough.found:
            continue
        full = detect(v.image, board)
        # from the rough corners themselves: the same detection (to rounding: the grid is
        # walked in canonical order, not the finder's)
        same = detect(v.image, board, start=rough.corners)
        assert np.array_equal(same.ids, full.ids)
        assert np.abs(same.corners - full.corners).max() <= 1e-9
        # from a start 0.4 px off every corner: the same corners to the refinement's
        # tolerance (its last step is below 1e-3 px)
        moved = detect(v.image, board,
                       start=rough.corners + rng.uniform(-0.4, 0.4, rough.corners.shape))
        common, ia, ib = np.intersect1d(full.ids, moved.ids, return_indices=True)
        assert len(common) >= 0.95 * len(full.ids)
        worst = max(worst, np.abs(full.corners[ia] - moved.corners[ib]).max())
        n += 1
    assert n >= 5
    assert worst <= 3e-3, worst


def test_rough_detection_is_the_finders_step_alone(hard_views):
    from rig.targets import rough_detection

    board = parse_board(HARD_BOARD)
    v = next(v for v in hard_views if detect(v.image, board).found)
    rough = rough_detection(v.image, board)
    assert rough.found and np.array_equal(rough.ids, np.arange(board.n_points))
    # within a pixel of the truth, in canonical order: enough to choose views by
    assert np.linalg.norm(rough.corners - v.uv_true, axis=1).max() < 1.5
    blank = np.full_like(v.image, 128)
    assert not rough_detection(blank, board).found
    with pytest.raises(ValueError, match="needs a chessboard and the grid finder"):
        rough_detection(v.image, board, chessboard_method="classic")
