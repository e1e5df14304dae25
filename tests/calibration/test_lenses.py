"""The four lens models against OpenCV, and their calibration (issue 13).

Oracles: ``cv2.projectPoints`` (5 and 8 coefficients, with its Jacobian),
``cv2.fisheye.projectPoints`` (with its Jacobian), ``cv2.undistortPoints`` /
``cv2.fisheye.undistortPoints``, ``cv2.fisheye.calibrate``, a synthetic camera's ground truth
and the Cramér–Rao bound σ²(JᵀJ)⁻¹ at the truth.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration import LENSES, CameraModel, calibrate_camera, calibrate_stereo, intrinsic_names
from calibration.board_warp import BoardWarp
from calibration.calibrate import free_parameters
from calibration.camera import LENS_DISTORTION_NAMES, project_views
from calibration.errors import InvalidInputError
from calibration.lenses import DISTORT_SCRATCH, distort, distortion_into
from calibration.poses import rotation_from_rvec
from calibration.refine import BundleProblem, Observations, arrowhead_covariance
from rig.synth.paper_sim import simulate_views

SIZE = (768, 576)
#: One camera of each lens: the pinhole ones wide (so that k3 and the rational terms
#: matter), the fisheye reaching 85° off-axis at the image corners (171° across).
LENS_CAMERAS = {
    "k1k2p1p2": CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=SIZE),
    "k1k2p1p2k3": CameraModel(420, 421, 390, 285, dist=(-0.42, 0.18, 8e-4, -6e-4, 0.02),
                              image_size=SIZE, lens="k1k2p1p2k3"),
    "rational": CameraModel(420, 420.84, 390, 285,
                            dist=(2.0, 1.0, 8e-4, -6e-4, 0.1, 2.3, 1.5, 0.2), image_size=SIZE,
                            lens="rational"),
    "fisheye": CameraModel(300, 300.6, 380, 290, dist=(0.05, -0.01, 0.003, -0.001),
                           image_size=SIZE, lens="fisheye"),
}


def _opencv_projection(cam: CameraModel, X_cam: np.ndarray, rvec=None, tvec=None):
    """OpenCV's pixels (N, 2) and Jacobian of points of the camera frame (or of a pose)."""
    rvec = np.zeros(3) if rvec is None else rvec
    tvec = np.zeros(3) if tvec is None else tvec
    K, D = cam.to_opencv()
    if cam.lens == "fisheye":
        uv, J = cv2.fisheye.projectPoints(X_cam[:, None], rvec, tvec, K, D)
    else:
        uv, J = cv2.projectPoints(X_cam, rvec, tvec, K, D)
    return uv[:, 0], J.reshape(len(X_cam), 2, -1)


@pytest.mark.parametrize("lens", LENSES)
def test_projection_and_jacobian_match_opencv(lens):
    """projection_rows of every lens against OpenCV's projection and Jacobian."""
    cam = LENS_CAMERAS[lens]
    rng = np.random.default_rng(11)
    X = np.column_stack([rng.uniform(-0.3, 0.3, (60, 2)), np.zeros(60)])
    rvec, tvec = np.array([0.3, -0.4, 0.1]), np.array([0.05, -0.02, 0.45])
    uv_cv, J_cv = _opencv_projection(cam, X, rvec, tvec)
    uv, J_intr, J_pose, _ = project_views(cam.params, rvec[None], tvec[None], X[None],
                                          jacobian=True, lens=lens)
    n = len(LENS_DISTORTION_NAMES[lens])
    assert J_intr.shape[-1] == 5 + n == len(intrinsic_names(lens))
    np.testing.assert_allclose(uv[0], uv_cv, atol=1e-9)
    if lens == "fisheye":  # columns f (2), c (2), k (4), rvec (3), tvec (3), alpha (1)
        cols = {"f": J_cv[..., 0:2], "c": J_cv[..., 2:4], "k": J_cv[..., 4:8],
                "r": J_cv[..., 8:11], "t": J_cv[..., 11:14]}
    else:  # columns rvec (3), tvec (3), f (2), c (2), dist (n)
        cols = {"r": J_cv[..., 0:3], "t": J_cv[..., 3:6], "f": J_cv[..., 6:8],
                "c": J_cv[..., 8:10], "k": J_cv[..., 10:10 + n]}
    ours = {"r": J_pose[0][..., :3], "t": J_pose[0][..., 3:], "f": J_intr[0][..., :2],
            "c": J_intr[0][..., 2:4], "k": J_intr[0][..., 5:]}
    for key, ref in cols.items():
        np.testing.assert_allclose(ours[key], ref, atol=1e-7 * max(1.0, np.abs(ref).max()),
                                   err_msg=f"{lens}: ∂uv/∂{key}")


@pytest.mark.parametrize("lens", LENSES)
def test_kernel_derivatives_against_central_differences(lens):
    """∂(x_d, y_d)/∂(x, y) of each kernel, including the fisheye's axis (r = 0)."""
    dist = LENS_CAMERAS[lens].dist
    rng = np.random.default_rng(12)
    xy = np.vstack([rng.uniform(-1.2, 1.2, (300, 2)), [[0.0, 0.0], [1e-9, -2e-9]]])
    scratch = np.empty((DISTORT_SCRATCH, len(xy)))
    xd, yd, d00, d01, d10, d11 = distortion_into(xy[:, 0].copy(), xy[:, 1].copy(), dist,
                                                 scratch, derivatives=True, lens=lens)
    assert np.all(np.isfinite([d00, d01, d11]))
    eps = 1e-7
    for k, (dx_col, dy_col) in enumerate(((d00, d10), (d01, d11))):
        step = np.zeros(2)
        step[k] = eps
        num = (distort(xy + step, dist, lens=lens) - distort(xy - step, dist, lens=lens))
        num /= 2 * eps
        np.testing.assert_allclose(dx_col, num[:, 0], atol=2e-6)
        np.testing.assert_allclose(dy_col, num[:, 1], atol=2e-6)
    if lens == "fisheye":  # on the axis the fisheye is the identity to first order
        np.testing.assert_allclose([d00[-2], d01[-2], d11[-2]], [1.0, 0.0, 1.0], atol=1e-12)


@pytest.mark.parametrize("lens", LENSES)
def test_undistortion_matches_opencv_over_the_whole_image(lens):
    cam = LENS_CAMERAS[lens]
    w, h = cam.image_size
    uu, vv = np.meshgrid(np.linspace(0, w - 1, 41), np.linspace(0, h - 1, 31))
    uv = np.stack([uu, vv], axis=-1).reshape(-1, 2)
    xy = cam.undistort_normalized(uv)
    back = cam.pixels_from_distorted(distort(xy, cam.dist, lens=lens))
    assert np.abs(back - uv).max() < 1e-6
    K, D = cam.to_opencv()
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    if lens == "fisheye":
        ref = cv2.fisheye.undistortPoints(uv[:, None], K, D, criteria=crit)[:, 0]
    else:
        ref = cv2.undistortPoints(uv[:, None], K, D, criteria=crit)[:, 0]
    # where OpenCV's fixed-point iteration has converged (its reprojection is exact): at
    # the wide lens's corners it stops short, while ours reprojects to 1e-6 px everywhere
    ok = np.abs(_opencv_projection(cam, np.c_[ref, np.ones(len(ref))])[0] - uv).max(1) < 1e-6
    assert ok.mean() > 0.8
    # compared as rays: near 90° off-axis a tiny angle is a long way in X/Z
    ray = np.c_[xy, np.ones(len(xy))]
    ray_cv = np.c_[ref, np.ones(len(ref))]
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    ray_cv /= np.linalg.norm(ray_cv, axis=1, keepdims=True)
    assert np.abs(ray - ray_cv)[ok].max() < 1e-9


@pytest.mark.parametrize("lens", LENSES)
def test_opencv_and_dict_conversions_keep_the_lens(lens):
    cam = LENS_CAMERAS[lens]
    K, D = cam.to_opencv()
    assert D.shape == ({"k1k2p1p2": 5, "k1k2p1p2k3": 5, "rational": 8, "fisheye": 4}[lens],)
    back = CameraModel.from_opencv(K, D, cam.image_size, lens=lens)
    assert back.lens == lens and np.array_equal(back.params, cam.params)
    again = CameraModel.from_dict(cam.to_dict())
    assert again.lens == lens and np.array_equal(again.params, cam.params)
    assert cam.to_dict()["dist_order"] == " ".join(LENS_DISTORTION_NAMES[lens])


def test_bad_lens_or_coefficient_count_is_named():
    with pytest.raises(InvalidInputError, match="lens must be one of"):
        CameraModel(500, 500, 320, 240, lens="kb8")
    with pytest.raises(InvalidInputError, match="rational"):
        CameraModel(500, 500, 320, 240, dist=np.full(5, 0.1), lens="rational")
    obj, img, *_ = simulate_views(LENS_CAMERAS["k1k2p1p2"], 4, 0.0, np.random.default_rng(0))
    with pytest.raises(InvalidInputError, match="lens must be one of"):
        calibrate_camera(obj, img, SIZE, lens="equidistant")


@pytest.mark.parametrize("lens", LENSES)
@pytest.mark.parametrize("model", ["mao2004", "zhang2000"])
def test_calibration_recovers_each_lens_from_exact_points(lens, model):
    """Noise-free views: both initialisations reach the truth of every lens."""
    cam = LENS_CAMERAS[lens]
    if model == "zhang2000" and lens != "fisheye":  # Zhang's model has no tangential terms
        d = cam.dist.copy()
        d[2:4] = 0.0
        cam = CameraModel(cam.fx, cam.fy, cam.cx, cam.cy, dist=d, image_size=SIZE, lens=lens)
    obj, img, *_ = simulate_views(cam, 12, 0.0, np.random.default_rng(21))
    res = calibrate_camera(obj, img, SIZE, model=model, lens=lens)
    assert res.camera.lens == lens
    assert res.camera.dist.shape == (len(LENS_DISTORTION_NAMES[lens]),)
    assert res.rms < 1e-6
    np.testing.assert_allclose(res.camera.params[:4], cam.params[:4], rtol=1e-7)
    if lens != "rational":  # the rational coefficients are not identifiable one by one
        np.testing.assert_allclose(res.camera.dist, cam.dist, atol=1e-6)
    assert set(res.free_names) == {n for n, f in zip(intrinsic_names(lens),
                                                     free_parameters(model, lens),
                                                     strict=True) if f}


def test_fisheye_matches_opencv_fisheye_calibrate():
    """On the same noisy points, cv2.fisheye.calibrate reaches the same optimum."""
    cam = LENS_CAMERAS["fisheye"]
    obj, img, *_ = simulate_views(cam, 12, 0.3, np.random.default_rng(22))
    res = calibrate_camera(obj, img, SIZE, lens="fisheye", flat_board=True)
    # stage 1 started from the equidistant ideal: its coefficients are 0
    assert not np.any(res.stage1.dist)
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    rms, K, D, _, _ = cv2.fisheye.calibrate([X[:, None] for X in obj],
                                            [u[:, None] for u in img], SIZE, None, None,
                                            flags=flags, criteria=crit)
    np.testing.assert_allclose(res.camera.K, K, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(res.camera.dist, D.ravel(), atol=1e-6)
    assert abs(res.rms - rms) < 1e-6


def _crlb(camera: CameraModel, obj, rvecs, tvecs, free) -> np.ndarray:
    """σ = 1 Cramér–Rao bound of the free intrinsics, (JᵀJ)⁻¹ at the truth (a flat board),
    the board warp estimated with them as ``calibrate_camera`` does by default."""
    obs = Observations.from_lists(obj, [np.zeros((len(X), 2)) for X in obj])
    problem = BundleProblem(obs, camera.params, free, lens=camera.lens,
                            warp=BoardWarp.of(obs.X, obs.mask))
    _, A, B, C, _, _ = problem.normal_blocks(problem.pack(camera.params, rvecs, tvecs))
    m = int(free.sum())
    return arrowhead_covariance(A, B, C, 1.0)[0][:m, :m]


@pytest.mark.parametrize("lens", ["k1k2p1p2", "k1k2p1p2k3", "rational"])
def test_efficiency_against_the_cramer_rao_bound(lens):
    """RMS error of fx, fy, Cx, Cy over 80 noise trials ≤ 1.05 × the Cramér–Rao bound.

    The paper's lens reaches it (the reference row); so must k3 and the rational model.
    12 views: at 10 views and 0.2 px one trial in 80 of the rational lens lands 7σ off in
    fx — at the optimum that the refinement reaches from the truth too, so the maximum-
    likelihood estimate itself is off there (the near-redundant N/D is far from linear).
    """
    cam = LENS_CAMERAS[lens]
    rng = np.random.default_rng(2)
    obj, img0, rvecs, tvecs = simulate_views(cam, 12, 0.0, rng)
    free = free_parameters("mao2004", lens)
    noise, trials = 0.2, 80
    crlb = np.sqrt(np.diag(_crlb(cam, obj, rvecs, tvecs, free))[:4]) * noise
    est = np.array([calibrate_camera(obj, [u + rng.normal(0, noise, u.shape) for u in img0],
                                     SIZE, lens=lens).camera.params[:4]
                    for _ in range(trials)])
    rmse = np.sqrt(((est - cam.params[:4]) ** 2).mean(axis=0))
    assert np.all(rmse / crlb <= 1.05), rmse / crlb


def _noise_trials(lens: str, trials: int, noise: float = 0.2):
    """The efficiency test's experiment: 12 views, ``trials`` noisy copies calibrated.

    Returns the camera, its estimates (trials, 5 + n_dist), and the σ = ``noise`` Cramér–Rao
    covariance of the free intrinsics with their mask."""
    cam = LENS_CAMERAS[lens]
    rng = np.random.default_rng(2)
    obj, img0, rvecs, tvecs = simulate_views(cam, 12, 0.0, rng)
    free = free_parameters("mao2004", lens)
    cov = _crlb(cam, obj, rvecs, tvecs, free) * noise**2
    est = np.array([calibrate_camera(obj, [u + rng.normal(0, noise, u.shape) for u in img0],
                                     SIZE, lens=lens).camera.params for _ in range(trials)])
    return cam, est, cov, free, img0


#: Monte-Carlo standard error of an RMS / σ ratio from n trials, 1/√(2n) (χ with n dof):
#: 0.035 at 400 trials, so that even the paper's lens measures 1.057 on k1 there.
def _mc_allowance(trials: int) -> float:
    return 2.0 / np.sqrt(2 * trials)


@pytest.mark.slow
@pytest.mark.parametrize("lens", ["k1k2p1p2", "k1k2p1p2k3"])
def test_every_coefficient_reaches_the_cramer_rao_bound(lens):
    """Every free intrinsic, distortion included: RMS error / bound ≤ 1.05 within two
    Monte-Carlo standard errors (400 trials).  Measured: the paper's lens 0.97–1.06, k3
    0.95–1.02 (k1 0.997, k2 1.014, p1 1.013, p2 0.949, k3 1.022)."""
    trials = 400
    cam, est, cov, free, _ = _noise_trials(lens, trials)
    rmse = np.sqrt(((est - cam.params)[:, free] ** 2).mean(axis=0))
    ratio = rmse / np.sqrt(np.diag(cov))
    assert np.all(ratio <= 1.05 + _mc_allowance(trials)), dict(
        zip([n for n, f in zip(intrinsic_names(lens), free, strict=True) if f], ratio,
            strict=True))


@pytest.mark.slow
def test_the_rational_lens_as_a_function_reaches_the_cramer_rao_bound():
    """The rational lens's coefficients are not determined one by one (measured over 200
    trials: RMS error / bound 0.58 on k1 and k4, 40–89 on k2, k3, k5, k6, from a few trials
    far along the valley where numerator and denominator move together — the median error
    is 0.03–0.15 of the bound), but the lens they make is: the pixels of fixed rays, out to
    the views' reach along the diagonal (r = 0.23 … 1.15), are estimated with the bound's
    RMS error (the bound by the delta method, J Σ Jᵀ).  Measured at 200 trials: 0.96–1.01
    (fx, fy, cx, cy 0.96–1.02, p1 1.06, p2 1.01)."""
    trials = 200
    cam, est, cov, free, img0 = _noise_trials("rational", trials)
    centre = np.array([cam.cx, cam.cy])
    reach = max(np.linalg.norm(u - centre, axis=1).max() for u in img0)
    corner = np.array(SIZE, dtype=float) - 1 - centre
    uv = centre + np.outer((0.25, 0.5, 0.75, 1.0), corner * reach / np.linalg.norm(corner))
    rays = cam.rays(uv)

    def pixels(p):
        return CameraModel.from_params(p, SIZE, lens="rational").project(rays).ravel()

    J = np.zeros((rays.size // 3 * 2, int(free.sum())))
    for j, k in enumerate(np.nonzero(free)[0]):
        step = np.zeros(len(cam.params))
        step[k] = 1e-7 * max(1.0, abs(cam.params[k]))
        J[:, j] = (pixels(cam.params + step) - pixels(cam.params - step)) / (2 * step[k])
    bound = np.sqrt(np.diag(J @ cov @ J.T))
    rmse = np.sqrt(((np.array([pixels(p) for p in est]) - pixels(cam.params)) ** 2).mean(0))
    assert np.all(rmse / bound <= 1.05 + _mc_allowance(trials)), rmse / bound


def test_fisheye_stereo_recovers_the_rig():
    cam_l = LENS_CAMERAS["fisheye"]
    cam_r = CameraModel(303, 302.5, 384, 286, dist=(0.04, -0.008, 0.002, -0.0008),
                        image_size=SIZE, lens="fisheye")
    R = cv2.Rodrigues(np.array([0.01, -0.03, 0.005]))[0]
    T = np.array([-0.12, 0.002, 0.001])
    rng = np.random.default_rng(31)
    obj, left, rv, tv = simulate_views(cam_l, 16, 0.0, rng)
    views = []
    for X, uv_l, r, t in zip(obj, left, rv, tv, strict=True):
        uv_r = cam_r.project((X @ cv2.Rodrigues(r)[0].T + t) @ R.T + T)
        if uv_r.min() > 5 and (uv_r < np.array(SIZE) - 5).all():  # seen by both
            views.append((X, uv_l, uv_r))
    assert len(views) >= 8
    obj, left, right = (list(v) for v in zip(*views, strict=True))
    res = calibrate_stereo(obj, left, right, SIZE, lens="fisheye")
    assert res.left.lens == res.right.lens == "fisheye"
    np.testing.assert_allclose(res.right.params, cam_r.params, atol=1e-6)
    np.testing.assert_allclose(res.T, T, atol=1e-8)
    np.testing.assert_allclose(res.R, R, atol=1e-9)


def test_rational_steps_through_a_pole_are_invalid():
    """lens_valid: the denominator 1 − 4 r² has its root at r = 0.5, among points reaching
    r = 0.6; not among points reaching 0.4 (beyond 1.1 × their largest radius)."""
    from calibration.refine import lens_valid

    p = LENS_CAMERAS["rational"].params.copy()
    x = np.linspace(0.0, 0.6, 7)
    X_cam = np.stack([x, np.zeros_like(x), np.ones_like(x)])[None]  # (1, 3, 7)
    mask = np.ones((1, 7), dtype=bool)
    assert lens_valid(p, X_cam, mask, "rational")
    p[10:13] = (-4.0, 0.0, 0.0)
    assert not lens_valid(p, X_cam, mask, "rational")
    # points reaching r = 0.4 only: the root at 0.5 is beyond 1.1 × 0.4, not among them
    assert lens_valid(p, X_cam[..., :5], mask[:, :5], "rational")
    assert lens_valid(p, X_cam[..., :3], mask[:, :3], "rational")  # r ≤ 0.2: no root near
    assert lens_valid(p, X_cam, mask, "fisheye")  # every other lens is valid


def test_rational_stereo_recovers_the_rig():
    cam_l = LENS_CAMERAS["rational"]
    cam_r = CameraModel(cam_l.fx + 3, cam_l.fy + 2, cam_l.cx - 4, cam_l.cy + 3,
                        dist=cam_l.dist * 0.95, image_size=SIZE, lens="rational")
    R = cv2.Rodrigues(np.array([0.01, -0.03, 0.005]))[0]
    T = np.array([-0.12, 0.002, 0.001])
    rng = np.random.default_rng(3)
    obj, left, rv, tv = simulate_views(cam_l, 30, 0.0, rng)
    views = []
    for X, uv_l, r, t in zip(obj, left, rv, tv, strict=True):
        uv_r = cam_r.project((X @ cv2.Rodrigues(r)[0].T + t) @ R.T + T)
        if uv_r.min() > 5 and (uv_r < np.array(SIZE) - 5).all():
            views.append((X, uv_l, uv_r))
    obj, left, right = (list(v) for v in zip(*views[:12], strict=True))
    res = calibrate_stereo(obj, left, right, SIZE, lens="rational")
    assert res.rms < 1e-6
    np.testing.assert_allclose(res.right.params[:4], cam_r.params[:4], rtol=1e-7)
    np.testing.assert_allclose(res.T, T, atol=1e-8)


def test_poses_from_rays_beyond_90_degrees():
    """The ray-space DLT recovers exact poses of boards whose points lie up to 100°
    off-axis (behind the image plane, z < 0), where the pinhole homography cannot."""
    from calibration.stage1 import poses_from_rays

    X = np.zeros((70, 3))
    X[:, :2] = np.stack(np.meshgrid(np.arange(10), np.arange(7)), -1).reshape(-1, 2) * 0.025
    rng = np.random.default_rng(4)
    rv_true = rng.normal(size=(4, 3)) * 0.6
    tv_true = np.array([[0.3, 0.0, 0.02], [-0.2, 0.1, -0.05], [0.0, 0.05, 0.3], [0.1, -0.3, 0.0]])
    Xs = np.repeat(X[None], 4, axis=0)
    X_cam = np.einsum("vij,vnj->vni", rotation_from_rvec(rv_true), Xs) + tv_true[:, None]
    rays = X_cam / np.linalg.norm(X_cam, axis=-1, keepdims=True)
    assert (X_cam[..., 2] < 0).any()  # some points are more than 90° off-axis
    rv, tv = poses_from_rays(Xs, rays, np.ones((4, 70), bool))
    np.testing.assert_allclose(rotation_from_rvec(rv), rotation_from_rvec(rv_true), atol=1e-9)
    np.testing.assert_allclose(tv, tv_true, atol=1e-9)


#: A circular fisheye: a 190° image circle of about 1000 px inside a 1280 × 1024 frame, so
#: that OpenCV's fisheye start (f = max(w, h) / π, a 180° lens across the width) is 35 % off.
CIRCULAR_FISHEYE = CameraModel(301.6, 301.9, 641.0, 509.0,
                               dist=(0.02, -0.004, 0.001, -0.0002),
                               image_size=(1280, 1024), lens="fisheye")
#: The 768 × 576 fisheye of tests/bench/bench_fisheye.py (180° across the width).
WIDE_FISHEYE = CameraModel(245.0, 245.4, 383.0, 289.0, dist=(0.03, -0.006, 0.002, -0.0004),
                           image_size=(768, 576), lens="fisheye")


@pytest.mark.parametrize("camera,n_views,seed", [
    (WIDE_FISHEYE, 5, 109),  # stage 1 turned a board behind the camera
    (CIRCULAR_FISHEYE, 12, 116),  # eq. (12) gave no real focal lengths
    (CIRCULAR_FISHEYE, 6, 101),
])
def test_fisheye_with_the_boards_far_off_axis(camera, n_views, seed):
    """Boards up to 85° off-axis, none near the centre: the two-stage fisheye calibration
    starts from a focal length searched under the equidistant ideal (stage 1's ray-space
    poses) and reaches the truth; on these sets it failed before."""
    from rig.synth.paper_sim import off_axis_views

    rng = np.random.default_rng(seed)
    obj, img = off_axis_views(camera, rng, n_views, 85.0)
    img = [u + rng.normal(0, 0.3, u.shape) for u in img]
    res = calibrate_camera(obj, img, camera.image_size, lens="fisheye")
    assert res.rms < 0.5  # the noise: 0.3 px a coordinate, 0.42 px rms
    assert abs(res.camera.fx - camera.fx) < 5 * res.std["fx"] + 0.01
    assert abs(res.camera.cx - camera.cx) < 5 * res.std["cx"] + 0.01
    assert abs(res.camera.dist[0] - camera.dist[0]) < 5 * res.std["k1"] + 1e-4
