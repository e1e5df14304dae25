"""``rig calibrate-points FILE``: calibrate one camera from a correspondence file."""

from __future__ import annotations

import json

from calibration.camera import LENSES
from rig.cli import numbers
from rig.cli.options import add_loss_options, loss_options, parse_views


def add_parser(sub) -> None:
    """The ``rig calibrate-points`` command's options."""
    c = sub.add_parser("calibrate-points", help="calibrate one camera from correspondences",
                       description="Calibrate one camera from a correspondence file: the "
                       "project's JSON, or Zhang's Model.txt + dataN.txt folder.")
    c.add_argument("file", help="correspondence .json, or a folder / Model.txt in Zhang's layout")
    c.add_argument("--model", choices=["mao2004", "zhang2000", "both"], default="mao2004",
                   help="initialisation: the two-stage method (default mao2004), Zhang's, "
                   "or both, one after the other")
    c.add_argument("--lens", choices=LENSES, default="k1k2p1p2",
                   help="distortion model (default the paper's k1k2p1p2; k1k2p1p2k3 and "
                   "rational as OpenCV, fisheye as cv2.fisheye)")
    c.add_argument("--views", help="1-based subset, e.g. 1-3 or 1,2,5 (default all)")
    c.add_argument("--image-size", type=numbers.image_size,
                   help="WIDTHxHEIGHT (px) when the file lacks it (default: the file's)")
    add_loss_options(c, default="huber, as rig calibrate")
    c.add_argument("--method", choices=["auto", "trf", "schur"], default="auto",
                   help="stage-2 solver (default auto: the Schur trust region)")
    c.add_argument("--out", help="write the result as JSON (default: print only)")
    c.set_defaults(func=cmd_calibrate_points)


def cmd_calibrate_points(args) -> int:
    from calibration import calibrate_camera
    from rig.io.atomic import atomic_write_text, check_output_file
    from rig.io.correspondences import read_correspondences
    from rig.rig_report import DEFAULT_F_SCALE, DEFAULT_LOSS, loss_meta

    opts = {"loss": DEFAULT_LOSS, "f_scale": DEFAULT_F_SCALE, **loss_options(args)}
    loss = loss_meta(opts["loss"], opts["f_scale"])
    if args.out:
        check_output_file(args.out, "--out", (".json",))
    c = read_correspondences(args.file, image_size=args.image_size)
    idx = parse_views(args.views, len(c.image_points)) if args.views else range(len(c.image_points))
    obj = [c.object_points[i] for i in idx]
    img = [c.image_points[i] for i in idx]
    models = ["mao2004", "zhang2000"] if args.model == "both" else [args.model]
    results = {}
    for m in models:
        res = calibrate_camera(obj, img, c.image_size, model=m, **opts,
                               method=args.method, lens=args.lens)
        results[m] = res
        print(f"== {c.source}: views {[i + 1 for i in idx]}, image {c.image_size[0]}×"
              f"{c.image_size[1]}")
        print(res.summary())
        print()
    print(loss["text"])
    if args.out:
        doc = {m: r.to_dict() for m, r in results.items()}
        doc["loss"] = loss
        doc["source"] = c.source
        doc["views"] = [c.names[i] for i in idx]
        atomic_write_text(args.out, json.dumps(doc, indent=2))
        print(f"wrote {args.out}")
    return 0
