"""``rig calibrate --images``: one camera from images, against a synthetic camera's ground
truth and OpenCV; and the robust default (a corner displaced in the detection cache)."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from rig.cli import main
from rig.io.camera_info import read_camera_info
from rig.synth.render import rig_from_truth_dict
from rig.viz.readback import first_screen, read_recording

# beside the checkout (../shared), or beside the folder of a git worktree (../../shared)
UDACITY = next((d for d in (Path(__file__).resolve().parents[k] / "shared/data/udacity-camera-cal"
                            for k in (3, 4)) if d.is_dir()),
               Path(__file__).resolve().parents[3] / "shared/data/udacity-camera-cal")
BOARD = "chessboard:9x6:0.035"


@pytest.fixture(scope="module")
def mono(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mono")
    seq = tmp / "seq"
    assert main(["synth", "--out", str(seq), "--frames", "12", "--seed", "3", "--quiet"]) == 0
    out = tmp / "cal"
    out.mkdir()
    args = ["calibrate", "--images", str(seq / "left"), "--board", BOARD,
            "--out", str(out / "camera.yaml"), "--out", str(out / "camera.json"),
            "--camera-info", str(out / "ros") + "/", "--recording", str(out / "cal.rrd"),
            "--quiet"]
    assert main(args) == 0
    truth = rig_from_truth_dict(json.loads((seq / "ground_truth.json").read_text())["rig"])
    return seq, out, args, truth.left


def test_rendered_camera_against_its_ground_truth(mono):
    _, out, _, truth = mono
    fs = cv2.FileStorage(str(out / "camera.yaml"), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients").mat()
    assert D.shape == (1, 5) and D[0, 4] == 0.0
    assert (fs.getNode("image_width").real(), fs.getNode("image_height").real()) == \
        tuple(float(v) for v in truth.image_size)
    np.testing.assert_allclose([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], truth.params[:4],
                               atol=2.0)
    np.testing.assert_allclose(D[0, :2], truth.dist[:2], atol=0.02)
    doc = json.loads((out / "camera.json").read_text())
    assert 0 < fs.getNode("avg_reprojection_error").real() < 0.5
    assert fs.getNode("avg_reprojection_error").real() == pytest.approx(
        doc["uncertainty"]["rms_px"])
    fs.release()
    std = doc["uncertainty"]["std"]
    assert std["fx"] > 0 and abs(doc["camera"]["fx"] - truth.fx) < 5 * std["fx"] + 0.5
    assert {"inputs", "date", "package_version", "command_line"} <= set(doc["provenance"])
    assert doc["meta"]["loss"]["loss"] == "huber" and doc["meta"]["loss"]["robust"]
    assert len(doc["meta"]["frames_used"]) == 12
    info = read_camera_info(out / "ros" / "camera.yaml")
    np.testing.assert_allclose(info["camera"].params, doc_params(doc), rtol=1e-12)
    np.testing.assert_array_equal(info["R_rect"], np.eye(3))
    assert (out / "detections_cache.json").is_file()
    rec = read_recording(out / "cal.rrd")
    assert "/rig/camera/image/residuals" in rec and "/plots/per_view_rms/camera" in rec
    screen = first_screen(out / "cal.rrd")
    assert screen.unprojected_2d == []
    assert "/rig/camera/image/detected" in screen.shown["camera"]


def doc_params(doc):
    c = doc["camera"]
    return [c["fx"], c["fy"], c["cx"], c["cy"], c["skew"], *c["dist"]]


def test_a_displaced_corner_is_rejected_and_listed(mono, capsys):
    """A corner moved 8 px in the (reused) detection cache: the robust default rejects it
    and names its frame and corner in the report, the JSON and the recording; --loss
    linear keeps it."""
    seq, out, args, truth = mono
    work = out.parent / "displaced"
    shutil.copytree(out, work, dirs_exist_ok=True)
    cache = json.loads((work / "detections_cache.json").read_text())
    key = sorted(cache["frames"])[0]
    det = cache["frames"][key]
    det["corners"][17][0] += 8.0
    corner = det["ids"][17]
    (work / "detections_cache.json").write_text(json.dumps(cache))
    moved = [a.replace(str(out), str(work)) for a in args if a != "--quiet"]
    capsys.readouterr()
    assert main(moved) == 0
    text = capsys.readouterr().out
    doc = json.loads((work / "camera.json").read_text())
    rej = doc["meta"]["corners_rejected"]
    assert [r["corner"] for r in rej] == [corner] and 6.0 < rej[0]["residual_px"] < 10.0
    frame = rej[0]["frame"]
    assert f"rejected camera frame {frame} corner {corner}:" in text
    # one list of the worst frames, by frame and name; one of the rejected corners (the
    # calibration's own lists, by view index, were printed too)
    assert "worst views" not in text and "as outliers" not in text
    (worst,) = [ln for ln in text.splitlines() if ln.startswith("worst frames (rms px): #")]
    assert worst.count(".png (") == 3
    assert "loss huber (f_scale 1 px, the default" in text
    np.testing.assert_allclose(doc_params(doc)[:4], truth.params[:4], atol=2.0)
    rec = read_recording(work / "cal.rrd")
    pts = rec["/rig/camera/image/rejected"]["Points2D:positions"]
    assert len(pts) == 1 and pts.latest.shape == (1, 2)
    np.testing.assert_allclose(pts.latest[0] - 0.5, det["corners"][17], atol=1e-3)
    # cleared at every other frame: the viewer drew them over every later frame's image
    views = set(rec["/rig/camera/image/detected"]["Points2D:positions"].times["frame"])
    clears = rec["/rig/camera/image/rejected"]["Clear:is_recursive"].times["frame"]
    assert set(clears) == views - {frame} and len(views) > 2
    assert main(moved + ["--loss", "linear"]) == 0
    doc = json.loads((work / "camera.json").read_text())
    assert doc["meta"]["corners_rejected"] == [] and not doc["meta"]["loss"]["robust"]
    assert "loss linear (no outlier rejection)" in capsys.readouterr().out


@pytest.mark.skipif(not UDACITY.is_dir(), reason=f"the Udacity set is not at {UDACITY}")
def test_mixed_image_sizes_name_the_odd_files(tmp_path, capsys):
    out = tmp_path / "camera.yaml"
    assert main(["calibrate", "--images", str(UDACITY), "--board", "chessboard:9x6:0.025",
                 "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "calibration7.jpg (1281×721)" in err and "calibration15.jpg (1281×721)" in err
    assert "2 of 20 images" in err and "1280×720" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_outputs_are_checked_before_any_work(tmp_path, capsys):
    assert main(["calibrate", "--images", str(tmp_path / "nothing"), "--board", BOARD,
                 "--out", str(tmp_path / "camera.txt")]) == 2
    assert "camera.txt: unknown extension '.txt'" in capsys.readouterr().err
    (tmp_path / "ros").mkdir()
    assert main(["calibrate", "--images", str(tmp_path / "nothing"), "--board", BOARD,
                 "--out", str(tmp_path / "ros" / "camera.yaml"),
                 "--camera-info", str(tmp_path / "ros")]) == 2
    assert "camera.yaml would be written twice in one run" in capsys.readouterr().err
    assert list((tmp_path / "ros").iterdir()) == []


@pytest.mark.slow
def test_udacity_consistent_subset_against_opencv(tmp_path, capsys):
    """The 18 images of one size calibrate end to end; OpenCV's calibrateCamera on the same
    detections (k3 fixed) agrees within the reported uncertainty."""
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for p in UDACITY.glob("*.jpg"):
        if p.name not in ("calibration7.jpg", "calibration15.jpg"):
            shutil.copy(p, imgs / p.name)
    out = tmp_path / "camera.json"
    assert main(["calibrate", "--images", str(imgs), "--board", "chessboard:9x6:0.025",
                 "--out", str(out), "--out", str(tmp_path / "camera.yaml"), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["camera"]["image_size"] == [1280, 720]
    cache = json.loads((tmp_path / "detections_cache.json").read_text())
    used = set(doc["meta"]["frames_used"])
    assert len(used) >= 15
    from rig.targets.boards import parse_board
    obj_all = parse_board("chessboard:9x6:0.025").object_points()
    obj, img = [], []
    for d in cache["frames"].values():
        if d["found"]:
            ids = np.asarray(d["ids"])
            obj.append(obj_all[ids].astype(np.float32))
            img.append(np.asarray(d["corners"], np.float32))
    assert len(obj) == len(used)
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img, (1280, 720), None, None,
                                          flags=cv2.CALIB_FIX_K3)
    std = doc["uncertainty"]["std"]
    for name, ref in (("fx", K[0, 0]), ("fy", K[1, 1]), ("cx", K[0, 2]), ("cy", K[1, 2])):
        assert abs(doc["camera"][name] - ref) < 3 * std[name], name
    assert abs(doc["uncertainty"]["rms_px"] - rms) < 0.05


def test_stereo_rejected_corners_in_report_json_and_recording(mono, tmp_path, capsys):
    """``rig calibrate`` (two cameras) is robust by default too: a right corner moved 8 px in
    the detection cache is rejected and listed by frame, corner and residual."""
    seq, _, _, _ = mono
    args = ["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
            "--board", BOARD, "--out", str(tmp_path / "rig.json"),
            "--recording", str(tmp_path / "rig.rrd"), "--quiet"]
    assert main(args) == 0
    cache = json.loads((tmp_path / "detections_cache.json").read_text())
    entry = cache["pairs"][sorted(cache["pairs"])[2]]["right"]
    entry["corners"][30][1] -= 8.0
    (tmp_path / "detections_cache.json").write_text(json.dumps(cache))
    capsys.readouterr()
    assert main(args[:-1]) == 0
    text = capsys.readouterr().out
    meta = json.loads((tmp_path / "rig.json").read_text())["meta"]
    assert meta["loss"]["loss"] == "huber"
    rej = meta["corners_rejected"]
    assert [(r["camera"], r["corner"]) for r in rej] == [("right", entry["ids"][30])]
    assert 6.0 < rej[0]["residual_px"] < 10.0
    assert f"rejected right frame {rej[0]['frame']} corner {entry['ids'][30]}:" in text
    assert "worst views" not in text
    (worst,) = [ln for ln in text.splitlines() if ln.startswith("worst frames (rms left/right")]
    assert worst.count(".png (") == 3
    rec = read_recording(tmp_path / "rig.rrd")
    assert len(rec["/rig/right/image/rejected"]["Points2D:positions"]) == 1
    logs = [str(t) for t in rec["/log/calibration"]["TextLog:text"]]
    assert any(f"rejected corner {entry['ids'][30]} of right frame" in t for t in logs)


def test_a_malformed_cache_entry_is_detected_again(mono, capsys):
    """One-camera cache entries get the stereo entries' checks: a malformed one is ignored
    with one warning naming the file and that frame is detected again (it raised a
    traceback from Detection.from_dict)."""
    seq, out, args, truth = mono
    work = out.parent / "malformed"
    shutil.copytree(out, work, dirs_exist_ok=True)
    cache_path = work / "detections_cache.json"
    cache = json.loads(cache_path.read_text())
    key = sorted(cache["frames"])[0]
    good = cache["frames"][key]
    cache["frames"][key] = dict(good, ids="not ids")
    cache_path.write_text(json.dumps(cache))
    capsys.readouterr()
    assert main([a.replace(str(out), str(work)) for a in args]) == 0
    err = capsys.readouterr().err
    assert f"warning: {cache_path}: 1 malformed entries ignored (detected again)" in err
    again = json.loads(cache_path.read_text())["frames"][key]
    assert again["ids"] == good["ids"]
    np.testing.assert_allclose(again["corners"], good["corners"], atol=1e-9)
