"""--sync auto with pre-screening (rig.detection.sync_prescreen) on rendered free-running
videos (300 frames, 7.4 frames apart): the offset and the rig within the truth's reach of
their σ, a fraction of the frames looked at.  Measured (budget 200): 323 of 600 frames
detected, offset 7.3999 ± 0.0013 frames, baseline +0.025 % (σ 0.019 %), fx −0.019 %; the
full pass (every frame): 7.4004 ± 0.0008, +0.013 %, −0.018 %."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.poses import rvec_from_rotation
from rig.detection.prescreen import Prescreen
from rig.pipeline import calibrate_rig
from rig.rig_report import baseline_std
from rig.synth.motion import make_free_running_sequence
from rig.synth.render import rig_from_truth_dict

BOARD = "chessboard:9x6:0.035"


@pytest.mark.slow
def test_sampled_sync_auto_finds_the_offset_and_the_rig(tmp_path):
    gt = make_free_running_sequence(tmp_path / "seq", n_frames=300, fps=30.0,
                                    offset=7.4 / 30.0, fmt="mp4", supersample=1, board=BOARD,
                                    seed=3, progress=False)
    truth = rig_from_truth_dict(gt["rig"])
    left, right = tmp_path / "seq" / "left.mp4", tmp_path / "seq" / "right.mp4"
    fast = calibrate_rig(left, right, BOARD, sync="auto", progress=False, cache=False,
                         halves=False, prescreen=Prescreen(budget=200))
    d, s = fast.detections, fast.stereo
    assert d.n_skipped > 0 and d.n_detected < 0.6 * 600
    assert "pre-screened" in d.sync["text"] and len(d.views) == 40
    assert abs(d.sync["offset_frames"] - 7.4) <= max(0.01, 3 * d.sync["std_frames"])
    assert abs(np.linalg.norm(s.T) - truth.baseline) <= 3 * baseline_std(s)
    assert np.degrees(np.linalg.norm(rvec_from_rotation(s.R @ truth.R.T))) <= 0.1
    assert abs(s.left.fx - truth.left.fx) <= 3 * s.std["left.fx"]
    # a given offset needs no coarse estimate (one pass over each video): the budget goes
    # to more views (358 frames detected)
    known = calibrate_rig(left, right, BOARD, sync="frames:7.4", progress=False,
                          cache=False, halves=False, prescreen=Prescreen(budget=200))
    assert known.detections.sync["offset_frames"] == pytest.approx(7.4)
    assert known.detections.n_skipped > 0 and known.detections.n_detected < 0.7 * 600
    assert abs(np.linalg.norm(known.stereo.T) - truth.baseline) <= 3 * baseline_std(
        known.stereo)
