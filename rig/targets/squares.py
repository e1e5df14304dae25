"""Zhang's pattern of separate dark squares.

The dark convex quadrilaterals of the image (contours of an Otsu and of an adaptive
threshold, each tried in turn); the cluster of similar-sized neighbours among them that
holds exactly ``cols × rows`` squares (else the largest, which then fails); their centres'
integer grid from the cluster's convex hull (a quadrilateral, mapped onto the grid by a
homography); the grid in canonical order (:mod:`rig.targets.detector`: the board's x axis
closest to the image's +u, square 0 then the bottom-left one, as in Zhang's data files)
and each square's corners in the order of ``board.object_points()``; last, each corner
refined as the intersection of line fits to the square's two edges through it (edge
points by the area under each profile across the edge).
"""

from __future__ import annotations

import cv2
import numpy as np

from rig.targets.boards import ZhangBoard
from rig.targets.image import cross_z
from rig.targets.sampling import bilinear_samples

__all__ = ["zhang_corners"]


def _find_quads(img: np.ndarray):
    """Dark convex quadrilaterals: list of (4, 2) corner arrays (image order) and areas."""
    quads, areas = [], []
    blurred = cv2.GaussianBlur(img, (3, 3), 0)
    h, w = img.shape
    block = int(max(15, (min(h, w) // 8) | 1))
    masks = [
        cv2.threshold(blurred, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)[1],
        cv2.adaptiveThreshold(blurred, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV,
                              block, 10),
    ]
    results = []
    for mask in masks:
        contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        quads, areas = [], []
        for c in contours:
            a = cv2.contourArea(c)
            if a < 30 or a > 0.05 * h * w:
                continue
            peri = cv2.arcLength(c, True)
            poly = cv2.approxPolyDP(c, 0.06 * peri, True)
            if len(poly) != 4 or not cv2.isContourConvex(poly):
                continue
            pa = cv2.contourArea(poly)
            if pa <= 0 or abs(a - pa) > 0.2 * pa:
                continue
            p = poly.reshape(4, 2).astype(np.float64)
            sides = np.linalg.norm(p - np.roll(p, -1, axis=0), axis=1)
            if sides.min() < 0.3 * sides.max():
                continue
            if np.any(p <= 1) or np.any(p[:, 0] >= w - 2) or np.any(p[:, 1] >= h - 2):
                continue
            quads.append(p)
            areas.append(pa)
        results.append((quads, np.asarray(areas)))
    return results


def _largest_cluster(quads, areas, n_expected):
    """Quads forming the biggest group of similar-sized neighbours."""
    n = len(quads)
    if n == 0:
        return []
    centres = np.array([q.mean(axis=0) for q in quads])
    size = np.sqrt(areas)
    d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    ratio = size[:, None] / size[None]
    link = (d < 2.6 * np.maximum(size[:, None], size[None])) & (ratio > 0.5) & (ratio < 2.0)
    # Remove duplicates (the same square found as two contours)
    parent = np.arange(n)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(link, 1)), strict=True):
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[ri] = rj
    roots = np.array([find(i) for i in range(n)])
    labels, counts = np.unique(roots, return_counts=True)
    # Prefer the cluster with the expected count, else the largest one.
    exact = labels[counts == n_expected]
    lab = exact[0] if len(exact) else labels[np.argmax(counts)]
    keep = np.nonzero(roots == lab)[0]
    # Drop near-duplicate centres (nested contours of one square).
    out = []
    for i in keep[np.argsort(-areas[keep])]:
        if all(np.linalg.norm(centres[i] - centres[j]) > 0.5 * size[i] for j in out):
            out.append(i)
    return sorted(out)


def _grid_from_centres(centres: np.ndarray, cols: int, rows: int):
    """Integer grid coordinates (a along one hull side, b along the next) of the centres."""
    hull = cv2.convexHull(centres.astype(np.float32)).reshape(-1, 2)
    peri = cv2.arcLength(hull.reshape(-1, 1, 2), True)
    corners4 = None
    for eps in (0.01, 0.02, 0.03, 0.05, 0.08):
        poly = cv2.approxPolyDP(hull.reshape(-1, 1, 2), eps * peri, True).reshape(-1, 2)
        if len(poly) == 4:
            corners4 = poly.astype(np.float64)
            break
    if corners4 is None:
        return None
    for na, nb in ((cols, rows), (rows, cols)) if cols != rows else ((cols, rows),):
        dst = np.array([[0, 0], [na - 1, 0], [na - 1, nb - 1], [0, nb - 1]], dtype=np.float64)
        for shift in (0, 1):
            src = np.roll(corners4, -shift, axis=0)
            H = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
            g = cv2.perspectiveTransform(centres.reshape(-1, 1, 2), H).reshape(-1, 2)
            gi = np.rint(g).astype(int)
            if np.abs(g - gi).max() > 0.35:
                continue
            if gi[:, 0].min() < 0 or gi[:, 0].max() >= na or gi[:, 1].min() < 0 \
                    or gi[:, 1].max() >= nb:
                continue
            flat = gi[:, 1] * na + gi[:, 0]
            if len(np.unique(flat)) != na * nb:
                continue
            return gi, na, nb
    return None


def _edge_refine(img: np.ndarray, quads: np.ndarray, iterations: int = 2,
                 half_width: float = 3.0) -> np.ndarray:
    """Sub-pixel corners of dark quads by line fits to their 4 edges.

    Parameters
    ----------
    quads : array, shape (Q, 4, 2)
        Approximate corners, consecutive around each quad.

    Returns
    -------
    refined : array, shape (Q, 4, 2)
    """
    imgf = img.astype(np.float32)
    t = np.linspace(0.18, 0.82, 15)
    s = np.arange(-half_width, half_width + 1e-9, 0.25)
    ds = s[1] - s[0]
    q = quads.astype(np.float64)
    for _ in range(iterations):
        p0 = q
        p1 = np.roll(q, -1, axis=1)
        d = p1 - p0
        length = np.linalg.norm(d, axis=-1, keepdims=True)
        u = d / length
        # Outward normal: depends on the quad's winding (centroid side).
        nrm = np.stack([u[..., 1], -u[..., 0]], axis=-1)
        centre = q.mean(axis=1, keepdims=True)
        mid = 0.5 * (p0 + p1)
        sign = np.sign(np.sum((mid - centre) * nrm, axis=-1, keepdims=True))
        nrm = nrm * sign
        base = p0[..., None, :] + t[None, None, :, None] * d[..., None, :]  # (Q,4,T,2)
        pts = base[..., None, :] + s[None, None, None, :, None] * nrm[..., None, None, :]
        prof = bilinear_samples(imgf, pts)  # (Q,4,T,S) dark → bright
        lo = prof[..., :3].mean(axis=-1, keepdims=True)
        hi = prof[..., -3:].mean(axis=-1, keepdims=True)
        contrast = hi - lo
        good = contrast[..., 0] > 10
        z = np.clip((prof - lo) / np.where(np.abs(contrast) < 1e-6, 1.0, contrast), 0.0, 1.0)
        # Area method: for a step at s_e, ∫ z ds over [s0 - ds/2, s1 + ds/2] = s1 + ds/2 - s_e
        s_edge = (s[-1] + 0.5 * ds) - z.sum(axis=-1) * ds  # (Q,4,T)
        edge_pts = base + s_edge[..., None] * nrm[..., None, :]
        # Total least-squares line per edge (weights: good samples only)
        wgt = good.astype(np.float64)
        wsum = np.maximum(wgt.sum(axis=-1, keepdims=True), 1e-9)
        c = (edge_pts * wgt[..., None]).sum(axis=-2) / wsum  # (Q,4,2)
        r = edge_pts - c[..., None, :]
        cov = np.einsum("qetw,qetx->qewx", r * wgt[..., None], r)
        _, vecs = np.linalg.eigh(cov)
        direction = vecs[..., :, 1]  # largest eigenvalue
        normal = np.stack([-direction[..., 1], direction[..., 0]], axis=-1)
        off = np.sum(normal * c, axis=-1)
        # Corner k = intersection of edge k-1 and edge k.
        n_prev = np.roll(normal, 1, axis=1)
        o_prev = np.roll(off, 1, axis=1)
        A = np.stack([n_prev, normal], axis=-2)  # (Q,4,2,2)
        b = np.stack([o_prev, off], axis=-1)
        det = np.linalg.det(A)
        ok = (np.abs(det) > 1e-6) & np.all(good.sum(axis=-1) >= 4, axis=1)[:, None]
        sol = np.linalg.solve(np.where(ok[..., None, None], A, np.eye(2)), b[..., None])[..., 0]
        q = np.where(ok[..., None], sol, q)
    return q


def zhang_corners(img: np.ndarray, board: ZhangBoard):
    """``(corners (4·cols·rows, 2), "")`` in the order of ``board.object_points()``, or
    ``(None, why)`` (module doc)."""
    n_sq = board.cols * board.rows
    best_reason = "no dark squares found"
    for quads, areas in _find_quads(img):
        keep = _largest_cluster(quads, areas, n_sq)
        if len(keep) != n_sq:
            best_reason = (f"found {len(keep)} of the {n_sq} squares of the "
                           f"{board.size_text} pattern")
            continue
        qs = np.array([quads[i] for i in keep])
        centres = qs.mean(axis=1)
        res = _grid_from_centres(centres, board.cols, board.rows)
        if res is None:
            best_reason = f"the {n_sq} squares do not form a {board.size_text} grid"
            continue
        gi, na, nb = res
        ordered = _order_zhang(qs, centres, gi, na, nb, board)
        if ordered is None:
            best_reason = "could not orient the grid of squares"
            continue
        refined = _edge_refine(img, ordered.reshape(-1, 4, 2))
        return refined.reshape(-1, 2), ""
    return None, best_reason


def _order_zhang(qs, centres, gi, na, nb, board: ZhangBoard):
    """Map grid indices to Model.txt's (c, r) and order each square's corners."""
    cols, rows = board.cols, board.rows
    # Affine fit centre ≈ origin + a e_a + b e_b for the image directions of the grid axes.
    A = np.column_stack([gi.astype(float), np.ones(len(gi))])
    coef, *_ = np.linalg.lstsq(A, centres, rcond=None)
    e_a, e_b = coef[0], coef[1]
    best = None
    for swap in (False, True):
        n1, n2 = (nb, na) if swap else (na, nb)
        if (n1, n2) != (cols, rows):
            continue
        for fa in (False, True):
            for fb in (False, True):
                ga = gi[:, 1] if swap else gi[:, 0]
                gb = gi[:, 0] if swap else gi[:, 1]
                va = e_b if swap else e_a
                vb = e_a if swap else e_b
                c = (n1 - 1 - ga) if fa else ga
                r = (n2 - 1 - gb) if fb else gb
                e_c = -va if fa else va
                e_r = -vb if fb else vb
                # Model: x along +c, y along -r; seen from the front cross(e_x, e_y) > 0.
                if cross_z(e_c, -e_r) <= 0:
                    continue
                score = e_c[0] / (np.linalg.norm(e_c) + 1e-12)
                if best is None or score > best[0] + 1e-9:
                    best = (score, c, r, e_c, e_r)
    if best is None:
        return None
    _, c, r, e_c, e_r = best
    order = np.argsort(r * cols + c)
    qs = qs[order]
    # Corner order in a square: (left, -y side), (right, -y side), (right, y0), (left, y0);
    # the -y side is towards +r.  Local coordinates in the (e_c, e_r) basis:
    M = np.linalg.inv(np.column_stack([e_c, e_r]))
    rel = (qs - qs.mean(axis=1, keepdims=True)) @ M.T  # (Q,4,2) in (dc, dr)
    targets = np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]], dtype=float)
    out = np.empty_like(qs)
    for k in range(len(qs)):
        score = rel[k] @ targets.T  # (4 corners, 4 targets)
        # Best cyclic assignment keeping the winding.
        best_s, best_perm = -np.inf, None
        for perm in _CORNER_PERMS:
            sc = score[perm, np.arange(4)].sum()
            if sc > best_s:
                best_s, best_perm = sc, perm
        out[k] = qs[k][best_perm]
    return out


_CORNER_PERMS = [np.roll(np.arange(4), -k) for k in range(4)] + [
    np.roll(np.arange(4)[::-1], -k) for k in range(4)]
