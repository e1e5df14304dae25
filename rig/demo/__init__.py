"""``rig demo``: the whole mission on the embedded synthetic scenario (``configs/demo.toml``,
parsed once into a :class:`~rig.demo.spec.DemoSpec`).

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
   (:mod:`rig.mission.loop`); the predicted 1σ at the tool tip comes from
   :mod:`rig.mission.accuracy`;
6. ``report``: parameters against ground truth, errors in mm, timings (``report.json``),
   and the rerun recording ``demo.rrd`` of every stage.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rig.demo.arm import connect_arm, release_arm
from rig.demo.calibrate import calibrate_from_sequences, render_sequences
from rig.demo.camera import closed_loop_setup
from rig.demo.guidance import guide_to_targets, write_loop_images
from rig.demo.output import StageClock, files_under, prepare_output, write_manifest
from rig.demo.registration import register_with_marker
from rig.demo.report import demo_report, report_text
from rig.demo.spec import load_config
from rig.demo.targets import locate_targets
from rig.errors import StageError
from rig.io.atomic import atomic_write_text
from rig.io.rigfiles import jsonable
from rig.synth.scenario import build_scenario

if TYPE_CHECKING:  # the heavy imports (Pinocchio, rerun) wait until a stage needs them
    from rig.demo.guidance import Guidance
    from rig.demo.registration import MarkerRegistration
    from rig.demo.targets import TargetsSeen
    from rig.pipeline import RigCalibration
    from rig.synth.scenario import Scenario
    from rig.viz.recording import Recording

__all__ = ["load_config", "report_text", "run_demo"]


def record_stages(rec: Recording, rc: RigCalibration, scen: Scenario,
                  reg: MarkerRegistration, seen: TargetsSeen, guided: Guidance,
                  arm_record, progress: bool = False) -> None:
    """Log every stage to the recording, in the world (= base) frame of the registration;
    ``arm_record`` is the commander's record of the bus (``guidance.MoveRecord``);
    ``progress``: a tqdm bar of the stages logged."""
    from tqdm import tqdm

    from rig.viz.stages import (
        log_closed_loop,
        log_guidance,
        log_registration,
        log_rig_calibration,
        log_targets,
    )

    T_base_cam = reg.result.T_base_cam
    with tqdm(total=5, desc="recording", unit="stage", disable=not progress) as bar:
        # its last images also at sim_time 0: the camera views are never empty there
        log_rig_calibration(rec, rc, T_world_left=T_base_cam, sim_time=0.0)
        bar.update()
        log_registration(rec, reg.result, reg.p_cam, reg.marker_true_base, reg.images,
                         T_world_left=T_base_cam, visit_times=reg.t_visit)
        bar.update()
        # the target images were taken while the arm held still before its first move
        log_targets(rec, seen.found, T_base_cam, scen.T_base_targets, seen.images,
                    t=guided.moves[0].t_start if guided.moves else reg.t_visit[-1])
        bar.update()
        log_guidance(rec, guided.tool_robot, arm_record, guided.moves, t_visit=reg.t_visit)
        bar.update()
        log_closed_loop(rec, guided.loop_steps, guided.moves)
        bar.update()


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
    from rig.viz.layout import default_layout
    from rig.viz.recording import Recording

    spec = load_config(config, frames=frames, seed=seed)
    out = Path(out_dir)
    prepare_output(out, force)
    clock = StageClock(out, files_under(out))
    rng = np.random.default_rng(spec.seed)
    report: dict = {"config": str(spec.path), "seed": spec.seed, "out_dir": str(out)}
    rec = Recording(out / "demo.rrd", spawn=spawn, blueprint=default_layout())
    arm = None
    try:
        with clock.stage("scenario"):
            scen = build_scenario(spec, rng)
            rec.log_text("log/demo", f"scenario from {spec.path}: seed {spec.seed}, rig baseline "
                         f"{scen.rig.baseline:.3f} m, {len(scen.T_base_targets)} targets",
                         frame=0, t=0.0)
        with clock.stage("sequences"):
            log(f"[sequences] rendering {spec.calibration.frames} stereo frames of the "
                "calibration board …")
            seqs = render_sequences(spec.calibration, out, scen.rig, rng, progress)
        with clock.stage("calibration"):
            log(f"[calibration] detecting and calibrating (model {spec.calibration.model}) …")
            rc = calibrate_from_sequences(spec.calibration, out, seqs, progress)
            log(rc.summary())
        with clock.stage("registration"):
            log("[registration] driving the arm through the marker visits over CAN …")
            arm = connect_arm(spec.robot, out, rng)
            reg = register_with_marker(spec, out, scen, rc.rig, arm, rng, rec, progress)
            log(f"[registration] {reg.result.n_visits} visits, residual rms "
                f"{1000 * reg.result.rms:.3f} mm")
        with clock.stage("targets"):
            log(f"[targets] rendering, detecting and triangulating "
                f"{len(scen.T_base_targets)} target sheets …")
            seen = locate_targets(spec.targets.image_noise, out, scen, rc.rig,
                                  reg.result.T_base_cam, rng, rec)
        with clock.stage("guidance"):
            log(f"[guidance] guiding the tool tip to {len(seen.base)} targets over CAN …")
            loop, scene = closed_loop_setup(spec.closed_loop, spec.targets.image_noise, scen,
                                            rc.rig, reg.result, seen, rng)
            guided = guide_to_targets(spec.robot, arm, scen, seen.base, loop, scene, progress)
            write_loop_images(out, guided)
        with clock.stage("report"):
            arm_record = arm.cmd.record
            release_arm(arm, stop=False)  # it holds still since the last move
            arm = None
            log("[report] comparing with the ground truth …")
            report.update(demo_report(rc, scen, reg.result, seen.found, guided.moves,
                                      seen.pixel_sigma))
            log(f"[report] recording every stage to {out / 'demo.rrd'} …")
            record_stages(rec, rc, scen, reg, seen, guided, arm_record, progress)
        report["timings_s"] = dict(clock.timings, total=sum(clock.timings.values()))
        atomic_write_text(out / "report.json", json.dumps(jsonable(report), indent=2))
        rec.log_text_rows("log/demo", report_text(report), frame=0, t=0.0)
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


