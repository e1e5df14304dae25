"""The halves' cross-validation of every calibration (issue 19 item 5) and the uncertainty map
that ``rig calibrate`` writes beside its outputs (item 2).

Oracles: synthetic views of a known camera (a correctly modelled lens: the halves agree
within 3σ; a lens the model cannot fit: they do not), the z of two independent calibrations
computed here from their own results, and ``rig uncertainty`` on the written file.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from calibration import CameraModel, calibrate_camera, calibrate_stereo
from rig.quality.halves import camera_halves, halves_line, stereo_halves
from rig.quality.uncertainty import run_uncertainty
from rig.synth.paper_sim import simulate_views
from tests.calibration.test_stereo import stereo_views

SIZE = (768, 576)
CAM = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=SIZE)
#: A wide lens with a strong k3: k1k2p1p2 cannot follow it towards the image corners.
WIDE_K3 = CameraModel(450, 450, 380, 280, dist=(-0.3, 0.1, 0.0, 0.0, -0.03), image_size=SIZE,
                      lens="k1k2p1p2k3")
# beside the checkout (../shared), or beside the folder of a git worktree (../../shared)
UDACITY = next((d for d in (Path(__file__).resolve().parents[k] / "shared/data/udacity-camera-cal"
                            for k in (3, 4)) if d.is_dir()),
               Path(__file__).resolve().parents[3] / "shared/data/udacity-camera-cal")


@pytest.mark.parametrize("seed", range(4))
def test_the_halves_of_a_correctly_modelled_camera_agree(seed):
    obj, img, _, _ = simulate_views(CAM, 16, 0.3, np.random.default_rng(seed))
    doc = camera_halves(obj, img, SIZE)
    assert doc["views"] == [8, 8]
    assert set(doc["z"]) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "warp.x", "warp.y"}
    assert max(abs(z) for z in doc["z"].values()) <= 3.0, doc["worst"]
    p = doc["projection"]["camera"]
    assert p["ratio_max"] <= 2.0 and 0 < p["max_px"] < 1.0
    assert doc["agree"] and "agree" in halves_line(doc)


def test_z_is_that_of_the_two_halves_calibrated_apart():
    obj, img, _, _ = simulate_views(CAM, 12, 0.3, np.random.default_rng(7))
    doc = camera_halves(obj, img, SIZE)
    a = calibrate_camera(obj[0::2], img[0::2], SIZE)
    b = calibrate_camera(obj[1::2], img[1::2], SIZE)
    for k, name in enumerate(("fx", "fy", "cx", "cy")):
        z = (a.camera.params[k] - b.camera.params[k]) / np.hypot(a.std[name], b.std[name])
        assert doc["z"][name] == pytest.approx(z, rel=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_the_check_flags_a_lens_the_model_cannot_fit(seed):
    """Rendered with a strong k3, fitted with k1k2p1p2: the halves disagree (measured |z| 10–22
    on k2); fitted with k1k2p1p2k3 the same views agree."""
    obj, img, _, _ = simulate_views(WIDE_K3, 16, 0.1, np.random.default_rng(seed))
    poor = camera_halves(obj, img, SIZE)
    assert not poor["agree"] and abs(poor["worst"]["z"]) > 3
    line = halves_line(poor)
    assert "DISAGREE" in line and "--lens k1k2p1p2k3" in line and "edges" in line
    rich = camera_halves(obj, img, SIZE, lens="k1k2p1p2k3")
    assert rich["agree"], rich["worst"]


def test_too_few_views_are_not_checked():
    obj, img, _, _ = simulate_views(CAM, 7, 0.3, np.random.default_rng(1))
    doc = camera_halves(obj, img, SIZE)
    assert set(doc) == {"skipped"} and "7 views" in halves_line(doc)


@pytest.mark.parametrize("seed", range(3))
def test_the_halves_of_a_synthetic_rig_agree_on_its_intrinsics_and_T(seed):
    """Measured over seeds 0–11: rms z 0.8–1.3 per parameter, one |z| > 3 (3.15, T.x of seed
    4) in 228 (0.6 expected); the projection ratio at most 0.82."""
    # the rig of test_stereo: the same views, noise and draws
    obj, ul, ur = stereo_views(16, 0.3, seed)
    doc = stereo_halves(obj, ul, ur, SIZE)
    assert {"T.x", "T.y", "T.z", "left.fx", "right.cy"} <= set(doc["z"])
    assert max(abs(z) for z in doc["z"].values()) <= 3.0, doc["worst"]
    assert set(doc["projection"]) == {"left", "right"} and doc["agree"]
    # T by its own halves, independently
    a = calibrate_stereo(obj[0::2], ul[0::2], ur[0::2], SIZE)
    b = calibrate_stereo(obj[1::2], ul[1::2], ur[1::2], SIZE)
    assert doc["z"]["T.x"] == pytest.approx(
        (a.T[0] - b.T[0]) / np.hypot(a.std["T"][0], b.std["T"][0]), rel=1e-6)


@pytest.mark.skipif(not UDACITY.is_dir(), reason=f"the Udacity set is not at {UDACITY}")
def test_calibrate_writes_the_map_and_the_halves_beside_its_outputs(tmp_path):
    """``rig calibrate --images`` on the 18 same-size Udacity images: uncertainty.png/.json
    beside the first output, equal to ``rig uncertainty`` on the written camera.json; the
    halves in its meta; the map in the recording; both options turn them off."""
    from rig.cli import main
    from rig.viz.readback import first_screen, read_recording

    images = tmp_path / "images"
    images.mkdir()
    for p in UDACITY.glob("*.jpg"):
        if p.name not in ("calibration7.jpg", "calibration15.jpg"):  # 1281×721
            shutil.copy(p, images / p.name)
    out = tmp_path / "out"
    assert main(["calibrate", "--images", str(images), "--board", "chessboard:9x6:0.025",
                 "--out", str(out / "camera.yaml"), "--out", str(out / "camera.json"),
                 "--recording", str(out / "cal.rrd"), "--quiet"]) == 0
    assert (out / "uncertainty.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    written = json.loads((out / "uncertainty.json").read_text())
    again = run_uncertainty(out / "camera.json", out_paths=[tmp_path / "again.json"])
    for key in ("distance", "centre_px", "corner_px", "median_px", "median_covered_px"):
        assert written[key] == pytest.approx(again[key], rel=1e-9), key
    np.testing.assert_allclose(np.array(written["grid"]["sigma_px"], float),
                               np.array(again["grid"]["sigma_px"], float), rtol=1e-9)
    halves = json.loads((out / "camera.json").read_text())["meta"]["halves"]
    assert halves["views"] == [9, 9] and set(halves["projection"]) == {"camera"}
    assert abs(halves["worst"]["z"]) == max(abs(z) for z in halves["z"].values())
    rec = read_recording(out / "cal.rrd")
    assert "Image:buffer" in rec["/calibration/camera/uncertainty"]
    screen = first_screen(out / "cal.rrd")
    assert "/calibration/camera/uncertainty" in screen.shown["camera: projection 1σ"]
    assert screen.unprojected_2d == []
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(out / "detections_cache.json", bare)  # the same images: not detected again
    assert main(["calibrate", "--images", str(images), "--board", "chessboard:9x6:0.025",
                 "--out", str(bare / "camera.json"), "--quiet", "--no-uncertainty-map",
                 "--no-halves"]) == 0
    assert sorted(p.name for p in bare.glob("*.json")) == ["camera.json",
                                                            "detections_cache.json"]
    assert not (bare / "uncertainty.png").exists()
    assert "halves" not in json.loads((bare / "camera.json").read_text())["meta"]


@pytest.mark.slow
def test_calibrate_a_rig_writes_both_cameras_maps_and_its_halves(tmp_path):
    """``rig calibrate`` on a rendered 10-pair sequence: the map of both cameras beside
    rig.json equal to ``rig uncertainty`` on it, both in the recording's first screen, the
    halves (5 + 5 pairs) in its meta (measured: worst z +1.9, right.k2; ratio ≤ 0.36)."""
    from rig.cli import main
    from rig.viz.readback import first_screen

    seq = tmp_path / "seq"
    assert main(["synth", "--out", str(seq), "--frames", "10", "--seed", "3", "--quiet"]) == 0
    out = tmp_path / "out"
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", "chessboard:9x6:0.035", "--out", str(out / "rig.json"),
                 "--recording", str(out / "cal.rrd"), "--quiet"]) == 0
    written = json.loads((out / "uncertainty.json").read_text())
    again = run_uncertainty(out / "rig.json", out_paths=[tmp_path / "again.json"])
    for cam in ("left", "right"):
        for key in ("centre_px", "corner_px", "median_px"):
            assert written["cameras"][cam][key] == pytest.approx(again["cameras"][cam][key],
                                                                 rel=1e-9)
    halves = json.loads((out / "rig.json").read_text())["meta"]["halves"]
    assert halves["views"] == [5, 5] and set(halves["projection"]) == {"left", "right"}
    assert {"T.x", "T.y", "T.z"} <= set(halves["z"]) and halves["agree"]
    screen = first_screen(out / "cal.rrd")
    for cam in ("left", "right"):
        assert f"/calibration/{cam}/uncertainty" in screen.shown[f"{cam}: projection 1σ"]
    assert screen.unprojected_2d == []
