"""``rig calibrate``: calibrate a stereo rig from two recorded sequences (or a bag); with
``--images``, one camera (:mod:`rig.cli.calibrate_camera`).
"""

from __future__ import annotations

import sys
from pathlib import Path

from calibration.camera import LENSES
from rig.cli import numbers
from rig.cli.calibrate_camera import (
    cmd_calibrate_camera,
    log_maps,
    map_paths,
    started_uncertainty_maps,
)
from rig.cli.options import (
    add_lens_options,
    add_loss_options,
    add_view_options,
    check_recording_path,
    lens_option,
    loss_options,
)
from rig.cli.report_options import add_report_options, left_out, report_folder, write_report
from rig.errors import CliError


def add_parser(sub) -> None:
    """The ``rig calibrate`` command's options."""
    k = sub.add_parser("calibrate", help="calibrate a stereo rig (or, with --images, one "
                       "camera) from recorded sequences",
                       description="Detect the board in every frame pair, select diverse "
                       "views, calibrate each camera with the two-stage method and refine the "
                       "rig jointly.")
    k.add_argument("--images", metavar="GLOB|FOLDER|VIDEO",
                   help="calibrate one camera from these images instead of a rig (--out "
                   "camera.yaml (default) / camera.json, --camera-info DIR: DIR/camera.yaml)")
    k.add_argument("--left", help="left image folder/glob or video (or --bag)")
    k.add_argument("--right", help="right image folder/glob or video (omit with --side-by-side)")
    k.add_argument("--side-by-side", action="store_true",
                   help="--left is one video with the left view in its left half")
    k.add_argument("--board", required=True,
                   help="chessboard:COLSxROWS:SQUARE (inner corners; square in m) | charuco:… "
                   "| zhang:… | board.toml")
    k.add_argument("--out", action="append",
                   help="rig file(s): .yaml/.xml (OpenCV) or .json (everything); repeatable "
                   "(default rig.yaml)")
    k.add_argument("--camera-info", metavar="DIR",
                   help="also write ROS camera_info left.yaml/right.yaml in DIR (default: "
                   "none)")
    k.add_argument("--model", choices=["mao2004", "zhang2000"], default="mao2004",
                   help="initialisation: the two-stage method (default mao2004) or Zhang's")
    add_lens_options(k, LENSES)
    add_view_options(k)
    k.add_argument("--bag", help="a ROS 1 .bag or ROS 2 bag (folder, .db3 or .mcap) instead "
                   "of --left/--right")
    k.add_argument("--topics", nargs=2, metavar=("LEFT", "RIGHT"),
                   help="with --bag: the two image topics (Image or CompressedImage)")
    k.add_argument("--sync", metavar="auto|none|stamps|frames:N|seconds:S",
                   help="default: frame i with frame i, by stamp when both inputs' stamps "
                   "show a dropped frame; none: frame i with frame i always; auto: estimate "
                   "the time offset of free-running cameras from the board's motion; "
                   "frames:N / seconds:S: a known offset (right = left + offset); stamps: "
                   "nearest common stamp")
    k.add_argument("--sync-tolerance", type=numbers.duration, metavar="SECONDS",
                   help="--sync stamps: largest stamp difference (s; default half a frame)")
    k.add_argument("--prescreen", type=numbers.integer_or("auto", "all"), nargs="?", const=640,
                   default="auto", metavar="PAIRS|all",
                   help="detect only about PAIRS sampled pairs (640 when given alone) and skip "
                   "those where nothing moved (by index; with --bag or stamps: about PAIRS of "
                   "the stamp pairs; with --sync auto, frames:N or seconds:S: about 2×PAIRS "
                   "frames, in windows where the pairs are made); all: detect every pair "
                   "(default auto: above 2560 pairs, said in the summary)")
    k.add_argument("--fps", type=numbers.frame_rate,
                   help="frame rate of image folders without stamps, for --sync and "
                   "--rolling-shutter (Hz; "
                   "default 30, assumed and said so)")
    k.add_argument("--fps-right", type=numbers.frame_rate,
                   help="the right one's, if different (Hz; default --fps)")
    add_loss_options(k)
    k.add_argument("--rolling-shutter", action="store_true",
                   help="also estimate each camera's rolling shutter line delay (µs/row, "
                   "with its 1σ) from the board's motion in a video (or stamped frames; a rig: "
                   "pairs by index, every pair detected) (default off: a global shutter)")
    k.add_argument("--no-cache", action="store_true",
                   help="neither read nor write detections_cache.json (detect every pair)")
    k.add_argument("--recording", help="write a rerun recording (.rrd) of the calibration "
                   "(default: none)")
    k.add_argument("--spawn", action="store_true",
                   help="also open a rerun viewer on the recording")
    k.add_argument("--rectification", choices=["auto", "pinhole", "latlon"], default="auto",
                   help="rectified view of the rig files (default auto: pinhole up to 120°, "
                   "lat-long beyond; the .yaml always holds a pinhole)")
    k.add_argument("--rectify-fov", type=numbers.finite_float(0, 360, True, "°"), metavar="DEG",
                   help="rectified horizontal field of view, degrees (default: what both "
                   "lenses fill, at most 120° for a pinhole)")
    k.add_argument("--rectify-size", type=numbers.image_size, metavar="WxH",
                   help="rectified image size, px (default: from the field of view at the "
                   "original focal length)")
    k.add_argument("--no-uncertainty-map", action="store_true",
                   help="do not write uncertainty.png and uncertainty.json (the projection 1σ "
                   "map, as rig uncertainty) beside the first --out, nor log it in the "
                   "recording")
    k.add_argument("--no-halves", action="store_true",
                   help="skip the cross-validation: the even and the odd views solved apart "
                   "and compared (worst z, projection difference; doubles the solve time)")
    k.add_argument("--quiet", action="store_true", help="no progress bars")
    add_report_options(k)
    k.set_defaults(func=cmd_calibrate)


def cmd_calibrate(args) -> int:
    from rig.io.atomic import OutputSet
    from rig.pipeline import calibrate_rig
    from rig.rig_outputs import rig_output_paths, write_rig_outputs
    from rig.stereo.rectify import RectificationChoice

    args.lens = lens_option(args)
    if args.images is not None:
        return cmd_calibrate_camera(args)
    outs = args.out or ["rig.yaml"]
    # Every output checked before the detection pass, not after it.
    maps = map_paths(outs, args, rig_output_paths(outs, args.camera_info))
    check_recording_path(args.recording)
    report = report_folder(args, outs[0])
    cache_dir = Path(outs[0]).resolve().parent
    if (args.bag is None) == (args.left is None):
        raise CliError("give --left (and --right or --side-by-side), or --bag FILE --topics "
                       "LEFT RIGHT")
    if args.bag is not None and not args.topics:
        from rig.io.bags import image_topics

        found = ", ".join(f"{t} ({kind}, {n} messages)" for t, kind, n in image_topics(args.bag))
        raise CliError("--bag needs --topics LEFT RIGHT (the two cameras' image topics); "
                       f"{args.bag} has: {found or 'no image topic'}")
    fps = (args.fps, args.fps_right or args.fps) if (args.fps or args.fps_right) else None
    rectification = RectificationChoice(args.rectification, args.rectify_fov, args.rectify_size)
    rc = calibrate_rig(args.left, args.right, args.board, side_by_side=args.side_by_side,
                       model=args.model, max_views=args.max_views, out_dir=cache_dir,
                       progress=not args.quiet, **loss_options(args), sync=args.sync, fps=fps,
                       sync_tolerance=args.sync_tolerance, bag=args.bag, topics=args.topics,
                       cache=not args.no_cache, lens=args.lens,
                       prescreen=_prescreen(args.prescreen), rectification=rectification,
                       halves=not args.no_halves, left_out=left_out(args),
                       views=args.views, rolling_shutter=args.rolling_shutter)
    print(rc.summary())
    for w in rc.warnings:
        print(f"rig calibrate: warning: {w}", file=sys.stderr)
    # One set: the recording and every rig file are replaced together, or none is.
    with OutputSet() as output_set:
        unc_maps = started_uncertainty_maps(  # in a child, beside the report (rig.beside)
            rc.stereo, [v.object_points for v in rc.detections.views], maps, outs[0],
            output_set)
        try:
            write_rig_outputs(rc.rig, outs, camera_info_dir=args.camera_info,
                              output_set=output_set)
            write_report(rc, report, output_set)
        finally:  # its files are written (or it failed) before the set is committed or not
            unc = unc_maps()
        if args.recording:
            from rig.viz.recording import Recording
            from rig.viz.stages import default_layout, log_rig_calibration

            with Recording(output_set.path(args.recording, make_parents=True),
                           spawn=args.spawn, blueprint=default_layout(
                               robot=False, uncertainty_maps=tuple(m["camera"] for m in unc))
                           ) as rec:
                log_rig_calibration(rec, rc)
                log_maps(rec, unc)
        written = output_set.destinations
    for p in written:
        print(f"wrote {p}")
    return 0


def _prescreen(budget):
    """The --prescreen option as pre-screening settings, or ``"auto"`` / ``"all"``
    (:func:`rig.pipeline.calibrate_rig`)."""
    if budget in ("auto", "all"):
        return budget
    from rig.detection.prescreen import Prescreen

    if budget < 1:
        raise CliError(f"--prescreen {budget}: give the number of pairs to detect (≥ 1), "
                       "e.g. --prescreen 640")
    return Prescreen(budget=budget)
