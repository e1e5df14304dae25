"""``rig compare``: the projection difference of two calibrations of one camera.

Two ``camera.json`` files (or two ``rig.json``: each camera with its namesake) are compared
by their projections, mrcal's ``projection_diff`` (:mod:`calibration.projection_diff`): a
grid of A's pixels is unprojected with A (at a distance, or at infinity by default), the
transform between the two camera frames that best maps A's points onto B's pixels is fitted
over the region both calibrations' views cover, and ``|q_B − q_A|`` is the map.

Outputs, by extension:

``.png``
    A heat map per camera in px with its colour bar, the covered region outlined, the
    figures in the title.
``.json``
    ``distance`` (null at infinity), per camera ``median_px`` and ``max_px`` (within the
    covered region), ``median_all_px`` (over the grid), ``covered_fraction``,
    ``rotation_deg`` (the fitted rotation's angle), ``translation`` (board units, 0 at
    infinity) and, since both files carry their covariance, the predicted uncertainties at
    the same distance: ``predicted_sigma_sum_px`` (median of σ_A + σ_B over the covered
    region) and ``ratio`` (``median``, ``max`` of ``|Δq| / (σ_A + σ_B)`` there,
    ``within_2x``: the fraction of the region where it is ≤ 2, ``all_within_2x``); and
    ``grid`` (``u``, ``v``, ``diff_px``, ``covered``).  One camera at the top level, a rig's
    under ``cameras``.

The ratio is lenient at infinity: there the predicted σ is mostly the uncertainty of the
camera's rotation against the boards, which the fitted rotation takes out of the
difference.  At the boards' distance (``--distance``) it is the stricter check; measured on
the shared Udacity set's halves (defaults): max ratio 0.52 at infinity, 1.14 at the boards'
median distance.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from calibration.projection_diff import projection_diff
from calibration.projection_uncertainty import image_grid, projection_uncertainty
from rig.errors import RigFileError
from rig.io.rigfiles import jsonable
from rig.quality.calibrations import CalibratedCamera, grid_pixels, load_calibration
from rig.quality.uncertainty import (
    CMAP,
    GRID_WIDTH,
    check_outputs,
    colour_bar,
    distance_text,
    draw_views,
    image_axes,
    write_outputs,
)


def _stats(x: np.ndarray) -> tuple[float | None, float | None]:
    x = x[np.isfinite(x)]
    return (float(np.median(x)), float(x.max())) if len(x) else (None, None)


def diff_map(a: CalibratedCamera, b: CalibratedCamera, distance: float | None = None,
             grid_width: int = GRID_WIDTH) -> dict:
    """The difference map of one camera's two calibrations (see the module for the keys).

    Raises
    ------
    RigFileError
        The two calibrations are of images of different sizes, or their views share no
        part of the image.
    """
    if tuple(a.camera.image_size) != tuple(b.camera.image_size):
        raise RigFileError(
            f"{b.path}: the {b.name} camera's image is {b.camera.image_size}, that of {a.path} "
            f"{a.camera.image_size}; compare calibrations of the same camera", b.path)
    u, v = image_grid(a.camera.image_size, grid_width)
    uv = grid_pixels(u, v)
    covered = a.coverage_mask(uv) & b.coverage_mask(uv)
    if covered.sum() < 6:
        raise RigFileError(f"{a.path} and {b.path}: the views of the two calibrations share no "
                           f"part of the {a.name} camera's image; nothing to compare", b.path)
    d = projection_diff(a.camera, b.camera, uv, distance, mask=covered)
    dist = np.inf if distance is None else float(distance)
    sig = (projection_uncertainty(a.covariance, uv, dist)
           + projection_uncertainty(b.covariance, uv, dist))
    ratio = d.diff / sig
    med, mx = _stats(np.where(covered, d.diff, np.nan))
    r_in = ratio[covered & np.isfinite(ratio)]
    angle = np.rad2deg(np.linalg.norm(d.rvec))
    return {
        "camera": a.name, "lens": [a.camera.lens, b.camera.lens],
        "image_size": list(a.camera.image_size), "distance": None if np.isinf(dist) else dist,
        "median_px": med, "max_px": mx,
        "median_all_px": _stats(d.diff)[0], "covered_fraction": float(covered.mean()),
        "rotation_deg": float(angle), "translation": d.tvec,
        "predicted_sigma_sum_px": _stats(np.where(covered, sig, np.nan))[0],
        "ratio": {"median": float(np.median(r_in)) if len(r_in) else None,
                  "max": float(r_in.max()) if len(r_in) else None,
                  "within_2x": float((r_in <= 2).mean()) if len(r_in) else None,
                  "all_within_2x": bool(len(r_in) and (r_in <= 2).all())},
        "grid": {"u": u, "v": v, "diff_px": d.diff.reshape(len(v), len(u)),
                 "covered": covered.reshape(len(v), len(u))},
        "polygons": (a.coverage_polygons(), b.coverage_polygons()),
    }


def plot_diff(maps: list[dict], a_name: str, b_name: str) -> bytes:
    """The PNG of the difference maps (one panel per camera)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(maps), figsize=(7.2 * len(maps), 4.9), squeeze=False,
                             constrained_layout=True)
    for ax, m in zip(axes[0], maps, strict=True):
        g = m["grid"]
        diff = np.ma.masked_invalid(g["diff_px"])
        inside = diff[g["covered"]]
        # the scale of the covered region: outside it the extrapolations may run far higher
        hi = float(np.ma.max(inside)) * 1.5 if inside.count() else float(diff.max())
        mesh = ax.pcolormesh(g["u"], g["v"], diff, cmap=CMAP, shading="gouraud", vmin=0,
                             vmax=max(hi, 1e-3))
        ax.contour(g["u"], g["v"], g["covered"].astype(float), [0.5], colors="lime",
                   linewidths=1.4)
        ax.plot([], [], color="lime", lw=1.4, label="covered by both")
        draw_views(ax, m["polygons"][0], "cyan", "A's views")
        draw_views(ax, m["polygons"][1], "white", "B's views")
        r = m["ratio"]
        image_axes(ax, m["image_size"],
                   f"{m['camera']}: |Δq| after a fitted {m['rotation_deg']:.3f}° rotation, at "
                   f"{distance_text(m['distance'])}\ncovered: median {m['median_px']:.2f} px, "
                   f"max {m['max_px']:.2f} px"
                   f"; |Δq| / (σA + σB) max {r['max']:.2f}")
        ax.legend(loc="lower right", fontsize=7, framealpha=0.6)
        colour_bar(fig, mesh, ax, "projection difference |q_B − q_A| (px)",
                   "max" if float(diff.max()) > hi else "neither")
    fig.suptitle(f"projection difference of B = {b_name} against A = {a_name}", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def _pairs(a_path, b_path) -> list[tuple[CalibratedCamera, CalibratedCamera]]:
    cams_a = load_calibration(a_path)
    cams_b = load_calibration(b_path)
    names_a = [c.name for c in cams_a]
    names_b = [c.name for c in cams_b]
    if names_a != names_b:
        raise RigFileError(f"{b_path} holds the cameras {names_b}, {a_path} {names_a}; "
                           "compare two camera files or two rig files", b_path)
    return list(zip(cams_a, cams_b, strict=True))


def run_compare(a_path, b_path, out_paths=("compare.png",), distance: float | None = None
                ) -> dict:
    """``rig compare A B [--distance D] --out diff.png [--out diff.json]``.

    Parameters
    ----------
    a_path, b_path : path
        Two ``camera.json`` (or two ``rig.json``) of one camera (rig), written by this
        version.
    out_paths : paths
        ``.png`` and/or ``.json``.
    distance : float, optional
        Of the points (board units); default infinity (a rotation is fitted; at a distance,
        a rigid transform).

    Returns
    -------
    doc : dict
        The JSON document.

    Raises
    ------
    RigFileError
        A file that cannot be used (named, with what to do), different cameras or image
        sizes, or views that share no part of the image.
    OutputPathError
        An output path that cannot be written (before any work).
    """
    paths = check_outputs(out_paths)
    maps = [diff_map(a, b, distance) for a, b in _pairs(a_path, b_path)]
    a_name, b_name = Path(a_path).name, Path(b_path).name
    clean = [{k: v for k, v in m.items() if k != "polygons"} for m in maps]
    head = {"a": a_name, "b": b_name}
    doc = jsonable({**head, **clean[0]} if len(clean) == 1 else
                   {**head, "distance": clean[0]["distance"],
                    "cameras": {m["camera"]: m for m in clean}}, "compare")
    png = plot_diff(maps, a_name, b_name) if any(p.suffix.lower() == ".png" for p in paths) \
        else b""
    write_outputs(paths, png, doc)
    return doc


def summary_lines(doc: dict) -> list[str]:
    """One line per camera of :func:`run_compare`'s document."""
    cams = doc["cameras"].values() if "cameras" in doc else [doc]
    return [f"{m['camera']}: |Δq| over the region both cover — median {m['median_px']:.2f} px, "
            f"max {m['max_px']:.2f} px; against σA + σB: max {m['ratio']['max']:.2f}×, "
            f"{100 * m['ratio']['within_2x']:.0f} % within 2×" for m in cams]


__all__ = ["diff_map", "plot_diff", "run_compare", "summary_lines"]
