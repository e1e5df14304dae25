"""``rig uncertainty``: the map of the projection uncertainty of a calibration.

For each camera of a ``camera.json`` / ``rig.json``: the 1σ (px, the major semi-axis of the
1σ ellipse, mrcal's worst direction) of the projection of a point at distance D behind
every pixel of a grid, through the full covariance of the calibration, board poses
included (:mod:`calibration.projection_uncertainty`).  D defaults to the median distance
of the calibration's boards.  Outputs, by extension:

``.png``
    A heat map per camera in px with its colour bar, the views' boards outlined (where the
    calibration saw corners), the distance in the title.
``.json``
    ``distance``, per camera ``lens``, ``image_size``, ``centre_px`` (at the image
    centre), ``corner_px`` (the largest of the four image corners), ``corners_px`` (top
    left, top right, bottom left, bottom right), ``median_px`` (over the grid),
    ``median_covered_px`` (over the views' boards) and ``grid`` (``u``, ``v``, ``sigma_px``
    rows by v, null beyond the lens's reach).  One camera at the top level, a rig's under
    ``cameras``.

Every output path is checked before the work and the files are written as one set
(:class:`rig.io.atomic.OutputSet`).  ``rig calibrate`` writes the same two files
(:data:`MAP_NAMES`) beside its first output, in its own set, from the calibration in memory
(:func:`calibration_map_files`): equal to what ``rig uncertainty`` gives on its JSON.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from calibration.projection_uncertainty import (
    boards_median_distance,
    image_grid,
    projection_uncertainty,
)
from rig.errors import OutputPathError
from rig.io.atomic import OutputSet, check_distinct_outputs, check_output_file
from rig.io.rigfiles import jsonable
from rig.quality.calibrations import CalibratedCamera, grid_pixels, load_calibration

#: Output extensions of both runners.
SUFFIXES = (".png", ".json")
#: Grid columns across the image (rows in proportion).
GRID_WIDTH = 64
#: Colour map of the heat maps.
CMAP = "magma"
#: The map's files that ``rig calibrate`` writes beside its first output.
MAP_NAMES = ("uncertainty.png", "uncertainty.json")


def check_outputs(out_paths, what: str = "--out") -> list[Path]:
    """The output paths, checked before any work (extension, writable, distinct)."""
    paths = [check_output_file(p, what, SUFFIXES) for p in out_paths]
    if not paths:
        raise OutputPathError("no output given: pass --out map.png and/or --out map.json")
    return check_distinct_outputs(paths, f"by {what}")


def default_distance(cal: CalibratedCamera) -> float:
    """The median distance (board units) of the calibration's boards from this camera."""
    return boards_median_distance(cal.covariance, cal.extents)


def uncertainty_map(cal: CalibratedCamera, distance: float, grid_width: int = GRID_WIDTH
                    ) -> dict:
    """The map of one camera and its figures (see the module for the keys).

    Returns
    -------
    m : dict
        JSON-ready but for numpy arrays: ``grid.sigma_px`` is (H, W); plus ``polygons``
        (the views' boards in the image, for the picture; not written to the JSON).
    """
    u, v = image_grid(cal.camera.image_size, grid_width)
    sig = projection_uncertainty(cal.covariance, grid_pixels(u, v), distance).reshape(len(v),
                                                                                       len(u))
    w, h = cal.camera.image_size
    centre = projection_uncertainty(cal.covariance, np.array([[(w - 1) / 2, (h - 1) / 2]]),
                                    distance)[0]
    corners = sig[[0, 0, -1, -1], [0, -1, 0, -1]]
    covered = cal.coverage_mask(grid_pixels(u, v)).reshape(sig.shape)
    finite = np.isfinite(sig)
    return {
        "camera": cal.name, "lens": cal.camera.lens, "image_size": list(cal.camera.image_size),
        "distance": float(distance), "sigma": "major semi-axis of the 1σ ellipse (px)",
        "centre_px": float(centre), "corner_px": float(np.nanmax(corners))
        if np.isfinite(corners).any() else None, "corners_px": corners,
        "median_px": float(np.median(sig[finite])) if finite.any() else None,
        "median_covered_px": float(np.median(sig[finite & covered]))
        if (finite & covered).any() else None,
        "n_views": cal.covariance.n_views, "noise_sigma_px": cal.covariance.sigma,
        "grid": {"u": u, "v": v, "sigma_px": sig},
        "polygons": cal.coverage_polygons(),
    }


def draw_views(ax, polygons, colour: str = "cyan", label: str = "the views' boards") -> None:
    """The views' boards as thin closed outlines (one legend entry)."""
    for k, poly in enumerate(polygons):
        if len(poly):
            ring = np.vstack([poly, poly[:1]])
            ax.plot(ring[:, 0], ring[:, 1], color=colour, lw=0.7, alpha=0.8,
                    label=label if k == 0 else None)


def image_axes(ax, image_size, title: str) -> None:
    w, h = image_size
    ax.set(xlim=(-0.5, w - 0.5), ylim=(h - 0.5, -0.5), aspect="equal", xlabel="u (px)",
           ylabel="v (px)", title=title)


def plot_uncertainty(maps: list[dict], source: str) -> bytes:
    """The PNG of the maps of one file's cameras (one panel each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    fig, axes = plt.subplots(1, len(maps), figsize=(7.2 * len(maps), 4.9), squeeze=False)
    # margins by hand: a layout engine measures every artist (a third of the figure's time)
    fig.subplots_adjust(left=0.065 / len(maps), right=1 - 0.02 / len(maps), top=0.86,
                        bottom=0.1, wspace=0.12)
    for ax, m in zip(axes[0], maps, strict=True):
        g = m["grid"]
        sig = np.ma.masked_invalid(g["sigma_px"])
        lo = max(float(sig.min()), 1e-3)
        hi = max(float(sig.max()), lo * 1.01)
        mesh = ax.pcolormesh(g["u"], g["v"], sig, cmap=CMAP, shading="gouraud",
                             norm=LogNorm(lo, hi))
        levels = [x for x in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50) if lo < x < hi]
        if levels:
            cs = ax.contour(g["u"], g["v"], sig.filled(np.nan), levels, colors="white",
                            linewidths=0.6, alpha=0.8)
            ax.clabel(cs, fmt="%g px", fontsize=7)
        draw_views(ax, m["polygons"])
        image_axes(ax, m["image_size"],
                   f"{m['camera']} ({m['lens']}): 1σ of the projection at "
                   f"{distance_text(m['distance'])}\ncentre {m['centre_px']:.2f} px, corner "
                   f"{_fmt(m['corner_px'])} px, median {_fmt(m['median_px'])} px, "
                   f"{m['n_views']} views")
        ax.legend(loc="lower right", fontsize=7, framealpha=0.6)
        colour_bar(fig, mesh, ax, "projection 1σ, major semi-axis (px)")
    fig.suptitle(f"projection uncertainty of {source} (noise σ "
                 f"{maps[0]['noise_sigma_px']:.3g} px, board poses included)", fontsize=10)
    buf = io.BytesIO()
    # zlib level 3 (PIL's default 6): 2.4× faster for 9 % more bytes on a smooth heat map
    fig.savefig(buf, format="png", dpi=100, pil_kwargs={"compress_level": 3})
    plt.close(fig)
    return buf.getvalue()


def colour_bar(fig, mesh, ax, label: str, extend: str = "neither"):
    """A colour bar with plain tick labels (``0.5``, not ``5×10⁻¹``) and its label
    (``extend="max"``: values above the scale are drawn in its top colour)."""
    from matplotlib.ticker import FuncFormatter

    cb = fig.colorbar(mesh, ax=ax, shrink=0.9, extend=extend)
    fmt = FuncFormatter(lambda x, _: f"{x:g}")
    cb.ax.yaxis.set_major_formatter(fmt)
    cb.ax.yaxis.set_minor_formatter(fmt)
    cb.ax.tick_params(which="minor", labelsize=7)
    cb.set_label(label)
    return cb


def distance_text(d) -> str:
    """A distance for the reader: None (JSON) or inf is infinity."""
    return "infinity" if d is None or np.isinf(d) else f"{d:.3g} m"


def _fmt(x) -> str:
    return "–" if x is None else f"{x:.2f}"


def map_document(maps: list[dict], source: str) -> dict:
    """The JSON document of the maps (one camera at the top level, a rig's under
    ``cameras``)."""
    clean = [{k: v for k, v in m.items() if k != "polygons"} for m in maps]
    if len(clean) == 1:
        return jsonable({"file": source, **clean[0]}, "uncertainty")
    return jsonable({"file": source, "distance": clean[0]["distance"],
                     "cameras": {m["camera"]: m for m in clean}}, "uncertainty")


def write_outputs(paths: list[Path], png: bytes, doc: dict) -> list[Path]:
    """Write the PNG and the JSON (by extension) as one set."""
    text = json.dumps(doc, indent=1, allow_nan=False) + "\n"
    with OutputSet() as outs:
        for p in paths:
            tmp = outs.path(p, make_parents=True)
            if p.suffix.lower() == ".png":
                tmp.write_bytes(png)
            else:
                tmp.write_text(text, encoding="utf-8")
    return paths


def run_uncertainty(cal_path, distance: float | None = None,
                    out_paths=("uncertainty.png",), camera: str | None = None) -> dict:
    """``rig uncertainty CAL.json [--distance D] --out unc.png [--out unc.json]``.

    Parameters
    ----------
    cal_path : path
        A ``camera.json`` or ``rig.json`` written by this version.
    distance : float, optional
        Of the point from the camera (board units, e.g. metres); default the median distance
        of the calibration's boards (per camera).  ``inf``: at infinity.
    out_paths : paths
        ``.png`` and/or ``.json``.
    camera : {None, "left", "right"}
        Of a rig: one camera only.

    Returns
    -------
    doc : dict
        The JSON document (also with no ``.json`` among the outputs).

    Raises
    ------
    rig.errors.RigFileError
        The file cannot be used (named, with what to do: an older file says to calibrate
        again).
    OutputPathError
        An output path that cannot be written (before any work).
    """
    paths = check_outputs(out_paths)
    cams = load_calibration(cal_path, camera)
    maps = [uncertainty_map(c, default_distance(c) if distance is None else distance)
            for c in cams]
    source = Path(cal_path).name
    doc = map_document(maps, source)
    png = plot_uncertainty(maps, source) if any(p.suffix.lower() == ".png" for p in paths) \
        else b""
    write_outputs(paths, png, doc)
    return doc


def map_output_paths(first_output) -> list[Path]:
    """The map files (:data:`MAP_NAMES`) of a calibration whose first output is
    ``first_output``: in its directory."""
    parent = Path(first_output).parent
    return [check_output_file(parent / n, "the uncertainty map", SUFFIXES) for n in MAP_NAMES]


def calibration_map_files(cams: list[CalibratedCamera], paths, output_set: OutputSet,
                          source: str) -> tuple[dict, list[dict]]:
    """The maps of a calibration in memory (:func:`rig.quality.calibrations.result_cameras`)
    at the boards' median distance, written into the caller's ``output_set``.

    Returns
    -------
    doc : dict
        The JSON document (as :func:`run_uncertainty`'s on the calibration's file).
    maps : list of dict
        :func:`uncertainty_map` of each camera (for the recording: :func:`map_rgb`).
    """
    maps = [uncertainty_map(c, default_distance(c)) for c in cams]
    doc = map_document(maps, source)
    for p in paths:
        tmp = output_set.path(p, make_parents=True)
        if Path(p).suffix.lower() == ".png":
            tmp.write_bytes(plot_uncertainty(maps, source))
        else:
            tmp.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return doc, maps


def map_rgb(m: dict, width: int = 640) -> tuple[np.ndarray, tuple[float, float]]:
    """A map as an RGB image (H, W, 3) uint8 of ``width`` columns over the camera's image,
    in :data:`CMAP` on the PNG's logarithmic scale (black beyond the lens's reach).

    Returns
    -------
    rgb : array, shape (H, W, 3)
    scale : (lo, hi)
        The px of the colour scale's ends.
    """
    import cv2
    from matplotlib import colormaps

    sig = np.asarray(m["grid"]["sigma_px"], float)
    finite = np.isfinite(sig)
    lo = max(float(np.min(sig[finite])), 1e-3) if finite.any() else 1e-3
    hi = max(float(np.max(sig[finite])), lo * 1.01) if finite.any() else 1.0
    w, h = m["image_size"]
    size = (int(width), max(2, int(round(width * h / w))))
    level = (np.log(np.clip(np.where(finite, sig, lo), lo, hi)) - np.log(lo)) / np.log(hi / lo)
    level = cv2.resize(level.astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
    mask = cv2.resize(finite.astype(np.float32), size, interpolation=cv2.INTER_LINEAR) > 0.5
    rgb = (colormaps[CMAP](level)[..., :3] * 255).astype(np.uint8)
    rgb[~mask] = 0
    return rgb, (lo, hi)


def summary_lines(doc: dict) -> list[str]:
    """One line per camera of :func:`run_uncertainty`'s document."""
    cams = doc["cameras"].values() if "cameras" in doc else [doc]
    return [f"{m['camera']}: projection 1σ at {distance_text(m['distance'])} — centre "
            f"{_fmt(m['centre_px'])} px, corner {_fmt(m['corner_px'])} px, median "
            f"{_fmt(m['median_px'])} px (over the views' boards "
            f"{_fmt(m['median_covered_px'])} px)" for m in cams]


__all__ = ["CMAP", "GRID_WIDTH", "MAP_NAMES", "SUFFIXES", "calibration_map_files",
           "check_outputs", "default_distance", "map_document", "map_output_paths", "map_rgb",
           "plot_uncertainty", "run_uncertainty", "summary_lines", "uncertainty_map",
           "write_outputs"]
