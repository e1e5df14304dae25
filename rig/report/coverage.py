"""The coverage picture: every kept corner over the image, ROS's X/Y/size/skew bars, and a
verdict — ``"enough"`` or ``"add views at <regions>"``.

The verdict (:func:`coverage_verdict`) is decided from the image thirds (a 3 × 3 grid) that
hold less than :data:`EMPTY_SHARE` of the corners — the distortion there is extrapolated —
and from ROS ``camera_calibration``'s bars (:func:`rig.detection.selection.view_coverage`):
a size or skew bar under :data:`MIN_PROGRESS` asks for nearer/farther or tilted views (the
focal length and the principal point are then poorly separated from the board's distance).
With a fisheye lens a third whose centre lies beyond the lens's image circle
(:func:`thirds_in_view`) cannot hold a corner: it is drawn grey and asked for by no verdict.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from rig.report.data import CameraData
from rig.report.errors import COLOURS

__all__ = ["EMPTY_SHARE", "MIN_PROGRESS", "coverage_figure",
           "coverage_verdict", "third_counts", "thirds_in_view"]

#: A third of the image (one of 3 × 3 cells) with less than this share of the corners is empty:
#: a quarter of its share were the corners spread evenly (the Udacity set's sparsest third
#: holds 4 %, the fisheye rig's, whose boards cover the central half, under 2 %).
EMPTY_SHARE = 1 / 36
#: ROS bars (progress 0..1) below this ask for more views of that kind.
MIN_PROGRESS = 0.3
_ROWS, _COLS = ("top", "middle", "bottom"), ("left", "centre", "right")


def thirds_in_view(camera, image_size: tuple[int, int]) -> np.ndarray:
    """Which thirds of the image (3 × 3, as :func:`third_counts`) the lens can see into: all
    for a pinhole lens; for a fisheye those whose centre lies within the image circle of a
    180° lens, ``((u − cx)/fx)² + ((v − cy)/fy)² ≤ (π/2)²`` (the equidistant model at 90°; the
    fitted polynomial is not trusted that far beyond the corners it was fitted on)."""
    w, h = image_size
    if getattr(camera, "lens", "") != "fisheye":
        return np.ones((3, 3), dtype=bool)
    u = (np.arange(3) + 0.5) * w / 3
    v = (np.arange(3) + 0.5) * h / 3
    r2 = ((u[None, :] - camera.cx) / camera.fx) ** 2 + ((v[:, None] - camera.cy) / camera.fy) ** 2
    return r2 <= (np.pi / 2) ** 2


def third_counts(corners: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Corners in each third of the image, shape (3, 3): rows top → bottom, columns left →
    right."""
    w, h = image_size
    counts = np.zeros((3, 3), dtype=int)
    if len(corners):
        col = np.clip((corners[:, 0] * 3 // w).astype(int), 0, 2)
        row = np.clip((corners[:, 1] * 3 // h).astype(int), 0, 2)
        np.add.at(counts, (row, col), 1)
    return counts


def _regions(empty: np.ndarray) -> list[str]:
    """Names of the empty cells: a whole empty row or column as one third."""
    names, done = [], np.zeros_like(empty)
    for j in range(3):
        if empty[:, j].all():
            names.append(f"the {_COLS[j]} third" if j != 1 else "the centre column")
            done[:, j] = True
    for i in range(3):
        if empty[i].all() and not done[i].all():
            names.append(f"the {_ROWS[i]} third" if i != 1 else "the middle row")
            done[i] = True
    names += [f"{_ROWS[i]} {_COLS[j]}" for i in range(3) for j in range(3)
              if empty[i, j] and not done[i, j]]
    return names


def coverage_verdict(camera: CameraData) -> dict:
    """The verdict on one camera's kept views.

    Returns
    -------
    dict
        ``verdict`` (``"enough"`` or ``"add views at …"``), ``empty_regions`` (names),
        ``thirds`` (3 × 3 corner counts), ``progress`` (ROS's bars, 0..1).
    """
    corners = np.concatenate(camera.corners) if camera.corners else np.zeros((0, 2))
    counts = third_counts(corners, camera.image_size)
    seen = thirds_in_view(camera.camera, camera.image_size)
    empty = (counts < EMPTY_SHARE * max(len(corners), 1)) & seen
    regions = _regions(empty)
    progress = {k: float(v["progress"]) for k, v in camera.coverage.items()}
    wants = []
    if regions:
        wants.append("add views at " + ", ".join(regions))
    if progress.get("size", 1.0) < MIN_PROGRESS:
        wants.append(f"add views nearer and farther (size bar {100 * progress['size']:.0f} %)")
    if progress.get("skew", 1.0) < MIN_PROGRESS:
        wants.append(f"add views with the board tilted (skew bar "
                     f"{100 * progress['skew']:.0f} %)")
    return {"verdict": "; ".join(wants) if wants else "enough", "empty_regions": regions,
            "thirds": counts.tolist(), "in_view": seen.tolist(), "progress": progress}


def coverage_figure(cameras: list[CameraData]) -> Figure:
    """Per camera (one row): every kept corner over the image with the thirds, empty ones
    in red (grey: beyond a fisheye's image circle); ROS's X/Y/size/skew bars; the verdict in
    the title."""
    aspect = max(c.image_size[1] / max(c.image_size[0], 1) for c in cameras)
    height = len(cameras) * (6.4 * aspect + 1.0)  # inches: the images at their aspect
    fig = Figure(figsize=(11.0, height), dpi=100)
    axes = fig.subplots(len(cameras), 2, squeeze=False, width_ratios=[2.2, 1],
                        gridspec_kw={"left": 0.07, "right": 0.97, "top": 1 - 0.3 / height,
                                     "bottom": 0.6 / height, "wspace": 0.25,
                                     "hspace": 1.0 / (6.4 * aspect)})
    for (ax, bx), c in zip(axes, cameras, strict=True):
        w, h = c.image_size
        v = coverage_verdict(c)
        seen = np.array(v["in_view"])
        empty = (np.array(v["thirds"]) < EMPTY_SHARE * max(sum(map(sum, v["thirds"])), 1)) \
            & seen
        for i in range(3):
            for j in range(3):
                if empty[i, j] or not seen[i, j]:
                    ax.add_patch(_rect(j * w / 3, i * h / 3, w / 3, h / 3,
                                       "#d62728" if seen[i, j] else "#888888"))
        uv = np.concatenate(c.corners) if c.corners else np.zeros((0, 2))
        ax.plot(uv[:, 0], uv[:, 1], ".", ms=2.5, color=COLOURS[c.name])
        for t in (1, 2):
            ax.axvline(t * w / 3, color="k", lw=0.6, alpha=0.5)
            ax.axhline(t * h / 3, color="k", lw=0.6, alpha=0.5)
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_aspect("equal")
        ax.set_title(f"{c.name}: {len(c.corners)} views — {v['verdict']}", fontsize=9,
                     wrap=True)
        ax.set_xlabel(f"u (px; red: a third with under {100 * EMPTY_SHARE:.1f} % of the corners"
                      + ("; grey: beyond the lens's image circle)" if not seen.all() else ")"))
        ax.set_ylabel("v (px)")
        names = ["X", "Y", "size", "skew"]
        p = [v["progress"].get(n, 0.0) for n in names]
        bx.barh(names[::-1], p[::-1], color=["#2ca02c" if q >= MIN_PROGRESS else "#d62728"
                                             for q in p[::-1]])
        bx.set_xlim(0, 1)
        bx.axvline(MIN_PROGRESS, color="k", ls=":", lw=1)
        bx.set_xlabel("ROS bar: kept views' range / ROS's range")
        for y, q in enumerate(p[::-1]):
            bx.text(min(q, 0.85) + 0.02, y, f"{100 * q:.0f} %", va="center", fontsize=8)
    return fig


def _rect(x, y, w, h, colour):
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, color=colour, alpha=0.15, lw=0)
