"""``rig guide``: drive the (simulated) Puma560 over CAN to a target."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rig.cli import numbers
from rig.cli.options import check_recording_path
from rig.errors import CliError
from rig.io import jsontext


def add_parser(sub) -> None:
    """The ``rig guide`` command's options."""
    g = sub.add_parser("guide", help="guide the (simulated) Puma560 to a target over CAN",
                       description="Solve the IK for a target and drive the arm there over "
                       "CANopen (a simulated arm on a virtual bus unless --interface is "
                       "given); an unreachable target moves nothing.")
    g.add_argument("--target", nargs=3, type=numbers.metres, required=True, metavar=("X", "Y", "Z"),
                   help="the tool tip's goal in metres (not mm), in --frame")
    g.add_argument("--frame", choices=["base", "camera"], default="base",
                   help="frame of --target (default base; camera: the left camera, needs the "
                   "registration)")
    g.add_argument("--rig", help="rig file (for --frame camera: a rig.json whose meta holds "
                   "T_base_cam, or pass --registration)")
    g.add_argument("--registration", help="registration.json with T_base_cam (for --frame "
                   "camera)")
    g.add_argument("--tool", nargs=3, type=numbers.metres, default=[0.0, 0.0, 0.1],
                   metavar=("X", "Y", "Z"),
                   help="tool tip on the flange (m; default 0 0 0.1)")
    g.add_argument("--interface", help="python-can interface (socketcan, pcan, …), or "
                   "sim-remote for python -m guidance.sim_server (token in the "
                   "GUIDANCE_SIM_TOKEN environment variable); default: a simulated arm on a "
                   "virtual bus")
    g.add_argument("--channel", help="python-can channel, e.g. can0 (sim-remote: the ws:// "
                   "URL the server printed)")
    g.add_argument("--bitrate", type=numbers.count,
                   help="CAN bitrate (bit/s, e.g. 500000; default: the interface's own)")
    g.add_argument("--wait", action="store_true", help="sim-remote: wait while another client "
                   "holds the arm (default: refused, with who holds it)")
    g.add_argument("--log", help="write a CAN log file (.asc or .blf; default: none)")
    g.add_argument("--recording", help="write a rerun recording (.rrd; default: none)")
    g.add_argument("--spawn", action="store_true",
                   help="also open a rerun viewer on the recording")
    g.set_defaults(func=cmd_guide)


def cmd_guide(args) -> int:
    from guidance import GuidanceError, Puma560, guide_to_target
    from rig.io.atomic import check_output_file

    if args.log:
        check_output_file(args.log, "--log", (".asc", ".blf"))
    check_recording_path(args.recording)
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
        rep = guide_to_target(target, robot=robot, bus_config=bus, log_path=args.log,
                              wait=args.wait)
    except GuidanceError as exc:
        # a goal typed in millimetres lands hundreds of metres away: say so
        hint = ("; --target is in metres (0.5 0.1 0.4), not millimetres"
                if np.max(np.abs(target)) > 10.0 else "")
        raise CliError(f"{type(exc).__name__}: {exc}{hint}") from None
    T = rep.T_reached
    print(f"target (base) {np.round(target, 5).tolist()} m")
    print(f"reached tool tip {np.round(T[:3, 3], 6).tolist()} m, error "
          f"{rep.position_error * 1e3:.4f} mm, joints {np.round(rep.q_goal, 5).tolist()} rad "
          f"({rep.ik.branch})")
    print(rep.message)
    if args.recording:
        from rig.viz.layout import default_layout
        from rig.viz.recording import SIM_TIMELINE, Recording
        from rig.viz.stages import log_guidance

        layout = default_layout(SIM_TIMELINE, cameras=False, calibration=False)
        with Recording(args.recording, spawn=args.spawn, blueprint=layout) as rec:
            log_guidance(rec, robot, rep, [rep.move])
            rec.log_points3d("targets/goal", target[None], colors=[255, 80, 80], radii=0.01)
        print(f"wrote {args.recording}")
    return 0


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


def _read_json(path: Path, what: str) -> dict:
    try:
        doc = jsontext.loads(_read_text(path, what))
    except json.JSONDecodeError as exc:
        raise CliError(f"{path}: the {what} is not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise CliError(f"{path}: the {what} must be a JSON object")
    return doc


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
