"""The error figures: per-view bar chart (MATLAB's), residual field and histogram (mrcal's).

Each function draws on a new :class:`matplotlib.figure.Figure` (the Agg canvas: no display)
and returns it; :mod:`rig.report.write` saves them.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from rig.report.data import CameraData

__all__ = ["COLOURS", "arrow_scale", "per_view_figure", "per_view_rows",
           "residual_field_figure", "residual_histogram_figure"]

#: One colour per camera, the same in every figure and as in the recordings
#: (``rig.viz.recording.CAMERA_COLORS``: left orange, right blue).
COLOURS = {"left": "#ff8c00", "right": "#2878ff", "camera": "#ff8c00"}


def per_view_rows(cameras: list[CameraData]) -> list[list]:
    """The chart's numbers as table rows: ``[label, rms of each camera (px)...]``."""
    return [[label, *(float(c.per_view_rms[v]) for c in cameras)]
            for v, label in enumerate(cameras[0].labels)]


def per_view_figure(cameras: list[CameraData]) -> Figure:
    """Bars of each view's RMS reprojection error per camera, each camera's mean over the
    views as a dashed line (MATLAB's "mean reprojection error per image")."""
    n = len(cameras[0].labels)
    fig = Figure(figsize=(min(14.0, max(6.0, 0.32 * n * len(cameras) + 2)), 4.6), dpi=100)
    # margins by hand: a layout engine measures every artist (seconds on a loaded machine)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.92, bottom=0.3)
    ax = fig.add_subplot()
    width = 0.8 / len(cameras)
    x = np.arange(n)
    for k, c in enumerate(cameras):
        ax.bar(x + (k - (len(cameras) - 1) / 2) * width, c.per_view_rms, width,
               color=COLOURS[c.name], label=c.name)
        mean = float(np.mean(c.per_view_rms))
        ax.axhline(mean, color=COLOURS[c.name], ls="--", lw=1.2,
                   label=f"{c.name}: mean of the views {mean:.3f} px")
    ax.set_xticks(x, cameras[0].labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("RMS reprojection error (px)")
    ax.set_title("Reprojection error per view (#frame from 0; --exclude takes a view's # or "
                 "file name)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return fig


def arrow_scale(residuals: np.ndarray, image_size: tuple[int, int]) -> float:
    """Pixels of arrow per pixel of residual: the 95th percentile residual drawn as 4 % of
    the image width, rounded to 1, 2 or 5 × a power of ten (stated on the figure)."""
    norms = np.linalg.norm(residuals, axis=1) if len(residuals) else np.zeros(1)
    p95 = max(float(np.percentile(norms, 95)), 1e-6)
    raw = 0.04 * image_size[0] / p95
    exp = 10.0 ** np.floor(np.log10(raw))
    return float(max(m * exp for m in (1, 2, 5) if m * exp <= raw))


def _all(camera: CameraData):
    """Every corner, its residual and whether it was rejected, stacked."""
    uv = np.concatenate(camera.corners) if camera.corners else np.zeros((0, 2))
    res = np.concatenate(camera.residuals) if camera.residuals else np.zeros((0, 2))
    rej = np.array([(v, i) in camera.rejected for v, r in enumerate(camera.residuals)
                    for i in range(len(r))], dtype=bool)
    return uv, res, rej


def residual_field_figure(camera: CameraData) -> Figure:
    """Each corner's residual as an arrow at the corner, scaled by :func:`arrow_scale` (the
    scale stated in the title); rejected corners in red."""
    uv, res, rej = _all(camera)
    w, h = camera.image_size
    s = arrow_scale(res[~rej] if (~rej).any() else res, camera.image_size)
    fig = Figure(figsize=(8.0, 7.0 * h / w + 1.2), dpi=100)
    fig.subplots_adjust(left=0.1, right=0.97, top=0.92, bottom=0.1)
    ax = fig.add_subplot()
    for mask, colour, label in ((~rej, COLOURS[camera.name], "residual"),
                                (rej, "red", "rejected by the robust loss")):
        if mask.any():
            ax.quiver(uv[mask, 0], uv[mask, 1], s * res[mask, 0], s * res[mask, 1],
                      angles="xy", scale_units="xy", scale=1.0, width=0.0025, color=colour,
                      label=f"{label} ({int(mask.sum())})")
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title(f"{camera.name}: residuals (observed − reprojected) at their corners, "
                 f"arrows ×{s:g} (1 px drawn as {s:g} px)", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    return fig


def residual_histogram_figure(camera: CameraData) -> Figure:
    """Histogram of the residuals' x and y components with the normal density of their
    standard deviation (mrcal's check that the noise is Gaussian); rejected corners out."""
    _, res, rej = _all(camera)
    kept = res[~rej]
    fig = Figure(figsize=(6.4, 4.0), dpi=100)
    fig.subplots_adjust(left=0.12, right=0.97, top=0.92, bottom=0.14)
    ax = fig.add_subplot()
    sigma = float(np.std(kept)) if len(kept) else 0.0
    lim = max(4 * sigma, float(np.abs(kept).max()) if len(kept) else 1.0, 1e-3)
    lim = min(lim, 8 * sigma) if sigma > 0 else lim
    bins = np.linspace(-lim, lim, 61)
    for j, (axis, colour) in enumerate((("x", COLOURS[camera.name]), ("y", "grey"))):
        ax.hist(np.clip(kept[:, j], -lim, lim), bins=bins, density=True, alpha=0.55,
                color=colour, label=f"{axis} residuals")
    if sigma > 0:
        t = np.linspace(-lim, lim, 400)
        ax.plot(t, np.exp(-0.5 * (t / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi)), "k-",
                lw=1.2, label=f"normal, σ = {sigma:.3f} px")
    ax.set_xlabel("residual component (px; beyond ±8σ piled at the ends)")
    ax.set_ylabel("density (1/px)")
    ax.set_title(f"{camera.name}: {len(kept)} corners, {int(rej.sum())} rejected", fontsize=10)
    ax.legend(fontsize=8)
    return fig
