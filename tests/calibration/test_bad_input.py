"""Every kind of bad input raises its own CalibrationError naming the view and the cause."""

import numpy as np
import pytest

from calibration import (
    CalibrationError,
    DegenerateConfigurationError,
    DegenerateViewError,
    InvalidInputError,
    TooFewViewsError,
    calibrate_camera,
)
from rig.synth.paper_sim import PAPER_CAMERA, chessboard_points, simulate_views

SIZE = PAPER_CAMERA.image_size


@pytest.fixture(scope="module")
def views():
    obj, img, *_ = simulate_views(PAPER_CAMERA, 4, 0.2, np.random.default_rng(11))
    return obj, img


def test_too_few_views(views):
    obj, img = views
    with pytest.raises(TooFewViewsError, match="at least 2 views"):
        calibrate_camera(obj[:1], img[:1], SIZE)


def test_mismatched_lengths(views):
    obj, img = views
    with pytest.raises(InvalidInputError, match="view 2: 70 object points but 69"):
        calibrate_camera(obj, img[:2] + [img[2][:-1]] + img[3:], SIZE)
    with pytest.raises(InvalidInputError, match="4 views of object points but 3"):
        calibrate_camera(obj, img[:3], SIZE)


def test_nan_names_the_view(views):
    obj, img = views
    img = [u.copy() for u in img]
    img[3][5, 0] = np.nan
    with pytest.raises(InvalidInputError, match="view 3 contains NaN") as e:
        calibrate_camera(obj, img, SIZE)
    assert e.value.view == 3


def test_points_outside_the_image(views):
    obj, img = views
    with pytest.raises(InvalidInputError, match="outside the 640×480 image"):
        calibrate_camera(obj, img, (640, 480))


def test_fewer_than_four_points_and_collinear(views):
    obj, img = views
    with pytest.raises(DegenerateViewError, match="view 1 has 3 points"):
        calibrate_camera([obj[0], obj[1][:3]], [img[0], img[1][:3]], SIZE)
    row = slice(0, 10)  # the first board row: collinear
    with pytest.raises(DegenerateViewError, match="view 1 are collinear"):
        calibrate_camera([obj[0], obj[1][row]], [img[0], img[1][row]], SIZE)


def test_boards_parallel_to_the_image_plane_are_degenerate():
    X = chessboard_points()
    obj, img = [], []
    for dx in (-0.05, 0.0, 0.05):
        t = np.array([dx - 0.11, -0.07, 0.6])
        obj.append(X)
        img.append(PAPER_CAMERA.project(X + t))
    for model in ("mao2004", "zhang2000"):
        with pytest.raises(DegenerateConfigurationError, match="parallel to the image plane"):
            calibrate_camera(obj, img, SIZE, model=model)


def test_bad_model_loss_and_non_planar(views):
    obj, img = views
    with pytest.raises(InvalidInputError, match="model must be one of"):
        calibrate_camera(obj, img, SIZE, model="tsai")
    with pytest.raises(InvalidInputError, match="loss must be one of"):
        calibrate_camera(obj, img, SIZE, loss="l2")
    bent = [o.copy() for o in obj]
    bent[0][0, 2] = 0.01
    with pytest.raises(InvalidInputError, match="view 0: the object points must lie on"):
        calibrate_camera(bent, img, SIZE)
    assert issubclass(InvalidInputError, CalibrationError)


def test_a_view_whose_corners_are_all_outliers_is_named():
    """One mis-detected frame (most corners 10–30 px off) under a robust loss: the view is
    named, not a singular-matrix error."""
    rng = np.random.default_rng(12)
    obj, img, *_ = simulate_views(PAPER_CAMERA, 8, 0.3, rng)
    img = [u.copy() for u in img]
    a = rng.uniform(0, 2 * np.pi, 66)
    img[5][:66] += rng.uniform(10, 30, (66, 1)) * np.column_stack([np.cos(a), np.sin(a)])
    with pytest.raises(DegenerateViewError, match="view 5: .* rejected as outliers") as e:
        calibrate_camera(obj, img, SIZE, loss="huber")
    assert e.value.view == 5


@pytest.mark.parametrize("f_scale", [float("nan"), float("inf"), -1.0, 0.0])
def test_f_scale_must_be_finite_and_positive(views, f_scale):
    # NaN used to reject good corners (issue 10: 139 corners, cx moved by 3.4 px)
    obj, img = views
    with pytest.raises(InvalidInputError, match="f_scale must be a finite number"):
        calibrate_camera(obj, img, SIZE, loss="huber", f_scale=f_scale)


def test_singular_covariance_blocks_are_named_errors():
    """A pose block or reduced matrix that cannot be inverted (a view with a handful of
    corners in a long recording's view selection raised numpy's LinAlgError) is a named
    DegenerateConfigurationError, the view given where one is to blame."""
    from calibration.errors import DegenerateConfigurationError
    from calibration.refine import arrowhead_covariance

    rng = np.random.default_rng(0)
    J = rng.normal(size=(200, 9 + 6 * 3))
    N = J.T @ J
    A, B, C = N[:9, :9], np.stack([N[:9, 9 + 6 * v:15 + 6 * v] for v in range(3)]), \
        np.stack([N[9 + 6 * v:15 + 6 * v, 9 + 6 * v:15 + 6 * v] for v in range(3)])
    cov, std = arrowhead_covariance(A, B, C, 1.0)  # the regular case inverts
    assert np.all(np.isfinite(cov)) and std.shape == (3, 6)
    C_bad = C.copy()
    C_bad[1] = 0.0  # view 1: nothing determines its pose
    with pytest.raises(DegenerateConfigurationError, match="view 1") as info:
        arrowhead_covariance(A, B, C_bad, 1.0)
    assert info.value.view == 1
    A_bad = np.zeros_like(A)
    with pytest.raises(DegenerateConfigurationError, match="do not determine"):
        arrowhead_covariance(A_bad, np.zeros_like(B), C, 1.0)


def test_huge_f_scale_object_points_and_image_sizes(views):
    """f_scale 1e300 overflowed the robust cost (OverflowError), a board scaled by 1e200
    or 1e-200 ended in numpy's "Singular matrix", an infinite image size in int()."""
    obj, img = views
    with pytest.raises(InvalidInputError, match=r"f_scale must be .* at most 1e\+06 .*got "
                                                r"1e\+300"):
        calibrate_camera(obj, img, SIZE, loss="huber", f_scale=1e300)
    # 1e-300 overflowed the squared scaled residuals (found by the 10,000-example fuzz run)
    with pytest.raises(InvalidInputError, match=r"f_scale must be .* at least 1e-06 .*got "
                                                r"1e-300"):
        calibrate_camera(obj, img, SIZE, loss="huber", f_scale=1e-300)
    for scale in (1e200, 1e-200):
        with pytest.raises(InvalidInputError, match=r"view 0: the object points span .* check "
                                                    "the board's square size"):
            calibrate_camera([X * scale for X in obj], img, SIZE)
    with pytest.raises(InvalidInputError, match="image_size must be"):
        calibrate_camera(obj, img, (float("inf"), 480))
    with pytest.raises(InvalidInputError, match=r"image_size must be 1 to 1000000 pixels"):
        calibrate_camera(obj, img, (10**300, 480))
    # a board in millimetres (scale 1000) calibrates as in metres
    assert calibrate_camera([X * 1000 for X in obj], img, SIZE).camera.fx == pytest.approx(
        calibrate_camera(obj, img, SIZE).camera.fx, rel=1e-6)
