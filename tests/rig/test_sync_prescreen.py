"""--sync auto with pre-screening (rig.detection.sync_prescreen) against the full pass in
time on the same rendered free-running videos: the offset and the rig within the truth's
reach, a fraction of the frames looked at."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.poses import rvec_from_rotation
from rig.detection.prescreen import Prescreen
from rig.pipeline import calibrate_rig
from rig.synth.motion import make_free_running_sequence
from rig.synth.render import rig_from_truth_dict

BOARD = "chessboard:9x6:0.035"


@pytest.mark.slow
def test_sampled_sync_auto_finds_the_offset_and_the_rig(tmp_path):
    gt = make_free_running_sequence(tmp_path / "seq", n_frames=150, fps=30.0,
                                    offset=7.4 / 30.0, fmt="mp4", supersample=1, board=BOARD,
                                    seed=3, progress=False)
    truth = rig_from_truth_dict(gt["rig"])
    left, right = tmp_path / "seq" / "left.mp4", tmp_path / "seq" / "right.mp4"
    full = calibrate_rig(left, right, BOARD, sync="auto", progress=False, cache=False,
                         halves=False)
    fast = calibrate_rig(left, right, BOARD, sync="auto", progress=False, cache=False,
                         halves=False, prescreen=Prescreen(budget=60))
    d = fast.detections
    assert d.n_skipped > 0 and d.n_detected < 0.8 * full.detections.n_detected
    assert "pre-screened" in d.sync["text"]
    assert abs(d.sync["offset_frames"] - 7.4) <= max(0.05, 3 * d.sync["std_frames"])
    for rc in (full, fast):
        s = rc.stereo
        assert abs(np.linalg.norm(s.T) / truth.baseline - 1) <= 0.005
        assert np.degrees(np.linalg.norm(rvec_from_rotation(s.R @ truth.R.T))) <= 0.1
        assert abs(s.left.fx / truth.left.fx - 1) <= 0.005
    # a given offset needs no coarse estimate: one pass over each video
    known = calibrate_rig(left, right, BOARD, sync="frames:7.4", progress=False,
                          cache=False, halves=False, prescreen=Prescreen(budget=60))
    assert known.detections.sync["offset_frames"] == pytest.approx(7.4)
    assert known.detections.n_detected < fast.detections.n_detected
