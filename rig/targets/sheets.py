"""Target sheets: their layout, and their detection in an image.

A target is a small sheet (:class:`TargetLayout`): a 4×4 checker whose centre is the target
(the centroid of its 9 saddle points), and an ArUco marker (OpenCV's predefined
dictionaries) that names it.  Sheet frames have z = 0 on the sheet, x right and y down on
the printed face, z into the sheet (away from a camera that sees it), like the boards of
:mod:`rig.targets.boards`.  :func:`detect_targets` finds every sheet of an image, real or
rendered (:func:`rig.synth.scene.render_planes`); :func:`rig.stereo.targets.triangulate_targets`
triangulates the sheets a stereo pair saw.  Where a sheet at a pose lies in a stereo pair's
images (:func:`sheet_pixels`, :func:`sheet_visible`) and whether two sheets' image boxes
overlap (:func:`image_boxes`, :func:`overlap`) is the geometry that places sheets where a
rig sees them and judges, from the calibrated rig, which views show a sheet clear of another.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rig.targets.saddles import (
    MAX_ASYMMETRY,
    MAX_FINAL_STEP,
    SYMMETRY_RADIUS,
    neighbour_spacing,
    symmetric_corners,
)

__all__ = ["TargetLayout", "aruco_dictionary", "detect_markers", "detect_targets", "image_boxes",
           "overlap", "sheet_pixels", "sheet_visible"]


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


def sheet_pixels(rig, T_cam_sheet, layout):
    """The sheet's outline in the left camera frame (4, 3) and in both images, [(4, 2)] × 2
    (``rig`` a :class:`rig.stereo.rig.StereoRig`, ``T_cam_sheet`` in its left camera frame)."""
    X = layout.outline() @ T_cam_sheet[:3, :3].T + T_cam_sheet[:3, 3]
    return X, [rig.left.project(X), rig.right.project(X @ rig.R.T + rig.T)]


def image_boxes(uvs, pad: float = 6.0) -> np.ndarray:
    """Bounding boxes (u0, v0, u1, v1) of a sheet in the left and right images, (2, 4)."""
    return np.array([np.concatenate([uv.min(axis=0) - pad, uv.max(axis=0) + pad])
                     for uv in uvs])


def overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the boxes ``a`` and ``b`` ((2, 4), :func:`image_boxes`) overlap in either
    image."""
    return bool(np.any((a[:, 0] < b[:, 2]) & (b[:, 0] < a[:, 2]) & (a[:, 1] < b[:, 3])
                       & (b[:, 1] < a[:, 3])))


def sheet_visible(rig, T_cam_sheet, X, uvs, margin: float = 12.0) -> bool:
    """In front of the cameras, printed face towards them, inside both images."""
    if np.any(X[:, 2] < 0.2) or T_cam_sheet[:3, 2] @ T_cam_sheet[:3, 3] <= 0:
        return False
    for cam, uv in zip((rig.left, rig.right), uvs, strict=True):
        w, h = cam.image_size
        if np.any(uv < margin) or np.any(uv[:, 0] > w - margin) or np.any(uv[:, 1] > h - margin):
            return False
    return True
