"""Degenerate rigs are refused, suspicious ones warned about, against a synthetic rig whose
ground truth is known: the same sequence twice, a copy of it, and swapped cameras."""

import json
import shutil

import numpy as np
import pytest

from rig.cli import main
from rig.synth.render import rig_from_truth_dict


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    seq = tmp_path_factory.mktemp("checks") / "seq"
    assert main(["synth", "--out", str(seq), "--frames", "10", "--seed", "4", "--quiet"]) == 0
    return seq


def _calibrate(left, right, out, capsys):
    rc = main(["calibrate", "--left", str(left), "--right", str(right), "--board",
               "chessboard:9x6:0.035", "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_the_same_sequence_twice_is_refused_and_writes_nothing(seq, tmp_path, capsys):
    # before: exit 0 with a baseline of 2.5e-14 m whose triangulations were (0, 0, 0), σ = 0
    out = tmp_path / "rig.json"
    out.write_text("previous rig")
    rc, _, err = _calibrate(seq / "left", seq / "left", out, capsys)
    assert rc == 2
    assert "baseline" in err and "is not resolvable" in err and "the same input" in err
    assert len(err.strip().splitlines()) == 1
    assert out.read_text() == "previous rig"
    copy = tmp_path / "copy"
    shutil.copytree(seq / "left", copy)
    rc, _, err = _calibrate(seq / "left", copy, tmp_path / "r2.json", capsys)
    assert rc == 2 and "two different cameras' recordings" in err
    assert not (tmp_path / "r2.json").exists()


def test_swapped_cameras_are_warned_about(seq, tmp_path, capsys):
    # before: T_x > 0 without a word
    truth = rig_from_truth_dict(json.loads((seq / "ground_truth.json").read_text())["rig"])
    rc, out, err = _calibrate(seq / "right", seq / "left", tmp_path / "swap.json", capsys)
    assert rc == 0
    doc = json.loads((tmp_path / "swap.json").read_text())
    T = np.array(doc["T"], float).ravel()
    # the swapped rig is the true one inverted: T' = -Rᵀ T, so T'_x = -T_x > 0
    np.testing.assert_allclose(T, -truth.R.T @ truth.T, atol=2e-3)
    assert T[0] > 0
    for text in (out, err, " ".join(doc["meta"]["warnings"])):
        assert "the cameras look swapped" in text
    rc, out, err = _calibrate(seq / "left", seq / "right", tmp_path / "ok.json", capsys)
    assert rc == 0 and "look swapped" not in out + err
    assert "warnings" not in json.loads((tmp_path / "ok.json").read_text())["meta"]


def test_a_failed_calibration_names_the_frame_to_blame(seq, monkeypatch):
    # a board "found" 176 px off in one left frame (as in a partly decoded video frame):
    # before, "did not converge" named no frame
    import rig.pipeline as pipeline
    from rig.detection.stereo_pass import detect_stereo_sequence
    from rig.errors import RigCalibrationError
    from rig.io.frames import open_stereo
    from rig.rig_checks import stereo_inconsistency
    from rig.targets.boards import parse_board

    det = detect_stereo_sequence(open_stereo(seq / "left", seq / "right"),
                                 parse_board("chessboard:9x6:0.035"), cache=False,
                                 progress=False, workers=1)
    bad = det.views[4]
    bad.left = bad.left + [0.0, 176.0]
    rms = stereo_inconsistency(det.views, det.image_size_left)
    assert np.argmax(rms) == 4 and rms[4] > 100 and np.delete(rms, 4).max() < rms[4] / 20
    monkeypatch.setattr(pipeline, "detect_stereo_sequence", lambda *a, **k: det)
    with pytest.raises(RigCalibrationError) as exc:
        pipeline.calibrate_rig(seq / "left", seq / "right", "chessboard:9x6:0.035",
                               progress=False)
    assert exc.value.frames == [bad.frame]
    assert f"#{bad.frame} ({bad.names[0]}: right corners" in str(exc.value)
