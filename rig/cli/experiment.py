"""``rig experiment paper-sim``: the paper's §4.1 simulation (Figures 2 and 3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rig.cli import numbers
from rig.cli.options import check_at_least
from rig.errors import CliError


def add_parser(sub) -> None:
    """The ``rig experiment`` command's options."""
    e = sub.add_parser("experiment", help="rerun the paper's simulation (Figures 2 and 3)")
    e.add_argument("name", choices=["paper-sim"],
                   help="the experiment: paper-sim, the paper's §4.1 simulation")
    e.add_argument("--trials", type=numbers.count, default=100,
                   help="calibrations per setting of each sweep (default 100)")
    e.add_argument("--min-images", type=numbers.count, default=2,
                   help="fewest images of the image-count sweep (Fig. 2; default 2)")
    e.add_argument("--max-images", type=numbers.count, default=20,
                   help="most images of the image-count sweep (default 20)")
    e.add_argument("--step", type=numbers.count, default=2,
                   help="image-count step of that sweep (default 2)")
    e.add_argument("--max-noise", type=numbers.noise_level, default=2.0,
                   help="largest corner noise of the noise sweep (Fig. 3; px, 1σ; default 2)")
    e.add_argument("--noise-step", type=numbers.sigma, default=0.25,
                   help="noise step of that sweep, from 0 (px; default 0.25)")
    e.add_argument("--noise-images", type=numbers.count, default=10,
                   help="number of images of the noise sweep (Fig. 3; default 10)")
    e.add_argument("--images-noise", type=numbers.noise_level, default=0.5,
                   help="corner noise of the image-count sweep (Fig. 2; px, 1σ; default 0.5)")
    e.add_argument("--seed", type=numbers.seed_int, default=0, help="random seed (default 0)")
    e.add_argument("--out", default="paper_sim", metavar="DIR",
                   help="folder of the CSV and the figures (default paper_sim)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_experiment)


def cmd_experiment(args) -> int:
    from rig.io.atomic import check_output_dir
    from rig.synth.paper_sim import run_paper_sim

    if args.name != "paper-sim":
        raise CliError(f"unknown experiment {args.name!r}; available: paper-sim")
    check_at_least(args, trials=1, min_images=2, step=1, max_noise=0.0, noise_images=2,
                    images_noise=0.0)
    if not args.noise_step > 0:
        raise CliError(f"--noise-step must be > 0, got {args.noise_step}")
    if args.max_images < args.min_images:
        raise CliError(f"--max-images {args.max_images} is below --min-images "
                       f"{args.min_images}")
    check_output_dir(args.out, "--out")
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
