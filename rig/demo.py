"""``rig demo``: the whole mission on the embedded synthetic scenario (``configs/demo.toml``).

Stages (each timed, each failure named; the files of earlier stages stay on disk):

1. ``sequences``: render the calibration sequence (a chessboard moved through the rig's
   view) to ``DIR/sequences/{left,right}/NNNN.png`` with its ``ground_truth.json``;
2. ``calibration``: the same path a user's recordings take — parallel detection, two-stage
   calibration of each camera, joint stereo refinement → ``rig.yaml`` (OpenCV),
   ``rig.json``, ``camera_info/{left,right}.yaml`` (ROS);
3. ``registration``: the simulated Puma560, driven over CAN, visits poses carrying a target
   sheet on its flange; the rig detects and triangulates it in rendered images
   (``DIR/registration/``); ``T_base_cam`` and the marker offset are solved
   (``registration.json``);
4. ``targets``: target sheets (ArUco-named checkers) in the workspace are rendered
   (``DIR/targets/``), detected, triangulated and mapped into the base frame;
5. ``guidance``: each target is solved by IK and the arm is driven to it over CAN; arrival
   is confirmed from the drives' reported joints (``can.asc`` holds all bus traffic);
6. ``report``: parameters against ground truth, errors in mm, timings (``report.json``),
   and the rerun recording ``demo.rrd`` of every stage.
"""

from __future__ import annotations

import json
import shutil
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration import CameraModel
from calibration.poses import invert_transform, look_at, rotation_from_rvec, transform_from_rt
from rig.errors import DemoConfigError, StageError
from rig.io.atomic import atomic_write_text, write_image
from rig.io.rigfiles import jsonable

REPO_CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def configs_dir() -> Path:
    """``configs/`` of the source tree, or of the installed data files."""
    if REPO_CONFIGS.is_dir():
        return REPO_CONFIGS
    import sys

    alt = Path(sys.prefix) / "share" / "rig" / "configs"
    return alt if alt.is_dir() else REPO_CONFIGS


#: Files of ``rig demo --out DIR`` besides its folders.
OUTPUT_FILES = ("rig.yaml", "rig.json", "registration.json", "report.json", "can.asc",
                "demo.rrd", "detections_cache.json")


# --------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------


class _Cfg:
    def __init__(self, doc: dict, path: Path):
        self.doc, self.path = doc, path

    def get(self, key: str, kind, *, default=None, min_value=None, length=None):
        node = self.doc
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is not None:
                    return default
                raise DemoConfigError(f"{self.path}: missing key '{key}'")
            node = node[part]
        try:
            if kind is list:
                vals = [float(v) for v in node]
                if length is not None and len(vals) != length:
                    raise ValueError(f"needs {length} numbers")
                return np.array(vals)
            if kind is int and (isinstance(node, bool) or float(node) != int(node)):
                raise ValueError("needs an integer")
            val = kind(node)
        except (TypeError, ValueError) as exc:
            raise DemoConfigError(
                f"{self.path}: '{key}' = {node!r} is invalid ({exc}); expected "
                f"{'a list of numbers' if kind is list else kind.__name__}") from None
        if min_value is not None and val < min_value:
            raise DemoConfigError(f"{self.path}: '{key}' = {val} must be ≥ {min_value}")
        return val


def load_config(path=None) -> _Cfg:
    path = Path(path) if path else configs_dir() / "demo.toml"
    if not path.is_file():
        raise DemoConfigError(f"{path}: demo configuration not found")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise DemoConfigError(f"{path}: not valid TOML ({exc})") from None
    return _Cfg(doc, path)


def _camera(cfg: _Cfg, side: str) -> CameraModel:
    k = f"rig.{side}"
    return CameraModel(cfg.get(f"{k}.fx", float, min_value=1.0), cfg.get(f"{k}.fy", float,
                       min_value=1.0), cfg.get(f"{k}.cx", float), cfg.get(f"{k}.cy", float),
                       dist=cfg.get(f"{k}.dist", list, length=4),
                       image_size=(cfg.get(f"{k}.width", int, min_value=16),
                                   cfg.get(f"{k}.height", int, min_value=16)))


def _tilted_frame(z_dir: np.ndarray, rng, max_tilt_deg: float) -> np.ndarray:
    """Rotation whose z axis is ``z_dir`` tilted by up to ``max_tilt_deg``, random roll."""
    R0 = look_at(np.zeros(3), z_dir)[:3, :3]  # sheet upright as seen by the camera
    z = R0[:, 2]
    axis = rng.normal(size=3)
    axis -= (axis @ z) * z
    axis /= np.linalg.norm(axis)
    tilt = np.deg2rad(rng.uniform(0, max_tilt_deg))
    roll = np.deg2rad(rng.uniform(-20, 20))
    return rotation_from_rvec(axis * tilt) @ R0 @ rotation_from_rvec(np.array([0, 0, roll]))


def _sheet_pose(p: np.ndarray, camera_position: np.ndarray, rng, max_tilt_deg: float):
    """``T_base_sheet`` at ``p`` facing the camera, tilted randomly by up to the limit."""
    return transform_from_rt(_tilted_frame(p - camera_position, rng, max_tilt_deg), p)


@dataclass
class Scenario:
    """Ground truth of the demo."""

    rig: object  # StereoRig
    T_base_cam: np.ndarray
    marker_offset: np.ndarray
    T_flange_tool: np.ndarray
    layout: object  # TargetLayout
    T_base_targets: dict


def build_scenario(cfg: _Cfg, rng) -> Scenario:
    from rig.stereo.rig import StereoRig
    from rig.synth.scene import TargetLayout

    left, right = _camera(cfg, "left"), _camera(cfg, "right")
    R = rotation_from_rvec(cfg.get("rig.right_rvec", list, length=3))
    C = cfg.get("rig.right_centre", list, length=3)
    rig = StereoRig(left, right, R, -R @ C)
    T_base_cam = look_at(cfg.get("rig.position", list, length=3),
                         cfg.get("rig.look_at", list, length=3))
    layout = TargetLayout(dictionary=cfg.get("target_sheet.dictionary", str),
                          square=cfg.get("target_sheet.square", float, min_value=0.005),
                          marker=cfg.get("target_sheet.marker", float, min_value=0.005))
    tool = np.eye(4)
    tool[:3, 3] = cfg.get("robot.tool", list, length=3)
    n = cfg.get("targets.count", int, min_value=1)
    first = cfg.get("targets.first_id", int, min_value=1)
    lo, hi = cfg.get("targets.region_min", list, length=3), cfg.get("targets.region_max",
                                                                     list, length=3)
    tilt = cfg.get("targets.max_tilt_deg", float, min_value=0.0)
    targets = {}
    cam_pos = T_base_cam[:3, 3]
    T_cam_base = invert_transform(T_base_cam)
    placed, boxes = [], []
    tries = 0
    while len(targets) < n:
        tries += 1
        if tries > 10000:
            raise DemoConfigError(f"{cfg.path}: cannot place {n} targets in the region "
                                  "targets.region_min/max seen by both cameras")
        p = rng.uniform(lo, hi)
        if any(np.linalg.norm(p - q) < 0.12 for q in placed):
            continue
        T = _sheet_pose(p, cam_pos, rng, tilt)
        T_cam_sheet = T_cam_base @ T
        X, uvs = _sheet_pixels(rig, T_cam_sheet, layout)
        if not _sheet_visible(rig, T_cam_sheet, X, uvs):
            continue
        box = _image_boxes(uvs)
        if any(_overlap(box, b) for b in boxes):  # one sheet must not hide another
            continue
        placed.append(p)
        boxes.append(box)
        targets[first + len(targets)] = T
    return Scenario(rig, T_base_cam, cfg.get("registration.marker_offset", list, length=3),
                    tool, layout, targets)


def _sheet_pixels(rig, T_cam_sheet, layout):
    """The sheet's outline in the left camera frame (4, 3) and in both images, [(4, 2)] × 2."""
    X = layout.outline() @ T_cam_sheet[:3, :3].T + T_cam_sheet[:3, 3]
    return X, [rig.left.project(X), rig.right.project(X @ rig.R.T + rig.T)]


def _image_boxes(uvs, pad: float = 6.0) -> np.ndarray:
    """Bounding boxes (u0, v0, u1, v1) of a sheet in the left and right images, (2, 4)."""
    return np.array([np.concatenate([uv.min(axis=0) - pad, uv.max(axis=0) + pad])
                     for uv in uvs])


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.any((a[:, 0] < b[:, 2]) & (b[:, 0] < a[:, 2]) & (a[:, 1] < b[:, 3])
                       & (b[:, 1] < a[:, 3])))


def _sheet_visible(rig, T_cam_sheet, X, uvs, margin: float = 12.0) -> bool:
    """In front of the cameras, printed face towards them, inside both images."""
    if np.any(X[:, 2] < 0.2) or T_cam_sheet[:3, 2] @ T_cam_sheet[:3, 3] <= 0:
        return False
    for cam, uv in zip((rig.left, rig.right), uvs, strict=True):
        w, h = cam.image_size
        if np.any(uv < margin) or np.any(uv[:, 0] > w - margin) or np.any(uv[:, 1] > h - margin):
            return False
    return True


# --------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------


def _render_pair(rig, T_cam_planes, noise, rng):
    from rig.synth.scene import render_planes

    left = render_planes(rig.left, T_cam_planes, noise_sigma=noise, rng=rng)
    right = render_planes(rig.right, [(rig.T_right_left @ T, tx) for T, tx in T_cam_planes],
                          noise_sigma=noise, rng=rng)
    return left, right


def run_demo(out_dir="demo_out", config=None, frames: int | None = None, force: bool = False,
             spawn: bool = False, progress: bool = True, log=print) -> dict:
    """Run every stage; returns the report (also written to ``DIR/report.json``).

    Parameters
    ----------
    out_dir : path
        Created; an existing non-empty folder needs ``force``.
    config : path, optional
        Default ``configs/demo.toml``.
    frames : int, optional
        Overrides ``calibration.frames`` (fewer frames for a quick run).
    spawn : bool
        Also stream the recording to a rerun viewer (127.0.0.1).
    """
    from guidance import DriveCommander, Puma560, SimulatedPuma560, register_rig_to_base
    from guidance.robot import SafeWorkspace
    from rig.io.rigfiles import save_camera_info, save_rig
    from rig.pipeline import calibrate_rig
    from rig.synth.render import make_stereo_sequence
    from rig.synth.scene import detect_targets, triangulate_targets
    from rig.viz.recording import Recording
    from rig.viz.stages import log_guidance, log_registration, log_rig_calibration, log_targets

    cfg = load_config(config)
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        if not force:
            raise FileExistsError(f"{out} exists and is not empty; pass --force to replace "
                                  "its contents")
        # the previous run's outputs go, so that none of them survives into this one
        for sub in ("sequences", "registration", "targets", "camera_info"):
            if (out / sub).exists():
                shutil.rmtree(out / sub)
        for name in OUTPUT_FILES:
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    seed = cfg.get("seed", int)
    rng = np.random.default_rng(seed)
    n_frames = frames if frames is not None else cfg.get("calibration.frames", int,
                                                         min_value=3)
    timings: dict[str, float] = {}
    report: dict = {"config": str(cfg.path), "seed": seed, "out_dir": str(out)}
    stage = "scenario"
    from rig.viz.stages import default_blueprint

    rec = Recording(out / "demo.rrd", spawn=spawn, blueprint=default_blueprint())
    sim = cmd = None
    try:
        t0 = time.perf_counter()
        scen = build_scenario(cfg, rng)
        rig_true = scen.rig
        T_base_cam = scen.T_base_cam
        rec.log_text("log/demo", f"scenario from {cfg.path}: seed {seed}, rig baseline "
                     f"{rig_true.baseline:.3f} m, {len(scen.T_base_targets)} targets")
        timings[stage] = time.perf_counter() - t0

        # -- 1. recorded sequences --------------------------------------------------------
        stage = "sequences"
        t0 = time.perf_counter()
        log(f"[{stage}] rendering {n_frames} stereo frames of the calibration board …")
        gt = make_stereo_sequence(
            out / "sequences", n_frames=n_frames, seed=int(rng.integers(2**31)),
            fmt=cfg.get("calibration.format", str, default="png"),
            noise=cfg.get("calibration.image_noise", float, min_value=0.0),
            blur=cfg.get("calibration.blur", float, min_value=0.0),
            board=cfg.get("calibration.board", str), rig=rig_true, progress=progress,
            distance=tuple(cfg.get("calibration.distance", list, length=2)),
            max_tilt_deg=cfg.get("calibration.max_tilt_deg", float, min_value=0.0))
        timings[stage] = time.perf_counter() - t0

        # -- 2. calibration -----------------------------------------------------------------
        stage = "calibration"
        t0 = time.perf_counter()
        log(f"[{stage}] detecting and calibrating (model "
            f"{cfg.get('calibration.model', str)}) …")
        fmt = gt["format"]
        if fmt == "png":
            src_l, src_r = out / "sequences" / "left", out / "sequences" / "right"
        else:
            src_l = out / "sequences" / gt["files"]["left"]
            src_r = out / "sequences" / gt["files"]["right"]
        rc = calibrate_rig(src_l, src_r, gt["board"], model=cfg.get("calibration.model", str),
                           max_views=cfg.get("calibration.max_views", int, min_value=3),
                           out_dir=out, progress=progress)
        rig = rc.rig
        save_rig(rig, out / "rig.yaml")
        save_rig(rig, out / "rig.json")
        (out / "camera_info").mkdir(exist_ok=True)
        save_camera_info(rig, out / "camera_info")
        log(rc.summary())
        timings[stage] = time.perf_counter() - t0

        # -- 3. registration -----------------------------------------------------------------
        stage = "registration"
        t0 = time.perf_counter()
        log(f"[{stage}] driving the arm through the marker visits over CAN …")
        robot = Puma560(safe_workspace=SafeWorkspace(
            z_min=cfg.get("robot.table_height", float)))
        cycle = cfg.get("robot.cycle_time", float, min_value=1e-4)
        bus = cfg.doc.get("robot", {}).get("bus", {"interface": "virtual"})
        if not isinstance(bus, dict) or not isinstance(bus.get("interface"), str):
            raise DemoConfigError(f"{cfg.path}: 'robot.bus' must be a table with an "
                                  f"'interface' (e.g. {{ interface = \"virtual\" }}), got {bus!r}")
        bus = dict(bus)
        sim_bus = None if bus.get("interface") == "virtual" and "channel" not in bus else bus
        sim = SimulatedPuma560(robot, bus_config=sim_bus, cycle_time=cycle).start()
        cmd = DriveCommander(robot, sim.bus_config, cycle_time=cycle,
                             log_path=out / "can.asc")
        cmd.connect()
        cmd.configure()
        cmd.enable()
        T_flange_marker = np.eye(4)
        T_flange_marker[:3, 3] = scen.marker_offset
        visits = _plan_visits(cfg, robot, scen, rng, cmd.q_reported)
        q_rep, q_true, t_visit = [], [], []
        for q in visits:
            cmd.move_to(q)
            q_rep.append(cmd.q_reported.copy())
            q_true.append(sim.q.copy())
            t_visit.append(sim.time)
        cmd.stop()  # hold still (quick stop) while the vision runs
        reg_dir = out / "registration"
        (reg_dir / "left").mkdir(parents=True, exist_ok=True)
        (reg_dir / "right").mkdir(parents=True, exist_ok=True)
        noise_t = cfg.get("targets.image_noise", float, min_value=0.0)
        mid = cfg.get("registration.marker_id", int, min_value=0)
        tex = scen.layout.texture(mid)
        p_cam, q_used, marker_true, reg_images = [], [], [], {}
        for i, q in enumerate(q_true):
            T_base_marker = robot.fk_flange(q) @ T_flange_marker
            T_cam_marker = invert_transform(T_base_cam) @ T_base_marker
            im_l, im_r = _render_pair(rig_true, [(T_cam_marker, tex)], noise_t, rng)
            write_image(reg_dir / "left" / f"{i:04d}.png", im_l)
            write_image(reg_dir / "right" / f"{i:04d}.png", im_r)
            reg_images[i] = (im_l, im_r)
            found = triangulate_targets(rig, detect_targets(im_l, scen.layout),
                                        detect_targets(im_r, scen.layout), [mid])
            if mid not in found:
                rec.log_text("log/registration", f"visit {i}: marker not seen in both "
                             "images; skipped", level="WARN")
                continue
            p_cam.append(found[mid].X_left)
            q_used.append(q_rep[i])
            marker_true.append(T_base_marker[:3, 3])
        reg = register_rig_to_base(np.array(p_cam), np.array(q_used), robot)
        atomic_write_text(out / "registration.json", json.dumps(jsonable({
            **reg.to_config(), "rms_m": reg.rms, "max_residual_m": reg.max_residual,
            "sigma_rotation_rad": reg.sigma_rotation,
            "sigma_translation_m": reg.sigma_translation, "sigma_marker_m": reg.sigma_marker,
            "n_visits": reg.n_visits, "residuals_m": reg.residuals,
            "q_visits": np.array(q_used)}), indent=2))
        log(f"[{stage}] {reg.n_visits} visits, residual rms {1000 * reg.rms:.3f} mm")
        timings[stage] = time.perf_counter() - t0

        # -- 4. targets ----------------------------------------------------------------------
        stage = "targets"
        t0 = time.perf_counter()
        planes = [(invert_transform(T_base_cam) @ T, scen.layout.texture(k))
                  for k, T in scen.T_base_targets.items()]
        im_l, im_r = _render_pair(rig_true, planes, noise_t, rng)
        (out / "targets").mkdir(exist_ok=True)
        write_image(out / "targets" / "left.png", im_l)
        write_image(out / "targets" / "right.png", im_r)
        found = triangulate_targets(rig, detect_targets(im_l, scen.layout),
                                    detect_targets(im_r, scen.layout),
                                    list(scen.T_base_targets))
        missing = sorted(set(scen.T_base_targets) - set(found))
        if missing:
            rec.log_text("log/targets", f"targets {missing} not found in both images",
                         level="WARN")
        T_bc = reg.T_base_cam
        targets_base = {k: T_bc[:3, :3] @ t.X_left + T_bc[:3, 3] for k, t in found.items()}
        timings[stage] = time.perf_counter() - t0

        # -- 5. guidance ---------------------------------------------------------------------
        stage = "guidance"
        t0 = time.perf_counter()
        log(f"[{stage}] guiding the tool tip to {len(targets_base)} targets over CAN …")
        tool_robot = Puma560(tool=scen.T_flange_tool, safe_workspace=robot.safe_workspace)
        cmd.robot = tool_robot
        cmd.enable()
        moves = []
        tol = cfg.get("robot.arrival_tolerance", float, min_value=1e-7)
        for k, p in targets_base.items():
            t_start = sim.time
            ik = tool_robot.ik(p, q_current=cmd.q_reported)
            cmd.move_to(ik.q)
            reached = tool_robot.fk(cmd.q_reported)[:3, 3]
            arrival = float(np.linalg.norm(reached - p))
            if arrival > tol:
                raise RuntimeError(f"target {k}: the drives report the tool tip "
                                   f"{arrival * 1000:.3f} mm from the goal (> {tol * 1000} mm)")
            truth = scen.T_base_targets[k][:3, 3]
            moves.append({"target": k, "goal_base": p, "reached_base": reached,
                          "true_base": truth, "q": cmd.q_reported.copy(),
                          "ik_position_error": ik.position_error, "arrival_error": arrival,
                          "tool_tip_error_mm": 1000 * float(np.linalg.norm(reached - truth)),
                          "t_start": t_start, "t_end": sim.time, "branch": ik.branch})
        cmd.move_to(robot.qn)
        cmd.stop()
        timings[stage] = time.perf_counter() - t0

        # -- 6. report and recording ----------------------------------------------------------
        stage = "report"
        t0 = time.perf_counter()
        record = cmd.record.arrays()
        cmd.close()
        cmd = None
        sim.close()
        sim = None
        report.update(_report(rc, gt, rig_true, scen, reg, found, moves, timings))
        log_rig_calibration(rec, rc, T_world_left=reg.T_base_cam)
        log_registration(rec, reg, np.array(p_cam), np.array(marker_true), reg_images,
                         T_world_left=reg.T_base_cam, visit_times=t_visit)
        log_targets(rec, found, reg.T_base_cam, scen.T_base_targets, (im_l, im_r))
        log_guidance(rec, tool_robot, record, moves, configs_dir() / "puma560.urdf",
                     t_visit=t_visit)
        timings[stage] = time.perf_counter() - t0
        report["timings_s"] = dict(timings, total=sum(timings.values()))
        atomic_write_text(out / "report.json", json.dumps(jsonable(report), indent=2))
        rec.log_text("log/demo", _report_text(report))
    except KeyboardInterrupt:
        raise
    except Exception as exc:
        rec.log_text("log/demo", f"stage '{stage}' failed: {exc}", level="ERROR")
        raise StageError(stage, exc) from exc
    finally:
        # each release on its own, so that one failing does not skip the others: the arm
        # stops, the bus and the simulator close, the recording gets its footer
        try:
            if cmd is not None:
                try:
                    cmd.stop()
                finally:
                    cmd.close()
        finally:
            try:
                if sim is not None:
                    sim.close()
            finally:
                rec.close()
    return report


def _plan_visits(cfg: _Cfg, robot, scen: Scenario, rng, q_now) -> list[np.ndarray]:
    """Joint vectors at which the flange marker faces the rig, diverse in orientation."""
    from guidance import ForbiddenGoal, Unreachable

    n = cfg.get("registration.visits", int, min_value=6)
    lo = cfg.get("registration.region_min", list, length=3)
    hi = cfg.get("registration.region_max", list, length=3)
    tilt = cfg.get("registration.max_tilt_deg", float, min_value=0.0)
    T_fm = np.eye(4)
    T_fm[:3, 3] = scen.marker_offset
    cam = scen.T_base_cam[:3, 3]
    T_cam_base = invert_transform(scen.T_base_cam)
    out, q = [], np.asarray(q_now, float)
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 5000:
            raise RuntimeError(f"could only plan {len(out)} of {n} marker visits visible to "
                               "the rig; widen registration.region_min/max")
        p = rng.uniform(lo, hi)
        T_bm = _sheet_pose(p, cam, rng, tilt)
        T_cam_marker = T_cam_base @ T_bm
        if not _sheet_visible(scen.rig, T_cam_marker,
                              *_sheet_pixels(scen.rig, T_cam_marker, scen.layout)):
            continue
        try:
            sol = robot.ik(T_bm @ invert_transform(T_fm), q_current=q)
        except (Unreachable, ForbiddenGoal):
            continue
        q = sol.q
        out.append(q)
    return out


def _report(rc, gt, rig_true, scen, reg, found, moves, timings) -> dict:
    from calibration.poses import rvec_from_rotation

    est = rc.rig
    cams = {}
    for side in ("left", "right"):
        c, t = getattr(est, side), getattr(rig_true, side)
        std = rc.stereo.std
        cams[side] = {n: {"estimate": float(c.params[i]), "truth": float(t.params[i]),
                          "error": float(c.params[i] - t.params[i]),
                          "sigma": float(std.get(f"{side}.{n}", 0.0))}
                      for i, n in enumerate(("fx", "fy", "cx", "cy", "skew", "k1", "k2",
                                             "p1", "p2")) if n != "skew"}
    rot_err = float(np.rad2deg(np.linalg.norm(rvec_from_rotation(est.R @ rig_true.R.T))))
    T_err = invert_transform(scen.T_base_cam) @ reg.T_base_cam
    tri = {}
    for k, t in found.items():
        X_true = (invert_transform(scen.T_base_cam) @ scen.T_base_targets[k])[:3, 3]
        tri[k] = {"error_mm": 1000 * float(np.linalg.norm(t.X_left - X_true)),
                  "sigma_mm": 1000 * np.sqrt(np.diag(t.covariance)),
                  "reprojection_px": t.reprojection_error}
    tip = [m["tool_tip_error_mm"] for m in moves]
    return {
        "cameras": cams,
        "stereo": {"rms_px": rc.stereo.rms, "rms_left_px": rc.stereo.rms_left,
                   "rms_right_px": rc.stereo.rms_right, "views": len(rc.detections.views),
                   "baseline_m": est.baseline, "baseline_true_m": rig_true.baseline,
                   "baseline_error_pct": 100 * (est.baseline - rig_true.baseline)
                   / rig_true.baseline, "rotation_error_deg": rot_err,
                   "vertical_disparity_px": rc.vertical_disparity},
        "registration": {"rms_mm": 1000 * reg.rms, "max_mm": 1000 * reg.max_residual,
                         "visits": reg.n_visits,
                         "T_base_cam_rotation_error_deg": float(np.rad2deg(np.linalg.norm(
                             rvec_from_rotation(T_err[:3, :3])))),
                         "T_base_cam_translation_error_mm": 1000 * float(np.linalg.norm(
                             T_err[:3, 3])),
                         "marker_offset_error_mm": 1000 * float(np.linalg.norm(
                             reg.marker_flange - scen.marker_offset))},
        "triangulation": tri,
        "guidance": {"moves": moves, "max_tool_tip_error_mm": max(tip) if tip else None,
                     "targets_reached": len(moves),
                     "targets_total": len(scen.T_base_targets)},
    }


def _report_text(r: dict) -> str:
    lines = ["== rig demo report"]
    for side, c in r["cameras"].items():
        lines.append(f"{side}: " + "  ".join(
            f"{n} {v['estimate']:.4g} ({v['error']:+.2g} ±{v['sigma']:.2g})"
            for n, v in c.items()))
    s = r["stereo"]
    lines.append(f"stereo: rms {s['rms_px']:.3f} px over {s['views']} views, baseline "
                 f"{s['baseline_m'] * 1000:.3f} mm ({s['baseline_error_pct']:+.3f} %), "
                 f"rotation error {s['rotation_error_deg']:.4f}°")
    g = r["registration"]
    lines.append(f"registration: {g['visits']} visits, residual rms {g['rms_mm']:.3f} mm, "
                 f"T_base_cam error {g['T_base_cam_translation_error_mm']:.2f} mm / "
                 f"{g['T_base_cam_rotation_error_deg']:.4f}°, marker offset error "
                 f"{g['marker_offset_error_mm']:.2f} mm")
    for k, t in r["triangulation"].items():
        lines.append(f"target {k}: triangulation error {t['error_mm']:.3f} mm "
                     f"(1σ {np.round(t['sigma_mm'], 3).tolist()} mm)")
    for m in r["guidance"]["moves"]:
        lines.append(f"target {m['target']}: tool tip {m['tool_tip_error_mm']:.3f} mm from the "
                     f"true target ({m['branch']}, arrival {m['arrival_error'] * 1e6:.1f} µm)")
    gg = r["guidance"]
    lines.append(f"reached {gg['targets_reached']}/{gg['targets_total']} targets, worst tool "
                 f"tip error {gg['max_tool_tip_error_mm']:.3f} mm")
    if "timings_s" in r:
        lines.append("timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in
                                              r["timings_s"].items()))
    return "\n".join(lines)
