"""Free-running cameras end to end: ``rig synth --motion smooth`` → ``rig calibrate --sync``,
against the synthetic ground truth (the true offset, the true rig, a synchronized recording
of the same board path)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from calibration.poses import rvec_from_rotation
from rig.cli import main
from rig.detection.synchronized import detect_synchronized
from rig.io.frames import open_camera
from rig.io.rigfiles import load_rig
from rig.io.streams import camera_frames, read_euroc_csv
from rig.synth.motion import STAMP_BASE_NS, make_free_running_sequence
from rig.synth.render import rig_from_truth_dict
from rig.targets.boards import parse_board
from rig.viz.readback import read_recording

BOARD = "chessboard:9x6:0.035"


def _calibrate(seq, out, *extra):
    args = ["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
            "--board", BOARD, "--out", str(out / "rig.json"), "--quiet", *extra]
    assert main(args) == 0
    return json.loads((out / "rig.json").read_text()), load_rig(out / "rig.json")


@pytest.fixture(scope="module")
def free_running(tmp_path_factory):
    """45 frames at 30 fps, the right camera 7.4 frames ahead (small and aliased: ss = 1)."""
    seq = tmp_path_factory.mktemp("free") / "seq"
    gt = make_free_running_sequence(seq, n_frames=45, fps=30.0, offset=7.4 / 30.0,
                                    supersample=1, seed=4, progress=False)
    return seq, gt


def test_synth_writes_stamps_and_the_true_offset(free_running):
    seq, gt = free_running
    assert gt["sync"]["offset_frames"] == pytest.approx(7.4)
    left = camera_frames(open_camera(seq / "left", "left"), "left")
    right = camera_frames(open_camera(seq / "right", "right"), "right")
    assert left.stamp_source == right.stamp_source == "data.csv"
    np.testing.assert_allclose(left.times, np.arange(45) / 30.0 + STAMP_BASE_NS * 1e-9,
                               atol=1e-9)
    # the right frame stamped s shows the instant s − offset of the left timeline
    for f in gt["frames"]["right"][:5]:
        s = (f["stamp_ns"] - STAMP_BASE_NS) * 1e-9
        assert f["time"] == pytest.approx(s - 7.4 / 30.0)
    # without data.csv the stamps come from the file names
    copy = seq.parent / "names"
    shutil.copytree(seq / "left", copy)
    (copy / "data.csv").unlink()
    by_name = camera_frames(open_camera(copy, "left"), "left")
    assert by_name.stamp_source == "file names, ns since the epoch"
    np.testing.assert_allclose(by_name.times, left.times, atol=1e-9)


def test_auto_sync_recovers_the_offset(free_running, tmp_path, capsys):
    seq, gt = free_running
    out = tmp_path / "cal"
    doc, rig = _calibrate(seq, out, "--sync", "auto", "--recording", str(tmp_path / "c.rrd"))
    sync = doc["meta"]["sync"]
    assert sync["mode"] == "auto"
    assert abs(sync["offset_frames"] - 7.4) <= 0.05
    assert sync["offset_s"] == pytest.approx(7.4 / 30.0, abs=0.05 / 30.0)
    assert 0 < sync["std_s"] < 0.02 / 30.0
    assert sync["convention"].startswith("right = left + offset")
    truth = rig_from_truth_dict(gt["rig"])
    assert abs(rig.baseline / truth.baseline - 1) < 0.01
    assert np.degrees(np.linalg.norm(rvec_from_rotation(rig.R @ truth.R.T))) < 0.2
    log = read_recording(tmp_path / "c.rrd")["/log/calibration"]["TextLog:text"]
    assert any(re.search(r"sync: right = left \+ 0\.24[67]\d+ s ± 0\.000\d+ s \(\+7\.[34]\d* ",
                         str(row)) for row in log)


def test_known_offset_and_bad_sync_spec(free_running, tmp_path, capsys):
    seq, gt = free_running
    doc, _ = _calibrate(seq, tmp_path, "--sync", "frames:7.4")
    assert doc["meta"]["sync"]["offset_frames"] == pytest.approx(7.4)
    assert doc["meta"]["sync"]["std_s"] == 0.0
    capsys.readouterr()
    args = ["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
            "--board", BOARD, "--sync", "later", "--out", str(tmp_path / "x.json"), "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "--sync 'later'" in err and "frames:N" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x.json").exists()


def test_stamps_pair_by_nearest_stamp_not_index(free_running, tmp_path):
    """Right stamps 5 ms late and one right frame missing: pairs follow the stamps, the
    left frame without a partner is reported, and so is the right frame without one."""
    seq, _ = free_running
    left, right = tmp_path / "left", tmp_path / "right"
    shutil.copytree(seq / "left", left)
    right.mkdir()
    rows = read_euroc_csv(seq / "right" / "data.csv")
    kept = []
    for i, (stamp, name) in enumerate(rows):
        if i == 10:
            continue  # a dropped frame
        new = f"{stamp + 5_000_000}.png"
        shutil.copy(seq / "right" / name, right / new)
        kept.append(f"{stamp + 5_000_000},{new}")
    kept.append(f"{rows[-1][0] + 90_000_000},extra.png")  # 90 ms after the last: no partner
    shutil.copy(seq / "right" / rows[-1][1], right / "extra.png")
    (right / "data.csv").write_text("#timestamp [ns],filename\n" + "\n".join(kept) + "\n")
    det = detect_synchronized(camera_frames(open_camera(left, "left"), "left"),
                              camera_frames(open_camera(right, "right"), "right"),
                              parse_board(BOARD), "stamps", progress=False)
    assert dict(det.rejected)[10].startswith("no right frame within 16.7 ms")
    assert [(s, i, n.endswith("extra.png")) for s, i, n in det.unpaired] == [("right", 44, True)]
    names = {v.frame: Path(v.names[1]).stem for v in det.views}
    for k, stem in names.items():  # the partner is stamped 5 ms after the left frame
        assert int(stem) == rows[k][0] + 5_000_000
    assert det.sync["mode"] == "stamps" and det.sync["offset_s"] == 0.0


@pytest.mark.slow
def test_auto_sync_matches_a_synchronized_recording(tmp_path):
    """The acceptance test of issue 9 on rendered images: 90 frames, 7.4 frames apart, with
    motion blur; the same seed with offset 0 is the synchronized reference (the same board
    path, the same left images)."""
    kw = {"n_frames": 90, "fps": 30.0, "exposure": 0.004, "seed": 7, "progress": False}
    make_free_running_sequence(tmp_path / "off", offset=7.4 / 30.0, **kw)
    make_free_running_sequence(tmp_path / "sync", offset=0.0, **kw)
    doc, got = _calibrate(tmp_path / "off", tmp_path / "c1", "--sync", "auto")
    _, ref = _calibrate(tmp_path / "sync", tmp_path / "c2")
    assert abs(doc["meta"]["sync"]["offset_frames"] - 7.4) <= 0.05
    assert abs(got.baseline / ref.baseline - 1) <= 0.002
    assert np.degrees(np.linalg.norm(rvec_from_rotation(got.R @ ref.R.T))) <= 0.05
    assert abs(got.left.fx / ref.left.fx - 1) <= 0.003
    assert abs(got.right.fx / ref.right.fx - 1) <= 0.003


@pytest.mark.slow
def test_different_frame_rates_calibrate_by_time(tmp_path):
    """25 fps left, 30 fps right, 0.1 s apart, as videos with container stamps."""
    gt = make_free_running_sequence(tmp_path / "seq", n_frames=60, fps=25.0, fps_right=30.0,
                                    offset=0.1, fmt="mp4", seed=2, progress=False)
    out = tmp_path / "cal"
    args = ["calibrate", "--left", str(tmp_path / "seq" / "left.mp4"), "--right",
            str(tmp_path / "seq" / "right.mp4"), "--board", BOARD, "--sync", "auto",
            "--out", str(out / "rig.json"), "--quiet"]
    assert main(args) == 0
    doc = json.loads((out / "rig.json").read_text())
    assert doc["meta"]["sync"]["stamps_left"] == "container"
    assert abs(doc["meta"]["sync"]["offset_s"] - 0.1) * 25.0 <= 0.05
    truth = rig_from_truth_dict(gt["rig"])
    rig = load_rig(out / "rig.json")
    assert abs(rig.baseline / truth.baseline - 1) < 0.005
