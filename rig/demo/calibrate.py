"""Stages 1 and 2 of the demo: render the calibration sequences of the true rig, then
calibrate them the way a user's recordings are (parallel detection, two-stage calibration
of each camera, joint stereo refinement)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rig.demo.spec import CalibrationSpec
    from rig.pipeline import RigCalibration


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


def render_sequences(spec: CalibrationSpec, out: Path, rig_true, rng,
                     progress: bool) -> RenderedSequences:
    """Render ``spec.frames`` views of the calibration board moved through the true rig's
    view to ``out/sequences``."""
    from rig.synth.render import make_stereo_sequence

    gt = make_stereo_sequence(
        out / "sequences", n_frames=spec.frames, seed=int(rng.integers(2**31)),
        fmt=spec.format, noise=spec.image_noise, blur=spec.blur, board=spec.board,
        rig=rig_true, progress=progress, distance=spec.distance,
        max_tilt_deg=spec.max_tilt_deg)
    if gt["format"] == "png":
        return RenderedSequences(gt, out / "sequences" / "left", out / "sequences" / "right")
    return RenderedSequences(gt, out / "sequences" / gt["files"]["left"],
                             out / "sequences" / gt["files"]["right"])


def calibrate_from_sequences(spec: CalibrationSpec, out: Path, seqs: RenderedSequences,
                             progress: bool) -> RigCalibration:
    """Stage 2: the user's path (detection, two-stage calibration, stereo refinement) on the
    rendered files; writes ``rig.yaml``, ``rig.json`` and ``camera_info/``.

    Returns
    -------
    RigCalibration
    """
    from rig.io.camera_info import save_camera_info
    from rig.io.rigfiles import save_rig
    from rig.pipeline import calibrate_rig

    rc = calibrate_rig(seqs.left, seqs.right, seqs.ground_truth["board"],
                       model=spec.model, max_views=spec.max_views,
                       out_dir=out, progress=progress)
    save_rig(rc.rig, out / "rig.yaml")
    save_rig(rc.rig, out / "rig.json")
    (out / "camera_info").mkdir(exist_ok=True)
    save_camera_info(rc.rig, out / "camera_info")
    return rc

