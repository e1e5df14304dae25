"""Every drop explained (issue 18 item 3): a corner spoiled in a rendered image and a view
without the board are named, with their reasons, in the summary, the JSON and the recording,
and the counts add up (kept + dropped = board corners × images of the kept views)."""

import json

import cv2
import numpy as np
import pytest

from calibration.poses import rvec_from_rotation
from rig.cli import main
from rig.detection.drops import NOT_FOUND, Drops, camera_drops, reason_kind
from rig.synth.render import make_stereo_sequence, rig_from_truth_dict
from rig.targets import Detection
from rig.targets.boards import parse_board
from rig.viz.readback import read_recording

SPOILED = 22  # an inner corner of frame 0's left image
EMPTY = 5  # the frame whose right image shows no board


@pytest.fixture(scope="module")
def spoiled(tmp_path_factory):
    """A rendered stereo sequence: corner 22 of left frame 0 under a white blob (as
    tests/rig/targets/test_detect_checks.py), right frame 5 blank."""
    seq = tmp_path_factory.mktemp("drops")
    gt = make_stereo_sequence(seq, n_frames=8, seed=2, progress=False)
    rig, board = rig_from_truth_dict(gt["rig"]), parse_board(gt["board"])
    M = np.array(gt["frames"][0]["T_leftcam_board"])
    uv = rig.left.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]), M[:3, 3])
    spacing = np.linalg.norm(uv[SPOILED + 1] - uv[SPOILED])
    path = seq / "left" / "0000.png"
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    centre = np.rint(uv[SPOILED] + 0.25 * spacing).astype(int)
    cv2.circle(img, (int(centre[0]), int(centre[1])), int(0.3 * spacing), 255, -1)
    cv2.imwrite(str(path), img)
    blank = seq / "right" / f"{EMPTY:04d}.png"
    cv2.imwrite(str(blank), np.full_like(cv2.imread(str(blank), cv2.IMREAD_GRAYSCALE), 128))
    return seq, gt["board"], board, uv[SPOILED]


def test_stereo_drops_in_summary_json_and_recording(spoiled, tmp_path, capsys):
    seq, spec, board, truth = spoiled
    out = tmp_path / "cal"
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", spec, "--out", str(out / "rig.json"),
                 "--recording", str(out / "cal.rrd")]) == 0
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if "corners dropped by the detector" in ln)
    meta = json.loads((out / "rig.json").read_text())["meta"]["detection"]
    reasons = meta["reasons"]
    left = meta["corners"]["left"]
    spoiled_rows = [r for r in left["dropped"] if r[:2] == [0, SPOILED]]
    assert len(spoiled_rows) == 1, left
    kind = reasons[spoiled_rows[0][2]]
    assert kind and kind != NOT_FOUND and kind in line
    assert left["names"]["0"].endswith("0000.png")
    # 7 pairs kept (frame 5 rejected), two images each
    assert meta["images"] == {"left": 7, "right": 7}
    n_dropped = sum(len(c["dropped"]) for c in meta["corners"].values())
    assert n_dropped == meta["corners_dropped"] >= 1
    assert sum(meta["corners_kept"].values()) + n_dropped == board.n_points * 14
    assert f"{n_dropped} of {board.n_points * 14}" in line
    assert sum(meta["corner_counts"].values()) == n_dropped
    # the blank right image: one rejected view, named with its reason
    assert meta["views_rejected"] == 1 and meta["views"][0][0] == EMPTY
    assert "views rejected: 1 (1 no " in line
    assert reasons[meta["views"][0][2]].startswith("no ")
    # the recording: the dropped corner drawn in the left image of frame 0, labelled
    rec = read_recording(out / "cal.rrd")
    boxes = rec["/rig/left/image/dropped"]
    at0 = list(boxes["Boxes2D:centers"].times["frame"]).index(0)
    labels = [str(t) for t in boxes["Boxes2D:labels"][at0]]
    assert f"#{SPOILED}" in labels
    # drawn where the calibrated camera puts it: at the renderer's truth
    centre = boxes["Boxes2D:centers"][at0][labels.index(f"#{SPOILED}")] - 0.5
    assert np.linalg.norm(centre - truth) < 0.5
    logs = [str(t) for row in rec["/log/calibration"]["TextLog:text"] for t in row]
    assert any(t.startswith("corners dropped by the detector") for t in logs)
    assert any(t.startswith("left frame 0 ") and f"corner {SPOILED} ({kind}" in t for t in logs)


def test_mono_drops_in_summary_and_json(spoiled, tmp_path, capsys):
    seq, spec, board, _ = spoiled
    out = tmp_path / "mono"
    assert main(["calibrate", "--images", str(seq / "left"), "--board", spec,
                 "--out", str(out / "camera.json"), "--recording", str(out / "cal.rrd")]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines()
                if "corners dropped by the detector" in ln)
    meta = json.loads((out / "camera.json").read_text())["meta"]["detection"]
    rows = meta["corners"]["camera"]["dropped"]
    assert any(r[:2] == [0, SPOILED] for r in rows)
    assert meta["images"] == {"camera": 8}
    assert meta["corners_kept"]["camera"] + len(rows) == board.n_points * 8
    assert f"{len(rows)} of {board.n_points * 8}" in line and "views rejected: 0" in line
    assert "/rig/camera/image/dropped" in read_recording(out / "cal.rrd")


def test_counts_per_kind_add_up():
    det = Detection(np.zeros((3, 2)), np.array([0, 1, 3]), True, "", 1.0, (64, 48),
                    np.array([2, 5]), ["off the prediction from its grid neighbours (1.23 px "
                                       "> 0.50)", "its window leaves the image"])
    drops = Drops(6)
    camera_drops(drops, "camera", [(4, "a.png", det)])
    drops.views = [(7, "b.png", "blurred (variance of Laplacian 12.0 < 100)")]
    assert [(d.corner, d.kind) for d in drops.corners] == [
        (2, "off the prediction from its grid neighbours"),
        (4, NOT_FOUND), (5, "its window leaves the image")]
    assert drops.n_corners == 6 and drops.n_kept == {"camera": 3}
    assert drops.summary_line().startswith("corners dropped by the detector: 3 of 6")
    assert drops.summary_line().endswith("views rejected: 1 (1 blurred)")
    d = drops.to_dict()
    assert [d["reasons"][r[2]] for r in d["corners"]["camera"]["dropped"]] == [
        drops.corners[i].kind for i in range(3)]
    assert reason_kind("left: blurred (x); right: no 9×6 chessboard found (y)") == \
        "blurred and no 9×6 chessboard found"
    assert reason_kind("refinement moved 3.1 px from the detector's corner") == \
        "refinement moved N px from the detector's corner"
