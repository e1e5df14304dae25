"""Hard synthetic chessboard views with exact corner truth, for detector accuracy checks.

The settings mimic the real sets where corner detection goes wrong: a wide lens with strong
barrel distortion (k1 = −0.3 at 640 × 480), steep views (60–70° between the board normal
and the ray to its centre), a 13 × 12 board filling about a quarter of the frame, defocus
(Gaussian blur), sensor noise and JPEG compression at quality 75.  The truth corners are
the projection of the board's inner-corner object points through the camera model, the
same model the renderer (:func:`rig.synth.render.render_board`) inverts pixel by pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibration.camera import CameraModel
from calibration.poses import rotation_from_rvec, rvec_from_rotation
from rig.synth.render import render_board
from rig.targets.boards import ChessBoard, parse_board

__all__ = ["HARD_BOARD", "HardView", "hard_camera", "hard_chessboard_views"]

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
    """

    image: np.ndarray
    uv_true: np.ndarray
    T_cam_board: np.ndarray
    tilt_deg: float
    blur_sigma: float
    area_fraction: float


def hard_camera() -> CameraModel:
    """640 × 480 wide lens: fx = fy = 650, (cx, cy) = (322, 236), k1 = −0.3 (barrel)."""
    return CameraModel(650.0, 650.0, 322.0, 236.0, dist=(-0.3, 0.0, 0.0, 0.0),
                       image_size=(640, 480))


def _pattern_area(camera: CameraModel, board: ChessBoard, R, t) -> float:
    """Image area (pixels²) of the pattern's outer corners' quadrilateral."""
    x0, x1, y0, y1 = board.pattern_extent()
    quad = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
    uv = camera.project(quad @ R.T + t).astype(np.float32)
    return abs(float(cv2.contourArea(uv)))


def _hard_pose(camera: CameraModel, board: ChessBoard, rng, tilt_deg, area_fraction,
               margin_px: float):
    """A pose ``(R, t)`` at the drawn tilt and area with the whole sheet in view, or None."""
    w, h = camera.image_size
    x0, x1, y0, y1 = board.extent()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    uv_c = np.array([rng.uniform(0.3 * w, 0.7 * w), rng.uniform(0.3 * h, 0.7 * h)])
    xy = camera.undistort_normalized(uv_c)
    ray = np.array([xy[0], xy[1], 1.0])
    ray /= np.linalg.norm(ray)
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
    # Beyond the fold of the radial model (r(1 + k1 r²) peaks at r² = −1/(3 k1)) a point
    # would project back into the image; the image corners are at r ≈ 0.74, so a sheet
    # reaching r > 0.8 is out of view anyway.
    if np.any(np.hypot(X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]) > 0.8):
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
                          supersample: int = 4, margin_px: float = 4.0) -> list[HardView]:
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
        pose = _hard_pose(camera, b, rng, tilt, area, margin_px)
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
        views.append(HardView(img, uv, M, float(tilt), float(sigma), float(area)))
    if len(views) < n:
        raise RuntimeError(f"found only {len(views)} of {n} hard poses in view; "
                           "narrow the area or tilt ranges")
    return views
