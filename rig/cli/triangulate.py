"""``rig triangulate``: 3-D points (with their uncertainty) from a calibrated rig."""

from __future__ import annotations

import sys

from rig.cli import numbers
from rig.cli.options import check_recording_path
from rig.errors import CliError

#: Shortest baseline a rig file may have for ``rig triangulate`` (a micrometre).
MIN_BASELINE_M = 1e-6
#: Default reprojection error (px) beyond which a point is warned about: a pair that is not
#: one point (a wrong match) shows tens of pixels; a calibrated rig's noise is well below 1.
MAX_ERROR_PX = 2.0


def add_parser(sub) -> None:
    """The ``rig triangulate`` command's options."""
    t = sub.add_parser("triangulate", help="3D points with uncertainty from a calibrated rig")
    t.add_argument("--rig", required=True, help="rig file (.yaml/.xml/.json)")
    t.add_argument("--points", help="CSV of u_left,v_left,u_right,v_right per line (px)")
    t.add_argument("--left-image", help="or: a left image with a board …")
    t.add_argument("--right-image", help="… and its right image")
    t.add_argument("--board", default="chessboard:9x6:0.025",
                   help="the board in the two images: chessboard:COLSxROWS:SQUARE (inner "
                   "corners; square in m) | charuco:… | zhang:… | board.toml (default "
                   "chessboard:9x6:0.025)")
    t.add_argument("--sigma", type=numbers.sigma, default=0.3,
                   help="pixel noise for the covariances (px, 1σ per coordinate; default "
                   "0.3)")
    t.add_argument("--max-error", type=numbers.sigma, default=MAX_ERROR_PX, metavar="PX",
                   help="warn about a point whose reprojection error in either image exceeds "
                   f"this (px; default {MAX_ERROR_PX:g})")
    t.add_argument("--strict", action="store_true",
                   help="exit 2 and write nothing when any point is warned about (behind a "
                   "camera, outside a lens's valid region, or beyond --max-error; default: "
                   "warn and go on)")
    t.add_argument("--out", help="write the CSV here instead of printing it (left camera "
                   "frame, m)")
    t.add_argument("--recording", help="write a rerun recording (.rrd; default: none)")
    t.add_argument("--spawn", action="store_true",
                   help="also open a rerun viewer on the recording")
    t.set_defaults(func=cmd_triangulate)


def cmd_triangulate(args) -> int:
    from rig.io.atomic import OutputSet, atomic_write_text, check_output_file
    from rig.io.rigfiles import load_rig

    if args.out:
        check_output_file(args.out, "--out")
    check_recording_path(args.recording)
    rig = load_rig(args.rig)
    if not rig.baseline >= MIN_BASELINE_M:
        # a rig calibrated from one sequence given twice: every point would come out at
        # the origin with σ = 0
        raise CliError(f"{args.rig}: the rig's baseline {rig.baseline:.3g} m cannot resolve "
                       "depth; calibrate it again from two cameras' recordings")
    if args.points:
        from rig.io.pairs import read_pixel_pairs

        pairs = read_pixel_pairs(args.points, image_sizes=(rig.left.image_size,
                                                           rig.right.image_size))
        uv_l, uv_r = pairs.uv_left, pairs.uv_right
        labels = [str(i) for i in range(len(uv_l))]
    elif args.left_image and args.right_image:
        import cv2

        from rig.targets import detect
        from rig.targets.boards import parse_board
        from rig.targets.pairs import shared_corners

        board = parse_board(args.board)
        ims = []
        for p in (args.left_image, args.right_image):
            im = cv2.imread(p, cv2.IMREAD_GRAYSCALE)
            if im is None:
                raise CliError(f"{p}: cannot read the image")
            ims.append(im)
        dl, dr = detect(ims[0], board), detect(ims[1], board)
        for d, p in ((dl, args.left_image), (dr, args.right_image)):
            if not d.found:
                raise CliError(f"{p}: no {board} found ({d.reason})")
        ids, uv_l, uv_r = shared_corners(dl, dr)
        labels = [f"corner{int(i)}" for i in ids]
    else:
        raise CliError("give --points pairs.csv, or --left-image, --right-image and --board")
    tri = rig.triangulate(uv_l, uv_r, pixel_sigma=args.sigma)
    warnings = point_warnings(tri, labels, args.max_error)
    for w in warnings:
        print(f"rig triangulate: warning: {w}", file=sys.stderr)
    if warnings and args.strict:
        raise CliError(f"{len(warnings)} of {len(labels)} points warned about (--strict); "
                       "nothing was written: check the pairs and the rig file")
    sig = tri.sigma_left
    lines = ["id,x,y,z,sigma_x,sigma_y,sigma_z,error_left_px,error_right_px,in_front"]
    for i, lab in enumerate(labels):
        x, y, z = tri.X_left[i]
        sx, sy, sz = sig[i]
        lines.append(f"{lab},{x:.6f},{y:.6f},{z:.6f},{sx:.6f},{sy:.6f},{sz:.6f},"
                     f"{tri.error_left[i]:.4f},{tri.error_right[i]:.4f},{int(tri.in_front[i])}")
    text = "\n".join(lines) + "\n"
    if not args.out:
        print(text, end="")
    # The CSV and the recording are replaced together, or (on a failure) neither.
    with OutputSet() as output_set:
        if args.out:
            atomic_write_text(output_set.path(args.out, make_parents=True), text)
        if args.recording:
            from rig.viz.layout import default_layout
            from rig.viz.recording import Recording
            from rig.viz.stages import log_triangulation

            images = None if args.points else ims
            layout = default_layout("log_time", cameras=images is not None,
                                    calibration=False, robot=False)
            with Recording(output_set.path(args.recording, make_parents=True),
                           spawn=args.spawn, blueprint=layout) as rec:
                log_triangulation(rec, rig, tri, labels, images=images,
                                  uv=None if images is None else (uv_l, uv_r))
    if args.out:
        print(f"wrote {len(labels)} points (left camera frame, metres; 1σ from --sigma "
              f"{args.sigma:g} px, an assumed corner noise) to {args.out}")
    if args.recording:
        print(f"wrote {args.recording}")
    return 0


def point_warnings(tri, labels, max_error: float) -> list[str]:
    """One line per point that is not a point in front of the rig: outside a lens's valid
    region (no ray), behind a camera, or reprojected beyond ``max_error`` px in either
    image (the two pixels are not one point: a wrong match, or another rig's file)."""
    out = []
    for i, lab in enumerate(labels):
        if not tri.in_lens[i]:
            out.append(f"point {lab}: a pixel lies outside its lens's valid region (no ray; "
                       "x, y, z are nan)")
            continue
        if not tri.in_front[i]:
            out.append(f"point {lab}: behind a camera (z = {tri.X_left[i, 2]:.3g} m in the "
                       "left camera)")
        worst = max(tri.error_left[i], tri.error_right[i])
        if not worst <= max_error:
            out.append(f"point {lab}: reprojection error {worst:.3g} px > {max_error:g} px "
                       "(--max-error): the two pixels are not one point")
    return out
