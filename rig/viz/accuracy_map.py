"""Pictures of the workspace accuracy map (:mod:`rig.accuracy_map`): a PNG of heat maps and
a rerun recording.

Recording entities (world = robot base frame, Z up, as :mod:`rig.viz.stages`):

- ``accuracy/open_loop``, ``accuracy/closed_loop``: the grid points that count, coloured by
  the predicted 1σ (``√tr Σ``, mm) on one scale; each point's label (shown on hover) gives
  its open- and closed-loop 1σ;
- ``accuracy/legend``: the colour scale as a bar of points beside the map, labelled in mm;
- ``rig/left``, ``rig/right``: the cameras (pose and pinhole) through the registration;
- ``robot``: the Puma560 (URDF, nominal pose) on its base, ``robot_base``: the base frame;
- ``plot``: the PNG itself; ``legend``: a text document (scale, parameters, counts).

:func:`accuracy_blueprint` opens on the open- and closed-loop 3-D views side by side, the
PNG and the text below.
"""

from __future__ import annotations

import io

import numpy as np

#: Colour map of the 1σ (matplotlib's name).
CMAP = "viridis"


def colour_scale(amap) -> tuple[float, float]:
    """``(lo, hi)`` (mm) of the colour scale shared by every panel and view: the 1st and
    99th percentiles of the open- and closed-loop 1σ over the map."""
    v = np.concatenate([amap.sigma_open_mm[amap.mask],
                        amap.sigma_closed_mm[amap.marker_seen]])
    v = v[np.isfinite(v)]
    if not len(v):
        return 0.0, 1.0
    lo, hi = np.percentile(v, [1, 99])
    return float(lo), float(max(hi, lo + 1e-3))


def clipping_text(amap) -> str | None:
    """What :func:`colour_scale` clips, for the reader (None when nothing is): the scale's
    ends and the full range of the map's values (mm)."""
    v = np.concatenate([amap.sigma_open_mm[amap.mask],
                        amap.sigma_closed_mm[amap.marker_seen]])
    v = v[np.isfinite(v)]
    if not len(v):
        return None
    lo, hi = colour_scale(amap)
    if v.min() >= lo and v.max() <= hi:
        return None
    return (f"colours clipped to the 1st–99th percentile, {lo:.2f}–{hi:.2f} mm (values "
            f"{v.min():.2f}–{v.max():.2f} mm)")


def _extend(amap) -> str:
    """The colour bar's arrows: which ends of :func:`colour_scale` clip values."""
    v = np.concatenate([amap.sigma_open_mm[amap.mask],
                        amap.sigma_closed_mm[amap.marker_seen]])
    v = v[np.isfinite(v)]
    lo, hi = colour_scale(amap)
    below, above = bool(len(v) and v.min() < lo), bool(len(v) and v.max() > hi)
    return {(True, True): "both", (True, False): "min", (False, True): "max"}.get(
        (below, above), "neither")


def colours(values_mm: np.ndarray, scale: tuple[float, float]) -> np.ndarray:
    """RGB (N, 3) uint8 of 1σ values (mm) on ``scale`` (clipped at its ends)."""
    import matplotlib

    lo, hi = scale
    c = matplotlib.colormaps[CMAP](np.clip((np.asarray(values_mm) - lo) / (hi - lo), 0, 1))
    return (255 * c[:, :3]).astype(np.uint8)


def footprint(camera, T_base_cam_i: np.ndarray, z: float, n: int = 40) -> np.ndarray:
    """Where the border of ``camera``'s image meets the plane at height ``z`` (base frame):
    (M, 2) x, y (m), NaN rows where a border ray does not reach the plane.

    ``T_base_cam_i`` (4, 4) is that camera's pose in the base frame."""
    w, h = camera.image_size
    s = np.linspace(0, 1, n)
    uv = np.concatenate([np.column_stack([s * w, 0 * s]), np.column_stack([w + 0 * s, s * h]),
                         np.column_stack([(1 - s) * w, h + 0 * s]),
                         np.column_stack([0 * s, (1 - s) * h])])
    d = camera.rays(uv) @ T_base_cam_i[:3, :3].T
    c = T_base_cam_i[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        k = (z - c[2]) / d[:, 2]
    xy = c[:2] + k[:, None] * d[:, :2]
    xy[~(k > 0)] = np.nan
    return xy


def camera_poses(rig, T_base_cam) -> dict:
    """``{"left": T_base_left, "right": T_base_right}`` (4, 4)."""
    from calibration.poses import stereo_right_pose

    return {"left": np.asarray(T_base_cam, float),
            "right": stereo_right_pose(T_base_cam, rig.R, rig.T)}


def plot_map(amap, rig, T_base_cam, tolerance_mm: float | None = None) -> bytes:
    """The map as a PNG: per plane a row of two heat maps (open loop, closed loop) of the
    predicted 1σ with one colour bar in mm, the cameras' footprints on the plane, where the
    arm reaches (dashed), the robot base, and with ``tolerance_mm`` the contour where the
    1σ equals it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scale = colour_scale(amap)
    poses = camera_poses(rig, T_base_cam)
    nz = len(amap.z)
    fig, axes = plt.subplots(nz, 2, figsize=(11, 4.8 * nz), squeeze=False,
                             constrained_layout=True)
    extent = (amap.x[0], amap.x[-1], amap.y[0], amap.y[-1])
    mesh = None
    for k, z in enumerate(amap.z):
        for col, (name, sig) in enumerate((("open loop", amap.sigma_open_mm[k]),
                                           ("closed loop", amap.sigma_closed_mm[k]))):
            ax = axes[k, col]
            mesh = ax.pcolormesh(amap.x, amap.y, np.ma.masked_invalid(sig), cmap=CMAP,
                                 vmin=scale[0], vmax=scale[1], shading="nearest")
            if amap.reachable[k].any() and not amap.reachable[k].all():
                ax.contour(amap.x, amap.y, amap.reachable[k].astype(float), [0.5],
                           colors="0.4", linestyles="--", linewidths=1)
            if tolerance_mm is not None and np.isfinite(sig).sum() > 3:
                cs = ax.contour(amap.x, amap.y, np.nan_to_num(sig, nan=np.inf),
                                [tolerance_mm], colors="red", linewidths=1.5)
                ax.clabel(cs, fmt=f"{tolerance_mm:g} mm", fontsize=8)
            for cam, colour in (("left", "#ff8c00"), ("right", "#2878ff")):  # the recordings'
                xy = footprint(getattr(rig, cam), poses[cam], z)
                ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.2, label=f"{cam} camera sees")
            ax.plot(0, 0, marker="P", color="k", ms=9, ls="", label="robot base")
            ax.set(xlim=extent[:2], ylim=extent[2:], aspect="equal", xlabel="x (m, base)",
                   ylabel="y (m, base)",
                   title=f"{name}, z = {z:.3f} m: {np.isfinite(sig).sum()} points")
            ax.legend(loc="lower left", fontsize=7)
    cb = fig.colorbar(mesh, ax=axes, shrink=0.8, extend=_extend(amap))
    clipped = clipping_text(amap)
    cb.set_label("predicted 1σ of the tool tip, √tr Σ (mm)"
                 + ("" if clipped is None else "\n" + clipped.replace(" (values", "\n(values")))
    fig.suptitle(f"tool pointing down, corner noise {amap.params['pixel_sigma_px']:g} px, "
                 f"repeatability {amap.params['repeatability_rad']:g} rad; dashed: the arm's "
                 "reach", fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def accuracy_blueprint(amap=None):
    """Open- and closed-loop 3-D views side by side over the PNG and the legend text; the
    3-D views look at the points of ``amap`` that count (from the −y side, above)."""
    import rerun.blueprint as rrb

    P = amap.points[amap.mask] if amap is not None and amap.mask.any() else np.zeros((1, 3))
    centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
    size = max(float(np.ptp(P[:, :2], axis=0).max()), 0.5)
    eye = rrb.EyeControls3D(position=centre + size * np.array([0.4, -1.7, 1.4]),
                            look_target=centre, eye_up=[0, 0, 1])
    common = ["+ /rig/**", "+ /robot/**", "+ /robot_base/**", "+ /accuracy/legend/**"]
    views = [rrb.Spatial3DView(origin="/", name=f"predicted 1σ, {name} (mm)",
                               contents=[*common, f"+ /accuracy/{path}/**"], eye_controls=eye)
             for name, path in (("open loop", "open_loop"), ("closed loop", "closed_loop"))]
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(*views),
                     rrb.Horizontal(rrb.Spatial2DView(origin="/plot", name="map (PNG)"),
                                    rrb.TextDocumentView(origin="/legend", name="legend"),
                                    column_shares=[2, 1]),
                     row_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


def legend_text(amap, scale, tolerance_mm: float | None = None) -> str:
    """The legend (markdown): the colour scale, what the map assumed, what it found."""
    p = amap.params
    lines = ["# Predicted 1σ of the tool tip",
             f"Colour: **{CMAP}**, dark = **{scale[0]:.3f} mm** … yellow = **{scale[1]:.3f} "
             "mm** (√tr Σ, the RMS of the tip's error; the bar beside the map is labelled in "
             "mm).  Hover a point for its open- and closed-loop 1σ.", "",
             "| | points | min (mm) | median (mm) | max (mm) |", "|---|---|---|---|---|"]
    for name, sig in (("open loop", amap.sigma_open_mm), ("closed loop",
                                                          amap.sigma_closed_mm)):
        v = sig[np.isfinite(sig)]
        if len(v):
            lines.append(f"| {name} | {len(v)} | {v.min():.3f} | {np.median(v):.3f} | "
                         f"{v.max():.3f} |")
    if tolerance_mm is not None:
        v = amap.sigma_open_mm[amap.mask]
        lines.append(f"\nWithin {tolerance_mm:g} mm (open loop): {(v <= tolerance_mm).sum()} "
                     f"of {len(v)} points.")
    lines += ["", f"Grid: z = {', '.join(f'{z:.3f}' for z in amap.z)} m, spacing "
              f"{p['spacing_m']:g} m; {int(amap.reachable.sum())} points reachable with the "
              f"tool pointing down, {int(amap.mask.sum())} of them seen by both cameras.",
              f"Target sheets {p['facing']}; corner noise {p['pixel_sigma_px']:g} px; "
              f"repeatability {p['repeatability_rad']:g} rad per joint; tool "
              f"{np.round(p['tool'], 4).tolist()} m; tool marker "
              f"{np.round(p['tool_marker_offset_m'], 4).tolist()} m (tool frame)."]
    return "\n".join(lines)


def log_accuracy_map(rec, amap, rig, T_base_cam, robot, png: bytes,
                     tolerance_mm: float | None = None) -> None:
    """Everything of the module's docstring into ``rec`` (static; the legend text on rerun's
    ``log_time``)."""
    import rerun as rr

    from rig.viz.stages import frustum_depth

    scale = colour_scale(amap)
    radius = 0.35 * float(amap.params["spacing_m"])
    P = amap.points[amap.mask]
    so, sc = amap.sigma_open_mm[amap.mask], amap.sigma_closed_mm[amap.mask]
    labels = [f"open {a:.3f} mm, closed " + (f"{b:.3f} mm" if np.isfinite(b) else "(marker "
              "not seen)") for a, b in zip(so, sc, strict=True)]
    rec.log_points3d("accuracy/open_loop", P, colors=colours(so, scale), radii=radius,
                     labels=labels, show_labels=False)
    seen = np.isfinite(sc)
    rec.log_points3d("accuracy/closed_loop", P[seen], colors=colours(sc[seen], scale),
                     radii=radius, labels=[lab for lab, s in zip(labels, seen, strict=True)
                                           if s], show_labels=False)
    # the colour bar: a column of points beside the map's +x, −y corner, labelled in mm
    n = 24
    vals = np.linspace(scale[0], scale[1], n)
    lo = P.min(axis=0) if len(P) else np.zeros(3)
    bar = np.column_stack([np.full(n, P[:, 0].max() + 0.12 if len(P) else 0.12),
                           np.full(n, lo[1]), lo[2] + np.linspace(0, 0.8, n)])
    ticks = set(np.linspace(0, n - 1, 5).round().astype(int))
    rec.log_points3d("accuracy/legend", bar, colors=colours(vals, scale), radii=0.02,
                     labels=[f"{v:.2f} mm" if i in ticks else "" for i, v in enumerate(vals)],
                     show_labels=True)
    for cam, T in camera_poses(rig, T_base_cam).items():
        camera = getattr(rig, cam)
        rec.log_camera(cam, camera, T, image_plane_distance=frustum_depth(camera))
    rec.log_robot_urdf(robot)
    rec.log("robot_base", rr.TransformAxes3D(0.2), static=True)
    rec.log_points3d("robot_base/label", np.zeros((1, 3)), radii=0.01, labels=["robot base"],
                     show_labels=True)
    import cv2

    im = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    rec.log("plot", rr.Image(im, color_model="BGR"), static=True)
    rec.log("legend", rr.TextDocument(legend_text(amap, scale, tolerance_mm),
                                      media_type=rr.MediaType.MARKDOWN), static=True)
