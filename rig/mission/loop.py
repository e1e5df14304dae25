"""The closed loop of a guided move: where the tool must stand for the rig to see its
marker beside the target, what the rig then measures, the corrections, and the predicted
1σ at the tool tip (:mod:`rig.mission.closed_loop` for the gap's geometry,
:mod:`rig.mission.accuracy` for the covariances).

The loop takes observations, not a scene: a ``camera(k)`` gives the rig's stereo pair as it
is taken (the demo renders the true scene, :meth:`rig.demo.camera.TrueScene.render`), and
the arm is moved through the ``arm`` given (``arm.move``, the commander's move-and-confirm;
``arm.cmd``, the :class:`guidance.DriveCommander`: ``stop``, ``q_reported``, ``robot``; the
demo's is :class:`rig.demo.arm.Arm`).
Frames: ``T_a_b`` maps b into a; base frame unless stated; metres, radians, pixels.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from calibration.poses import invert_transform
from rig.targets.sheets import image_boxes, overlap, sheet_pixels, sheet_visible

if TYPE_CHECKING:
    from guidance import RegistrationResult
    from rig.targets.sheets import TargetLayout


@dataclass
class LoopSetup:
    """What the closed loop needs (:mod:`rig.mission.closed_loop`), none of it ground truth.

    ``rig`` is the calibrated rig, ``reg`` the registration, ``found`` the targets'
    sightings (:class:`rig.stereo.targets.TriangulatedTarget` by id, left camera frame) and
    ``layout`` their sheets; ``marker_id`` names the tool marker, ``T_tool_marker`` its
    sheet in the tool frame; ``tolerance``, ``max_step`` (m), ``max_corrections``;
    ``link_capsules(robot, q)`` the arm's links at joints ``q`` (6,) as capsules ``(A, B,
    radius)`` ((N, 3), (N, 3), (N,); base frame, m), by which :func:`facing_goals` judges
    whether the arm hides the marker or the target.
    """

    rig: object
    reg: RegistrationResult
    found: dict
    layout: TargetLayout
    marker_id: int
    T_tool_marker: np.ndarray
    tolerance: float
    max_corrections: int
    max_step: float
    link_capsules: Callable


def _found_sheet_boxes(t, layout) -> np.ndarray:
    """Image boxes (2, 4) of a sighted sheet (``TriangulatedTarget``): its outline mapped by
    the homography of its detected saddles, in the left and right images."""
    import cv2

    uvs = []
    for uv in (t.uv_left, t.uv_right):
        H, _ = cv2.findHomography(layout.saddles(), uv)
        uvs.append(cv2.perspectiveTransform(layout.outline()[None, :, :2], H)[0])
    return image_boxes(uvs, pad=2.0)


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
    IKSolution, q_now)`` (the IK solved from the joints ``q_now`` (6,), as
    :func:`guidance.route.straight_first` takes its poses), best first (marker seen nearest
    its normal), lazily: the poses that also keep the marker off the other targets' sheets,
    then (once those are exhausted) those where it lies in front of another sheet, and last
    those where it may lie behind one."""
    from guidance import ForbiddenGoal, Unreachable
    from rig.mission.closed_loop import facing_tool_goal

    q_now = np.array(q_now, float)
    T_base_cam = loop.reg.T_base_cam
    T_cam_base = invert_transform(T_base_cam)
    layout = loop.layout
    found = loop.found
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
        X, uvs = sheet_pixels(loop.rig, T_cam_marker, layout)
        box = image_boxes(uvs, pad=2.0)
        if not sheet_visible(loop.rig, T_cam_marker, X, uvs) or overlap(box, boxes[k]):
            continue
        try:
            ik = tool_robot.ik(T_goal, q_current=q_now)
        except (Unreachable, ForbiddenGoal):
            continue
        A, B, r = loop.link_capsules(tool_robot, ik.q)
        caps = (A @ T_cam_base[:3, :3].T + T_cam_base[:3, 3],
                B @ T_cam_base[:3, :3].T + T_cam_base[:3, 3], r)
        depth = min(X[:, 2].min(), found[k].X_left[2] - 0.07)
        if _hidden_by_arm(loop.rig, caps, [box, boxes[k]], depth):
            continue
        over = [j for j, b in boxes.items() if j != k and overlap(box, b)]
        if not over:
            yield T_goal, ik, q_now
        elif all(X[:, 2].max() + 0.01 < found[j].saddles[:, 2].min() for j in over):
            fallback.append((T_goal, ik, q_now))
        else:  # the boxes overlap, the sheets may not: the last resort
            behind.append((T_goal, ik, q_now))
    yield from fallback
    yield from behind


def observe_gap(loop: LoopSetup, k: int, tool_robot, q_reported, images) -> dict:
    """Detect and triangulate target ``k`` and the tool marker in the stereo pair ``images``
    (left, right) with the calibrated rig and measure the gap
    (:func:`rig.mission.closed_loop.tool_tip_gap`, with FK of ``q_reported``).

    Returns
    -------
    dict
        ``images``; when both sheets were seen also ``gap_base`` (3,), ``tip_base``,
        ``target_base`` (base frame, m) and ``target``, ``marker``
        (``TriangulatedTarget``, covariances for 1 px of corner noise).
    """
    from rig.mission.closed_loop import tool_tip_gap
    from rig.stereo.targets import triangulate_targets
    from rig.targets.sheets import detect_targets

    layout = loop.layout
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


def close_the_loop(loop: LoopSetup, arm, camera: Callable, k: int, T_goal, tol: float,
                   sigma_q: float):
    """Observe the gap at target ``k`` and move to close it until it is ≤ ``loop.tolerance``
    or ``loop.max_corrections`` moves are made (then one last look measures what is left).
    Each look places the target at the tip (FK of the reported joints) plus the gap; the
    tool goes to the mean of those places so far, from where it is (``T_goal`` (4, 4),
    the open-loop move's pose).

    ``camera(k)`` gives the stereo pair (left, right) the rig takes now and its time (s);
    the arm (its tool robot ``arm.cmd.robot``, repeatability ``sigma_q`` rad 1σ per joint)
    moves by ``arm.move`` (the commander's move-and-confirm, arrival within ``tol`` m).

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
    steps : list of dict
        One per observation (:func:`observe_gap`'s, with ``t`` the time it was taken).
    status : str
    corrections : int
        The moves made.
    last : guidance.MoveReport or None
        The last move (None when none was made).
    """
    tool_robot = arm.cmd.robot
    steps, n, last = [], 0, None
    while True:
        arm.cmd.stop()  # hold still (quick stop) while the vision runs: no SYNC is lost
        images, t = camera(k)
        obs = observe_gap(loop, k, tool_robot, arm.cmd.q_reported, images)
        obs["t"] = t
        steps.append(obs)
        if "gap_base" not in obs:
            return steps, "the tool marker or the target was not seen", n, last
        gap = float(np.linalg.norm(obs["gap_base"]))
        if gap <= loop.tolerance:
            return steps, "closed", n, last
        if n == loop.max_corrections:
            return steps, f"gap {1000 * gap:.3f} mm after {n} corrections", n, last
        if gap > loop.max_step:
            return steps, (f"gap {1000 * gap:.2f} mm exceeds closed_loop.max_step "
                                   f"({1000 * loop.max_step:.1f} mm): not corrected"), n, last
        if n == 0:  # is the rig's look at the gap worth more than the open-loop move?
            pred = predicted_tip_sigma(loop, k, tool_robot, arm.cmd.q_reported, sigma_q, obs)
            s_open, s_closed = pred["open_loop"]["norm"], pred["closed_loop"]["norm"]
            if s_closed >= s_open:
                return steps, (f"not corrected: the measured gap (predicted 1σ "
                                       f"{s_closed:.3f} mm) is no surer than the open-loop "
                                       f"move (1σ {s_open:.3f} mm)"), n, last
            bound = CONSISTENT_SIGMAS * np.hypot(s_open, s_closed)
            if 1000 * gap > bound:
                return steps, (f"not corrected: the measured gap {1000 * gap:.3f} mm "
                                       f"exceeds {CONSISTENT_SIGMAS:g}σ ({bound:.3f} mm) of "
                                       "what the open-loop move can leave"), n, last
        else:
            prev = float(np.linalg.norm(steps[-2]["gap_base"]))
            if gap >= prev:
                return steps, (f"stopped: the measured gap did not shrink "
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
            return steps, (f"not corrected: the move {1000 * step:.2f} mm exceeds "
                                   "closed_loop.max_step"), n, last
        last = arm.move(T_goal, tol, what=f"target {k}, correction {n + 1}")
        n += 1


#: How many (predicted) σ of the open-loop move and the first look together a measured gap
#: may reach before the loop refuses to move by it: at 5σ fewer than one true gap in 10⁶ is
#: refused (that many if all the variance lies along one axis), a gross mis-sighting always.
CONSISTENT_SIGMAS = 5.0


def predicted_tip_sigma(loop: LoopSetup | None, k: int, tool_robot, q, sigma_q: float,
                        last_obs: dict | None) -> dict:
    """Predicted 1σ of the tool tip's error at target ``k`` (:mod:`rig.mission.accuracy`), open loop
    and (when ``last_obs`` measured a gap) closed loop; the corner noise of each is pooled
    from the residuals of its own sightings, the calibration's error comes from the rig's
    covariance (:mod:`rig.stereo.calibration_error`: all of it open loop, the part the two
    sightings do not share closed loop; ``calibration_open`` / ``calibration_closed`` its
    share)."""
    from rig.mission.accuracy import (
        closed_loop_tip_covariance,
        open_loop_tip_covariance,
        pixel_sigma_from_residuals,
        repeatability_covariance,
        sigma_summary,
    )
    from rig.stereo.calibration_error import gap_calibration_covariance
    from rig.stereo.targets import triangulate_targets

    if loop is None:
        return {}
    found, reg = loop.found, loop.reg
    R = reg.T_base_cam[:3, :3]
    cov_arm = repeatability_covariance(tool_robot, q, sigma_q)
    s_open = pixel_sigma_from_residuals([t.reprojection_error for t in found.values()],
                                        [len(t.saddles) for t in found.values()])
    t = triangulate_targets(loop.rig, {k: found[k].uv_left}, {k: found[k].uv_right},
                            pixel_sigma=s_open)[k]
    # the target's pixels' noise and the calibration's error (rig.stereo.calibration_error)
    out = {"open_loop": sigma_summary(open_loop_tip_covariance(
        R, t.covariance + t.calibration_covariance, reg.covariance, t.X_left, cov_arm)),
        "pixel_sigma_open": s_open,
        "calibration_open": sigma_summary(R @ t.calibration_covariance @ R.T)}
    if last_obs is not None and "gap_base" in last_obs:
        tk, tm = last_obs["target"], last_obs["marker"]
        s = pixel_sigma_from_residuals([tk.reprojection_error, tm.reprojection_error],
                                       [len(tk.saddles), len(tm.saddles)])
        lever = tool_robot.fk(q)[:3, :3] @ loop.T_tool_marker[:3, 3]
        # the calibration's error is common to both sightings: only their difference counts
        cal = gap_calibration_covariance(loop.rig, tk.calibration_jacobian,
                                         tm.calibration_jacobian)
        out["closed_loop"] = sigma_summary(closed_loop_tip_covariance(
            R, s**2 * tk.covariance + cal, s**2 * tm.covariance, reg.covariance, lever,
            cov_arm))
        out["calibration_closed"] = sigma_summary(R @ cal @ R.T)
        out["pixel_sigma_closed"] = s
    return out
