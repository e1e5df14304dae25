"""``rig calibrate --lens auto`` end to end: rendered recordings, the table in the report,
the files and the recording; the chosen lens against the lens the images were rendered with.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration import CameraModel, rotation_from_rvec
from rig.cli import main
from rig.stereo.rig import StereoRig
from rig.synth.render import make_stereo_sequence
from rig.viz.readback import read_recording
from tests.calibration.test_lens_selection import SELECTION_CAMERAS

BOARD = "chessboard:9x6:0.035"


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    """12 rendered frames of the default rig (the paper's lens, k1k2p1p2, in both cameras)."""
    out = tmp_path_factory.mktemp("lensauto") / "seq"
    assert main(["synth", "--out", str(out), "--frames", "12", "--seed", "4", "--quiet"]) == 0
    return out


def test_one_camera_auto_writes_the_table(seq, tmp_path, capsys):
    out = tmp_path / "camera.json"
    assert main(["calibrate", "--images", str(seq / "left"), "--board", BOARD, "--lens", "auto",
                 "--out", str(out), "--recording", str(tmp_path / "cal.rrd"), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "lens auto: 5-fold cross-validation over 12 views" in text
    assert "<- chosen" in text and "lens selection" in text  # the table and its timing
    doc = json.loads(out.read_text())
    sel = doc["meta"]["lens_selection"]
    assert sel["chosen"] == doc["meta"]["lens"] == doc["camera"]["lens"] == "k1k2p1p2"
    assert [r["lens"] for r in sel["table"]] == ["k1k2p1p2", "fisheye", "k1k2p1p2k3",
                                                  "rational", "splined"]
    # the splined lens counted by its effective parameters: more than any parametric lens,
    # fewer than its 2 × 10 × 8 control points (768 × 576)
    assert 12 < sel["table"][-1]["n_params"] < 160 + 4
    row = sel["table"][0]
    assert row["status"] == "ok" and 0 < row["heldout_rms_px"] < 0.5
    assert len(sel["folds"]) == 12 and sel["n_folds"] == 5
    rec = read_recording(tmp_path / "cal.rrd")
    logs = [str(v) for rows in rec["/log/calibration"].values() for v in rows]
    assert any("lens auto:" in t for t in logs)


def test_stereo_auto_writes_the_table_into_the_rig_file(seq, tmp_path, capsys):
    out = tmp_path / "rig.json"
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", BOARD, "--lens", "auto", "--out", str(out), "--quiet"]) == 0
    assert "lens auto:" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["meta"]["lens_selection"]["chosen"] == doc["meta"]["lens"] == "k1k2p1p2"
    assert doc["left"]["lens"] == doc["right"]["lens"] == "k1k2p1p2"


def _lens_rig(camera: CameraModel) -> StereoRig:
    """A rig of two copies of ``camera``, 12 cm apart (only the left camera is used)."""
    R = rotation_from_rvec(np.array([0.01, -0.02, 0.005]))
    return StereoRig(camera, camera, R, -R @ np.array([0.12, 0.0, 0.0]))


@pytest.mark.slow
@pytest.mark.parametrize("truth", list(SELECTION_CAMERAS))
def test_auto_picks_the_lens_images_were_rendered_with(truth, tmp_path):
    """Done-when of issue 13: rendered images of each of the four lenses, detected and
    cross-validated by ``rig calibrate --images --lens auto``."""
    seq = tmp_path / "seq"
    camera = SELECTION_CAMERAS[truth]
    # the wide lenses (fx 300–420 px) see the board at the default 0.6–1.5 m as 6–14 % of
    # the image: too small for stage 1's focal lengths (eq. (12)); nearer, as one would hold it
    distance = (0.3, 0.8) if camera.fx < 500 else (0.6, 1.5)
    make_stereo_sequence(seq, n_frames=16, seed=7, rig=_lens_rig(camera), board=BOARD,
                         progress=False, distance=distance)
    out = tmp_path / "camera.json"
    assert main(["calibrate", "--images", str(seq / "left"), "--board", BOARD, "--lens", "auto",
                 "--out", str(out), "--quiet"]) == 0
    sel = json.loads(out.read_text())["meta"]["lens_selection"]
    assert sel["chosen"] == truth, sel["table"]
