"""``rig synth`` → ``rig calibrate`` → ``rig triangulate``, and ``rig guide``, from the command
line, against the synthetic ground truth."""

import json
import re

import cv2
import numpy as np
import pytest

from calibration.poses import rvec_from_rotation
from rig.cli import main
from rig.io.rigfiles import load_rig
from rig.synth.render import rig_from_truth_dict
from rig.viz.readback import first_screen, read_recording


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    seq = tmp / "seq"
    assert main(["synth", "--out", str(seq), "--frames", "12", "--seed", "3", "--quiet"]) == 0
    out = tmp / "cal"
    out.mkdir()
    args = ["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
            "--board", "chessboard:9x6:0.035", "--out", str(out / "rig.yaml"),
            "--out", str(out / "rig.json"), "--camera-info", str(out / "ros"),
            "--recording", str(out / "cal.rrd"), "--quiet"]
    assert main(args) == 0
    return seq, out, args


def test_calibrate_recovers_the_synthetic_rig(calibrated, capsys):
    seq, out, _ = calibrated
    truth = rig_from_truth_dict(json.loads((seq / "ground_truth.json").read_text())["rig"])
    for name in ("rig.yaml", "rig.json"):
        rig = load_rig(out / name)
        assert abs(rig.baseline - truth.baseline) / truth.baseline < 1e-3
        dR = np.rad2deg(np.linalg.norm(rvec_from_rotation(rig.R @ truth.R.T)))
        assert dR < 0.1
        np.testing.assert_allclose(rig.left.params[:4], truth.left.params[:4], atol=2.0)
    doc = json.loads((out / "rig.json").read_text())
    assert doc["model"] == "mao2004" and len(doc["meta"]["frames_used"]) == 12
    assert {"inputs", "date", "package_version"} <= set(doc["provenance"])
    assert doc["uncertainty"]["std"]["left.fx"] > 0
    assert (out / "ros" / "left.yaml").is_file() and (out / "ros" / "right.yaml").is_file()
    assert (out / "detections_cache.json").is_file()
    rec = read_recording(out / "cal.rrd")
    assert "/rig/left/image/residuals" in rec and "/plots/per_view_rms/right" in rec
    fs = first_screen(out / "cal.rrd")
    assert fs.timeline == "frame" and fs.unprojected_2d == [] and fs.log_entries >= 2
    assert "/rig/right/image/detected" in fs.shown["right camera"]
    assert "/plots/per_view_rms/left" in fs.shown["per-view RMS (px)"]


def test_second_run_uses_the_detection_cache(calibrated, capsys):
    _, _, args = calibrated
    capsys.readouterr()
    assert main(args[:-1]) == 0  # without --quiet: the summary says what was detected
    out = capsys.readouterr().out
    assert re.search(r"\(0 detected, [1-9]\d* from the cache\)", out), out


def test_triangulate_pairs_and_images(calibrated, tmp_path, capsys):
    seq, out, _ = calibrated
    gt = json.loads((seq / "ground_truth.json").read_text())
    truth = rig_from_truth_dict(gt["rig"])
    X = np.array([[0.05, -0.02, 0.9], [-0.1, 0.05, 1.1], [0.0, 0.0, 0.7]])
    uv_l, uv_r = truth.project(X)
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("u_left,v_left,u_right,v_right\n" + "\n".join(
        ",".join(f"{v:.6f}" for v in np.r_[a, b]) for a, b in zip(uv_l, uv_r, strict=True)))
    res = tmp_path / "pts.csv"
    capsys.readouterr()
    assert main(["triangulate", "--rig", str(out / "rig.json"), "--points", str(pairs),
                 "--out", str(res), "--recording", str(tmp_path / "t.rrd")]) == 0
    capsys.readouterr()
    rows = np.loadtxt(res, delimiter=",", skiprows=1)
    assert rows.shape == (3, 10)
    err = np.linalg.norm(rows[:, 1:4] - X, axis=1)
    assert np.all(err < 5 * np.linalg.norm(rows[:, 4:7], axis=1) + 1e-3)
    # the recording draws them in the world (the left camera frame turned Z up)
    drawn = read_recording(tmp_path / "t.rrd")["points/triangulated"]["Points3D:positions"]
    np.testing.assert_allclose(drawn.latest, rows[:, [1, 3, 2]] * [1, 1, -1], atol=1e-5)
    fs = first_screen(tmp_path / "t.rrd")
    assert fs.timeline == "log_time" and sorted(fs.labels_3d) == ["0", "1", "2"]
    # a detected board in an image pair
    assert main(["triangulate", "--rig", str(out / "rig.yaml"), "--left-image",
                 str(seq / "left" / "0000.png"), "--right-image", str(seq / "right" / "0000.png"),
                 "--board", "chessboard:9x6:0.035"]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0].startswith("id,x,y,z") and len(text) == 1 + 54
    T = np.array(gt["frames"][0]["T_leftcam_board"])
    from rig.targets.boards import parse_board

    Xb = parse_board("chessboard:9x6:0.035").object_points() @ T[:3, :3].T + T[:3, 3]
    got = np.array([[float(v) for v in line.split(",")[1:4]] for line in text[1:]])
    assert np.sqrt(np.mean(np.sum((got - Xb) ** 2, axis=1))) < 0.005


def test_bad_inputs_end_in_one_clear_line(tmp_path, capsys):
    assert main(["triangulate", "--rig", str(tmp_path / "none.yaml"), "--points", "x"]) == 2
    assert "none.yaml" in capsys.readouterr().err
    assert main(["calibrate", "--left", str(tmp_path / "nope"), "--right", str(tmp_path),
                 "--board", "chessboard:9x6:0.025", "--out", str(tmp_path / "r.yaml")]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["calibrate", "--left", "a", "--right", "b", "--board", "hexagon:3"]) == 2
    assert "chessboard:COLSxROWS:SQUARE" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep")
    assert main(["synth", "--out", str(tmp_path / "full")]) == 2
    assert (tmp_path / "full" / "x").read_text() == "keep"


def test_guide_reaches_a_target_and_refuses_an_unreachable_one(tmp_path, capsys):
    log = tmp_path / "bus.asc"
    assert main(["guide", "--target", "0.5", "0.1", "0.4", "--log", str(log),
                 "--recording", str(tmp_path / "g.rrd")]) == 0
    out = capsys.readouterr().out
    reached = [float(v) for v in out.split("reached tool tip [")[1].split("]")[0].split(",")]
    np.testing.assert_allclose(reached, [0.5, 0.1, 0.4], atol=1e-4)
    assert log.stat().st_size > 1000
    fs = first_screen(tmp_path / "g.rrd")
    assert fs.timeline == "sim_time" and fs.log_entries == 2  # reached; arrival and branch
    assert fs.shown["joints (rad)"] == ["/plots/joints/reported_rad"]
    assert fs.shown["joints commanded (rad)"] == ["/plots/joints_commanded/commanded_rad"]
    assert "/robot/joint_transforms/joint1" in fs.shown["world (robot base, Z up)"]
    assert main(["guide", "--target", "2", "2", "2", "--log", str(tmp_path / "u.asc")]) == 2
    assert "Unreachable" in capsys.readouterr().err
    assert not (tmp_path / "u.asc").exists() or (tmp_path / "u.asc").stat().st_size < 200
    assert main(["guide", "--target", "0.5", "0.1", "-0.3"]) == 2  # below the table
    assert "below the table" in capsys.readouterr().err


def test_calibrate_reads_a_board_toml(calibrated, tmp_path):
    board = tmp_path / "b.toml"
    board.write_text('[board]\ntype = "chessboard"\ncols = 9\nrows = 6\nsquare = 0.035\n')
    seq, _, _ = calibrated
    truth = rig_from_truth_dict(json.loads((seq / "ground_truth.json").read_text())["rig"])
    out = tmp_path / "r.json"
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", str(board), "--out", str(out), "--quiet"]) == 0
    # the square size sets the scale: a misread board would show in the baseline
    assert abs(load_rig(out).baseline - truth.baseline) / truth.baseline < 1e-3
    fs = cv2.FileStorage(str(tmp_path / "none.yaml"), cv2.FILE_STORAGE_READ)
    assert not fs.isOpened()


def _euroc(seq, root, drop_right=()):
    """``seq``'s frames as an EuRoC/ASL layout written here (not by rig synth):
    ``mav0/cam{0,1}/data.csv`` and ``data/{stamp}.png``, one stamp per pair (hardware
    trigger, 50 ms apart), the right frames ``drop_right`` left out."""
    cams = []
    for cam, side in (("cam0", "left"), ("cam1", "right")):
        data = root / "mav0" / cam / "data"
        data.mkdir(parents=True)
        rows = []
        for i, src in enumerate(sorted((seq / side).glob("*.png"))):
            if side == "right" and i in drop_right:
                continue
            stamp = 1403636579763555584 + 50_000_000 * i
            cv2.imwrite(str(data / f"{stamp}.png"), cv2.imread(str(src), cv2.IMREAD_GRAYSCALE))
            rows.append(f"{stamp},{stamp}.png")
        (data.parent / "data.csv").write_text("#timestamp [ns],filename\n" + "\n".join(rows))
        cams.append(data.parent)
    return cams


def test_euroc_folders_with_a_dropped_frame_pair_by_stamp(calibrated, tmp_path, capsys):
    """EuRoC camera folders (``cam0/`` holding ``data.csv`` and ``data/``) as given; a right
    frame dropped: with the defaults the pairs follow the stamps (index pairing put every
    later left frame with the next right one, and the refinement diverged), the frame
    without a partner is reported, and the rig matches the truth."""
    seq, _, _ = calibrated
    cam0, cam1 = _euroc(seq, tmp_path, drop_right=(4,))
    out = tmp_path / "rig.json"
    capsys.readouterr()
    assert main(["calibrate", "--left", str(cam0), "--right", str(cam1), "--board",
                 "chessboard:9x6:0.035", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "rejected frame 4: no right frame within 25.0 ms" in text
    assert "left frame 4 (" in text and "+50.0 ms from right frame 4" in text
    doc = json.loads(out.read_text())
    assert doc["meta"]["sync"]["mode"] == "stamps" and len(doc["meta"]["frames_used"]) == 11
    truth = rig_from_truth_dict(json.loads((seq / "ground_truth.json").read_text())["rig"])
    rig = load_rig(out)
    assert abs(rig.baseline - truth.baseline) / truth.baseline < 1e-3
    assert np.rad2deg(np.linalg.norm(rvec_from_rotation(rig.R @ truth.R.T))) < 0.1
    # no frame dropped: by index, through the detection cache, as before
    full = tmp_path / "full"
    cam0, cam1 = _euroc(seq, full)
    assert main(["calibrate", "--left", str(cam0), "--right", str(cam1), "--board",
                 "chessboard:9x6:0.035", "--out", str(full / "rig.json"), "--quiet"]) == 0
    assert "sync" not in json.loads((full / "rig.json").read_text())["meta"]
    assert (full / "detections_cache.json").is_file()


def test_a_board_size_in_millimetres_is_warned(calibrated, tmp_path, capsys):
    """``chessboard:9x6:35`` (millimetres where metres are meant): the rig is still
    consistent (its baseline 1000× the truth, as the size), and a warning says so (the run
    was silent)."""
    seq, _, _ = calibrated
    out = tmp_path / "rig.json"
    capsys.readouterr()
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", "chessboard:9x6:35", "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "warning: the board chessboard:9x6:35 is 350 m across: sizes are in metres" in err
    assert err.count("350 m across") == 1, err  # once, not once per place that reads it
    truth = rig_from_truth_dict(json.loads((seq / "ground_truth.json").read_text())["rig"])
    assert load_rig(out).baseline / truth.baseline == pytest.approx(1000.0, rel=1e-3)
    assert any("1000× too large" in w for w in json.loads(out.read_text())["meta"]["warnings"])
