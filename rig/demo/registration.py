"""Stage 3 of the demo: the rig registered to the arm's base.  The simulated Puma560,
driven over CAN, visits poses carrying a target sheet on its flange; the rig detects and
triangulates it in rendered images; ``T_base_cam`` and the marker offset are solved."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from calibration.poses import invert_transform
from rig.io.atomic import write_image
from rig.synth.scenario import render_pair, sheet_pose
from rig.targets.sheets import sheet_pixels, sheet_visible

if TYPE_CHECKING:
    from guidance import RegistrationResult
    from rig.demo.arm import Arm
    from rig.demo.spec import DemoSpec, RegistrationSpec
    from rig.synth.scenario import Scenario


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


def register_with_marker(spec: DemoSpec, out: Path, scen: Scenario, rig, arm: Arm, rng,
                         rec, progress: bool = False) -> MarkerRegistration:
    """Drive the arm through the planned marker visits, render what the true rig sees at each
    (``out/registration/{left,right}/NNNN.png``), triangulate the marker with the calibrated
    ``rig`` and solve ``T_base_cam`` and the marker offset (``out/registration.json``);
    ``progress``: tqdm bars of the planning, the visits and the images."""
    from guidance import register_rig_to_base
    from rig.io.registration import save_registration
    from rig.stereo.targets import triangulate_targets
    from rig.targets.sheets import detect_targets

    arm.cmd.stop()  # hold still while the visits are planned (see DriveCommander.drive_to)
    paths = []  # each visit's path as the commander planned and checked it when vetting it

    with tqdm(total=spec.registration.visits, desc="planning visits", unit="visit",
              disable=not progress) as bar:
        def plan(q_goal, q_start):
            paths.append(arm.cmd.plan(q_goal, q_start=q_start))
            bar.update()  # a path the check refuses raised above: not counted

        visits = plan_visits(spec.registration, arm.robot, scen, rng, arm.cmd.q_reported, plan)
    q_rep, q_true, t_visit = [], [], []
    for _, path in tqdm(list(zip(visits, paths, strict=True)), desc="driving to the visits",
                        unit="visit", disable=not progress):
        arm.cmd.drive_to(trajectory=path)  # not planned nor checked again
        q_rep.append(arm.cmd.q_reported.copy())
        q_true.append(arm.settle())
        t_visit.append(arm.sim.time)
    arm.cmd.stop()  # hold still (quick stop) while the vision runs
    reg_dir = out / "registration"
    (reg_dir / "left").mkdir(parents=True, exist_ok=True)
    (reg_dir / "right").mkdir(parents=True, exist_ok=True)
    noise = spec.targets.image_noise
    mid = spec.registration.marker_id
    tex = scen.layout.texture(mid)
    T_flange_marker = np.eye(4)
    T_flange_marker[:3, 3] = scen.marker_offset
    p_cam, q_used, marker_true, images = [], [], [], {}
    for i, q in enumerate(tqdm(q_true, desc="rendering and triangulating the marker",
                               unit="visit", disable=not progress)):
        T_base_marker = arm.robot.fk_flange(q) @ T_flange_marker
        T_cam_marker = invert_transform(scen.T_base_cam) @ T_base_marker
        im_l, im_r = render_pair(scen.rig, [(T_cam_marker, tex)], noise, rng)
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


def plan_visits(spec: RegistrationSpec, robot, scen: Scenario, rng, q_now,
                plan=None) -> list[np.ndarray]:
    """Joint vectors at which the flange marker faces the rig, diverse in orientation.

    ``plan(q_goal, q_start=...)`` (the commander's, which checks the path) vets the move
    from the previous visit: a visit whose path the check refuses is drawn again rather
    than failing the run when the arm gets there (a link of the arm in the pedestal's
    keep-out, found only by the commander's check of the move, would stop the run); the
    calls that return are those of the visits kept, in order.
    """
    from guidance import BranchChange, ForbiddenGoal, Unreachable, UnsafePath

    n, lo, hi, tilt = spec.visits, spec.region_min, spec.region_max, spec.max_tilt_deg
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
        T_bm = sheet_pose(p, cam, rng, tilt)
        T_cam_marker = T_cam_base @ T_bm
        if not sheet_visible(scen.rig, T_cam_marker,
                             *sheet_pixels(scen.rig, T_cam_marker, scen.layout)):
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
