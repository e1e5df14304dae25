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
import contextlib
import json
import os
import re
import sys
import traceback
from pathlib import Path

import numpy as np

from calibration.camera import LENSES
from rig.errors import CliError, RigError, Terminated, quote


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None


#: Shortest baseline a rig file may have for ``rig triangulate`` (a micrometre).
MIN_BASELINE_M = 1e-6

_VIEW_RANGE = re.compile(r"^\s*(\d{1,9})\s*(?:-\s*(\d{1,9})\s*)?$")


def _views(text: str, n: int) -> list[int]:
    """'1-3' or '1,2,5' (1-based, as in the paper's tables) to 0-based indices.

    Each range is checked against ``n`` before it is expanded, so that ``1-99999999`` is a
    short error, not a list of a hundred million numbers.
    """
    out: list[int] = []
    for part in text.split(","):
        m = _VIEW_RANGE.match(part)
        if m is None:
            raise CliError(f"--views {quote(text)}: expected e.g. 1-3 or 1,2,5; "
                           f"{quote(part)} is not a view number or range")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) else a
        if b < a:
            raise CliError(f"--views {quote(text)}: {quote(part)} runs backwards")
        if a < 1 or b > n:
            raise CliError(f"--views {quote(text)}: views are numbered 1..{n}, got "
                           f"{quote(part.strip())}")
        out.extend(range(a, b + 1))
    if len(set(out)) < len(out):
        twice = sorted({v for v in out if out.count(v) > 1})[:5]
        raise CliError(f"--views {quote(text)}: views {twice} are given more than once; "
                       "name each view once")
    return [v - 1 for v in out]


# ----------------------------------------------------------------------------------------


def cmd_calibrate_points(args) -> int:
    from calibration import calibrate_camera
    from rig.io.atomic import atomic_write_text, check_output_file
    from rig.io.correspondences import read_correspondences
    from rig.pipeline import DEFAULT_F_SCALE, DEFAULT_LOSS, loss_meta

    opts = {"loss": DEFAULT_LOSS, "f_scale": DEFAULT_F_SCALE, **_loss_options(args)}
    loss = loss_meta(opts["loss"], opts["f_scale"])
    if args.out:
        check_output_file(args.out, "--out", (".json",))
    c = read_correspondences(args.file, image_size=args.image_size)
    idx = _views(args.views, len(c.image_points)) if args.views else range(len(c.image_points))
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


def cmd_experiment(args) -> int:
    from rig.io.atomic import check_output_dir
    from rig.synth.paper_sim import run_paper_sim

    if args.name != "paper-sim":
        raise CliError(f"unknown experiment {args.name!r}; available: paper-sim")
    _check_at_least(args, trials=1, min_images=2, step=1, max_noise=0.0, noise_images=2,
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


def cmd_synth(args) -> int:
    from rig.synth.render import make_stereo_sequence

    out = Path(args.out)
    _check_at_least(args, frames=1, noise=0.0, blur=0.0)
    if args.side_by_side and args.format == "png" and args.motion != "smooth":
        raise CliError("--side-by-side writes one video: add --format mp4 or --format avi")
    _check_out_dir(out, args.force)
    free = (args.offset, args.fps_right, args.exposure) != (0.0, None, 0.0) \
        or args.format.startswith("bag") or args.drop_right or args.late_right
    if free and args.motion != "smooth":
        raise CliError("--offset, --fps-right, --exposure, --format bag1|bag2 and "
                       "--drop-right/--late-right need --motion smooth (a board path in "
                       "time); random poses have no time between frames")
    if args.motion == "smooth":
        return _synth_free_running(args, out)
    gt = make_stereo_sequence(out, n_frames=args.frames, seed=args.seed, fmt=args.format,
                              noise=args.noise, blur=args.blur, board=args.board,
                              side_by_side=args.side_by_side, fps=args.fps or 10.0,
                              progress=not args.quiet)
    print(f"wrote {args.frames} stereo frames ({args.format}) of {gt['board']} and "
          f"ground_truth.json to {out}")
    return 0


def _check_at_least(args, **minimum) -> None:
    """Each named option must be ≥ its minimum (``frames=1`` checks ``--frames``)."""
    for name, low in minimum.items():
        value = getattr(args, name)
        if not value >= low:  # also NaN
            raise CliError(f"--{name.replace('_', '-')} must be ≥ {low}, got {value}")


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
                                    late_right=args.late_right or ())
    s = gt["sync"]
    print(f"wrote {len(gt['frames']['left'])} left ({s['fps_left']:g} fps) and "
          f"{len(gt['frames']['right'])} right ({s['fps_right']:g} fps) frames ({args.format}) "
          f"of {gt['board']}, right = left + {s['offset_s']:+g} s, and ground_truth.json to "
          f"{out}" + (f" (bag {gt['files']['bag']}: topics {' '.join(gt['files']['topics'])})"
                      if "bag" in gt["files"] else ""))
    return 0


def _check_out_dir(out: Path, force: bool) -> None:
    from rig.io.atomic import check_output_dir

    check_output_dir(out, "--out")
    if out.exists() and any(out.iterdir()) and not force:
        raise CliError(f"{out} exists and is not empty; pass --force to write into it "
                       "(files of the same name are replaced)")


def _prescreen(budget: int | None):
    """The --prescreen option as pre-screening settings, or None (detect every pair)."""
    if budget is None:
        return None
    from rig.io.prescreen import Prescreen

    if budget < 1:
        raise CliError(f"--prescreen {budget}: give the number of pairs to detect (≥ 1), "
                       "e.g. --prescreen 640")
    return Prescreen(budget=budget)


def _loss_options(args) -> dict:
    """``loss`` and ``f_scale`` as given (the pipeline's robust defaults otherwise)."""
    return {k: v for k, v in (("loss", args.loss), ("f_scale", args.f_scale)) if v is not None}


def _add_loss_options(parser, default: str = "huber") -> None:
    """``--loss`` and ``--f-scale`` (read back by :func:`_loss_options`)."""
    parser.add_argument("--loss", choices=["linear", "huber", "soft_l1", "cauchy", "arctan"],
                        help=f"stage-2 loss (default {default}: robust, outlier corners "
                        "rejected and listed; linear turns it off)")
    parser.add_argument("--f-scale", type=float,
                        help="robust loss inlier scale, px (default 1)")


def cmd_calibrate_camera(args) -> int:
    """``rig calibrate --images``: one camera (see :mod:`rig.monocular`)."""
    from rig.io.atomic import OutputSet
    from rig.io.camerafiles import camera_output_paths, write_camera_outputs
    from rig.monocular import calibrate_camera_images

    if args.left or args.right or args.bag or args.side_by_side or args.sync not in (None, "none"):
        raise CliError("--images calibrates one camera: drop --left/--right/--side-by-side/"
                       "--bag/--sync (or drop --images for a stereo rig)")
    outs = args.out or ["camera.yaml"]
    # Every output checked before the detection pass, not after it.
    camera_output_paths(outs, args.camera_info)
    _check_recording_path(args.recording)
    cc = calibrate_camera_images(args.images, args.board, model=args.model,
                                 max_views=args.max_views,
                                 out_dir=Path(outs[0]).resolve().parent,
                                 progress=not args.quiet, cache=not args.no_cache,
                                 lens=args.lens, **_loss_options(args))
    print(cc.summary())
    # One set: the recording and every camera file are replaced together, or none is.
    with OutputSet() as output_set:
        if args.recording:
            from rig.viz.recording import Recording
            from rig.viz.stages import default_blueprint, log_camera_calibration

            with Recording(output_set.path(args.recording, make_parents=True),
                           spawn=args.spawn, blueprint=default_blueprint(
                               robot=False, camera_views=("camera",))) as rec:
                log_camera_calibration(rec, cc)
        write_camera_outputs(cc, outs, camera_info_dir=args.camera_info,
                             output_set=output_set)
        written = output_set.destinations
    for p in written:
        print(f"wrote {p}")
    return 0


def cmd_calibrate(args) -> int:
    from rig.io.atomic import OutputSet
    from rig.pipeline import calibrate_rig, rig_output_paths, write_rig_outputs

    if args.images is not None:
        return cmd_calibrate_camera(args)
    outs = args.out or ["rig.yaml"]
    # Every output checked before the detection pass, not after it.
    rig_output_paths(outs, args.camera_info)
    _check_recording_path(args.recording)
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
    rc = calibrate_rig(args.left, args.right, args.board, side_by_side=args.side_by_side,
                       model=args.model, max_views=args.max_views, out_dir=cache_dir,
                       progress=not args.quiet, **_loss_options(args), sync=args.sync, fps=fps,
                       sync_tolerance=args.sync_tolerance, bag=args.bag, topics=args.topics,
                       cache=not args.no_cache, lens=args.lens,
                       prescreen=_prescreen(args.prescreen))
    print(rc.summary())
    for w in rc.warnings:
        print(f"rig calibrate: warning: {w}", file=sys.stderr)
    # One set: the recording and every rig file are replaced together, or none is.
    with OutputSet() as output_set:
        if args.recording:
            from rig.viz.recording import Recording
            from rig.viz.stages import default_blueprint, log_rig_calibration

            with Recording(output_set.path(args.recording, make_parents=True),
                           spawn=args.spawn, blueprint=default_blueprint(robot=False)) as rec:
                log_rig_calibration(rec, rc)
        write_rig_outputs(rc.rig, outs, camera_info_dir=args.camera_info,
                          output_set=output_set)
        written = output_set.destinations
    for p in written:
        print(f"wrote {p}")
    return 0


def _check_recording_path(path) -> None:
    """A ``--recording`` must be a writable ``.rrd`` path (checked before any work)."""
    if path:
        from rig.io.atomic import check_output_file

        check_output_file(path, "--recording", (".rrd",))


def cmd_triangulate(args) -> int:
    from rig.io.atomic import OutputSet, atomic_write_text, check_output_file
    from rig.io.rigfiles import load_rig

    if args.out:
        check_output_file(args.out, "--out")
    _check_recording_path(args.recording)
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

        from rig.targets.boards import parse_board
        from rig.targets.detect import detect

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
        ids = np.intersect1d(dl.ids, dr.ids)
        uv_l = dl.corners[np.searchsorted(dl.ids, ids)]
        uv_r = dr.corners[np.searchsorted(dr.ids, ids)]
        labels = [f"corner{int(i)}" for i in ids]
    else:
        raise CliError("give --points pairs.csv, or --left-image, --right-image and --board")
    tri = rig.triangulate(uv_l, uv_r, pixel_sigma=args.sigma)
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
            from rig.viz.recording import Recording
            from rig.viz.stages import default_blueprint, log_triangulation

            layout = default_blueprint("log_time", cameras=False, calibration=False,
                                       robot=False)
            with Recording(output_set.path(args.recording, make_parents=True),
                           spawn=args.spawn, blueprint=layout) as rec:
                log_triangulation(rec, rig, tri, labels)
    if args.out:
        print(f"wrote {len(labels)} points (left camera frame, metres) to {args.out}")
    if args.recording:
        print(f"wrote {args.recording}")
    return 0


def cmd_demo(args) -> int:
    from rig.demo import StageError, report_text, run_demo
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


def cmd_guide(args) -> int:
    from guidance import GuidanceError, Puma560, guide_to_target
    from rig.io.atomic import check_output_file

    if args.log:
        check_output_file(args.log, "--log", (".asc", ".blf"))
    _check_recording_path(args.recording)
    target = np.array(args.target, dtype=float)
    if args.frame == "camera":
        T = _T_base_cam(args)
        target = T[:3, :3] @ target + T[:3, 3]
    tool = np.eye(4)
    tool[:3, 3] = args.tool
    robot = Puma560(tool=tool)
    bus = None
    if args.interface:
        bus = {"interface": args.interface}
        if args.channel:
            bus["channel"] = args.channel
        if args.bitrate:
            bus["bitrate"] = args.bitrate
    try:
        rep = guide_to_target(target, robot=robot, bus_config=bus, log_path=args.log)
    except GuidanceError as exc:
        raise CliError(f"{type(exc).__name__}: {exc}") from None
    T = rep.T_reached
    print(f"target (base) {np.round(target, 5).tolist()} m")
    print(f"reached tool tip {np.round(T[:3, 3], 6).tolist()} m, error "
          f"{rep.position_error * 1e6:.1f} µm, joints {np.round(rep.q_goal, 5).tolist()} rad "
          f"({rep.ik.branch})")
    print(rep.message)
    if args.recording:
        from rig.demo import configs_dir
        from rig.viz.recording import SIM_TIMELINE, Recording
        from rig.viz.stages import default_blueprint, log_guidance

        rec_d = {"t": rep.t, "q_commanded": rep.q_commanded, "q_reported": rep.q_reported,
                 "statusword": rep.statusword}
        move = {"target": 0, "ik_position_error": rep.ik.position_error,
                "tool_tip_error_mm": 1000 * rep.position_error, "arrival_error":
                rep.position_error, "t_end": float(rep.t[-1]) if len(rep.t) else 0.0,
                "branch": rep.ik.branch}
        layout = default_blueprint(SIM_TIMELINE, cameras=False, calibration=False)
        with Recording(args.recording, spawn=args.spawn, blueprint=layout) as rec:
            log_guidance(rec, robot, rec_d, [move], configs_dir() / "puma560.urdf")
            rec.log_points3d("targets/goal", target[None], colors=[255, 80, 80], radii=0.01)
        print(f"wrote {args.recording}")
    return 0


def _read_text(path: Path, what: str) -> str:
    """The text of a user-given file; a missing, unreadable or binary file is a CliError."""
    path = Path(path)
    if not path.exists():
        raise CliError(f"{path}: no such file")
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CliError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise CliError(f"{path}: the {what} file is not text (UTF-8)") from None


def _read_json(path: Path, what: str) -> dict:
    try:
        doc = json.loads(_read_text(path, what))
    except json.JSONDecodeError as exc:
        raise CliError(f"{path}: the {what} is not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise CliError(f"{path}: the {what} must be a JSON object")
    return doc


def _T_base_cam(args) -> np.ndarray:
    """``T_base_cam`` of ``--registration`` or of ``--rig``'s meta, checked to be rigid."""
    from rig.io.registration import load_T_base_cam

    if args.registration is not None:
        return load_T_base_cam(args.registration, "T_base_cam")
    if args.rig and Path(args.rig).suffix == ".json":
        meta = _read_json(args.rig, "rig file").get("meta")
        if isinstance(meta, dict) and "T_base_cam" in meta:
            return load_T_base_cam(args.rig, "meta.T_base_cam")
    raise CliError("--frame camera needs --registration registration.json (from rig demo "
                   "or your own hand–eye registration) with T_base_cam")


# ----------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rig", description="Stereo-rig calibration (Mao, Zou & Zhu 2004 two-stage method), "
        "triangulation and Puma560 guidance over CAN, visualized in rerun.")
    sub = p.add_subparsers(dest="command", required=True)
    _add_calibrate_points_parser(sub)
    _add_experiment_parser(sub)
    _add_synth_parser(sub)
    _add_calibrate_parser(sub)
    _add_triangulate_parser(sub)
    _add_demo_parser(sub)
    _add_guide_parser(sub)
    _add_accuracy_parser(sub)
    return p


def _add_calibrate_points_parser(sub) -> None:
    """The ``rig calibrate-points`` command's options."""
    c = sub.add_parser("calibrate-points", help="calibrate one camera from correspondences",
                       description="Calibrate one camera from a correspondence file: the "
                       "project's JSON, or Zhang's Model.txt + dataN.txt folder.")
    c.add_argument("file", help="correspondence .json, or a folder / Model.txt in Zhang's layout")
    c.add_argument("--model", choices=["mao2004", "zhang2000", "both"], default="mao2004")
    c.add_argument("--lens", choices=LENSES, default="k1k2p1p2",
                   help="distortion model (default the paper's k1k2p1p2; k1k2p1p2k3 and "
                   "rational as OpenCV, fisheye as cv2.fisheye)")
    c.add_argument("--views", help="1-based subset, e.g. 1-3 or 1,2,5 (default all)")
    c.add_argument("--image-size", type=_size, help="WIDTHxHEIGHT when the file lacks it")
    _add_loss_options(c, default="huber, as rig calibrate")
    c.add_argument("--method", choices=["auto", "trf", "schur"], default="auto",
                   help="stage-2 solver (default auto: the Schur trust region)")
    c.add_argument("--out", help="write the result as JSON")
    c.set_defaults(func=cmd_calibrate_points)


def _add_experiment_parser(sub) -> None:
    """The ``rig experiment`` command's options."""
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


def _add_synth_parser(sub) -> None:
    """The ``rig synth`` command's options."""
    s = sub.add_parser("synth", help="write a synthetic recorded stereo sequence",
                       description="Render a board moved through a synthetic stereo rig "
                       "(the paper's §4.1 camera, without skew, on the left) and write it "
                       "with its ground truth.")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--frames", type=int, default=30)
    s.add_argument("--format", choices=["png", "mp4", "avi", "bag1", "bag2"], default="png",
                   help="bag1/bag2 (with --motion smooth): a ROS 1 / ROS 2 bag, raw left and "
                   "JPEG right topics, and the same frames as PNG folders")
    s.add_argument("--side-by-side", action="store_true", help="one video, both halves")
    s.add_argument("--board", default="chessboard:9x6:0.035")
    s.add_argument("--noise", type=float, default=1.0, help="image noise (grey levels)")
    s.add_argument("--blur", type=float, default=0.0, help="Gaussian blur sigma (px)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--motion", choices=["random", "smooth"], default="random",
                   help="random poses (paired frames) or a smooth board path in time seen by "
                   "two free-running cameras (stamps in data.csv / the videos)")
    s.add_argument("--fps", type=float, help="frame rate (smooth: of the left camera, "
                   "default 30)")
    s.add_argument("--fps-right", type=float, help="smooth: the right camera's frame rate")
    s.add_argument("--offset", type=float, default=0.0, metavar="SECONDS",
                   help="smooth: right = left + SECONDS (the right clock runs ahead)")
    s.add_argument("--exposure", type=float, default=0.0, metavar="SECONDS",
                   help="smooth: exposure time, motion blur from averaged sub-frame renders")
    s.add_argument("--drop-right", type=int, action="append", metavar="K",
                   help="bags: leave right frame K out (repeatable)")
    s.add_argument("--late-right", type=int, action="append", metavar="K",
                   help="bags: right frame K arrives three frames late (repeatable)")
    s.add_argument("--speed", type=float, default=10.0,
                   help="smooth: mean board speed in the left image (px per frame)")
    s.add_argument("--force", action="store_true", help="write into a non-empty folder")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_synth)


def _add_calibrate_parser(sub) -> None:
    """The ``rig calibrate`` command's options."""
    k = sub.add_parser("calibrate", help="calibrate a stereo rig (or, with --images, one "
                       "camera) from recorded sequences",
                       description="Detect the board in every frame pair, select diverse "
                       "views, calibrate each camera with the two-stage method and refine the "
                       "rig jointly.")
    k.add_argument("--images", metavar="GLOB|FOLDER|VIDEO",
                   help="calibrate one camera from these images instead of a rig (--out "
                   "camera.yaml (default) / camera.json, --camera-info DIR: DIR/camera.yaml)")
    k.add_argument("--left", help="left image folder/glob or video")
    k.add_argument("--right", help="right image folder/glob or video (omit with --side-by-side)")
    k.add_argument("--side-by-side", action="store_true",
                   help="--left is one video with the left view in its left half")
    k.add_argument("--board", required=True,
                   help="chessboard:COLSxROWS:SQUARE | charuco:… | zhang:… | board.toml")
    k.add_argument("--out", action="append",
                   help="rig file(s): .yaml/.xml (OpenCV) or .json (everything); repeatable "
                   "(default rig.yaml)")
    k.add_argument("--camera-info", help="also write ROS camera_info left.yaml/right.yaml here")
    k.add_argument("--model", choices=["mao2004", "zhang2000"], default="mao2004",
                   help="initialisation: the two-stage method (default) or Zhang's")
    k.add_argument("--lens", choices=(*LENSES, "auto"), default="k1k2p1p2",
                   help="distortion model of both cameras (default the paper's k1k2p1p2; "
                   "k1k2p1p2k3 and rational as OpenCV, fisheye as cv2.fisheye; auto: the "
                   "simplest the views support, by cross-validation, table in the report)")
    k.add_argument("--max-views", type=int, default=40)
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
    k.add_argument("--sync-tolerance", type=float, metavar="SECONDS",
                   help="--sync stamps: largest stamp difference (default half a frame)")
    k.add_argument("--prescreen", type=int, nargs="?", const=640, metavar="PAIRS",
                   help="long recordings: detect only about PAIRS sampled pairs (default 640) "
                   "and skip those where nothing moved (with --sync none; with --bag: about PAIRS "
                   "of its header-stamp pairs)")
    k.add_argument("--fps", type=float, help="frame rate of image folders without stamps")
    k.add_argument("--fps-right", type=float, help="the right one's, if different")
    _add_loss_options(k)
    k.add_argument("--no-cache", action="store_true",
                   help="neither read nor write detections_cache.json (detect every pair)")
    k.add_argument("--recording", help="write a rerun recording (.rrd) of the calibration")
    k.add_argument("--spawn", action="store_true", help="also open a rerun viewer")
    k.add_argument("--quiet", action="store_true")
    k.set_defaults(func=cmd_calibrate)


def _add_triangulate_parser(sub) -> None:
    """The ``rig triangulate`` command's options."""
    t = sub.add_parser("triangulate", help="3D points with uncertainty from a calibrated rig")
    t.add_argument("--rig", required=True, help="rig file (.yaml/.xml/.json)")
    t.add_argument("--points", help="CSV of u_left,v_left,u_right,v_right per line")
    t.add_argument("--left-image", help="or: a left image with a board …")
    t.add_argument("--right-image", help="… and its right image")
    t.add_argument("--board", default="chessboard:9x6:0.025")
    t.add_argument("--sigma", type=float, default=0.3, help="pixel noise (px) for covariances")
    t.add_argument("--out", help="write CSV here instead of printing")
    t.add_argument("--recording", help="write a rerun recording (.rrd)")
    t.add_argument("--spawn", action="store_true")
    t.set_defaults(func=cmd_triangulate)


def _add_demo_parser(sub) -> None:
    """The ``rig demo`` command's options."""
    d = sub.add_parser("demo", help="the whole mission on the embedded synthetic rig",
                       description="Render recorded sequences of a synthetic stereo rig, "
                       "calibrate it with the two-stage method, register it to a simulated "
                       "Puma560, triangulate targets and drive the arm to them over CAN; "
                       "everything goes into DIR with a rerun recording demo.rrd.")
    d.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    d.add_argument("--config", help="scenario TOML (default configs/demo.toml)")
    d.add_argument("--frames", type=int, help="calibration frames (overrides the config)")
    d.add_argument("--seed", type=int, help="scenario seed (overrides the config's seed)")
    d.add_argument("--force", action="store_true",
                   help="replace the files of the previous demo run in --out (its own only)")
    d.add_argument("--spawn", action="store_true", help="also open a rerun viewer")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_demo)


def _add_guide_parser(sub) -> None:
    """The ``rig guide`` command's options."""
    g = sub.add_parser("guide", help="guide the (simulated) Puma560 to a target over CAN",
                       description="Solve the IK for a target and drive the arm there over "
                       "CANopen (a simulated arm on a virtual bus unless --interface is "
                       "given); an unreachable target moves nothing.")
    g.add_argument("--target", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"))
    g.add_argument("--frame", choices=["base", "camera"], default="base",
                   help="frame of --target (camera: the left camera, needs the registration)")
    g.add_argument("--rig", help="rig file (for --frame camera: a rig.json whose meta holds "
                   "T_base_cam, or pass --registration)")
    g.add_argument("--registration", help="registration.json with T_base_cam")
    g.add_argument("--tool", nargs=3, type=float, default=[0.0, 0.0, 0.1],
                   metavar=("X", "Y", "Z"), help="tool tip on the flange (m)")
    g.add_argument("--interface", help="python-can interface (socketcan, pcan, …), or "
                   "sim-remote for python -m guidance.sim_server (token in the "
                   "GUIDANCE_SIM_TOKEN environment variable); default: a simulated arm on a "
                   "virtual bus")
    g.add_argument("--channel", help="python-can channel, e.g. can0 (sim-remote: the ws:// "
                   "URL the server printed)")
    g.add_argument("--bitrate", type=int)
    g.add_argument("--log", help="CAN log file (.asc or .blf)")
    g.add_argument("--recording", help="write a rerun recording (.rrd)")
    g.add_argument("--spawn", action="store_true")
    g.set_defaults(func=cmd_guide)


def _add_accuracy_parser(sub) -> None:
    """The ``rig accuracy`` command's options (the command: rig.accuracy_map.cmd_accuracy)."""
    a = sub.add_parser("accuracy", help="map the predicted tool-tip 1σ over the workspace",
                       description="Evaluate the predicted 1σ of the tool tip (open and "
                       "closed loop) on a grid of the table that the arm reaches with the "
                       "tool pointing down and both cameras see; writes the map (.npz), a "
                       "PNG of heat maps and optionally a rerun recording.")
    a.add_argument("--rig", required=True, help="rig file (.yaml/.xml/.json)")
    a.add_argument("--registration", required=True,
                   help="registration.json of this rig (rig demo writes it)")
    a.add_argument("--out", default="accuracy_map.npz", help="the map (.npz)")
    a.add_argument("--plot", help="the PNG (default: --out with .png)")
    a.add_argument("--recording", help="write a rerun recording (.rrd)")
    a.add_argument("--spawn", action="store_true", help="also open a rerun viewer")
    a.add_argument("--z", nargs="+", type=float, metavar="Z",
                   help="heights of the grid's planes (m, base frame; default: the table)")
    a.add_argument("--x", nargs=2, type=float, default=[-1.0, 1.0], metavar=("LO", "HI"))
    a.add_argument("--y", nargs=2, type=float, default=[-1.0, 1.0], metavar=("LO", "HI"))
    a.add_argument("--spacing", type=float, default=0.02, help="grid spacing (m)")
    a.add_argument("--facing", choices=["up", "rig"], default="up",
                   help="target sheets face up (parts on the table) or turned to the rig")
    a.add_argument("--pixel-sigma", type=float, default=0.06,
                   help="corner noise assumed (px, 1σ per coordinate; default 0.06, a "
                        "printed sheet seen by a real camera; the demo's rendered targets "
                        "pool ~0.014 from their residuals: report.json's pixel_sigma_open)")
    a.add_argument("--repeatability", type=float, default=2e-5,
                   help="the arm's joint repeatability (rad, 1σ per joint)")
    a.add_argument("--tool", nargs=3, type=float, default=[0.0, 0.0, 0.1],
                   metavar=("X", "Y", "Z"), help="tool tip on the flange (m)")
    a.add_argument("--tool-marker", nargs=3, type=float, default=[0.16, 0.0, 0.02],
                   metavar=("X", "Y", "Z"), help="closed loop's tool marker (m, tool frame)")
    a.add_argument("--table-height", type=float, default=0.05,
                   help="goals below are forbidden (m)")
    a.add_argument("--tolerance", type=float, help="draw and count where the 1σ ≤ this (mm)")
    a.set_defaults(func=_cmd_accuracy)


def _cmd_accuracy(args) -> int:
    from rig.accuracy_map import cmd_accuracy

    return cmd_accuracy(args)


def _known_errors() -> tuple[type[BaseException], ...]:
    """The errors that end in one line and exit 2: :class:`rig.errors.RigError`,
    ``calibration.CalibrationError``, ``guidance.GuidanceError``.

    Those packages are only looked up if already imported (an error cannot come from a
    package that was never loaded, and ``guidance`` takes a second to import).
    """
    known: list[type[BaseException]] = [RigError]
    for module, name in (("calibration.errors", "CalibrationError"),
                         ("guidance.errors", "GuidanceError")):
        if module in sys.modules:
            known.append(getattr(sys.modules[module], name))
    return tuple(known)


class _PipeSafeStdout:
    """``sys.stdout`` that ends quietly on a broken pipe (``rig … | head -1``).

    The Python documentation's recipe: once the reader has gone, point the file descriptor
    at ``/dev/null`` so that the rest of the run (which still writes its files) and the
    final flush succeed; later output is dropped.
    """

    def __init__(self, stream):
        self._stream = stream
        self.broken = False

    def _silence(self) -> None:
        self.broken = True
        with contextlib.suppress(OSError, ValueError, AttributeError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._silence()
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._silence()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv=None) -> int:
    """Run one ``rig`` command; returns the exit code.

    0: done.  2: a known error (bad input, a failed calibration, an unreachable target, …)
    printed as one line naming the file, frame or parameter.  1: anything else, which is a
    bug: its traceback is printed.  130: Ctrl-C; 143: SIGTERM (temporary files removed).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    from rig.io.atomic import sigterm_raises

    stdout = sys.stdout
    sys.stdout = guard = _PipeSafeStdout(stdout)
    try:
        with sigterm_raises():
            code = int(args.func(args) or 0)
            guard.flush()
            return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"rig {args.command}: terminated (SIGTERM); temporary files removed",
              file=sys.stderr)
        return 143
    except _known_errors() as exc:
        guard.flush()
        print(f"rig {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception:
        guard.flush()
        traceback.print_exc()
        print(f"rig {args.command}: internal error (a bug, please report it with the "
              "traceback above)", file=sys.stderr)
        return 1
    finally:
        sys.stdout = stdout


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
