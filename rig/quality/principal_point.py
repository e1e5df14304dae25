"""Whether the views pin the lens down: the principal point's σ, the halves' disagreement
on it, and which part of the image lacks views — one line of the summary.

The principal point ``(cx, cy)`` is what a calibration learns last: it is fixed by how the
distortion and the perspective change across the image, so views bunched in one part of
it (a board never beyond 40 % of the image width, all its views in the centre) leave it to
trade against the distortion and the board's poses.  Two symptoms, either enough:

- its σ above :data:`SIGMA_LIMIT` of the image's diagonal (4.4 px at 1280×720): the views
  say themselves that they do not fix it;
- the halves (:mod:`rig.quality.halves`: the even and the odd views solved apart) disagree
  on ``cx`` or ``cy`` by more than :data:`rig.quality.halves.Z_LIMIT` σ: the σ is too small
  for what the views really fix (a lens model too poor, rolling shutter, a bent board
  trade against the principal point where the views do not hold it).

Then the line names what the views lack: the image is cut into 3 × 3 cells, a cell is
covered where the corners of at least :data:`MIN_VIEWS_PER_CELL` views fall in it, and an
uncovered column or row of cells is named as a third ("the left third"), a lone cell as an
edge or a corner ("the bottom edge", "the top-left corner", "the centre").  Silent when
neither symptom shows.  Pixels; the σ is the calibration's 1σ.
"""

from __future__ import annotations

import numpy as np

from rig.quality.halves import Z_LIMIT

__all__ = ["MIN_VIEWS_PER_CELL", "SIGMA_LIMIT", "principal_point_check",
           "principal_point_line", "uncovered_regions"]

#: The principal point's σ, as a fraction of the image's diagonal, above which it is
#: uncertain (0.3 %: 4.4 px at 1280×720, 2.4 px at 640×480).
SIGMA_LIMIT = 0.003
#: Views whose corners must fall in a cell of the 3 × 3 grid for it to count as covered.
MIN_VIEWS_PER_CELL = 2

_COLS = ("left", "middle", "right")
_ROWS = ("top", "middle", "bottom")
_CELL = {(0, 0): "the top-left corner", (0, 1): "the top edge", (0, 2): "the top-right corner",
         (1, 0): "the left edge", (1, 1): "the centre", (1, 2): "the right edge",
         (2, 0): "the bottom-left corner", (2, 1): "the bottom edge",
         (2, 2): "the bottom-right corner"}


def uncovered_regions(image_points, image_size) -> list[str]:
    """The parts of the image no board covers (module doc), largest first.

    Parameters
    ----------
    image_points : list of arrays, shape (N_i, 2)
        Each view's corners (pixels).
    image_size : (int, int)
        ``(width, height)``.

    Returns
    -------
    list of str
        E.g. ``["the left third", "the bottom edge"]``; empty when every cell is covered.
    """
    w, h = image_size
    views = np.zeros((3, 3), int)
    for uv in image_points:
        uv = np.asarray(uv, float).reshape(-1, 2)
        col = np.clip((3 * uv[:, 0] / w).astype(int), 0, 2)
        row = np.clip((3 * uv[:, 1] / h).astype(int), 0, 2)
        hit = np.zeros((3, 3), bool)
        hit[row, col] = True
        views += hit
    empty = views < MIN_VIEWS_PER_CELL
    named, out = np.zeros((3, 3), bool), []
    for c in (0, 2, 1):  # the outer thirds first: they hold the principal point's leverage
        if empty[:, c].all():
            out.append(f"the {_COLS[c]} third" if c != 1 else "the middle third (vertical)")
            named[:, c] = True
    for r in (0, 2, 1):
        if empty[r, :].all():
            out.append(f"the {_ROWS[r]} third" if r != 1 else "the middle third (horizontal)")
            named[r, :] = True
    out += [_CELL[rc] for rc in zip(*np.nonzero(empty & ~named), strict=True)]
    return out


def principal_point_check(cameras: dict, halves: dict | None = None) -> dict:
    """The principal point of each camera against the module's two symptoms.

    Parameters
    ----------
    cameras : dict
        ``name: (sigma_cx, sigma_cy, image_points, image_size)`` — the calibration's 1σ
        (px), each kept view's corners in that camera, the image size; ``name`` ``""`` for
        one camera, ``"left"``/``"right"`` for a rig (the halves' parameter prefix).
    halves : dict, optional
        :func:`rig.quality.halves.camera_halves` / :func:`~rig.quality.halves.stereo_halves`'s
        document (its ``z``).

    Returns
    -------
    dict
        ``uncertain`` (bool), ``sigma_limit_px`` per camera, and per camera
        (``cameras``: ``name: {...}``) ``sigma_cx``, ``sigma_cy``, ``z_cx``, ``z_cy`` (None
        without halves), ``uncertain``, ``why`` (list of str) and ``lacking`` (the
        :func:`uncovered_regions`); JSON-ready.
    """
    z = (halves or {}).get("z") or {}
    out = {}
    for name, (s_cx, s_cy, points, size) in cameras.items():
        limit = SIGMA_LIMIT * float(np.hypot(*size))
        pre = f"{name}." if name else ""
        doc = {"sigma_cx": float(s_cx), "sigma_cy": float(s_cy), "sigma_limit_px": limit,
               "z_cx": z.get(pre + "cx"), "z_cy": z.get(pre + "cy"), "why": []}
        for axis in ("cx", "cy"):
            if doc[f"sigma_{axis}"] > limit:
                doc["why"].append(f"{pre}{axis} ± {doc[f'sigma_{axis}']:.1f} px")
        for axis in ("cx", "cy"):
            zv = doc[f"z_{axis}"]
            if zv is not None and abs(zv) > Z_LIMIT:
                doc["why"].append(f"halves disagree by {abs(zv):.1f}σ on {pre}{axis}")
        doc["uncertain"] = bool(doc["why"])
        doc["lacking"] = uncovered_regions(points, size)
        out[name] = doc
    return {"uncertain": any(d["uncertain"] for d in out.values()), "cameras": out}


def principal_point_line(doc: dict | None) -> str | None:
    """The summary's one line of :func:`principal_point_check`, None when the principal
    point is not uncertain, e.g. "the principal point is uncertain (cy ± 5.6 px; halves
    disagree by 5.1σ on cy): no board covers the left third / the bottom edge — add views
    there"."""
    if not doc or not doc.get("uncertain"):
        return None
    bad = {n: d for n, d in doc["cameras"].items() if d["uncertain"]}
    why = "; ".join(w for d in bad.values() for w in d["why"])
    where = []
    for n, d in bad.items():
        image = f" of the {n} image" if n else ""
        if d["lacking"]:
            where.append(f"no board covers {' / '.join(d['lacking'])}{image}")
    if where:
        tail = ": " + "; ".join(where) + " — add views there"
    elif any("±" in w for d in bad.values() for w in d["why"]):
        tail = (": the views reach every part of the image; more of them, the board nearer "
                "and tilted further (30–45°), pin it down")
    else:
        tail = (": the views reach every part of the image, so the lens model (--lens), a "
                "moving board (motion blur, rolling shutter) or a bent board is more likely")
    return f"the principal point is uncertain ({why}){tail}"
