"""``rig uncertainty`` and ``rig compare``: how far a calibration can be trusted, as maps
(:mod:`rig.quality.uncertainty`, :mod:`rig.quality.compare`)."""

from __future__ import annotations

from rig.cli import numbers


def add_parser(sub) -> None:
    """The ``rig uncertainty`` and ``rig compare`` commands' options."""
    u = sub.add_parser(
        "uncertainty", help="map the projection uncertainty (1σ, px) of a calibration",
        description="The 1σ (px, the major semi-axis of the 1σ ellipse) of the projection of "
        "a point fixed at distance D behind every pixel, through the calibration's full "
        "covariance (intrinsics and board poses, as mrcal), as a heat map with the views' "
        "boards drawn on it (.png) and as numbers (.json: centre_px, corner_px, median_px "
        "and the grid).")
    u.add_argument("calibration", metavar="CAL.json",
                   help="a camera.json or rig.json written by rig calibrate")
    u.add_argument("--distance", type=numbers.distance_or_infinity, metavar="M",
                   help="distance of the points from the camera (m, or inf; default: the "
                   "median distance of the calibration's boards)")
    u.add_argument("--camera", choices=["left", "right"],
                   help="of a rig, one camera only (default: both)")
    u.add_argument("--out", action="append", metavar="FILE",
                   help="uncertainty.png and/or uncertainty.json (repeatable; default "
                   "uncertainty.png)")
    u.set_defaults(func=cmd_uncertainty)
    c = sub.add_parser(
        "compare", help="the projection difference of two calibrations of one camera (px)",
        description="Unproject a grid of pixels through calibration A, fit the rotation (at "
        "infinity) or the rigid motion (at a distance) that best maps A's rays onto B's "
        "within the region both calibrations' views cover, and map |q_B − q_A| (mrcal's "
        "projection_diff): a heat map (.png) and median_px, max_px in the covered region "
        "with the ratio to the sum of the two predicted uncertainties (.json).")
    c.add_argument("a", metavar="A.json", help="the first camera.json or rig.json")
    c.add_argument("b", metavar="B.json", help="the second, of the same camera or rig")
    c.add_argument("--distance", type=numbers.distance_or_infinity, metavar="M",
                   help="distance of the points (m, or inf; default inf)")
    c.add_argument("--out", action="append", metavar="FILE",
                   help="diff.png and/or diff.json (repeatable; default diff.png)")
    c.set_defaults(func=cmd_compare)


def cmd_uncertainty(args) -> int:
    from rig.quality.uncertainty import run_uncertainty, summary_lines

    outs = args.out or ["uncertainty.png"]
    doc = run_uncertainty(args.calibration, distance=args.distance, out_paths=outs,
                          camera=args.camera)
    for line in summary_lines(doc):
        print(line)
    print("wrote " + ", ".join(outs))
    return 0


def cmd_compare(args) -> int:
    from rig.quality.compare import run_compare, summary_lines

    outs = args.out or ["diff.png"]
    doc = run_compare(args.a, args.b, out_paths=outs, distance=args.distance)
    for line in summary_lines(doc):
        print(line)
    print("wrote " + ", ".join(outs))
    return 0
