"""``rig synth``: write a synthetic recorded stereo sequence with its ground truth."""

from __future__ import annotations

from pathlib import Path

from rig.cli import numbers
from rig.cli.options import check_at_least, check_out_dir
from rig.errors import CliError


def add_parser(sub) -> None:
    """The ``rig synth`` command's options."""
    s = sub.add_parser("synth", help="write a synthetic recorded stereo sequence",
                       description="Render a board moved through a synthetic stereo rig "
                       "(the paper's §4.1 camera, without skew, on the left) and write it "
                       "with its ground truth.")
    s.add_argument("--out", required=True, metavar="DIR", help="output folder")
    s.add_argument("--frames", type=numbers.count, default=30,
                   help="stereo frames (smooth: left frames) to render (default 30)")
    s.add_argument("--format", choices=["png", "mp4", "avi", "bag1", "bag2"], default="png",
                   help="bag1/bag2 (with --motion smooth): a ROS 1 / ROS 2 bag, raw left and "
                   "JPEG right topics, and the same frames as PNG folders (default png)")
    s.add_argument("--side-by-side", action="store_true",
                   help="one video, the left view in its left half")
    s.add_argument("--board", default="chessboard:9x6:0.035",
                   help="chessboard:COLSxROWS:SQUARE (inner corners; square in m) | "
                   "charuco:… | zhang:… | board.toml (default chessboard:9x6:0.035)")
    s.add_argument("--noise", type=numbers.noise_level, default=1.0,
                   help="image noise (grey levels of 0–255, 1σ; default 1)")
    s.add_argument("--blur", type=numbers.noise_level, default=0.0,
                   help="Gaussian blur sigma (px; default 0: none)")
    s.add_argument("--seed", type=numbers.seed_int, default=0, help="random seed (default 0)")
    s.add_argument("--motion", choices=["random", "smooth"], default="random",
                   help="random poses (paired frames) or a smooth board path in time seen by "
                   "two free-running cameras (stamps in data.csv / the videos; default random)")
    s.add_argument("--fps", type=numbers.frame_rate,
                   help="frame rate (Hz; default 10; smooth: of the left camera, default 30)")
    s.add_argument("--fps-right", type=numbers.frame_rate,
                   help="smooth: the right camera's frame rate (Hz; default --fps)")
    s.add_argument("--offset", type=numbers.seconds, default=0.0, metavar="SECONDS",
                   help="smooth: right = left + SECONDS (s, the right clock runs ahead; "
                   "default 0)")
    s.add_argument("--exposure", type=numbers.exposure, default=0.0, metavar="SECONDS",
                   help="smooth: exposure time, motion blur from averaged sub-frame renders "
                   "(s; default 0: none)")
    s.add_argument("--line-delay", type=numbers.line_delay_us, default=0.0, metavar="US",
                   help="smooth: a rolling shutter in both cameras, row v of a frame exposed "
                   "US·v µs after its stamp (µs per row; default 0: a global shutter)")
    s.add_argument("--drop-right", type=numbers.frame_index, action="append", metavar="K",
                   help="bags: leave right frame K (0-based) out (repeatable; default none)")
    s.add_argument("--late-right", type=numbers.frame_index, action="append", metavar="K",
                   help="bags: right frame K (0-based) arrives three frames late "
                   "(repeatable; default none)")
    s.add_argument("--speed", type=numbers.loss_scale, default=10.0,
                   help="smooth: mean board speed in the left image (px per frame; "
                   "default 10)")
    s.add_argument("--force", action="store_true", help="write into a non-empty folder")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_synth)


def cmd_synth(args) -> int:
    from rig.synth.render import make_stereo_sequence

    out = Path(args.out)
    check_at_least(args, frames=1, noise=0.0, blur=0.0)
    if args.side_by_side and args.format == "png" and args.motion != "smooth":
        raise CliError("--side-by-side writes one video: add --format mp4 or --format avi")
    check_out_dir(out, args.force)
    free = (args.offset, args.fps_right, args.exposure, args.line_delay) != (0.0, None, 0.0, 0.0) \
        or args.format.startswith("bag") or args.drop_right or args.late_right
    if free and args.motion != "smooth":
        raise CliError("--offset, --fps-right, --exposure, --line-delay, --format bag1|bag2 and "
                       "--drop-right/--late-right need --motion smooth (a board path in "
                       "time); random poses have no time between frames")
    if args.motion == "smooth":
        if args.frames < 2:  # a path in time needs two instants
            raise CliError(f"--frames {args.frames}: --motion smooth needs at least 2 frames")
        return _synth_free_running(args, out)
    gt = make_stereo_sequence(out, n_frames=args.frames, seed=args.seed, fmt=args.format,
                              noise=args.noise, blur=args.blur, board=args.board,
                              side_by_side=args.side_by_side, fps=args.fps or 10.0,
                              progress=not args.quiet)
    print(f"wrote {args.frames} stereo frames ({args.format}) of {gt['board']} and "
          f"ground_truth.json to {out}")
    return 0


def _synth_free_running(args, out: Path) -> int:
    from rig.synth.motion import make_free_running_sequence

    if args.side_by_side:
        raise CliError("--motion smooth writes one stream per camera (each at its own rate); "
                       "drop --side-by-side")
    fps = args.fps or 30.0
    gt = make_free_running_sequence(out, n_frames=args.frames, fps=fps,
                                    fps_right=args.fps_right, offset=args.offset,
                                    exposure=args.exposure, speed_px=args.speed,
                                    fmt=args.format, noise=args.noise, board=args.board,
                                    seed=args.seed, progress=not args.quiet,
                                    drop_right=args.drop_right or (),
                                    late_right=args.late_right or (),
                                    line_delay=1e-6 * args.line_delay)
    s = gt["sync"]
    print(f"wrote {len(gt['frames']['left'])} left ({s['fps_left']:g} fps) and "
          f"{len(gt['frames']['right'])} right ({s['fps_right']:g} fps) frames ({args.format}) "
          f"of {gt['board']}, right = left + {s['offset_s']:+g} s, and ground_truth.json to "
          f"{out}" + (f", line delay {args.line_delay:g} µs/row" if args.line_delay else "")
          + (f" (bag {gt['files']['bag']}: topics {' '.join(gt['files']['topics'])})"
                      if "bag" in gt["files"] else ""))
    return 0
