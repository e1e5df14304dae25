"""Scenes of planar markers: rendering (for the synthetic demo) and detection + triangulation.

A target is a small sheet (:class:`TargetLayout`): a 4×4 checker whose centre is the target
(the centroid of its 9 saddle points), and an ArUco marker (OpenCV's predefined
dictionaries) that names it.  Sheet frames have z = 0 on the sheet, x right and y down on
the printed face, z into the sheet (away from a camera that sees it), like the boards of
:mod:`rig.targets.boards`.

Rendering is by inverse mapping through the exact camera model (the sample grid of
:mod:`rig.synth.render`): each sub-pixel ray is intersected with every plane, the nearest hit that
lies on its texture wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rig.synth.render import BACKGROUND, pixel_sample_grid


def aruco_dictionary(name: str):
    """OpenCV dictionary by name, e.g. ``"DICT_4X4_50"``."""
    code = getattr(cv2.aruco, name, None)
    if code is None or not name.startswith("DICT_"):
        raise ValueError(f"unknown ArUco dictionary {name!r}; use e.g. DICT_4X4_50, "
                         "DICT_5X5_100 or DICT_6X6_250")
    return cv2.aruco.getPredefinedDictionary(code)


@dataclass(frozen=True)
class TargetLayout:
    """A target sheet: a 4×4 checker whose centre is the target point, with an ArUco marker
    above it that names it.

    Sheet frame (metres): origin at the checker's centre, x right, y down on the printed
    face, z into the sheet.  The squares have side ``square`` (the top-left one black); the
    checker's 9 inner corners — saddle points on the grid ``{−1, 0, 1}² · square`` — are
    located to a few hundredths of a pixel each, and the target is their centroid (the
    centre saddle), so 9 measurements average into one point.  The marker (side
    ``marker``) is centred at ``(0, −(2 square + gap + marker / 2))`` and only identifies
    the sheet; a white margin ``margin`` surrounds everything.
    """

    dictionary: str = "DICT_4X4_50"
    square: float = 0.025
    marker: float = 0.045
    gap: float = 0.006
    margin: float = 0.01
    n_squares: int = 4

    @property
    def marker_centre(self) -> np.ndarray:
        return np.array([0.0, -(self.n_squares / 2 * self.square + self.gap + self.marker / 2)])

    def marker_corners(self) -> np.ndarray:
        """The marker's corners in the sheet frame, OpenCV's order (TL, TR, BR, BL), (4, 2)."""
        h = self.marker / 2
        return self.marker_centre + np.array([[-h, -h], [h, -h], [h, h], [-h, h]])

    def saddles(self) -> np.ndarray:
        """The inner checker corners in the sheet frame, row by row from the top, (9, 2)."""
        k = np.arange(1, self.n_squares) - self.n_squares / 2
        gx, gy = np.meshgrid(k, k)
        return np.column_stack([gx.ravel(), gy.ravel()]) * self.square

    def texture(self, marker_id: int):
        """Texture callback ``(N, 2) -> (N,)`` in [0, 1], NaN off the sheet."""
        d = aruco_dictionary(self.dictionary)
        cells = d.markerSize + 2  # with the marker's own black border
        bits = (cv2.aruco.generateImageMarker(d, int(marker_id), cells, borderBits=1) > 127)
        bits = bits.astype(np.float32)
        a, m, mc = self.square, self.marker, self.marker_centre
        c = self.n_squares / 2 * a  # half the checker's side
        half_w = max(c, m / 2) + self.margin
        y_lo, y_hi = mc[1] - m / 2 - self.margin, c + self.margin

        def texture(xy: np.ndarray) -> np.ndarray:
            x, y = xy[:, 0], xy[:, 1]
            out = np.full(len(xy), np.nan, dtype=np.float32)
            sheet = (np.abs(x) <= half_w) & (y >= y_lo) & (y <= y_hi)
            out[sheet] = 1.0
            chk = sheet & (np.abs(x) < c) & (np.abs(y) < c)
            i = np.floor((x[chk] + c) / a)
            j = np.floor((y[chk] + c) / a)
            out[chk] = ((i + j) % 2).astype(np.float32)  # even: black
            mk = sheet & (np.abs(x - mc[0]) < m / 2) & (np.abs(y - mc[1]) < m / 2)
            ci = np.clip(((x[mk] - mc[0] + m / 2) / m * cells).astype(int), 0, cells - 1)
            ri = np.clip(((y[mk] - mc[1] + m / 2) / m * cells).astype(int), 0, cells - 1)
            out[mk] = bits[ri, ci]
            return out

        return texture

    def outline(self) -> np.ndarray:
        """Corners of the printed sheet in its frame, shape (4, 3)."""
        c = self.n_squares / 2 * self.square
        half_w = max(c, self.marker / 2) + self.margin
        y_lo = self.marker_centre[1] - self.marker / 2 - self.margin
        y_hi = c + self.margin
        return np.array([[-half_w, y_lo, 0], [half_w, y_lo, 0], [half_w, y_hi, 0],
                         [-half_w, y_hi, 0]])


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


def detect_markers(image: np.ndarray, dictionary: str):
    """ArUco markers of an image: ``(ids (M,), corners (M, 4, 2))`` (OpenCV's detector)."""
    det = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), cv2.aruco.DetectorParameters())
    corners, ids, _ = det.detectMarkers(image)
    if ids is None:
        return np.zeros(0, int), np.zeros((0, 4, 2))
    return ids.ravel().astype(int), np.array([c.reshape(4, 2) for c in corners], float)


def detect_targets(image: np.ndarray, layout: TargetLayout) -> dict[int, np.ndarray]:
    """The saddle points (px, shape (9, 2), order of :meth:`TargetLayout.saddles`) of every
    target sheet found, by marker id.

    The marker's corners give a homography of the sheet; it predicts the saddles, row by
    row away from the marker, and each is refined by point symmetry
    (:func:`rig.targets.saddles.symmetric_corners`, the calibration board's refinement,
    window radius half the distance to the nearest saddle): on the demo's views 0.014 px
    RMS against the true projections where ``cv2.cornerSubPix`` (window 0.4 square) left
    0.07 px, a bias that averaging over frames would not remove.  A sheet is dropped when
    a saddle's window leaves the image or is not point symmetric (the arm or the sheet's
    edge in it), when a refinement does not converge, or when the saddles do not obey one
    homography to a fraction of a pixel.
    """
    from rig.targets.saddles import (
        MAX_ASYMMETRY,
        MAX_FINAL_STEP,
        SYMMETRY_RADIUS,
        neighbour_spacing,
        symmetric_corners,
    )

    ids, corners = detect_markers(image, layout.dictionary)
    out = {}
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h, w = gray.shape
    sheet = layout.saddles()
    n = layout.n_squares - 1
    rows = np.unique(sheet[:, 1])  # from the marker side down
    for mid, c in zip(ids, corners, strict=True):
        src, dst = layout.marker_corners(), c
        H, _ = cv2.findHomography(src, dst)
        if H is None:
            continue
        pts = np.zeros_like(sheet)
        ok = True
        # row by row away from the marker, each predicted from a homography that includes
        # the rows refined so far (the marker alone extrapolates poorly that far)
        for y in rows:
            sel = sheet[:, 1] == y
            grid = cv2.perspectiveTransform(sheet.reshape(-1, 1, 2), H).reshape(n, n, 2)
            radius = SYMMETRY_RADIUS * neighbour_spacing(grid).reshape(-1)[sel]
            pr = grid.reshape(-1, 2)[sel]
            if not (np.all(radius >= 2.0) and np.all(pr >= radius[:, None] + 2)
                    and np.all(pr < np.array([w, h]) - radius[:, None] - 2)):
                ok = False
                break
            uv, last, asym, _ = symmetric_corners(gray, pr, radius)
            if np.any(last > MAX_FINAL_STEP) or np.any(asym > MAX_ASYMMETRY):
                ok = False
                break
            pts[sel] = uv
            src, dst = np.vstack([src, sheet[sel]]), np.vstack([dst, pts[sel]])
            H, _ = cv2.findHomography(src, dst)
        if not ok:
            continue
        # consistency: the saddles of a plane obey one homography to a fraction of a pixel
        H, _ = cv2.findHomography(sheet, pts)
        pred = cv2.perspectiveTransform(sheet.reshape(-1, 1, 2), H).reshape(-1, 2)
        if np.abs(pred - pts).max() > 0.25:
            continue
        out[int(mid)] = pts
    return out


@dataclass
class TriangulatedTarget:
    """A target point triangulated by a stereo rig (left camera frame, metres).

    Attributes
    ----------
    marker_id : int
    X_left : array, shape (3,)
        Centroid of the triangulated saddles (the sheet's centre).
    saddles : array, shape (S, 3)
    covariance : array, shape (3, 3)
        Of ``X_left``, propagated from ``pixel_sigma`` (saddles independent: mean / S).
    reprojection_error : float
        RMS over the saddles and both images (px).
    uv_left, uv_right : arrays, shape (S, 2)
    """

    marker_id: int
    X_left: np.ndarray
    saddles: np.ndarray
    covariance: np.ndarray
    reprojection_error: float
    uv_left: np.ndarray
    uv_right: np.ndarray


def triangulate_targets(rig, found_left: dict, found_right: dict, ids=None,
                        pixel_sigma: float = 0.3) -> dict[int, TriangulatedTarget]:
    """Triangulate the targets seen in both images (all common ids, or ``ids``)."""
    common = sorted(set(found_left) & set(found_right))
    if ids is not None:
        wanted = {int(v) for v in ids}
        common = [i for i in common if i in wanted]
    if not common:
        return {}
    uv_l = np.concatenate([found_left[i] for i in common])
    uv_r = np.concatenate([found_right[i] for i in common])
    tri = rig.triangulate(uv_l, uv_r, pixel_sigma=pixel_sigma)
    out = {}
    n = len(found_left[common[0]])
    for k, mid in enumerate(common):
        s = slice(n * k, n * k + n)
        err = float(np.sqrt(np.mean(np.concatenate([tri.error_left[s], tri.error_right[s]])
                                    ** 2)))
        out[mid] = TriangulatedTarget(mid, tri.X_left[s].mean(axis=0), tri.X_left[s],
                                      tri.cov_left[s].mean(axis=0) / n, err, uv_l[s],
                                      uv_r[s])
    return out
