"""``rig demo``: the whole mission on the embedded synthetic rig (:mod:`rig.demo`)."""

from __future__ import annotations

from rig.cli import numbers
from rig.errors import CliError


def add_parser(sub) -> None:
    """The ``rig demo`` command's options."""
    d = sub.add_parser("demo", help="the whole mission on the embedded synthetic rig",
                       description="Render recorded sequences of a synthetic stereo rig, "
                       "calibrate it with the two-stage method, register it to a simulated "
                       "Puma560, triangulate targets and drive the arm to them over CAN; "
                       "everything goes into DIR with a rerun recording demo.rrd.")
    d.add_argument("--out", default="demo_out", metavar="DIR",
                   help="output folder (default demo_out)")
    d.add_argument("--config", metavar="TOML",
                   help="scenario TOML (default configs/demo.toml)")
    d.add_argument("--frames", type=numbers.count,
                   help="calibration frames (default: the config's)")
    d.add_argument("--seed", type=numbers.seed_int, help="scenario seed (default: the config's)")
    d.add_argument("--force", action="store_true",
                   help="replace the files of the previous demo run in --out (its own only)")
    d.add_argument("--spawn", action="store_true", help="also open a rerun viewer")
    d.add_argument("--quiet", action="store_true",
                   help="no progress bars and no stage log, only the report")
    d.set_defaults(func=cmd_demo)


def cmd_demo(args) -> int:
    from rig.demo import report_text, run_demo
    from rig.errors import StageError
    from rig.io.atomic import check_output_dir

    check_output_dir(args.out, "--out")
    try:
        report = run_demo(args.out, config=args.config, frames=args.frames, force=args.force,
                          spawn=args.spawn, progress=not args.quiet, seed=args.seed,
                          log=(lambda *a: None) if args.quiet else print)
    except StageError as exc:
        raise CliError(f"{exc} (the files of the earlier stages are in {args.out})") from None
    except FileExistsError as exc:
        raise CliError(str(exc)) from None
    print(report_text(report))
    print(f"everything is in {args.out}/ — open {args.out}/demo.rrd with the rerun viewer "
          f"(rerun {args.out}/demo.rrd)")
    return 0
