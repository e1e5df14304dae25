"""``rig accuracy``: the map of the predicted tool-tip 1σ over the workspace
(:mod:`rig.mission.accuracy_map`).
"""

from __future__ import annotations

import numpy as np

from rig.cli import numbers
from rig.errors import CliError


def add_parser(sub) -> None:
    """The ``rig accuracy`` command's options."""
    a = sub.add_parser("accuracy", help="map the predicted tool-tip 1σ over the workspace",
                       description="Evaluate the predicted 1σ of the tool tip (open and "
                       "closed loop) on a grid of the table that the arm reaches with the "
                       "tool pointing down and both cameras see; writes the map (.npz), a "
                       "PNG of heat maps and optionally a rerun recording.")
    a.add_argument("--rig", required=True, help="rig file (.yaml/.xml/.json)")
    a.add_argument("--registration", required=True,
                   help="registration.json of this rig (rig demo writes it)")
    a.add_argument("--out", default="accuracy_map.npz",
                   help="the map (.npz; default accuracy_map.npz)")
    a.add_argument("--plot", help="the PNG (default: --out with .png)")
    a.add_argument("--recording", help="write a rerun recording (.rrd; default: none)")
    a.add_argument("--spawn", action="store_true",
                   help="also open a rerun viewer on the recording")
    a.add_argument("--z", nargs="+", type=numbers.metres, metavar="Z",
                   help="heights of the grid's planes (m, base frame; default: the table)")
    a.add_argument("--x", nargs=2, type=numbers.metres, default=[-1.0, 1.0], metavar=("LO", "HI"),
                   help="the grid's extent along the base's X (m; default -1 1)")
    a.add_argument("--y", nargs=2, type=numbers.metres, default=[-1.0, 1.0], metavar=("LO", "HI"),
                   help="the grid's extent along the base's Y (m; default -1 1)")
    a.add_argument("--spacing", type=numbers.step_metres, default=0.02,
                   help="grid spacing (m; default 0.02)")
    a.add_argument("--facing", choices=["up", "rig"], default="up",
                   help="target sheets face up (parts on the table) or turned to the rig "
                   "(default up)")
    a.add_argument("--pixel-sigma", type=numbers.sigma, default=0.06,
                   help="corner noise assumed (px, 1σ per coordinate; default 0.06, a "
                        "printed sheet seen by a real camera; the demo's rendered targets "
                        "pool ~0.014 from their residuals: report.json's pixel_sigma_open)")
    a.add_argument("--repeatability", type=numbers.radians, default=2e-5,
                   help="the arm's joint repeatability (rad, 1σ per joint; default 2e-5)")
    a.add_argument("--tool", nargs=3, type=numbers.metres, default=[0.0, 0.0, 0.1],
                   metavar=("X", "Y", "Z"),
                   help="tool tip on the flange (m; default 0 0 0.1)")
    a.add_argument("--tool-marker", nargs=3, type=numbers.metres, default=[0.16, 0.0, 0.02],
                   metavar=("X", "Y", "Z"), help="closed loop's tool marker (m, tool frame; "
                   "default 0.16 0 0.02)")
    a.add_argument("--table-height", type=numbers.metres, default=0.05,
                   help="goals below are forbidden (m, base frame; "
                   "default 0.05)")
    a.add_argument("--tolerance", type=numbers.mm, help="draw and count where the 1σ ≤ this (mm; "
                   "default: none)")
    a.set_defaults(func=cmd_accuracy)


def _checked_options(args) -> None:
    for name, ok, what in (("--spacing", args.spacing > 0, "> 0 m"),
                           ("--pixel-sigma", args.pixel_sigma > 0, "> 0 px"),
                           ("--repeatability", args.repeatability >= 0, "≥ 0 rad"),
                           ("--tolerance", args.tolerance is None or args.tolerance > 0,
                            "> 0 mm")):
        if not ok:
            raise CliError(f"{name} must be {what}")
    values = [args.spacing, args.pixel_sigma, args.repeatability, *args.x, *args.y,
              *(args.z or []), *args.tool, *args.tool_marker, args.table_height]
    if not np.all(np.isfinite(values)):
        raise CliError("the grid, noise, tool and table options must be finite numbers")
    for name, (lo, hi) in (("--x", args.x), ("--y", args.y)):
        if not hi > lo:
            raise CliError(f"{name} {lo:g} {hi:g}: give the range as LO HI with LO < HI (m)")
        if (hi - lo) / args.spacing > 2000:
            raise CliError(f"{name} {lo:g} {hi:g} at --spacing {args.spacing:g} m has more "
                           "than 2000 points a side; take a larger spacing")


def cmd_accuracy(args) -> int:
    """``rig accuracy``: the map of the predicted 1σ (see :mod:`rig.mission.accuracy_map`); writes
    ``--out`` (.npz), ``--plot`` (.png, default beside ``--out``) and ``--recording``."""
    from rig.io.atomic import (
        OutputSet,
        atomic_write_bytes,
        check_distinct_outputs,
        check_output_file,
    )
    from rig.mission.accuracy_map import registered_accuracy_map, save_map
    from rig.viz.accuracy_map import (
        accuracy_blueprint,
        clipping_text,
        log_accuracy_map,
        plot_map,
    )

    _checked_options(args)
    out = check_output_file(args.out, "--out", (".npz",))
    plot = check_output_file(args.plot or out.with_suffix(".png"), "--plot", (".png",))
    outputs = [out, plot]
    if args.recording:
        outputs.append(check_output_file(args.recording, "--recording", (".rrd",)))
    check_distinct_outputs(outputs, "by --out, --plot and --recording")
    z = args.z if args.z else [args.table_height]
    amap, rig, T, robot = registered_accuracy_map(
        args.rig, args.registration, tool=args.tool, table_height=args.table_height, x=args.x,
        y=args.y, z=z, spacing=args.spacing, pixel_sigma=args.pixel_sigma,
        repeatability=args.repeatability, tool_marker=args.tool_marker, facing=args.facing)
    if not amap.mask.any():
        raise CliError(f"no point of the grid (--x, --y, --z {' '.join(map(str, z))}) is both "
                       f"reachable by the arm and seen by both cameras of {args.rig}; widen "
                       "the grid or move its planes, or check that the registration belongs "
                       "to this rig")
    png = plot_map(amap, rig, T, args.tolerance)
    with OutputSet() as output_set:
        save_map(amap, output_set.path(out, make_parents=True))
        atomic_write_bytes(output_set.path(plot, make_parents=True), png)
        if args.recording:
            from rig.viz.recording import Recording

            with Recording(output_set.path(args.recording, make_parents=True),
                           spawn=args.spawn, blueprint=accuracy_blueprint(amap)) as rec:
                log_accuracy_map(rec, amap, rig, T, robot,
                                 png, args.tolerance)
    for name, sig in (("open loop", amap.sigma_open_mm), ("closed loop",
                                                          amap.sigma_closed_mm)):
        v = sig[np.isfinite(sig)]
        if len(v):
            print(f"{name}: predicted 1σ {v.min():.3f} … {np.median(v):.3f} (median) … "
                  f"{v.max():.3f} mm over {len(v)} points")
    print(f"{int(amap.mask.sum())} of {amap.mask.size} grid points are reachable and seen by "
          "both cameras")
    print("calibration error: counted from the rig's covariance" if amap.params.get(
        "calibration_covariance") else f"calibration error: not counted ({args.rig} carries no "
          "calibration covariance; the rig.json rig calibrate writes does)")
    print(closed_loop_text(amap))
    clipped = clipping_text(amap)
    if clipped:
        print(f"{plot}: {clipped}")
    if args.tolerance is not None:
        v = amap.sigma_open_mm[amap.mask]
        print(f"within {args.tolerance:g} mm (1σ, open loop): {(v <= args.tolerance).sum()} "
              "points")
    print("wrote " + ", ".join(str(p) for p in outputs))
    return 0


def closed_loop_text(amap) -> str:
    """What the closed loop's map assumes and where it helps, counted on this map."""
    both = amap.marker_seen & np.isfinite(amap.sigma_closed_mm) & np.isfinite(amap.sigma_open_mm)
    n = int(both.sum())
    better = int((amap.sigma_closed_mm[both] < amap.sigma_open_mm[both]).sum())
    return ("closed loop: the rig measures the gap from the tool marker (--tool-marker) to the "
            "target and the arm moves by it, so the registration's error at the target and "
            "the arm's absolute error are replaced by a second sheet's triangulation; it "
            "helps where the registration's error is the larger (the lower the corner noise, "
            f"the more): here at {better} of {n} points where both sheets are seen"
            + ("" if better else f"; at {amap.params['pixel_sigma_px']:g} px the open loop is "
               "the surer move everywhere"))
