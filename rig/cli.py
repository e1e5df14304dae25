"""The ``rig`` command line.

Subcommands
-----------
rig calibrate-points FILE   calibrate one camera from a correspondence file
rig experiment paper-sim    the paper's §4.1 simulation (Figures 2 and 3)
rig synth                   write a synthetic recorded stereo sequence with ground truth
rig calibrate               calibrate a stereo rig from two recorded sequences
rig triangulate             3D points (with uncertainty) from a calibrated rig
rig guide                   drive the (simulated) Puma560 over CAN to a target
rig demo                    the whole mission on the embedded synthetic rig
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


class CliError(Exception):
    """An error the command line reports in one line and exits 2 for."""


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None


def _views(text: str, n: int) -> list[int]:
    """'1-3' or '1,2,5' (1-based, as in the paper's tables) to 0-based indices."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = (int(v) for v in part.split("-"))
            out.extend(range(a, b + 1))
        else:
            out.append(int(part))
    bad = [v for v in out if not 1 <= v <= n]
    if bad:
        raise CliError(f"--views {text}: views are numbered 1..{n}, got {bad}")
    return [v - 1 for v in out]


# ----------------------------------------------------------------------------------------


def cmd_calibrate_points(args) -> int:
    from calibration import calibrate_camera

    from .atomic import atomic_write_text
    from .correspondences import read_correspondences

    c = read_correspondences(args.file, image_size=args.image_size)
    idx = _views(args.views, len(c.image_points)) if args.views else range(len(c.image_points))
    obj = [c.object_points[i] for i in idx]
    img = [c.image_points[i] for i in idx]
    models = ["mao2004", "zhang2000"] if args.model == "both" else [args.model]
    results = {}
    for m in models:
        res = calibrate_camera(obj, img, c.image_size, model=m, loss=args.loss,
                               f_scale=args.f_scale, method=args.method)
        results[m] = res
        print(f"== {c.source}: views {[i + 1 for i in idx]}, image {c.image_size[0]}×"
              f"{c.image_size[1]}")
        print(res.summary())
        print()
    if args.out:
        doc = {m: r.to_dict() for m, r in results.items()}
        doc["source"] = c.source
        doc["views"] = [c.names[i] for i in idx]
        atomic_write_text(args.out, json.dumps(doc, indent=2))
        print(f"wrote {args.out}")
    return 0


def cmd_experiment(args) -> int:
    from .experiments import run_paper_sim

    if args.name != "paper-sim":
        raise CliError(f"unknown experiment {args.name!r}; available: paper-sim")
    n_images = list(range(args.min_images, args.max_images + 1, args.step))
    noises = [float(v) for v in np.round(np.arange(0.0, args.max_noise + 1e-9,
                                                   args.noise_step), 6)]
    rows, summary = run_paper_sim(Path(args.out), trials=args.trials, n_images=n_images,
                                  noises=noises, noise_at_images=args.noise_images,
                                  images_at_noise=args.images_noise, seed=args.seed,
                                  progress=not args.quiet)
    print(f"wrote {args.out}/paper_sim.csv, fig2_images.png, fig3_noise.png "
          f"({len(rows)} calibrations)")
    print(f"{'method':<10} {'failures':>8} {'median stage-1 |fx err| (px)':>30} "
          f"{'median stage-2 iterations':>26}")
    for m, s in summary.items():
        init = "—" if s["median_init_fx_error"] is None else f"{s['median_init_fx_error']:.3f}"
        it = "—" if s["median_iterations"] is None else f"{s['median_iterations']:.0f}"
        print(f"{m:<10} {s['failures']:>8} {init:>30} {it:>26}")
    return 0


def _not_yet(name: str):
    def run(args) -> int:
        print(f"rig {name}: not yet — this part of the mission is still being built "
              "(see the open issues).")
        return 3
    return run


# ----------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rig", description="Stereo-rig calibration (Mao, Zou & Zhu 2004 two-stage method), "
        "triangulation and Puma560 guidance over CAN, visualized in rerun.")
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("calibrate-points", help="calibrate one camera from correspondences",
                       description="Calibrate one camera from a correspondence file: the "
                       "project's JSON, or Zhang's Model.txt + dataN.txt folder.")
    c.add_argument("file", help="correspondence .json, or a folder / Model.txt in Zhang's layout")
    c.add_argument("--model", choices=["mao2004", "zhang2000", "both"], default="mao2004")
    c.add_argument("--views", help="1-based subset, e.g. 1-3 or 1,2,5 (default all)")
    c.add_argument("--image-size", type=_size, help="WIDTHxHEIGHT when the file lacks it")
    c.add_argument("--loss", default="linear",
                   choices=["linear", "huber", "soft_l1", "cauchy", "arctan"])
    c.add_argument("--f-scale", type=float, default=1.0, help="robust loss scale (px)")
    c.add_argument("--method", choices=["auto", "trf", "schur"], default="auto",
                   help="stage-2 solver (default auto: the Schur trust region)")
    c.add_argument("--out", help="write the result as JSON")
    c.set_defaults(func=cmd_calibrate_points)

    e = sub.add_parser("experiment", help="rerun the paper's simulation (Figures 2 and 3)")
    e.add_argument("name", choices=["paper-sim"])
    e.add_argument("--trials", type=int, default=100)
    e.add_argument("--min-images", type=int, default=2)
    e.add_argument("--max-images", type=int, default=20)
    e.add_argument("--step", type=int, default=2)
    e.add_argument("--max-noise", type=float, default=2.0)
    e.add_argument("--noise-step", type=float, default=0.25)
    e.add_argument("--noise-images", type=int, default=10,
                   help="number of images of the noise sweep (Fig. 3)")
    e.add_argument("--images-noise", type=float, default=0.5,
                   help="noise (px) of the image-count sweep (Fig. 2)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", default="paper_sim")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=cmd_experiment)

    for name, helptext in (("synth", "write a synthetic stereo sequence"),
                           ("calibrate", "calibrate a stereo rig from recorded sequences"),
                           ("triangulate", "triangulate points with a calibrated rig"),
                           ("guide", "guide the simulated Puma560 to a target over CAN"),
                           ("demo", "the whole mission on the embedded synthetic rig")):
        s = sub.add_parser(name, help=helptext)
        s.set_defaults(func=_not_yet(name))
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (CliError, ValueError, OSError) as exc:
        # CalibrationError, file errors and the like are ValueError/OSError subclasses with
        # messages that name the file, view or parameter.
        print(f"rig {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
