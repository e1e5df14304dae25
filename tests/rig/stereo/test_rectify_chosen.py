"""Chosen rectifications (rig.stereo.rectify.pinhole_rectification, latlon_rectification)
on a synthetic wide fisheye rig whose pixels come from cv2.fisheye.projectPoints (the
oracle): the two cameras' corners on the same rows, the board at its size, lat-long ranges
equal to the true points, OpenCV's own maps and Q agreeing, and the refusals."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.camera import CameraModel
from calibration.errors import InvalidInputError
from calibration.poses import rotation_from_rvec
from rig.stereo.rectify import (
    PINHOLE_MAX_AUTO_FOV_DEG,
    Rectification,
    RectificationChoice,
    board_scale,
    chosen_rectification,
    disparity_report,
    file_rectification,
    latlon_rectification,
    pinhole_rectification,
    vertical_disparity,
)
from rig.stereo.rectify_latlon import LatLonRectification
from rig.stereo.rig import StereoRig
from tests.rig.stereo.conftest import make_rig

SIZE = (960, 600)
D_L = np.array([0.012, 0.003, -0.006, 0.0012])
D_R = np.array([0.02, -0.015, 0.02, -0.0098])
K_L = np.array([[227.5, 0, 472.4], [0, 227.0, 307.4], [0, 0, 1]])
K_R = np.array([[226.9, 0, 477.8], [0, 226.0, 296.2], [0, 0, 1]])
R_TRUE = rotation_from_rvec(np.radians([-0.3, -0.2, 0.15]))
T_TRUE = np.array([-0.11, 0.0004, 0.001])


def fisheye_rig(R=R_TRUE, T=T_TRUE, choice=None) -> StereoRig:
    left = CameraModel.from_opencv(K_L, D_L, image_size=SIZE, lens="fisheye")
    right = CameraModel.from_opencv(K_R, D_R, image_size=SIZE, lens="fisheye")
    return StereoRig(left, right, R, T, rectification_choice=choice)


def _opencv_pixels(X_cam, K, D):
    uv = cv2.fisheye.projectPoints(X_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)[0]
    return uv.reshape(-1, 2)


def boards(max_off_axis_deg: float, n: int = 12, seed: int = 0):
    """9×6 boards (24 mm squares) 0.3–1.2 m away, tilted, their centres up to
    ``max_off_axis_deg`` off the left axis: points in the left frame and both cameras'
    pixels (cv2.fisheye.projectPoints), per view."""
    rng = np.random.default_rng(seed)
    grid = np.array([[i, j, 0.0] for j in range(6) for i in range(9)]) * 0.024
    grid -= grid.mean(axis=0)
    out = []
    while len(out) < n:
        a = np.radians(rng.uniform(-max_off_axis_deg, max_off_axis_deg))
        b = np.radians(rng.uniform(-0.6, 0.6) * max_off_axis_deg)
        centre = rng.uniform(0.3, 1.2) * np.array([np.sin(a), np.sin(b), np.cos(a) * np.cos(b)])
        R = rotation_from_rvec(rng.normal(0, 0.3, 3))
        X = grid @ R.T + centre
        Xr = X @ R_TRUE.T + T_TRUE
        if X[:, 2].min() < 0.05 or Xr[:, 2].min() < 0.05:
            continue
        ul, ur = _opencv_pixels(X, K_L, D_L), _opencv_pixels(Xr, K_R, D_R)
        if all(((uv > 2) & (uv < np.array(SIZE) - 3)).all() for uv in (ul, ur)):
            out.append((X, ul, ur))
    return [list(v) for v in zip(*out, strict=True)]


@pytest.fixture(scope="module")
def rig():
    return fisheye_rig()


def test_pinhole_rectification_of_a_fisheye_puts_corners_on_rows(rig):
    X, ul, ur = boards(50.0)
    rect = pinhole_rectification(rig)
    assert rect.fov_deg[0] == pytest.approx(PINHOLE_MAX_AUTO_FOV_DEG, abs=0.1)
    f = np.mean([K_L[0, 0], K_L[1, 1], K_R[0, 0], K_R[1, 1]])
    assert rect.P1[0, 0] == pytest.approx(f)  # the original focal length at the centre
    vd = vertical_disparity(rig, np.concatenate(ul), np.concatenate(ur), rect)
    assert vd.max_abs <= 0.05
    assert board_scale(rig, ul, ur, rect) >= 0.3
    # OpenCV from (K, D, R1, P1) alone: undistortPoints lands on our rectified pixels and
    # its remap table at that pixel reads back the source pixel
    uv = np.concatenate(ul)
    cv = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), K_L, D_L, R=rect.R1,
                                     P=rect.P1).reshape(-1, 2)
    ours = rect.rectified_pixels(rig.left, 0, uv)
    assert np.abs(cv - ours).max() < 1e-3
    mx, my = cv2.fisheye.initUndistortRectifyMap(K_L, D_L, rect.R1, rect.P1, rect.image_size,
                                                 cv2.CV_32FC1)
    i = np.round(ours).astype(int)
    ray = np.c_[i, np.ones(len(i))] @ np.linalg.inv(rect.P1[:, :3] @ rect.R1).T
    want = _opencv_pixels(ray, K_L, D_L)
    got = np.c_[mx[i[:, 1], i[:, 0]], my[i[:, 1], i[:, 0]]]
    assert np.abs(got - want).max() < 1e-2
    # Q: (u, v, disparity) to the point in the rectified left frame
    ur_rect = rect.rectified_pixels(rig.right, 1, np.concatenate(ur))
    uvd = np.c_[ours, ours[:, 0] - ur_rect[:, 0]].reshape(-1, 1, 3)
    X_rect = cv2.perspectiveTransform(uvd, rect.Q).reshape(-1, 3)
    np.testing.assert_allclose(X_rect, np.concatenate(X) @ rect.R1.T, atol=1e-6)


def test_a_wrong_rotation_shows_in_the_vertical_disparity(rig):
    X, ul, ur = boards(50.0, seed=1)
    bad = fisheye_rig(R=rotation_from_rvec([3e-3, 0, 0]) @ R_TRUE)
    report = disparity_report(bad, ul, ur, pinhole_rectification(bad, maps=False))
    assert report["reported"] and report["rms"] > 0.5
    good = disparity_report(rig, ul, ur, pinhole_rectification(rig, maps=False))
    assert good["reported"] and good["rms"] < 0.05


def test_a_collapsed_rectification_is_not_reported(rig):
    """OpenCV's collapse (a focal length of a thousandth of a pixel) puts every corner on
    one pixel: its zero disparity is refused, with the reason."""
    X, ul, ur = boards(50.0, seed=2)
    rect = pinhole_rectification(rig, maps=False)
    P1, P2 = rect.P1.copy(), rect.P2.copy()
    for P in (P1, P2):
        P[:2] *= 1e-3 / P[0, 0]
    collapsed = Rectification(rect.R1, rect.R2, P1, P2, rect.Q, rect.roi_left,
                              rect.roi_right, rect.image_size, rect.alpha, fov_deg=rect.fov_deg)
    report = disparity_report(rig, ul, ur, collapsed)
    assert report["rms"] < 1e-4 and report["board_scale"] < 1e-4
    assert not report["reported"] and "not reported" in report["text"]
    assert "1/3" in report["warning"] or "0.33" in report["warning"]


def test_latlon_rectification_rows_and_ranges(rig):
    X, ul, ur = boards(75.0, n=16, seed=3)
    rect = latlon_rectification(rig)
    assert isinstance(rect, LatLonRectification)
    assert rect.fov_deg[0] > 150.0  # the fisheye's width, which no pinhole shows
    a = rect.rectified_pixels(rig.left, 0, np.concatenate(ul))
    b = rect.rectified_pixels(rig.right, 1, np.concatenate(ur))
    assert np.abs(b[:, 1] - a[:, 1]).max() <= 0.05
    assert board_scale(rig, ul, ur, rect) >= 0.3
    X_true = np.concatenate(X)
    assert np.degrees(np.arccos(X_true[:, 2] / np.linalg.norm(X_true, axis=1))).max() > 60
    X_back = rect.points_from_disparity(a, a[:, 0] - b[:, 0])
    np.testing.assert_allclose(X_back, X_true, atol=1e-6)
    # the remap table at a point's lat-long pixel reads back its fisheye pixel
    mx, my = rect.map_left
    i = np.round(a).astype(int)
    d = np.stack([np.sin((i[:, 0] - rect.centre[0]) * rect.scale),
                  np.cos((i[:, 0] - rect.centre[0]) * rect.scale)
                  * np.sin((i[:, 1] - rect.centre[1]) * rect.scale),
                  np.cos((i[:, 0] - rect.centre[0]) * rect.scale)
                  * np.cos((i[:, 1] - rect.centre[1]) * rect.scale)], axis=1)
    want = _opencv_pixels(d @ rect.R1, K_L, D_L)
    got = np.c_[mx[i[:, 1], i[:, 0]], my[i[:, 1], i[:, 0]]]
    assert np.abs(got - want).max() < 1e-2
    # a disparity ≤ 0 meets nothing in front
    assert np.isnan(rect.points_from_disparity(a[:2], [0.0, -1.0])).all()


def test_the_choice_follows_the_field_of_view(rig):
    assert isinstance(chosen_rectification(rig, maps=False), LatLonRectification)
    pin = chosen_rectification(rig, RectificationChoice(fov_deg=100.0), maps=False)
    assert isinstance(pin, Rectification) and pin.fov_deg[0] == pytest.approx(100.0, abs=0.1)
    forced = chosen_rectification(rig, RectificationChoice("pinhole"), maps=False)
    assert isinstance(forced, Rectification)
    assert file_rectification(rig).fov_deg[0] == pytest.approx(PINHOLE_MAX_AUTO_FOV_DEG, abs=0.1)
    sized = pinhole_rectification(rig, fov_deg=90.0, size=(400, 300), maps=False)
    assert sized.image_size == (400, 300)
    assert sized.P1[0, 0] == pytest.approx(200.0 / np.tan(np.radians(45.0)))
    narrow = make_rig()  # 640×480 at f ≈ 800: a pinhole of the lens's own ~44°
    rect = chosen_rectification(narrow, maps=False)
    assert isinstance(rect, Rectification) and 35.0 < rect.fov_deg[0] < 50.0


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"fov_deg": 180.0}, "--rectify-fov 180°: a pinhole rectification cannot show 180°"),
    ({"fov_deg": 150.0, "size": (900, 600)}, None),
    ({"size": (20000, 600)}, "--rectify-size 20000x600: a field of view of 177.4"),
])
def test_a_pinhole_the_lens_cannot_fill_is_refused(rig, kwargs, words):
    if words is None:  # 150° fits the fisheye
        assert pinhole_rectification(rig, maps=False, **kwargs).fov_deg[0] == pytest.approx(150)
        return
    with pytest.raises(InvalidInputError, match=words.replace("°", ".")):
        pinhole_rectification(rig, maps=False, **kwargs)


def test_a_narrow_lens_refuses_a_wide_pinhole():
    with pytest.raises(InvalidInputError, match=r"--rectify-fov 90°: the calibrated lenses "
                                                r"fill only \d+\.\d°"):
        pinhole_rectification(make_rig(), fov_deg=90.0, maps=False)
    with pytest.raises(InvalidInputError, match="--rectify-fov"):
        RectificationChoice("pinhole", fov_deg=185.0)


def test_a_vertical_rig_rectifies_both_ways():
    R = rotation_from_rvec(np.radians([0.2, -0.1, 0.1]))
    rig = StereoRig(*(CameraModel.from_opencv(K_L, D_L, image_size=SIZE, lens="fisheye")
                      for _ in range(2)), R, np.array([0.0004, -0.11, 0.001]))
    X = np.random.default_rng(4).uniform([-1, -0.6, 1.0], [1, 0.6, 2.5], (200, 3))
    ul, ur = rig.project(X)
    pin = pinhole_rectification(rig, maps=False)
    assert pin.vertical and vertical_disparity(rig, ul, ur, pin).max_abs < 0.05
    ll = latlon_rectification(rig, maps=False)
    a, b = ll.rectified_pixels(rig.left, 0, ul), ll.rectified_pixels(rig.right, 1, ur)
    assert np.abs(a[:, 1] - b[:, 1]).max() < 0.05
    np.testing.assert_allclose(ll.points_from_disparity(a, a[:, 0] - b[:, 0]), X, atol=1e-6)


@pytest.mark.slow
def test_rendered_fisheye_pair_rectified_by_opencv_from_the_written_file(tmp_path):
    """Images of the project's renderer (a true fisheye rig), rectified by
    cv2.fisheye.initUndistortRectifyMap from the rig.yaml written for it, the board found
    again by OpenCV: the same rows in both images and the board at its size (measured:
    rows 0.089 px RMS over 3 pairs, board 1.04–1.37×; slow: six renders, ~16 s)."""
    from rig.io.rigfiles import save_rig
    from rig.synth.render import random_board_poses, render_stereo
    from rig.targets.boards import parse_board
    from tests.rig.stereo.test_fisheye_pair import LEFT, R_TRUE, RIGHT, T_TRUE
    from tests.rig.stereo.test_rectify_real_fisheye import _corners, _span

    rig = StereoRig(LEFT, RIGHT, R_TRUE, T_TRUE)
    save_rig(rig, tmp_path / "rig.yaml")
    fs = cv2.FileStorage(str(tmp_path / "rig.yaml"), cv2.FILE_STORAGE_READ)
    m = {k: fs.getNode(k).mat() for k in ("M1", "D1", "M2", "D2", "R1", "R2", "P1", "P2")}
    fs.release()
    size = (int(round(2 * m["P1"][0, 2] + 1)), int(round(2 * m["P1"][1, 2] + 1)))
    maps = [cv2.fisheye.initUndistortRectifyMap(m[f"M{i}"], m[f"D{i}"], m[f"R{i}"],
                                                m[f"P{i}"], size, cv2.CV_32FC1) for i in (1, 2)]
    board = parse_board("chessboard:9x6:0.035")
    dy, ratios = [], []
    for k, M in enumerate(random_board_poses(rig, board, 3, seed=7, distance=(0.4, 0.7))):
        images = render_stereo(rig, M, board, noise_sigma=1.0, rng=k)  # uint8
        rect = [cv2.remap(im, *mp, cv2.INTER_LINEAR) for im, mp in zip(images, maps,
                                                                         strict=True)]
        found = [_corners(im) for im in rect]
        orig = [_corners(im) for im in images]
        if any(c is None for c in found + orig):
            continue
        dy.append(found[1][:, 1] - found[0][:, 1])
        ratios += [_span(r) / _span(o) for r, o in zip(found, orig, strict=True)]
    assert len(dy) >= 2
    assert np.sqrt(np.mean(np.concatenate(dy) ** 2)) < 0.15
    assert min(ratios) >= 0.3
