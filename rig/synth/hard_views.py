"""Hard synthetic chessboard views with exact corner truth, for detector accuracy checks.

The settings mimic the real sets where corner detection goes wrong: a wide lens with strong
barrel distortion (k1 = −0.3 at 640 × 480), steep views (60–70° between the board normal
and the ray to its centre), a 13 × 12 board filling about a quarter of the frame, defocus
(Gaussian blur), sensor noise and JPEG compression at quality 75.  The truth corners are
the projection of the board's inner-corner object points through the camera model, the
same model the renderer (:func:`rig.synth.render.render_board`) inverts pixel by pixel.

:func:`hard_fisheye_views` draws the same kind of views through a ~180° fisheye
(:func:`hard_fisheye_camera`), with the board centres drawn by their angle off the optical
axis in three bands, centre (0–30°), mid (30–60°) and edge (60–80°, where the board's rows
and columns are strongly curved in the image).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibration.camera import CameraModel
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.synth.render import render_board
from rig.targets.boards import ChessBoard, parse_board

__all__ = ["HARD_BOARD", "HardView", "hard_camera", "hard_chessboard_views",
           "FISHEYE_BANDS", "hard_fisheye_camera", "hard_fisheye_views"]

#: The board of the hard set: 13 × 12 inner corners (14 × 13 squares of 20 mm).
HARD_BOARD = "chessboard:13x12:0.02"


@dataclass
class HardView:
    """One rendered view.

    Attributes
    ----------
    image : array, shape (H, W), uint8
        After blur, noise and the JPEG round trip.
    uv_true : array, shape (N, 2)
        Truth pixels of all ``board.object_points()`` (N = cols · rows), board order.
    T_cam_board : array, shape (4, 4)
    tilt_deg, blur_sigma, area_fraction : float
        The view's draw: tilt of the board normal from the ray to its centre, blur sigma
        (pixels), pattern area over image area.
    off_axis_deg : float
        Angle of the ray to the board's centre from the optical axis.
    """

    image: np.ndarray
    uv_true: np.ndarray
    T_cam_board: np.ndarray
    tilt_deg: float
    blur_sigma: float
    area_fraction: float
    off_axis_deg: float


def hard_camera() -> CameraModel:
    """640 × 480 wide lens: fx = fy = 650, (cx, cy) = (322, 236), k1 = −0.3 (barrel)."""
    return CameraModel(650.0, 650.0, 322.0, 236.0, dist=(-0.3, 0.0, 0.0, 0.0),
                       image_size=(640, 480))


#: Bands of the angle off the optical axis (degrees) of :func:`hard_fisheye_views`' boards:
#: centre, mid and edge.
FISHEYE_BANDS = ((0.0, 30.0), (30.0, 60.0), (60.0, 80.0))


def hard_fisheye_camera() -> CameraModel:
    """1280 × 1024 Kannala–Brandt fisheye whose width spans 180°.

    fx = fy = 387, (cx, cy) = (641, 509), k = (0.03, −0.006, 0.002, −0.0004) (the mild
    coefficients of ``tests/bench/bench_fisheye.py``'s lens, a near-equidistant one):
    θ_d(90°) · fx = 640 px, so the 90° circle touches the left and right edges; the top and
    bottom edges are 73° off-axis, the image corners beyond 90° (they see no board).
    """
    return CameraModel(387.0, 387.0, 641.0, 509.0, dist=(0.03, -0.006, 0.002, -0.0004),
                       image_size=(1280, 1024), lens="fisheye")


def _pattern_area(camera: CameraModel, board: ChessBoard, R, t) -> float:
    """Image area (pixels²) of the pattern's outer corners' quadrilateral."""
    x0, x1, y0, y1 = board.pattern_extent()
    quad = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
    uv = camera.project(quad @ R.T + t).astype(np.float32)
    return abs(float(cv2.contourArea(uv)))


def _hard_pose(camera: CameraModel, board: ChessBoard, rng, tilt_deg, area_fraction,
               margin_px: float, off_axis_deg, max_ray_deg: float):
    """A pose ``(R, t)`` at the drawn tilt and area with the whole sheet in view, or None.

    The board's centre is on a ray drawn at ``off_axis_deg`` (a range, uniform in the angle,
    the azimuth uniform) or, when None, through a pixel of the central 40 % of the image;
    every point of the sheet is less than ``max_ray_deg`` off-axis.
    """
    w, h = camera.image_size
    x0, x1, y0, y1 = board.extent()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    if off_axis_deg is None:
        uv_c = np.array([rng.uniform(0.3 * w, 0.7 * w), rng.uniform(0.3 * h, 0.7 * h)])
        ray = camera.rays(uv_c)
    else:
        th, az = np.deg2rad(rng.uniform(*off_axis_deg)), rng.uniform(0, 2 * np.pi)
        ray = np.array([np.sin(th) * np.cos(az), np.sin(th) * np.sin(az), np.cos(th)])
    # Tilt about an axis in the plane normal to the ray, so the angle to the ray is exact.
    phi = rng.uniform(0, 2 * np.pi)
    a = np.cross([0.0, 0.0, 1.0], ray)  # R_ray maps the optical axis onto the ray
    R_ray = rotation_from_rvec(a / np.linalg.norm(a) * np.arcsin(np.linalg.norm(a))) \
        if np.linalg.norm(a) > 1e-9 else np.eye(3)
    axis = R_ray @ np.array([np.cos(phi), np.sin(phi), 0.0])
    R = rotation_from_rvec(np.deg2rad(tilt_deg) * axis) @ R_ray \
        @ rotation_from_rvec(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
    z = 1.0
    for _ in range(6):  # depth for the drawn area: area ∝ 1/z²
        t = ray * z - R @ centre_b
        z *= np.sqrt(_pattern_area(camera, board, R, t) / (area_fraction * w * h))
    t = ray * z - R @ centre_b
    sheet = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
    dense = np.concatenate([sheet[k] + np.linspace(0, 1, 16)[:, None] * (sheet[(k + 1) % 4]
                                                                          - sheet[k])
                            for k in range(4)])
    X = dense @ R.T + t
    if np.any(X[:, 2] <= 0.05) or float(R[:, 2] @ t) <= 0:
        return None
    # Beyond the fold of a radial model a point would project back into the image (the hard
    # camera's r(1 + k1 r²) peaks at r² = −1/(3 k1); a fisheye's normalized coordinates end
    # at 90°).
    if np.any(np.hypot(X[:, 0], X[:, 1]) > np.tan(np.deg2rad(max_ray_deg)) * X[:, 2]):
        return None
    uv = camera.project(X)
    if not np.all((uv >= margin_px) & (uv <= [w - 1 - margin_px, h - 1 - margin_px])):
        return None
    return R, t


def hard_chessboard_views(n: int, seed: int = 0, board: str = HARD_BOARD,
                          camera: CameraModel | None = None,
                          tilt_deg: tuple[float, float] = (60.0, 70.0),
                          area_fraction: tuple[float, float] = (0.2, 0.3),
                          blur_sigma: tuple[float, float] = (0.5, 1.3),
                          noise_sigma: float = 2.0, jpeg_quality: int = 75,
                          supersample: int = 4, margin_px: float = 4.0,
                          off_axis_deg: tuple[float, float] | None = None,
                          max_ray_deg: float = 38.66) -> list[HardView]:
    """Render ``n`` seeded hard views of a chessboard (see the module doc).

    Parameters
    ----------
    n : int
    seed : int
    board : str
        A chessboard spec.
    camera : CameraModel, optional
        Default :func:`hard_camera`.
    tilt_deg, area_fraction, blur_sigma : (float, float)
        Uniform ranges of each view's tilt (degrees), pattern area over image area and
        Gaussian blur sigma (pixels).
    noise_sigma : float
        Gaussian noise (grey levels) before the JPEG round trip.
    jpeg_quality : int
        ``cv2.IMWRITE_JPEG_QUALITY`` (0 or None: no JPEG).
    supersample : int
        Renderer samples per pixel side.
    margin_px : float
        The sheet stays this far inside the image.
    off_axis_deg : (float, float), optional
        Uniform range of the angle between the optical axis and the ray to the board's
        centre (degrees); by default that ray goes through a pixel of the central 40 % of
        the image.
    max_ray_deg : float
        Every point of the sheet stays less than this far off-axis (degrees): the default,
        atan 0.8, keeps it before the fold of the hard camera's k1 (the image corners are at
        36.5°).

    Returns
    -------
    list of HardView
    """
    b = parse_board(board)
    if not isinstance(b, ChessBoard):
        raise ValueError(f"hard_chessboard_views needs a chessboard spec, got {board!r}")
    camera = camera or hard_camera()
    rng = np.random.default_rng(seed)
    views: list[HardView] = []
    for _ in range(200 * n):
        if len(views) == n:
            break
        tilt = rng.uniform(*tilt_deg)
        area = rng.uniform(*area_fraction)
        pose = _hard_pose(camera, b, rng, tilt, area, margin_px, off_axis_deg, max_ray_deg)
        if pose is None:
            continue
        R, t = pose
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, t
        sigma = rng.uniform(*blur_sigma)
        img = render_board(camera, M, b, supersample=supersample, blur_sigma=sigma,
                           noise_sigma=noise_sigma, lighting=tuple(rng.uniform(-0.2, 0.2, 2)),
                           rng=rng)
        if jpeg_quality:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
            img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        uv = camera.project_points(b.object_points(), rvec_from_rotation(R), t)
        c = R @ np.r_[np.mean(b.extent()[:2]), np.mean(b.extent()[2:]), 0.0] + t
        off_axis = float(np.degrees(np.arctan2(np.hypot(c[0], c[1]), c[2])))
        views.append(HardView(img, uv, M, float(tilt), float(sigma), float(area), off_axis))
    if len(views) < n:
        raise RuntimeError(f"found only {len(views)} of {n} hard poses in view; "
                           "narrow the area or tilt ranges")
    return views


def hard_fisheye_views(n: int, seed: int = 0, board: str = HARD_BOARD,
                       camera: CameraModel | None = None,
                       bands: tuple[tuple[float, float], ...] = FISHEYE_BANDS,
                       tilt_deg: tuple[float, float] = (10.0, 60.0),
                       area_fraction: tuple[float, float] = (0.015, 0.06),
                       supersample: int = 3, **options) -> list[HardView]:
    """Render ``n`` seeded hard views through a ~180° fisheye (module doc).

    :func:`hard_chessboard_views` with the board centres drawn by their angle off-axis, as
    many in each band of ``bands`` (view ``i`` in band ``i mod len(bands)``: the sheet must
    fit in the image, so a draw uniform in the angle would leave few boards near the edge),
    the sheets within 88° of the axis (the renderer's rays end at 89.9°) and the blur, noise
    and JPEG of the pinhole set.

    Parameters
    ----------
    n, seed, board
        As :func:`hard_chessboard_views`.
    camera : CameraModel, optional
        Default :func:`hard_fisheye_camera`.
    bands : tuple of (float, float)
        Ranges of the board centre's angle from the optical axis (degrees), each drawn
        uniformly.
    tilt_deg, area_fraction : (float, float)
        Uniform ranges of the board's tilt from the ray to its centre (degrees) and of the
        pattern's area over the image's (1.5–6 %: squares of 8–20 px; a bigger sheet does
        not fit in the image far off-axis).
    supersample : int
        Renderer samples per pixel side (3: a 1280 × 1024 frame renders in a few seconds).
    **options
        Further keywords of :func:`hard_chessboard_views` (``blur_sigma``, ``noise_sigma``,
        ``jpeg_quality``, ``margin_px``).

    Returns
    -------
    list of HardView
    """
    per_band = [hard_chessboard_views(
        len(range(k, n, len(bands))), seed=seed + 1000 * k, board=board,
        camera=camera or hard_fisheye_camera(), tilt_deg=tilt_deg, area_fraction=area_fraction,
        supersample=supersample, off_axis_deg=band, max_ray_deg=88.0, **options)
        if k < n else [] for k, band in enumerate(bands)]
    return [per_band[i % len(bands)][i // len(bands)] for i in range(n)]
