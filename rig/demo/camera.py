"""The demo's side of the closed loop of stage 5: its set-up from the spec's ``[closed_loop]``
and the simulated camera, what the true rig sees of the true scene with the arm where it
really stopped.  The loop itself (:mod:`rig.mission.loop`) takes the camera's stereo pairs
and the arm's link capsules, never the scenario.

Frames: ``T_a_b`` maps b into a; base frame unless stated; metres, radians, pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from calibration.poses import invert_transform
from rig.mission.loop import LoopSetup
from rig.synth.scenario import render_pair

if TYPE_CHECKING:
    from guidance import Puma560, RegistrationResult
    from rig.demo.spec import ClosedLoopSpec
    from rig.demo.targets import TargetsSeen
    from rig.synth.scenario import Scenario


@dataclass
class TrueScene:
    """The scene the simulated camera renders: the true rig and target sheets
    (``target_planes``, left camera frame, with their textures and outlines), the tool
    marker (``marker_id``, ``T_tool_marker``) on its stalk (``stalk_tool`` (3, 3), the
    polyline in the tool frame, m), the images' ``noise`` (grey levels, 1σ, drawn by
    ``rng``) and the ``supersample`` of the window framing target and marker."""

    scen: Scenario
    marker_id: int
    T_tool_marker: np.ndarray
    stalk_tool: np.ndarray
    supersample: int
    noise: float
    rng: object
    target_planes: list

    def render(self, k: int, tool_robot: Puma560, q_true) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair (left, right) the true rig takes with the arm at its true joints
        ``q_true`` (6,) (links as capsules, the tool marker on its stalk, every target
        sheet), the window framing target ``k`` and the marker finely sampled."""
        from rig.synth.arm import arm_capsules

        scen, layout = self.scen, self.scen.layout
        T_cam_base = invert_transform(scen.T_base_cam)  # the truth: this is the renderer
        T_cam_marker = T_cam_base @ tool_robot.fk(q_true) @ self.T_tool_marker
        A, B, r = arm_capsules(tool_robot, q_true, self.stalk_tool)
        R, t = T_cam_base[:3, :3], T_cam_base[:3, 3]
        T_cam_target = T_cam_base @ scen.T_base_targets[k]
        frame = np.vstack([layout.outline() @ T[:3, :3].T + T[:3, 3]
                           for T in (T_cam_target, T_cam_marker)])
        marker = (T_cam_marker, layout.texture(self.marker_id), layout.outline()[:, :2])
        return render_pair(scen.rig, [*self.target_planes, marker], self.noise, self.rng,
                           (A @ R.T + t, B @ R.T + t, r), (self.supersample, frame))


def link_capsules(robot: Puma560, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arm's links at joints ``q`` (6,) as the scene draws them
    (:func:`rig.synth.arm.arm_capsules` without the tool's probe): ``(A, B, radius)``, base
    frame, m."""
    from rig.synth.arm import arm_capsules

    A, B, r = (c[:5] for c in arm_capsules(robot, q))
    return A, B, r


def closed_loop_setup(spec: ClosedLoopSpec | None, noise: float, scen: Scenario, rig,
                      reg: RegistrationResult, seen: TargetsSeen, rng
                      ) -> tuple[LoopSetup, TrueScene] | tuple[None, None]:
    """The closed loop's set-up from the spec's ``[closed_loop]`` and the scene its camera
    renders (``(None, None)`` when it is disabled); ``rig`` the calibrated rig, ``reg`` the
    registration, ``seen`` stage 4's sightings, ``noise`` (grey levels, 1σ) of the images
    the rig takes."""
    from rig.mission.closed_loop import tool_marker_pose

    if spec is None:
        return None, None
    p = np.array(spec.tool_marker_offset)
    T_tool_marker = tool_marker_pose(p, np.deg2rad(spec.tool_marker_tilt_deg))
    # the stalk: from the probe 4 cm behind the tip out to behind the marker's centre (1 cm
    # behind its face, so that the sheet hides its end)
    stalk = np.array([[0.0, 0.0, -0.04], [p[0], p[1], -0.04], p + 0.01 * T_tool_marker[:3, 2]])
    T_cam_base = invert_transform(scen.T_base_cam)
    setup = LoopSetup(rig, reg, seen.found, scen.layout, spec.tool_marker_id, T_tool_marker,
                      spec.tolerance, spec.max_corrections, spec.max_step, link_capsules)
    scene = TrueScene(scen, spec.tool_marker_id, T_tool_marker, stalk, spec.supersample, noise,
                      rng, [(T_cam_base @ T, scen.layout.texture(k), scen.layout.outline()[:, :2])
                            for k, T in scen.T_base_targets.items()])
    return setup, scene
