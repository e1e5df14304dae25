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
   is confirmed from the drives' reported joints (``can.asc`` holds all bus traffic).  With
   ``[closed_loop]`` the tool faces the rig, which then sees the tool marker (a sheet on a
   stalk of the tool) beside the target and the arm's links (capsules) in front of or
   behind them (``DIR/closed_loop/``); the measured gap is closed by up to three more moves
   (:mod:`rig.closed_loop`); the predicted 1σ at the tool tip comes from
   :mod:`rig.accuracy`;
6. ``report``: parameters against ground truth, errors in mm, timings (``report.json``),
   and the rerun recording ``demo.rrd`` of every stage.
"""

from __future__ import annotations

import itertools
import json
import time
import tomllib
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

import numpy as np

from calibration import CameraModel
from calibration.poses import invert_transform, look_at, rotation_from_rvec, transform_from_rt
from guidance.paths import config_path
from rig.errors import DemoConfigError, StageError, quote
from rig.io.atomic import atomic_write_text, write_image
from rig.io.rigfiles import jsonable

if TYPE_CHECKING:  # the heavy imports (Pinocchio, rerun) wait until a stage needs them
    from guidance import DriveCommander, Puma560, RegistrationResult, SimulatedPuma560
    from rig.pipeline import RigCalibration
    from rig.viz.recording import Recording

# --------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------


class DemoConfig:
    """The scenario TOML (``doc``, read from ``path``); :meth:`get` reads a checked value."""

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
                if not np.all(np.isfinite(vals)):
                    raise ValueError("needs finite numbers")
                return np.array(vals)
            if kind is int and (isinstance(node, bool) or float(node) != int(node)):
                raise ValueError("needs an integer")
            val = kind(node)
            if kind is float and not np.isfinite(val):
                raise ValueError("needs a finite number")
        except (TypeError, ValueError, OverflowError) as exc:
            raise DemoConfigError(
                f"{self.path}: '{key}' = {quote(node)} is invalid ({exc}); expected "
                f"{'a list of numbers' if kind is list else kind.__name__}") from None
        if min_value is not None and val < min_value:
            raise DemoConfigError(f"{self.path}: '{key}' = {val} must be ≥ {min_value}")
        return val


def load_config(path=None) -> DemoConfig:
    path = Path(path) if path else config_path("demo.toml")
    if not path.is_file():
        raise DemoConfigError(f"{path}: demo configuration not found")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise DemoConfigError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise DemoConfigError(f"{path}: not a text file (TOML is UTF-8); pass the scenario "
                              "TOML, e.g. a copy of configs/demo.toml") from None
    except OSError as exc:
        raise DemoConfigError(f"{path}: cannot read the demo configuration ({exc.strerror})"
                              ) from None
    return DemoConfig(doc, path)


def _camera(cfg: DemoConfig, side: str) -> CameraModel:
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


def build_scenario(cfg: DemoConfig, rng) -> Scenario:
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


def _render_pair(rig, T_cam_planes, noise, rng, capsules=None, detail=None):
    """Render the planes ``[(T_left_plane, texture)]`` (and the ``capsules`` (A, B, radius),
    left camera frame) in both cameras of ``rig``; ``detail = (supersample, X (N, 3))``
    renders the window framing the left-camera points ``X`` with that finer sampling."""
    from rig.synth.scene import render_planes

    if capsules is None and detail is None:
        left = render_planes(rig.left, T_cam_planes, noise_sigma=noise, rng=rng)
        right = render_planes(rig.right, [(rig.T_right_left @ T, tx) for T, tx in T_cam_planes],
                              noise_sigma=noise, rng=rng)
        return left, right
    views = []
    for cam, T_c_l in ((rig.left, np.eye(4)), (rig.right, rig.T_right_left)):
        R, t = T_c_l[:3, :3], T_c_l[:3, 3]
        planes = [(T_c_l @ pl[0], *pl[1:]) for pl in T_cam_planes]
        caps = None if capsules is None else (capsules[0] @ R.T + t, capsules[1] @ R.T + t,
                                              capsules[2])
        img = render_planes(cam, planes, capsules=caps).astype(float)
        if detail is not None and detail[0] != 3:  # 3: the whole image's own sampling
            uv = cam.project(detail[1] @ R.T + t)
            w, h = cam.image_size
            # on a 32-px lattice: the window (and its cached sample grid) stays put while
            # the tool makes its sub-millimetre corrections
            u0, v0 = np.clip((np.floor(uv.min(axis=0)).astype(int) - 8) // 32 * 32, 0, [w, h])
            u1, v1 = np.clip(-(-(np.ceil(uv.max(axis=0)).astype(int) + 9) // 32) * 32, 0,
                             [w, h])
            if u1 > u0 and v1 > v0:
                img[v0:v1, u0:u1] = render_planes(cam, planes, detail[0], capsules=caps,
                                                  box=(u0, v0, u1, v1))
        img += np.random.default_rng(rng).normal(0, noise, img.shape) if noise > 0 else 0.0
        views.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return views[0], views[1]


# --------------------------------------------------------------------------------------
# The output folder: only what the demo wrote is ever removed
# --------------------------------------------------------------------------------------

#: The demo's record of the files it wrote under ``DIR`` (POSIX paths relative to ``DIR``),
#: rewritten atomically after every stage and when the run ends, however it ends.
MANIFEST = "demo_manifest.json"


def files_under(out: Path) -> set[str]:
    """Every file below ``out`` (recursively), as POSIX paths relative to ``out``."""
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


def write_manifest(out: Path, before: set[str]) -> None:
    """Record the files of this run: those below ``out`` now that were not there at its start
    (``before``, the user's own files once the previous run's are gone)."""
    names = sorted(files_under(out) - before - {MANIFEST})
    atomic_write_text(out / MANIFEST, json.dumps({"written_by": "rig demo", "files": names},
                                                 indent=1))


def manifest_files(out: Path) -> list[str]:
    """The files the previous run recorded in ``out/demo_manifest.json``, each checked to lie
    inside ``out``; raises ``FileExistsError`` (nothing removed) when it cannot be trusted."""
    path = out / MANIFEST
    hint = "so --force removes nothing; empty the folder yourself or choose another --out"
    if not path.is_file():
        raise FileExistsError(f"{out} is not empty and holds no {MANIFEST} (it was not written "
                              f"by this version of rig demo), {hint}")
    try:
        names = json.loads(path.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FileExistsError(f"{path}: unreadable demo manifest ({exc}), {hint}") from None
    root = out.resolve()
    for name in names if isinstance(names, list) else [names]:
        p = PurePosixPath(name) if isinstance(name, str) else None
        if (p is None or p.is_absolute() or ".." in p.parts or not p.parts
                or not (out / p).parent.resolve().is_relative_to(root)):
            raise FileExistsError(f"{path}: entry {name!r} is not a file inside {out}, {hint}")
    return names


def clear_previous_run(out: Path) -> None:
    """Remove the files the previous demo run wrote in ``out`` (from its manifest) and the
    folders that leaves empty; any other file, e.g. the user's own in ``sequences/``, stays."""
    names = manifest_files(out)  # every entry checked before anything goes
    folders = set()
    for name in names:
        path = out / name
        path.unlink(missing_ok=True)
        folders.update(p for p in path.parents if p != out and p.is_relative_to(out))
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):  # deepest first
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    (out / MANIFEST).unlink()


def prepare_output(out: Path, force: bool) -> None:
    """Create ``out``; a non-empty one needs ``force``, and then loses the previous run's files
    only (see :func:`clear_previous_run`)."""
    if out.exists() and any(out.iterdir()):
        if not force:
            raise FileExistsError(f"{out} exists and is not empty; pass --force to replace "
                                  "the files of the previous demo run")
        clear_previous_run(out)
    out.mkdir(parents=True, exist_ok=True)


@dataclass
class StageClock:
    """The stage running now (named if it fails), the seconds of each finished stage, and
    the manifest of ``out`` brought up to date after each stage."""

    out: Path
    before: set[str]
    current: str = "setup"
    timings: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str):
        self.current = name
        t0 = time.perf_counter()
        yield
        self.timings[name] = time.perf_counter() - t0
        write_manifest(self.out, self.before)


# --------------------------------------------------------------------------------------
# The stages
# --------------------------------------------------------------------------------------


@dataclass
class RenderedSequences:
    """Stage 1: the recorded calibration sequences.

    Attributes
    ----------
    ground_truth : dict
        The ``ground_truth.json`` document of :func:`rig.synth.render.make_stereo_sequence`.
    left, right : Path
        The image folders (or videos) of the two cameras.
    """

    ground_truth: dict
    left: Path
    right: Path


def render_sequences(cfg: DemoConfig, out: Path, rig_true, n_frames: int, rng,
                     progress: bool) -> RenderedSequences:
    """Render the calibration board moved through the true rig's view to ``out/sequences``."""
    from rig.synth.render import make_stereo_sequence

    gt = make_stereo_sequence(
        out / "sequences", n_frames=n_frames, seed=int(rng.integers(2**31)),
        fmt=cfg.get("calibration.format", str, default="png"),
        noise=cfg.get("calibration.image_noise", float, min_value=0.0),
        blur=cfg.get("calibration.blur", float, min_value=0.0),
        board=cfg.get("calibration.board", str), rig=rig_true, progress=progress,
        distance=tuple(cfg.get("calibration.distance", list, length=2)),
        max_tilt_deg=cfg.get("calibration.max_tilt_deg", float, min_value=0.0))
    if gt["format"] == "png":
        return RenderedSequences(gt, out / "sequences" / "left", out / "sequences" / "right")
    return RenderedSequences(gt, out / "sequences" / gt["files"]["left"],
                             out / "sequences" / gt["files"]["right"])


def calibrate_from_sequences(cfg: DemoConfig, out: Path, seqs: RenderedSequences,
                             progress: bool) -> RigCalibration:
    """Stage 2: the user's path (detection, two-stage calibration, stereo refinement) on the
    rendered files; writes ``rig.yaml``, ``rig.json`` and ``camera_info/``.

    Returns
    -------
    RigCalibration
    """
    from rig.io.rigfiles import save_camera_info, save_rig
    from rig.pipeline import calibrate_rig

    rc = calibrate_rig(seqs.left, seqs.right, seqs.ground_truth["board"],
                       model=cfg.get("calibration.model", str),
                       max_views=cfg.get("calibration.max_views", int, min_value=3),
                       out_dir=out, progress=progress)
    save_rig(rc.rig, out / "rig.yaml")
    save_rig(rc.rig, out / "rig.json")
    (out / "camera_info").mkdir(exist_ok=True)
    save_camera_info(rc.rig, out / "camera_info")
    return rc


@dataclass
class Arm:
    """The simulated Puma560 on its CAN bus and the commander driving it (stages 3 and 5).

    ``robot`` is the bare arm (flange, no tool) with the table's safe workspace.
    """

    robot: Puma560
    sim: SimulatedPuma560
    cmd: DriveCommander | None


def connect_arm(cfg: DemoConfig, out: Path) -> Arm:
    """Start the simulated drives, connect, configure and enable them; bus traffic goes to
    ``out/can.asc``. On failure whatever was started is released before the error goes on."""
    from guidance import DriveCommander, Puma560, SimulatedPuma560
    from guidance.robot import SafeWorkspace

    robot = Puma560(safe_workspace=SafeWorkspace(z_min=cfg.get("robot.table_height", float)))
    cycle = cfg.get("robot.cycle_time", float, min_value=1e-4)
    bus = cfg.doc.get("robot", {}).get("bus", {"interface": "virtual"})
    if not isinstance(bus, dict) or not isinstance(bus.get("interface"), str):
        raise DemoConfigError(f"{cfg.path}: 'robot.bus' must be a table with an "
                              f"'interface' (e.g. {{ interface = \"virtual\" }}), got {bus!r}")
    bus = dict(bus)
    sim_bus = None if bus.get("interface") == "virtual" and "channel" not in bus else bus
    arm = Arm(robot, SimulatedPuma560(robot, bus_config=sim_bus, cycle_time=cycle).start(), None)
    try:
        arm.cmd = DriveCommander(robot, arm.sim.bus_config, cycle_time=cycle,
                                 log_path=out / "can.asc")
        arm.cmd.connect()
        arm.cmd.configure()
        arm.cmd.enable()
    except BaseException:
        release_arm(arm)
        raise
    return arm


def release_arm(arm: Arm, stop: bool = True) -> None:
    """Quick-stop the arm (unless ``stop`` is false: it already holds still), close the bus
    and the simulator; each release on its own, so that one failing does not skip the rest."""
    try:
        if arm.cmd is not None:
            try:
                if stop:
                    arm.cmd.stop()
            finally:
                arm.cmd.close()
    finally:
        arm.sim.close()


@dataclass
class MarkerRegistration:
    """Stage 3: the rig registered to the arm's base from the flange marker's visits.

    Attributes
    ----------
    result : guidance.RegistrationResult
        ``T_base_cam`` and the marker offset as solved.
    p_cam : ndarray, shape (M, 3)
        The marker triangulated in the left camera frame (m), visits where both cameras saw it.
    marker_true_base : ndarray, shape (M, 3)
        Its true position in the base frame (m), same visits.
    images : dict[int, tuple[ndarray, ndarray]]
        Every visit's rendered (left, right) images, by visit index.
    t_visit : list[float]
        Simulator time of each visit (s).
    """

    result: RegistrationResult
    p_cam: np.ndarray
    marker_true_base: np.ndarray
    images: dict
    t_visit: list


def register_with_marker(cfg: DemoConfig, out: Path, scen: Scenario, rig, arm: Arm, rng,
                         rec) -> MarkerRegistration:
    """Drive the arm through the planned marker visits, render what the true rig sees at each
    (``out/registration/{left,right}/NNNN.png``), triangulate the marker with the calibrated
    ``rig`` and solve ``T_base_cam`` and the marker offset (``out/registration.json``)."""
    from guidance import register_rig_to_base
    from rig.io.registration import save_registration
    from rig.synth.scene import detect_targets, triangulate_targets

    arm.cmd.stop()  # hold still while the visits are planned (see drive_to)
    visits = _plan_visits(cfg, arm.robot, scen, rng, arm.cmd.q_reported, plan=arm.cmd.plan)
    q_rep, q_true, t_visit = [], [], []
    sigma_q = cfg.get("robot.repeatability", float, default=0.0, min_value=0.0)
    for q in visits:
        drive_to(arm, q)
        q_rep.append(arm.cmd.q_reported.copy())
        q_true.append(_settle(arm, sigma_q, rng))
        t_visit.append(arm.sim.time)
    arm.cmd.stop()  # hold still (quick stop) while the vision runs
    reg_dir = out / "registration"
    (reg_dir / "left").mkdir(parents=True, exist_ok=True)
    (reg_dir / "right").mkdir(parents=True, exist_ok=True)
    noise = cfg.get("targets.image_noise", float, min_value=0.0)
    mid = cfg.get("registration.marker_id", int, min_value=0)
    tex = scen.layout.texture(mid)
    T_flange_marker = np.eye(4)
    T_flange_marker[:3, 3] = scen.marker_offset
    p_cam, q_used, marker_true, images = [], [], [], {}
    for i, q in enumerate(q_true):
        T_base_marker = arm.robot.fk_flange(q) @ T_flange_marker
        T_cam_marker = invert_transform(scen.T_base_cam) @ T_base_marker
        im_l, im_r = _render_pair(scen.rig, [(T_cam_marker, tex)], noise, rng)
        write_image(reg_dir / "left" / f"{i:04d}.png", im_l)
        write_image(reg_dir / "right" / f"{i:04d}.png", im_r)
        images[i] = (im_l, im_r)
        found = triangulate_targets(rig, detect_targets(im_l, scen.layout),
                                    detect_targets(im_r, scen.layout), [mid])
        if mid not in found:
            rec.log_text("log/registration", f"visit {i}: marker not seen in both "
                         "images; skipped", level="WARN", t=t_visit[i])
            continue
        p_cam.append(found[mid].X_left)
        q_used.append(q_rep[i])
        marker_true.append(T_base_marker[:3, 3])
    reg = register_rig_to_base(np.array(p_cam), np.array(q_used), arm.robot)
    save_registration(out / "registration.json", reg, q_used)
    return MarkerRegistration(reg, np.array(p_cam), np.array(marker_true), images, t_visit)


@dataclass
class TargetsSeen:
    """Stage 4: the target sheets the rig found.

    Attributes
    ----------
    found : dict[int, rig.synth.scene.TriangulatedTarget]
        By marker id, triangulated in the left camera frame.
    base : dict[int, ndarray]
        Their positions (3,) in the base frame (m), through the registered ``T_base_cam``.
    images : tuple[ndarray, ndarray]
        The rendered (left, right) images.
    """

    found: dict
    base: dict
    images: tuple


def locate_targets(cfg: DemoConfig, out: Path, scen: Scenario, rig, T_base_cam: np.ndarray,
                   rng, rec) -> TargetsSeen:
    """Render the workspace's target sheets as the true rig sees them (``out/targets/``),
    detect and triangulate them with the calibrated ``rig`` and map them into the base frame
    with the registered ``T_base_cam``."""
    from rig.synth.scene import detect_targets, triangulate_targets

    planes = [(invert_transform(scen.T_base_cam) @ T, scen.layout.texture(k))
              for k, T in scen.T_base_targets.items()]
    noise = cfg.get("targets.image_noise", float, min_value=0.0)
    im_l, im_r = _render_pair(scen.rig, planes, noise, rng)
    (out / "targets").mkdir(exist_ok=True)
    write_image(out / "targets" / "left.png", im_l)
    write_image(out / "targets" / "right.png", im_r)
    found = triangulate_targets(rig, detect_targets(im_l, scen.layout),
                                detect_targets(im_r, scen.layout), list(scen.T_base_targets))
    missing = sorted(set(scen.T_base_targets) - set(found))
    if missing:
        rec.log_text("log/targets", f"targets {missing} not found in both images",
                     level="WARN")
    base = {k: T_base_cam[:3, :3] @ t.X_left + T_base_cam[:3, 3] for k, t in found.items()}
    return TargetsSeen(found, base, (im_l, im_r))


@dataclass
class Move:
    """Stage 5: one move of the tool tip to a target (base frame; m, rad, s).

    ``goal_base`` is where the rig put the target, ``reached_base`` where the drives' reported
    joints put the tool tip (after the last correction), ``true_base`` the target's true
    position; ``arrival_error`` is reached − goal (m), ``tool_tip_error_mm`` the true tool
    tip (the joints as they settled, see ``robot.repeatability``) − true target (mm), after
    the closed loop, ``open_loop_error_mm`` the same before it; ``corrections`` the moves the
    loop made, ``gaps_mm`` the gap it measured before each (and after the last),
    ``loop_status`` how it ended; ``q`` (6,) the reported joints; ``t_start``, ``t_end``
    simulator times; ``branch`` the IK branch; ``path`` the trajectory's kind of the last
    move (``"line"``: a straight tool line, ``"quintic"``: joint space, see
    ``guidance.trajectory.plan_move``); ``tool_tip_sigma_mm`` the predicted 1σ of the tip's
    error, open and closed loop (:mod:`rig.accuracy`); ``path_deviation_mm`` how far the tool
    tip (FK of the reported joints) left the straight segment from where it was at
    ``t_start`` (the previous target) to ``reached_base``, every move to this target and
    its corrections included.
    """

    target: int
    goal_base: np.ndarray
    reached_base: np.ndarray
    true_base: np.ndarray
    q: np.ndarray
    ik_position_error: float
    arrival_error: float
    tool_tip_error_mm: float
    t_start: float
    t_end: float
    branch: str
    path: str = ""
    open_loop_error_mm: float = float("nan")
    corrections: int = 0
    gaps_mm: list = field(default_factory=list)
    loop_status: str = "off"
    tool_tip_sigma_mm: dict = field(default_factory=dict)
    path_deviation_mm: float = float("nan")


@dataclass
class Guidance:
    """Stage 5: the arm with its tool (``guidance.Puma560``), the moves in target order and
    the closed loop's observations (``loop_steps``: per target, one dict per observation
    with its ``t``, measured ``gap_base`` (m), ``tip_base``, ``target_base`` and
    ``images`` (left, right))."""

    tool_robot: Puma560
    moves: list[Move]
    loop_steps: dict = field(default_factory=dict)


@dataclass
class LoopSetup:
    """What the closed loop of stage 5 needs (:mod:`rig.closed_loop`).

    ``rig`` is the calibrated rig, ``reg`` the registration, ``seen`` stage 4's sightings;
    ``T_tool_marker`` the tool marker's sheet in the tool frame, ``stalk_tool`` (3, 3) the
    polyline (tool frame, m) of the stalk that holds it; ``tolerance``, ``max_step`` (m);
    ``target_planes`` the true target sheets (left camera frame) the renderer draws.
    """

    rig: object
    reg: RegistrationResult
    seen: TargetsSeen
    scen: Scenario
    marker_id: int
    T_tool_marker: np.ndarray
    stalk_tool: np.ndarray
    tolerance: float
    max_corrections: int
    max_step: float
    supersample: int
    noise: float
    rng: object
    target_planes: list


def loop_setup(cfg: DemoConfig, scen: Scenario, rig, reg: RegistrationResult,
               seen: TargetsSeen, rng) -> LoopSetup | None:
    """The closed loop's set-up from ``[closed_loop]`` (``None`` when it is disabled)."""
    from rig.closed_loop import tool_marker_pose

    if not cfg.get("closed_loop.enabled", bool, default=True):
        return None
    mid = cfg.get("closed_loop.tool_marker_id", int, min_value=0)
    if mid in scen.T_base_targets or mid == cfg.get("registration.marker_id", int):
        raise DemoConfigError(f"{cfg.path}: 'closed_loop.tool_marker_id' = {mid} is already a "
                              "target's or the registration marker's id; choose another")
    p = cfg.get("closed_loop.tool_marker_offset", list, length=3)
    tilt = np.deg2rad(cfg.get("closed_loop.tool_marker_tilt_deg", float, default=0.0))
    T_tool_marker = tool_marker_pose(p, tilt)
    # the stalk: from the probe 4 cm behind the tip out to behind the marker's centre (1 cm
    # behind its face, so that the sheet hides its end)
    stalk = np.array([[0.0, 0.0, -0.04], [p[0], p[1], -0.04], p + 0.01 * T_tool_marker[:3, 2]])
    T_cam_base = invert_transform(scen.T_base_cam)
    return LoopSetup(rig, reg, seen, scen, mid, T_tool_marker, stalk,
                     cfg.get("closed_loop.tolerance", float, min_value=1e-6),
                     cfg.get("closed_loop.max_corrections", int, min_value=0),
                     cfg.get("closed_loop.max_step", float, default=0.01, min_value=1e-4),
                     cfg.get("closed_loop.supersample", int, min_value=1),
                     cfg.get("targets.image_noise", float, min_value=0.0), rng,
                     [(T_cam_base @ T, scen.layout.texture(k), scen.layout.outline()[:, :2])
                      for k, T in scen.T_base_targets.items()])


def _found_sheet_boxes(t, layout) -> np.ndarray:
    """Image boxes (2, 4) of a sighted sheet (``TriangulatedTarget``): its outline mapped by
    the homography of its detected saddles, in the left and right images."""
    import cv2

    uvs = []
    for uv in (t.uv_left, t.uv_right):
        H, _ = cv2.findHomography(layout.saddles(), uv)
        uvs.append(cv2.perspectiveTransform(layout.outline()[None, :, :2], H)[0])
    return _image_boxes(uvs, pad=2.0)


def _hidden_by_arm(rig, capsules_cam, boxes, depth: float) -> bool:
    """Whether a capsule (left camera frame) nearer than ``depth`` (m) reaches into one of
    ``boxes`` ((2, 4) each) in either image: each capsule sampled at 16 points along its
    axis, each a disc of its radius's projected size."""
    A, B, r = capsules_cam
    s = np.linspace(0.0, 1.0, 16)[:, None, None]
    X = (A[None] + s * (B - A)[None]).reshape(-1, 3)
    rad = np.broadcast_to(r, (16, len(r))).reshape(-1)
    near = X[:, 2] < depth
    if not near.any():
        return False
    X, rad = X[near], rad[near]
    for side, cam, Xc in ((0, rig.left, X), (1, rig.right, X @ rig.R.T + rig.T)):
        uv = cam.project(Xc)
        pad = cam.K[0, 0] * rad / Xc[:, 2]
        for box in boxes:
            b = box[side]
            if np.any((uv[:, 0] + pad > b[0]) & (uv[:, 0] - pad < b[2])
                      & (uv[:, 1] + pad > b[1]) & (uv[:, 1] - pad < b[3])):
                return True
    return False


def facing_goals(loop: LoopSetup, k: int, p_base: np.ndarray, tool_robot, q_now):
    """The tool poses for target ``k`` at ``p_base`` (base frame, m) from which the rig sees
    the tool marker beside the target: the tool's z axis at the rig (or tilted from it by
    up to 60° where the wrist needs it), rolled about it until the marker lies inside both
    images, clear of the target's sheet and not hidden by the arm (judged with the
    calibrated rig and the registration, no ground truth).  Yields ``(T_base_tool,
    IKSolution)``, best first (marker seen nearest its normal), lazily: the poses that
    also keep the marker off the other targets' sheets, then (once those are exhausted)
    those where it lies in front of another sheet, and last those where it may lie behind
    one."""
    from guidance import ForbiddenGoal, Unreachable
    from rig.closed_loop import facing_tool_goal
    from rig.synth.arm import arm_capsules

    T_base_cam = loop.reg.T_base_cam
    T_cam_base = invert_transform(T_base_cam)
    layout = loop.scen.layout
    found = loop.seen.found
    boxes = {j: _found_sheet_boxes(t, layout) for j, t in found.items()}
    turns = np.deg2rad(np.arange(0, 360, 45))
    cands = []
    for tilt, azimuth, roll in itertools.product(np.deg2rad([0, 15, 30, 45, 60]), turns, turns):
        if tilt > 0 or azimuth == 0:  # without a tilt the azimuth does not matter
            T_goal = facing_tool_goal(p_base, T_base_cam, roll, tilt, azimuth)
            T_cam_marker = T_cam_base @ T_goal @ loop.T_tool_marker
            view = T_cam_marker[:3, 3] / np.linalg.norm(T_cam_marker[:3, 3])
            incidence = float(np.arccos(np.clip(view @ T_cam_marker[:3, 2], -1, 1)))
            if incidence < np.deg2rad(35):  # the marker seen at most 35° off its normal
                cands.append((incidence, T_goal, T_cam_marker))
    fallback, behind = [], []
    for _, T_goal, T_cam_marker in sorted(cands, key=lambda c: c[0]):
        X, uvs = _sheet_pixels(loop.rig, T_cam_marker, layout)
        box = _image_boxes(uvs, pad=2.0)
        if not _sheet_visible(loop.rig, T_cam_marker, X, uvs) or _overlap(box, boxes[k]):
            continue
        try:
            ik = tool_robot.ik(T_goal, q_current=q_now)
        except (Unreachable, ForbiddenGoal):
            continue
        A, B, r = (c[:5] for c in arm_capsules(tool_robot, ik.q))  # the links, not the tool
        caps = (A @ T_cam_base[:3, :3].T + T_cam_base[:3, 3],
                B @ T_cam_base[:3, :3].T + T_cam_base[:3, 3], r)
        depth = min(X[:, 2].min(), loop.seen.found[k].X_left[2] - 0.07)
        if _hidden_by_arm(loop.rig, caps, [box, boxes[k]], depth):
            continue
        over = [j for j, b in boxes.items() if j != k and _overlap(box, b)]
        if not over:
            yield T_goal, ik
        elif all(X[:, 2].max() + 0.01 < found[j].saddles[:, 2].min() for j in over):
            fallback.append((T_goal, ik))
        else:  # the boxes overlap, the sheets may not: the last resort
            behind.append((T_goal, ik))
    yield from fallback
    yield from behind


def observe_gap(loop: LoopSetup, k: int, tool_robot, q_reported, q_true) -> dict:
    """Render what the true rig sees with the arm at its true joints ``q_true`` (links as
    capsules, the tool marker on its stalk, every target sheet), detect and triangulate
    target ``k`` and the tool marker with the calibrated rig and measure the gap
    (:func:`rig.closed_loop.tool_tip_gap`, with FK of ``q_reported``).

    Returns
    -------
    dict
        ``images`` (left, right); when both sheets were seen also ``gap_base`` (3,),
        ``tip_base``, ``target_base`` (base frame, m) and ``target``, ``marker``
        (``TriangulatedTarget``, covariances for 1 px of corner noise).
    """
    from rig.closed_loop import tool_tip_gap
    from rig.synth.arm import arm_capsules
    from rig.synth.scene import detect_targets, triangulate_targets

    scen, layout = loop.scen, loop.scen.layout
    T_cam_base = invert_transform(scen.T_base_cam)  # the truth: this is the renderer
    T_cam_marker = T_cam_base @ tool_robot.fk(q_true) @ loop.T_tool_marker
    A, B, r = arm_capsules(tool_robot, q_true, loop.stalk_tool)
    R, t = T_cam_base[:3, :3], T_cam_base[:3, 3]
    T_cam_target = T_cam_base @ scen.T_base_targets[k]
    frame = np.vstack([layout.outline() @ T[:3, :3].T + T[:3, 3]
                       for T in (T_cam_target, T_cam_marker)])
    images = _render_pair(scen.rig, [*loop.target_planes, (T_cam_marker,
                                                            layout.texture(loop.marker_id),
                                                            layout.outline()[:, :2])],
                          loop.noise, loop.rng, (A @ R.T + t, B @ R.T + t, r),
                          (loop.supersample, frame))
    found = triangulate_targets(loop.rig, detect_targets(images[0], layout),
                                detect_targets(images[1], layout), [k, loop.marker_id],
                                pixel_sigma=1.0)
    obs = {"images": images}
    if k in found and loop.marker_id in found:
        T_est = loop.reg.T_base_cam
        R_base_tool = tool_robot.fk(q_reported)[:3, :3]
        gap = tool_tip_gap(found[k].X_left, found[loop.marker_id].X_left, T_est[:3, :3],
                           R_base_tool, loop.T_tool_marker[:3, 3])
        target_base = T_est[:3, :3] @ found[k].X_left + T_est[:3, 3]
        obs.update(gap_base=gap, target_base=target_base, tip_base=target_base - gap,
                   target=found[k], marker=found[loop.marker_id])
    return obs


def _settle(arm: Arm, sigma_q: float, rng) -> np.ndarray:
    """The joints (6,) where the arm really stopped: the simulator's, off by the arm's
    repeatability (``sigma_q`` rad, 1σ per joint) that its encoders do not see."""
    return arm.sim.q.copy() + (rng.normal(0.0, sigma_q, 6) if sigma_q > 0 else 0.0)


def drive_to(arm: Arm, q_goal, mode: str = "auto"):
    """Plan (``mode`` as :meth:`guidance.DriveCommander.plan`) and check the move to
    ``q_goal`` (6,) (rad) while the drives hold still, then enable them and stream it;
    returns the ``JointTrajectory``.

    Enabled drives fault (EMCY 0x8700 SYNC_LOST) when no SYNC comes for their watchdog's
    second, and planning (IK, the path, its collision check) takes that long on a loaded
    machine; quick-stopped, at rest, they are not watched.  So, as ``guidance.guide`` plans
    before it enables, the path is checked before anything moves and streamed unchanged
    (``stream`` refuses one that does not start at the reported joints)."""
    arm.cmd.stop()
    traj = arm.cmd.plan(q_goal, mode=mode)
    arm.cmd.enable()
    return arm.cmd.stream(traj)


def _move_checked(arm: Arm, tool_robot, goal, tol: float, what: str, mode: str = "auto"):
    """IK for ``goal`` ((3,) or (4, 4)) while the drives hold still, drive there
    (:func:`drive_to` with ``mode``), confirm from the reported joints; returns
    ``(IKSolution, reached (3,), arrival error (m), trajectory kind)``."""
    p = np.asarray(goal, float)
    p = p[:3, 3] if p.shape == (4, 4) else p
    from guidance import BranchChange

    arm.cmd.stop()
    ik = tool_robot.ik(goal, q_current=arm.cmd.q_reported)
    try:
        traj = drive_to(arm, ik.q, mode)
    except BranchChange:  # refused as it was planned, before anything moved
        if mode != "line":
            raise
        traj = drive_to(arm, ik.q, "joint")
    reached = tool_robot.fk(arm.cmd.q_reported)[:3, 3]
    arrival = float(np.linalg.norm(reached - p))
    if arrival > tol:
        raise RuntimeError(f"{what}: the drives report the tool tip {arrival * 1000:.3f} mm "
                           f"from the goal (> {tol * 1000} mm)")
    return ik, reached, arrival, traj.kind


def close_the_loop(loop: LoopSetup, arm: Arm, tool_robot, k: int, T_goal, q_true, tol: float,
                   sigma_q: float):
    """Observe the gap at target ``k`` and move to close it until it is ≤ ``loop.tolerance``
    or ``loop.max_corrections`` moves are made (then one last look measures what is left).
    Each look places the target at the tip (FK of the reported joints) plus the gap; the
    tool goes to the mean of those places so far.

    A wrong move is worse than none, so every correction must be consistent with what the
    loop knows, else the loop stops where it is and says why:

    - the first look's gap must be no larger than ``loop.max_step`` (a mistaken sighting
      would drive the tool into the sheet) nor than :data:`CONSISTENT_SIGMAS` times the 1σ
      of what the open-loop move and the look together leave
      (:func:`predicted_tip_sigma`, from this look's own residuals), and that look must be
      surer than the open-loop move;
    - after a correction the measured gap must have shrunk (else the looks disagree by
      more than the gap: moving by them would walk, not converge);
    - the commanded move itself is bounded by ``loop.max_step``.

    Returns
    -------
    q_true : array, shape (6,)
        The true joints after the last move.
    steps : list of dict
        One per observation (:func:`observe_gap`'s, with ``t`` the simulator time).
    status : str
    corrections : int
        The moves made.
    last : tuple
        ``(ik, reached, arrival, path)`` of the last move (``None`` × 4 when none was
        made).
    """
    steps, n, last = [], 0, (None, None, None, None)
    while True:
        arm.cmd.stop()  # hold still (quick stop) while the vision runs: no SYNC is lost
        obs = observe_gap(loop, k, tool_robot, arm.cmd.q_reported, q_true)
        obs["t"] = arm.sim.time
        steps.append(obs)
        if "gap_base" not in obs:
            return q_true, steps, "the tool marker or the target was not seen", n, last
        gap = float(np.linalg.norm(obs["gap_base"]))
        if gap <= loop.tolerance:
            return q_true, steps, "closed", n, last
        if n == loop.max_corrections:
            return q_true, steps, f"gap {1000 * gap:.3f} mm after {n} corrections", n, last
        if gap > loop.max_step:
            return q_true, steps, (f"gap {1000 * gap:.2f} mm exceeds closed_loop.max_step "
                                   f"({1000 * loop.max_step:.1f} mm): not corrected"), n, last
        if n == 0:  # is the rig's look at the gap worth more than the open-loop move?
            pred = predicted_tip_sigma(loop, k, tool_robot, arm.cmd.q_reported, sigma_q, obs)
            s_open, s_closed = pred["open_loop"]["norm"], pred["closed_loop"]["norm"]
            if s_closed >= s_open:
                return q_true, steps, (f"not corrected: the measured gap (predicted 1σ "
                                       f"{s_closed:.3f} mm) is no surer than the open-loop "
                                       f"move (1σ {s_open:.3f} mm)"), n, last
            bound = CONSISTENT_SIGMAS * np.hypot(s_open, s_closed)
            if 1000 * gap > bound:
                return q_true, steps, (f"not corrected: the measured gap {1000 * gap:.3f} mm "
                                       f"exceeds {CONSISTENT_SIGMAS:g}σ ({bound:.3f} mm) of "
                                       "what the open-loop move can leave"), n, last
        else:
            prev = float(np.linalg.norm(steps[-2]["gap_base"]))
            if gap >= prev:
                return q_true, steps, (f"stopped: the measured gap did not shrink "
                                       f"({1000 * prev:.3f} → {1000 * gap:.3f} mm)"), n, last
        # every look places the target at tip + gap, the tip known from the drives to µm:
        # the looks' mean is the goal (the marker's errors, new at each pose, average out)
        tip = tool_robot.fk(arm.cmd.q_reported)[:3, 3]
        obs["target_by_tip"] = tip + obs["gap_base"]
        T_goal = T_goal.copy()
        T_goal[:3, 3] = np.mean([o["target_by_tip"] for o in steps if "target_by_tip" in o],
                                axis=0)
        step = float(np.linalg.norm(T_goal[:3, 3] - tip))
        if step > loop.max_step:  # the mean of bounded gaps cannot be farther; kept as a guard
            return q_true, steps, (f"not corrected: the move {1000 * step:.2f} mm exceeds "
                                   "closed_loop.max_step"), n, last
        last = _move_checked(arm, tool_robot, T_goal, tol, f"target {k}, correction {n + 1}")
        q_true = _settle(arm, sigma_q, loop.rng)
        n += 1


#: How many (predicted) σ of the open-loop move and the first look together a measured gap
#: may reach before the loop refuses to move by it: at 5σ fewer than one true gap in 10⁶ is
#: refused (that many if all the variance lies along one axis), a gross mis-sighting always.
CONSISTENT_SIGMAS = 5.0


def predicted_tip_sigma(loop: LoopSetup | None, k: int, tool_robot, q, sigma_q: float,
                        last_obs: dict | None) -> dict:
    """Predicted 1σ of the tool tip's error at target ``k`` (:mod:`rig.accuracy`), open loop
    and (when ``last_obs`` measured a gap) closed loop; the corner noise of each is pooled
    from the residuals of its own sightings."""
    from rig.accuracy import (
        closed_loop_tip_covariance,
        open_loop_tip_covariance,
        pixel_sigma_from_residuals,
        repeatability_covariance,
        sigma_summary,
    )
    from rig.synth.scene import triangulate_targets

    if loop is None:
        return {}
    found, reg = loop.seen.found, loop.reg
    R = reg.T_base_cam[:3, :3]
    cov_arm = repeatability_covariance(tool_robot, q, sigma_q)
    s_open = pixel_sigma_from_residuals([t.reprojection_error for t in found.values()],
                                        [len(t.saddles) for t in found.values()])
    t = triangulate_targets(loop.rig, {k: found[k].uv_left}, {k: found[k].uv_right},
                            pixel_sigma=s_open)[k]
    out = {"open_loop": sigma_summary(open_loop_tip_covariance(
        R, t.covariance, reg.covariance, t.X_left, cov_arm)), "pixel_sigma_open": s_open}
    if last_obs is not None and "gap_base" in last_obs:
        tk, tm = last_obs["target"], last_obs["marker"]
        s = pixel_sigma_from_residuals([tk.reprojection_error, tm.reprojection_error],
                                       [len(tk.saddles), len(tm.saddles)])
        lever = tool_robot.fk(q)[:3, :3] @ loop.T_tool_marker[:3, 3]
        out["closed_loop"] = sigma_summary(closed_loop_tip_covariance(
            R, s**2 * tk.covariance, s**2 * tm.covariance, reg.covariance, lever, cov_arm))
        out["pixel_sigma_closed"] = s
    return out


#: The poses of the tool from which the loop tries to see its marker beside a target before
#: it settles for the open-loop move.
VIEWS_TRIED = 3


def _next_pose(arm: Arm, poses):
    """The next pose from :func:`facing_goals` (``None`` when there is none, or no loop):
    the drives hold still meanwhile, as the planning takes longer than they wait for a
    SYNC (the next move enables them, :func:`drive_to`)."""
    if poses is None:
        return None
    arm.cmd.stop()
    return next(poses, None)


#: How far (m) the planned tool tip may leave the straight segment of a move from one
#: target to the next (or between poses at one target) for the move to count as straight
#: (issue 11 allows 5 cm; a straight tool line keeps it within 1 mm).
PATH_TOLERANCE = 0.01


def segment_deviation_mm(P: np.ndarray, a, b) -> float:
    """The largest distance (mm) of the points ``P`` (N, 3) from the segment ``a``–``b``
    (3,) (m)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    s = np.clip((P - a) @ d / max(float(d @ d), 1e-18), 0.0, 1.0)
    return 1000 * float(np.linalg.norm(P - a - s[:, None] * d, axis=1).max(initial=0.0))


def _line_or_none(tool_robot, dt: float, q0, q1):
    """The straight tool line from ``q0`` to ``q1`` (6,) (:func:`guidance.trajectory.
    plan_move`, ``mode="line"``), None when the arm cannot follow it."""
    from guidance import BranchChange, UnsafePath
    from guidance.trajectory import plan_move

    try:
        return plan_move(tool_robot, q0, q1, dt, mode="line")
    except (BranchChange, UnsafePath):
        return None


def _path_option(arm: Arm, tool_robot, T_goal):
    """How the tool gets from the reported joints to ``T_goal`` (4, 4) along the straight
    segment between the tips, if it can: ``(IKSolution, legs, deviation (mm),
    trajectories)``, ``legs`` the ``(T_base_tool, mode)`` moves for :func:`_move_checked`.

    One straight tool line; else two, one turning the tool about its tip and one moving it
    with its orientation fixed, in either order (a line that turns and moves at once can
    run into a joint limit: an elbow folded to its limit by a pose facing the rig); else a
    joint-space quintic, ``deviation`` how far its tip leaves the segment.  None when
    ``T_goal`` is out of reach.  The paths are not yet checked for collisions."""
    from guidance import ForbiddenGoal, Unreachable
    from guidance.trajectory import plan_move

    q0, dt = arm.cmd.q_reported, arm.cmd.cycle_time
    T0 = tool_robot.fk(q0)
    try:
        ik = tool_robot.ik(T_goal, q_current=q0)
    except (Unreachable, ForbiddenGoal):
        return None

    def dev(trajs):
        P = np.vstack([tool_robot.fk_batch(t.q)[:, :3, 3] for t in trajs])
        return segment_deviation_mm(P, T0[:3, 3], T_goal[:3, 3])

    line = _line_or_none(tool_robot, dt, q0, ik.q)
    if line is not None:
        return ik, [(T_goal, "line")], dev([line]), [line]
    for R, t in ((T0[:3, :3], T_goal[:3, 3]), (T_goal[:3, :3], T0[:3, 3])):
        V = np.eye(4)
        V[:3, :3], V[:3, 3] = R, t
        try:
            ik_v = tool_robot.ik(V, q_current=q0)
            ik_g = tool_robot.ik(T_goal, q_current=ik_v.q)
        except (Unreachable, ForbiddenGoal):
            continue
        first = _line_or_none(tool_robot, dt, q0, ik_v.q)
        second = None if first is None else _line_or_none(tool_robot, dt, ik_v.q, ik_g.q)
        if second is not None:
            return ik_g, [(V, "line"), (T_goal, "line")], dev([first, second]), [first, second]
    quintic = plan_move(tool_robot, q0, ik.q, dt, mode="joint")
    return ik, [(T_goal, "joint")], dev([quintic]), [quintic]


def _collision_free(arm: Arm, trajs) -> bool:
    """Whether the commander's path check passes every trajectory of ``trajs``."""
    from guidance import UnsafePath

    try:
        for traj in trajs:
            arm.cmd.check(traj)
    except UnsafePath:
        return False
    return True


def straight_first(poses, arm: Arm, tool_robot, from_home: bool):
    """``(T_base_tool, IKSolution, legs, deviation_mm)`` for each ``(T_base_tool,
    IKSolution)`` of ``poses`` (:func:`facing_goals`) whose path from where the arm is
    (when the pose is drawn; :func:`_path_option`) passes the collision check, reordered:
    those whose tool tip stays within :data:`PATH_TOLERANCE` of the straight segment as
    they come, then the others, least deviation first.

    Issue 11 wants the tool path between neighbouring targets within 5 cm of the straight
    segment; a pose on another IK branch than the arm's (a wrist flip, the shoulder turned
    back) or whose line crosses a singularity or a joint limit needs a joint-space quintic,
    which left it by 41-1338 mm on seeds 57, 63, 88, 123 and 256 of the default demo when
    the best-facing pose was taken.  The first pose of the first target (``from_home``:
    from the arm's nominal pose, not a target) is taken as it comes (one leg, ``"auto"``,
    deviation NaN)."""
    later = []
    for T_goal, ik in poses:
        if from_home:
            from_home = False
            yield T_goal, ik, [(T_goal, "auto")], float("nan")
            continue
        opt = _path_option(arm, tool_robot, T_goal)
        if opt is None:
            continue
        if opt[2] <= 1000 * PATH_TOLERANCE:
            if _collision_free(arm, opt[3]):
                yield T_goal, *opt[:3]
        else:
            later.append(T_goal)
    # from where the arm is now (it may have moved since they were drawn)
    opts = [(T, _path_option(arm, tool_robot, T)) for T in later]
    for T_goal, opt in sorted(((T, o) for T, o in opts if o is not None),
                              key=lambda c: c[1][2]):
        if _collision_free(arm, opt[3]):
            yield T_goal, *opt[:3]


#: Turns (rotation vectors in the tool frame, rad) of the tool's orientation that
#: :func:`_open_loop_option` tries when neither the kept nor the IK's orientation gives a
#: straight move: turned about its tip first, the tool may then move along the segment
#: where the kept orientation runs the wrist into its singularity or the elbow into its
#: limit (seed 777 of the default demo: 4 of these 18 turns do, the others not).
OPEN_LOOP_TURNS = tuple(np.deg2rad(a) * np.eye(3)[axis] for a in (30, -30, 60, -60, 90, -90)
                        for axis in range(3))


def _open_loop_option(arm: Arm, tool_robot, p):
    """``(legs, deviation_mm)`` (:func:`_path_option`) of the tool tip's move to ``p`` (3,)
    (base frame, m) without the closed loop, the tool's orientation kept, else the one of
    the tool-point IK nearest the joints (an elbow at its limit may not keep it), else the
    kept one turned by :data:`OPEN_LOOP_TURNS`: the first within :data:`PATH_TOLERANCE` of
    the straight segment, else the one that leaves it least; its path passes the
    collision check.  None when none does.  The drives hold still meanwhile."""
    from guidance import ForbiddenGoal, Unreachable

    arm.cmd.stop()
    q = arm.cmd.q_reported
    kept = tool_robot.fk(q)
    kept[:3, 3] = p

    def cands():
        yield kept
        try:
            yield tool_robot.fk(tool_robot.ik(p, q_current=q).q)
        except (Unreachable, ForbiddenGoal):
            pass
        for rvec in OPEN_LOOP_TURNS:
            T = kept.copy()
            T[:3, :3] = kept[:3, :3] @ rotation_from_rvec(rvec)
            yield T

    best = None
    for T in cands():
        o = _path_option(arm, tool_robot, T)
        if o is None or (best is not None and o[2] >= best[1]):
            continue
        if _collision_free(arm, o[3]):
            best = (o[1], o[2])
            if o[2] <= 1000 * PATH_TOLERANCE:
                break
    return best


def path_deviation_mm(arm: Arm, tool_robot, t0: float, t1: float, a, b) -> float:
    """The largest distance (mm) of the tool tip (FK of the joints the drives reported
    between bus times ``t0`` and ``t1``, s) from the segment ``a``–``b`` (base frame, m)."""
    rec = arm.cmd.record
    t = np.asarray(rec.t, float)
    on = (t > t0 + 1e-9) & (t <= t1 + 1e-9)
    if not on.any():
        return 0.0
    q = np.asarray(rec.q_reported, float).reshape(-1, 6)[on]
    return segment_deviation_mm(tool_robot.fk_batch(q)[:, :3, 3], a, b)


def guide_to_targets(cfg: DemoConfig, arm: Arm, scen: Scenario,
                     targets_base: dict[int, np.ndarray], loop: LoopSetup | None = None,
                     rng=None) -> Guidance:
    """Solve each target (base frame, m) by IK for the tool tip and drive the arm there over
    CAN; arrival is confirmed from the drives' reported joints (``robot.arrival_tolerance``).
    With a ``loop`` the tool faces the rig (:func:`facing_goals`) and the gap the rig
    measures is closed (:func:`close_the_loop`).  Then the arm returns to its nominal pose
    and stops."""
    from guidance import Puma560

    tool_robot = Puma560(tool=scen.T_flange_tool, safe_workspace=arm.robot.safe_workspace)
    arm.cmd.robot = tool_robot
    tol = cfg.get("robot.arrival_tolerance", float, min_value=1e-7)
    sigma_q = cfg.get("robot.repeatability", float, default=0.0, min_value=0.0)
    rng = np.random.default_rng(rng)
    moves, loop_steps = [], {}
    for k, p in targets_base.items():
        t_start = arm.sim.time
        truth = scen.T_base_targets[k][:3, 3]
        start = tool_robot.fk(arm.cmd.q_reported)[:3, 3]
        poses = None if loop is None else straight_first(
            facing_goals(loop, k, p, tool_robot, arm.cmd.q_reported), arm, tool_robot,
            from_home=not moves)
        planned = _next_pose(arm, poses)
        status, steps, n = ("off" if loop is None else "no roll of the tool shows its "
                            "marker beside the target"), [], 0
        legs = [(p, "auto")]
        if moves and (planned is None or not planned[3] <= 1000 * PATH_TOLERANCE):
            # from a target no facing pose is a straight move away: the open-loop move
            # instead if it is straighter (the loop is worth tenths of a mm, a swing of
            # the arm leaves the segment by up to a metre)
            alt = _open_loop_option(arm, tool_robot, p)
            if alt is not None and (planned is None or alt[1] < planned[3]):
                legs = alt[0]
                if planned is not None:
                    planned, status = None, ("no pose a straight move away shows the tool's "
                                             "marker beside the target")
        for view in range(1, VIEWS_TRIED + 1):
            if planned is not None:
                legs = planned[2]
            # straight tool lines between neighbouring targets (straight_first or
            # _open_loop_option found them), a joint-space quintic for a far first move
            for goal, mode in legs:
                ik, reached, arrival, path = _move_checked(arm, tool_robot, goal, tol,
                                                           f"target {k}", mode)
            q_true = _settle(arm, sigma_q, rng)
            open_err = 1000 * float(np.linalg.norm(tool_robot.fk(q_true)[:3, 3] - truth))
            if planned is None:
                break
            q_true, seen, status, n, last = close_the_loop(loop, arm, tool_robot, k, goal,
                                                           q_true, tol, sigma_q)
            steps += seen
            if last[0] is not None:
                ik, reached, arrival, path = last
            if "gap_base" in seen[0] or view == VIEWS_TRIED:
                break
            # the planner's judgement (no ground truth) was wrong for this pose, e.g. the
            # marker's stalk hid the target: the next pose it would accept, if a straight
            # move (the tip held on the target) gets there; one on another IK branch
            # would swing the arm about the target (1.18 m on seed 8 of the small demo)
            # and the open-loop move stands
            nxt = _next_pose(arm, poses)
            if nxt is None or not nxt[3] <= 1000 * PATH_TOLERANCE:
                break
            planned = nxt
        if steps:
            loop_steps[k] = steps
            if view > 1 and "gap_base" in steps[-1]:
                status += (f" (from the tool's pose {view}: the rig did not see both sheets "
                           "from the earlier ones)")
        gaps = [1000 * float(np.linalg.norm(s["gap_base"])) for s in steps if "gap_base" in s]
        m = Move(k, p, reached, truth, arm.cmd.q_reported.copy(), ik.position_error, arrival,
                 1000 * float(np.linalg.norm(tool_robot.fk(q_true)[:3, 3] - truth)), t_start,
                 arm.sim.time, ik.branch, path, open_loop_error_mm=open_err, corrections=n,
                 gaps_mm=gaps, loop_status=status,
                 path_deviation_mm=path_deviation_mm(arm, tool_robot, t_start, arm.sim.time,
                                                     start, reached),
                 tool_tip_sigma_mm=predicted_tip_sigma(loop, k, tool_robot, arm.cmd.q_reported,
                                                       sigma_q, steps[-1] if steps else None))
        moves.append(m)
    drive_to(arm, arm.robot.qn)
    arm.cmd.stop()
    return Guidance(tool_robot, moves, loop_steps)


def write_loop_images(out: Path, guided: Guidance) -> None:
    """The closed loop's views: ``out/closed_loop/{left,right}/T_I.png`` (target T,
    observation I)."""
    for k, steps in guided.loop_steps.items():
        for i, step in enumerate(steps):
            for side, im in zip(("left", "right"), step["images"], strict=True):
                (out / "closed_loop" / side).mkdir(parents=True, exist_ok=True)
                write_image(out / "closed_loop" / side / f"{k}_{i}.png", im)


def record_stages(rec: Recording, rc: RigCalibration, scen: Scenario,
                  reg: MarkerRegistration, seen: TargetsSeen, guided: Guidance,
                  arm_record: dict) -> None:
    """Log every stage to the recording, in the world (= base) frame of the registration;
    ``arm_record`` is the commander's record of the bus (:meth:`MoveRecord.arrays`)."""
    from rig.viz.stages import (
        log_closed_loop,
        log_guidance,
        log_registration,
        log_rig_calibration,
        log_targets,
    )

    T_base_cam = reg.result.T_base_cam
    log_rig_calibration(rec, rc, T_world_left=T_base_cam)
    log_registration(rec, reg.result, reg.p_cam, reg.marker_true_base, reg.images,
                     T_world_left=T_base_cam, visit_times=reg.t_visit)
    # the target images were taken while the arm held still before its first move
    log_targets(rec, seen.found, T_base_cam, scen.T_base_targets, seen.images,
                t=guided.moves[0].t_start if guided.moves else reg.t_visit[-1])
    log_guidance(rec, guided.tool_robot, arm_record, [asdict(m) for m in guided.moves],
                 config_path("puma560.urdf"), t_visit=reg.t_visit)
    log_closed_loop(rec, guided.loop_steps, [asdict(m) for m in guided.moves])


def run_demo(out_dir="demo_out", config=None, frames: int | None = None, force: bool = False,
             spawn: bool = False, progress: bool = True, log=print,
             seed: int | None = None) -> dict:
    """Run every stage; returns the report (also written to ``DIR/report.json``).

    Parameters
    ----------
    out_dir : path
        Created; an existing non-empty folder needs ``force``, which removes the files of
        the previous demo run there (from its ``demo_manifest.json``) and nothing else.
    config : path, optional
        Default: the shipped ``configs/demo.toml``.
    frames : int, optional
        Overrides ``calibration.frames`` (fewer frames for a quick run).
    spawn : bool
        Also stream the recording to a rerun viewer (127.0.0.1).
    seed : int, optional
        Overrides the scenario's ``seed``: the whole run (scene, noise, visits) follows it.
    """
    from rig.viz.recording import Recording
    from rig.viz.stages import default_blueprint

    cfg = load_config(config)
    out = Path(out_dir)
    prepare_output(out, force)
    clock = StageClock(out, files_under(out))
    seed = cfg.get("seed", int) if seed is None else int(seed)
    rng = np.random.default_rng(seed)
    n_frames = frames if frames is not None else cfg.get("calibration.frames", int,
                                                         min_value=3)
    report: dict = {"config": str(cfg.path), "seed": seed, "out_dir": str(out)}
    rec = Recording(out / "demo.rrd", spawn=spawn, blueprint=default_blueprint())
    arm = None
    try:
        with clock.stage("scenario"):
            scen = build_scenario(cfg, rng)
            rec.log_text("log/demo", f"scenario from {cfg.path}: seed {seed}, rig baseline "
                         f"{scen.rig.baseline:.3f} m, {len(scen.T_base_targets)} targets",
                         frame=0, t=0.0)
        with clock.stage("sequences"):
            log(f"[sequences] rendering {n_frames} stereo frames of the calibration board …")
            seqs = render_sequences(cfg, out, scen.rig, n_frames, rng, progress)
        with clock.stage("calibration"):
            log(f"[calibration] detecting and calibrating (model "
                f"{cfg.get('calibration.model', str)}) …")
            rc = calibrate_from_sequences(cfg, out, seqs, progress)
            log(rc.summary())
        with clock.stage("registration"):
            log("[registration] driving the arm through the marker visits over CAN …")
            arm = connect_arm(cfg, out)
            reg = register_with_marker(cfg, out, scen, rc.rig, arm, rng, rec)
            log(f"[registration] {reg.result.n_visits} visits, residual rms "
                f"{1000 * reg.result.rms:.3f} mm")
        with clock.stage("targets"):
            seen = locate_targets(cfg, out, scen, rc.rig, reg.result.T_base_cam, rng, rec)
        with clock.stage("guidance"):
            log(f"[guidance] guiding the tool tip to {len(seen.base)} targets over CAN …")
            loop = loop_setup(cfg, scen, rc.rig, reg.result, seen, rng)
            guided = guide_to_targets(cfg, arm, scen, seen.base, loop, rng)
            write_loop_images(out, guided)
        with clock.stage("report"):
            arm_record = arm.cmd.record.arrays()
            release_arm(arm, stop=False)  # it holds still since the last move
            arm = None
            report.update(demo_report(rc, scen, reg.result, seen.found, guided.moves))
            record_stages(rec, rc, scen, reg, seen, guided, arm_record)
        report["timings_s"] = dict(clock.timings, total=sum(clock.timings.values()))
        atomic_write_text(out / "report.json", json.dumps(jsonable(report), indent=2))
        rec.log_text("log/demo", report_text(report), frame=0, t=0.0)
    except KeyboardInterrupt:
        raise
    except Exception as exc:
        rec.log_text("log/demo", f"stage '{clock.current}' failed: {exc}", level="ERROR",
                     frame=0, t=0.0)
        raise StageError(clock.current, exc) from exc
    finally:
        # the arm stops, the bus and the simulator close, the recording gets its footer and
        # the manifest lists every file written, each even when another fails
        try:
            if arm is not None:
                release_arm(arm)
        finally:
            try:
                rec.close()
            finally:
                write_manifest(out, clock.before)
    return report


def _plan_visits(cfg: DemoConfig, robot, scen: Scenario, rng, q_now,
                 plan=None) -> list[np.ndarray]:
    """Joint vectors at which the flange marker faces the rig, diverse in orientation.

    ``plan(q_goal, q_start=...)`` (the commander's, which checks the path) vets the move
    from the previous visit: a visit whose path the check refuses is drawn again rather
    than failing the run when the arm gets there (seeds 9 and 22 of the small demo did:
    link 2 in the pedestal's keep-out).
    """
    from guidance import BranchChange, ForbiddenGoal, Unreachable, UnsafePath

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
        if plan is not None:
            try:
                plan(sol.q, q_start=q)
            except (UnsafePath, BranchChange):
                continue
        q = sol.q
        out.append(q)
    return out


def demo_report(rc: RigCalibration, scen: Scenario, reg: RegistrationResult, found: dict,
                moves: list[Move]) -> dict:
    """The report's numbers against the ground truth ``scen`` (``report.json`` less its
    ``config``, ``seed``, ``out_dir`` and ``timings_s``): cameras, stereo, registration
    (``reg``, a ``guidance.RegistrationResult``), triangulation of ``found`` and guidance."""
    from calibration.poses import rvec_from_rotation

    est, rig_true = rc.rig, scen.rig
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
    tip = [m.tool_tip_error_mm for m in moves]
    tip_open = [m.open_loop_error_mm for m in moves]
    between = [m.path_deviation_mm for m in moves[1:]]  # from the previous target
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
        "tool_tip_sigma_mm": {m.target: m.tool_tip_sigma_mm for m in moves},
        "guidance": {"moves": [asdict(m) for m in moves],
                     "max_tool_tip_error_mm": max(tip) if tip else None,
                     "max_open_loop_error_mm": max(tip_open) if tip_open else None,
                     "corrections": sum(m.corrections for m in moves),
                     "max_path_deviation_mm": max(between) if between else None,
                     "targets_reached": len(moves),
                     "targets_total": len(scen.T_base_targets)},
    }


def report_text(r: dict) -> str:
    """The report (as :func:`run_demo` returns it) as the lines ``rig demo`` prints."""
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
        sig = m.get("tool_tip_sigma_mm") or {}
        pred = "".join(f", predicted 1σ {name.replace('_', ' ')} {sig[name]['norm']:.3f} mm"
                       for name in ("open_loop", "closed_loop") if name in sig)
        lines.append(f"target {m['target']}: tool tip {m['tool_tip_error_mm']:.3f} mm from the "
                     f"true target (open loop {m['open_loop_error_mm']:.3f} mm, "
                     f"{m['corrections']} corrections: {m['loop_status']}{pred}; "
                     f"{m['branch']}, {m['path']} path, at most "
                     f"{m.get('path_deviation_mm', float('nan')):.1f} mm off the straight "
                     f"segment, arrival {m['arrival_error'] * 1e6:.1f} µm)")
    gg = r["guidance"]
    lines.append(f"reached {gg['targets_reached']}/{gg['targets_total']} targets, worst tool "
                 f"tip error {gg['max_tool_tip_error_mm']:.3f} mm (open loop "
                 f"{gg['max_open_loop_error_mm']:.3f} mm, {gg['corrections']} corrections)"
                 + ("" if gg.get("max_path_deviation_mm") is None else
                    f"; tool paths between neighbouring targets at most "
                    f"{gg['max_path_deviation_mm']:.1f} mm off the straight segments"))
    if "timings_s" in r:
        lines.append("timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in
                                              r["timings_s"].items()))
    return "\n".join(lines)
