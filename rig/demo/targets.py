"""Stage 4 of the demo: the target sheets (ArUco-named checkers) in the workspace, rendered
as the true rig sees them, detected, triangulated and mapped into the base frame."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calibration.poses import invert_transform
from rig.io.atomic import write_image
from rig.synth.scenario import render_pair

if TYPE_CHECKING:
    from rig.synth.scenario import Scenario


@dataclass
class TargetsSeen:
    """Stage 4: the target sheets the rig found.

    Attributes
    ----------
    found : dict[int, rig.stereo.targets.TriangulatedTarget]
        By marker id, triangulated in the left camera frame; their covariances propagated
        from ``pixel_sigma``.
    base : dict[int, ndarray]
        Their positions (3,) in the base frame (m), through the registered ``T_base_cam``.
    images : tuple[ndarray, ndarray]
        The rendered (left, right) images.
    pixel_sigma : float or None
        The corner noise (px, 1σ per coordinate) pooled from the sheets' own triangulation
        residuals (:func:`rig.mission.accuracy.pixel_sigma_from_residuals`); None when no
        sheet was found.
    """

    found: dict
    base: dict
    images: tuple
    pixel_sigma: float | None = None


def locate_targets(noise: float, out: Path, scen: Scenario, rig, T_base_cam: np.ndarray,
                   rng, rec) -> TargetsSeen:
    """Render the workspace's target sheets as the true rig sees them (``out/targets/``),
    detect and triangulate them with the calibrated ``rig`` and map them into the base frame
    with the registered ``T_base_cam``; ``noise`` is the images' (grey levels, 1σ)."""
    from rig.mission.accuracy import pixel_sigma_from_residuals
    from rig.stereo.targets import triangulate_targets
    from rig.targets.sheets import detect_targets

    planes = [(invert_transform(scen.T_base_cam) @ T, scen.layout.texture(k))
              for k, T in scen.T_base_targets.items()]
    im_l, im_r = render_pair(scen.rig, planes, noise, rng)
    (out / "targets").mkdir(exist_ok=True)
    write_image(out / "targets" / "left.png", im_l)
    write_image(out / "targets" / "right.png", im_r)
    seen_l, seen_r = detect_targets(im_l, scen.layout), detect_targets(im_r, scen.layout)
    found = triangulate_targets(rig, seen_l, seen_r, list(scen.T_base_targets))
    sigma = pixel_sigma_from_residuals([t.reprojection_error for t in found.values()],
                                       [len(t.saddles) for t in found.values()]) \
        if found else None
    if sigma:  # the residuals do not depend on the noise assumed: propagate the measured one
        found = triangulate_targets(rig, seen_l, seen_r, list(scen.T_base_targets),
                                    pixel_sigma=sigma)
    missing = sorted(set(scen.T_base_targets) - set(found))
    if missing:
        rec.log_text("log/targets", f"targets {missing} not found in both images",
                     level="WARN")
    base = {k: T_base_cam[:3, :3] @ t.X_left + T_base_cam[:3, 3] for k, t in found.items()}
    return TargetsSeen(found, base, (im_l, im_r), sigma)

