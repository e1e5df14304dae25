"""Rendering of scenes of planar markers and opaque capsules (for the synthetic demo).

The planes are textured (a target sheet's :meth:`rig.targets.sheets.TargetLayout.texture`,
a board's); the capsules are shaded, e.g. the links of an arm.  Rendering is by inverse
mapping through the exact camera model (the sample grid of :mod:`rig.synth.render`): each
sub-pixel ray is intersected with every plane and capsule, the nearest hit that lies on its
texture wins.
"""

from __future__ import annotations

import cv2
import numpy as np

from rig.synth.render import BACKGROUND, pixel_sample_grid

__all__ = ["capsule_hits", "render_planes"]


def render_planes(camera, planes, supersample: int = 3, background: float = BACKGROUND,
                  noise_sigma: float = 0.0, blur_sigma: float = 0.0, rng=None,
                  capsules=None, box=None) -> np.ndarray:
    """Render textured planes and shaded capsules seen by a camera, nearest surface first.

    Parameters
    ----------
    camera : CameraModel
    planes : list of (T_cam_plane (4, 4), texture callable[, outline (K, 2)])
        With an outline (the texture's support, plane coordinates, m — e.g.
        ``TargetLayout.outline()[:, :2]``) only the pixels it covers are evaluated.
    supersample, background, noise_sigma (grey levels), blur_sigma (px), rng
        As :func:`rig.synth.render_board`.
    capsules : tuple (A (N, 3), B (N, 3), radius (N,)), optional
        Opaque capsules (segments A–B swept by a sphere, camera frame, m), e.g. the links of
        an arm, shaded by the angle between their surface and the viewing ray
        (:func:`capsule_hits`); they hide whatever lies behind them.
    box : (u0, v0, u1, v1), optional
        Render only this window of the image (integer pixels, end exclusive); the result
        then has shape (v1 − v0, u1 − u0).

    Returns
    -------
    image : array, shape (H, W), uint8
    """
    grid = pixel_sample_grid(camera, supersample, box)
    origin = (0, 0) if box is None else (int(box[0]), int(box[1]))
    best_depth = np.full(grid.shape[:3], np.inf, dtype=np.float32)
    vals = np.full(grid.shape[:3], background, dtype=np.float32)
    for plane in planes:
        T = np.asarray(plane[0], float)
        texture = plane[1]
        sl = np.s_[:, :]
        if len(plane) > 2:
            X = np.column_stack([plane[2], np.zeros(len(plane[2]))]) @ T[:3, :3].T + T[:3, 3]
            sl = _pixel_window(camera, X, grid.shape, origin)
            if sl is None:
                continue
        x, y, bd, vv = grid[sl][..., 0], grid[sl][..., 1], best_depth[sl], vals[sl]
        H = np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])
        Hi = np.linalg.inv(H).astype(np.float32)
        wz = Hi[2, 0] * x + Hi[2, 1] * y + Hi[2, 2]
        front = wz > 1e-6
        depth = np.where(front, 1.0 / np.where(front, wz, 1.0), np.inf).astype(np.float32)
        cand = front & (depth < bd)
        if not cand.any():
            continue
        idx = np.nonzero(cand)
        d = depth[idx]
        bx = (Hi[0, 0] * x[idx] + Hi[0, 1] * y[idx] + Hi[0, 2]) * d
        by = (Hi[1, 0] * x[idx] + Hi[1, 1] * y[idx] + Hi[1, 2]) * d
        v = np.asarray(texture(np.stack([bx, by], axis=-1)), dtype=np.float32)
        hit = np.isfinite(v)
        sel = tuple(i[hit] for i in idx)
        vv[sel] = v[hit]
        bd[sel] = d[hit]
    if capsules is not None:
        for a, b, r in zip(*(np.asarray(c, float) for c in capsules), strict=True):
            lo, hi = np.minimum(a, b) - r, np.maximum(a, b) + r
            corners = np.array([[X, Y, Z] for X in (lo[0], hi[0]) for Y in (lo[1], hi[1])
                                for Z in (lo[2], hi[2])])
            sl = _pixel_window(camera, corners, grid.shape, origin)
            if sl is None:
                continue
            x, y, bd, vv = grid[sl][..., 0], grid[sl][..., 1], best_depth[sl], vals[sl]
            depth, shade = capsule_hits(x.ravel(), y.ravel(), a, b, float(r))
            depth, shade = depth.reshape(x.shape), shade.reshape(x.shape)
            closer = depth < bd
            vv[closer] = shade[closer]
            bd[closer] = depth[closer]
    img = vals.mean(axis=-1) * 255.0
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if noise_sigma > 0:
        img = img + np.random.default_rng(rng).normal(0, noise_sigma, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _pixel_window(camera, X, shape, origin, pad: int = 3):
    """The slice of a sample grid of ``shape`` (rows, columns, …) whose top-left pixel is
    ``origin`` (u, v) that holds the image of the convex hull of the points ``X`` (K, 3,
    camera frame): the box of their projections, ``pad`` px wider (the lens bends the hull's
    edges by less).  ``None`` when it misses the grid; the whole grid when a point lies
    behind the camera (the box would be meaningless)."""
    if np.any(X[:, 2] <= 1e-6):
        return np.s_[:, :]
    uv = camera.project(X)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - pad - np.array(origin)
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + pad + 1 - np.array(origin)
    u0, u1 = max(u0, 0), min(u1, shape[1])
    v0, v1 = max(v0, 0), min(v1, shape[0])
    if u1 <= u0 or v1 <= v0:
        return None
    return np.s_[v0:v1, u0:u1]


def capsule_hits(x, y, a, b, r, ambient: float = 0.15, diffuse: float = 0.6):
    """First intersection of viewing rays with a capsule, and its shade.

    Parameters
    ----------
    x, y : arrays, shape (N,)
        Normalized image coordinates of the rays ``λ (x, y, 1)`` from the camera centre.
    a, b : arrays, shape (3,)
        The capsule's segment (camera frame, m).
    r : float
        Its radius (m).
    ambient, diffuse : float
        Shade ``ambient + diffuse · cos θ`` (θ between the surface normal and the ray back
        to the camera: a light at the camera), in [0, 1].

    Returns
    -------
    depth : array, shape (N,)
        The hit's z in the camera frame (m), ``inf`` where the ray misses.
    shade : array, shape (N,)
    """
    d = np.stack([x, y, np.ones_like(x)], axis=-1).astype(np.float64)
    ba, oa = b - a, -a
    dd = np.einsum("ij,ij->i", d, d)
    baba, baoa, oaoa = ba @ ba, ba @ oa, oa @ oa
    bard, rdoa = d @ ba, d @ oa
    # the infinite cylinder about a–b: |(λd − a) × ba|² = r² |ba|², a quadratic in λ
    qa = baba * dd - bard**2
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa**2 - r * r * baba
    h = qb**2 - qa * qc
    lam = np.full(len(d), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_cyl = (-qb - np.sqrt(h)) / qa
        s = (baoa + t_cyl * bard) / baba  # position along a–b of the hit, 0..1 on the body
        body = (h >= 0) & (qa > 1e-15) & (s > 0) & (s < 1)
        lam[body] = t_cyl[body]
        # the end caps: spheres about a and b
        for c in (a, b):
            oc = -c
            sb = d @ oc
            sc = oc @ oc - r * r
            hs = sb**2 - dd * sc
            t_sph = (-sb - np.sqrt(hs)) / dd
            cap = (hs >= 0) & (t_sph > 0) & (t_sph < lam)
            lam[cap] = t_sph[cap]
    hit = np.isfinite(lam)
    shade = np.zeros(len(d))
    if hit.any():
        p = d[hit] * lam[hit, None]
        s_near = np.clip(((p - a) @ ba) / baba, 0.0, 1.0) if baba > 0 else np.zeros(len(p))
        n = p - (a + s_near[:, None] * ba)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        view = -d[hit] / np.sqrt(dd[hit])[:, None]
        shade[hit] = ambient + diffuse * np.clip(np.einsum("ij,ij->i", n, view), 0.0, 1.0)
    return lam.astype(np.float32), shade.astype(np.float32)
