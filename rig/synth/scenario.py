"""The demo's synthetic scenario: the true rig, where it stands, the tool, the target sheets
placed where both cameras see them, and the rendering of what the true rig sees.

Frames: ``T_a_b`` maps b into a; the base frame is the world, Z up; the rig's frame is its
left camera's.  Metres, radians, pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from calibration import CameraModel
from calibration.poses import invert_transform, look_at, rotation_from_rvec, transform_from_rt
from rig.errors import DemoConfigError

if TYPE_CHECKING:
    from rig.demo.spec import CameraSpec, DemoSpec


def camera_model(c: CameraSpec) -> CameraModel:
    """The ``CameraModel`` of one camera of the demo spec's ``[rig]``."""
    return CameraModel(c.fx, c.fy, c.cx, c.cy, dist=np.array(c.dist),
                       image_size=(c.width, c.height))


def tilted_frame(z_dir: np.ndarray, rng, max_tilt_deg: float) -> np.ndarray:
    """Rotation whose z axis is ``z_dir`` tilted by up to ``max_tilt_deg``, random roll."""
    R0 = look_at(np.zeros(3), z_dir)[:3, :3]  # sheet upright as seen by the camera
    z = R0[:, 2]
    axis = rng.normal(size=3)
    axis -= (axis @ z) * z
    axis /= np.linalg.norm(axis)
    tilt = np.deg2rad(rng.uniform(0, max_tilt_deg))
    roll = np.deg2rad(rng.uniform(-20, 20))
    return rotation_from_rvec(axis * tilt) @ R0 @ rotation_from_rvec(np.array([0, 0, roll]))


def sheet_pose(p: np.ndarray, camera_position: np.ndarray, rng, max_tilt_deg: float):
    """``T_base_sheet`` at ``p`` facing the camera, tilted randomly by up to the limit."""
    return transform_from_rt(tilted_frame(p - camera_position, rng, max_tilt_deg), p)


@dataclass
class Scenario:
    """Ground truth of the demo."""

    rig: object  # StereoRig
    T_base_cam: np.ndarray
    marker_offset: np.ndarray
    T_flange_tool: np.ndarray
    layout: object  # TargetLayout
    T_base_targets: dict


def build_scenario(spec: DemoSpec, rng) -> Scenario:
    """The true rig, its pose, the tool and the target sheets of ``spec`` (placed at random
    by ``rng``: apart, facing the rig, inside both images, none hiding another)."""
    from rig.stereo.rig import StereoRig
    from rig.targets.sheets import TargetLayout, image_boxes, overlap, sheet_pixels, sheet_visible

    left, right = camera_model(spec.rig.left), camera_model(spec.rig.right)
    R = rotation_from_rvec(np.array(spec.rig.right_rvec))
    rig = StereoRig(left, right, R, -R @ spec.rig.right_centre)
    T_base_cam = look_at(np.array(spec.rig.position), np.array(spec.rig.look_at))
    sheet = spec.target_sheet
    layout = TargetLayout(dictionary=sheet.dictionary, square=sheet.square,
                          marker=sheet.marker)
    tool = np.eye(4)
    tool[:3, 3] = spec.robot.tool
    ts = spec.targets
    n, first = ts.count, ts.first_id
    targets = {}
    cam_pos = T_base_cam[:3, 3]
    T_cam_base = invert_transform(T_base_cam)
    _check_region_seen(spec, rig, T_cam_base)
    placed, boxes = [], []
    tries = 0
    while len(targets) < n:
        tries += 1
        if tries > 10000:
            raise DemoConfigError(f"{spec.path}: cannot place {n} targets in the region "
                                  "targets.region_min/max seen by both cameras")
        p = rng.uniform(ts.region_min, ts.region_max)
        if any(np.linalg.norm(p - q) < 0.12 for q in placed):
            continue
        T = sheet_pose(p, cam_pos, rng, ts.max_tilt_deg)
        T_cam_sheet = T_cam_base @ T
        X, uvs = sheet_pixels(rig, T_cam_sheet, layout)
        if not sheet_visible(rig, T_cam_sheet, X, uvs):
            continue
        box = image_boxes(uvs)
        if any(overlap(box, b) for b in boxes):  # one sheet must not hide another
            continue
        placed.append(p)
        boxes.append(box)
        targets[first + len(targets)] = T
    return Scenario(rig, T_base_cam, np.array(spec.registration.marker_offset), tool, layout,
                    targets)


def _check_region_seen(spec: DemoSpec, rig, T_cam_base: np.ndarray, n: int = 9) -> None:
    """Refuse at once a target region of which no point is seen by both cameras (a sheet
    centred there never is: the random placement would only give up after its last try)."""
    lo, hi = np.asarray(spec.targets.region_min, float), np.asarray(spec.targets.region_max, float)
    grid = np.stack(np.meshgrid(*(np.linspace(a, b, n) for a, b in zip(lo, hi, strict=True)),
                                indexing="ij"), -1).reshape(-1, 3)
    X_left = grid @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    seen = X_left[:, 2] > 0.2
    for cam, X in ((rig.left, X_left), (rig.right, X_left @ rig.R.T + rig.T)):
        w, h = cam.image_size
        front = X[:, 2] > 0.2
        seen &= front
        if not seen.any():
            break
        uv = np.full((len(X), 2), np.nan)
        uv[front] = cam.project(X[front])
        with np.errstate(invalid="ignore"):
            seen &= (uv[:, 0] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] >= 0) & (uv[:, 1] <= h)
    if not seen.any():
        raise DemoConfigError(f"{spec.path}: no point of the target region "
                              "targets.region_min/max is seen by both cameras; move the region "
                              "in front of the rig or check [rig]'s cameras and pose")


def render_pair(rig, T_cam_planes, noise, rng, capsules=None, detail=None):
    """Render the planes ``[(T_left_plane, texture)]`` (and the ``capsules`` (A, B, radius),
    left camera frame) in both cameras of ``rig``; ``detail = (supersample, X (N, 3))``
    renders the window framing the left-camera points ``X`` with that finer sampling."""
    from rig.synth.scene import render_planes

    if capsules is None and detail is None:
        left = render_planes(rig.left, T_cam_planes, noise_sigma=noise, rng=rng)
        right = render_planes(rig.right, [(rig.T_right_left @ T, tx) for T, tx in T_cam_planes],
                              noise_sigma=noise, rng=rng)
        return left, right
    views = []
    for cam, T_c_l in ((rig.left, np.eye(4)), (rig.right, rig.T_right_left)):
        R, t = T_c_l[:3, :3], T_c_l[:3, 3]
        planes = [(T_c_l @ pl[0], *pl[1:]) for pl in T_cam_planes]
        caps = None if capsules is None else (capsules[0] @ R.T + t, capsules[1] @ R.T + t,
                                              capsules[2])
        img = render_planes(cam, planes, capsules=caps).astype(float)
        if detail is not None and detail[0] != 3:  # 3: the whole image's own sampling
            uv = cam.project(detail[1] @ R.T + t)
            w, h = cam.image_size
            # on a 32-px lattice: the window (and its cached sample grid) stays put while
            # the tool makes its sub-millimetre corrections
            u0, v0 = np.clip((np.floor(uv.min(axis=0)).astype(int) - 8) // 32 * 32, 0, [w, h])
            u1, v1 = np.clip(-(-(np.ceil(uv.max(axis=0)).astype(int) + 9) // 32) * 32, 0,
                             [w, h])
            if u1 > u0 and v1 > v0:
                img[v0:v1, u0:u1] = render_planes(cam, planes, detail[0], capsules=caps,
                                                  box=(u0, v0, u1, v1))
        img += np.random.default_rng(rng).normal(0, noise, img.shape) if noise > 0 else 0.0
        views.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return views[0], views[1]
