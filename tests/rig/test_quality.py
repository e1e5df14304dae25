"""``rig uncertainty`` and ``rig compare`` runners on synthetic calibration files (issue 19).

Oracles: the maps computed directly from the calibration results (the file's fields must
carry what they need: a round trip), zero for a calibration against itself, the ground
truth's agreement of two independent calibrations within their predicted uncertainty.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from calibration import CameraModel, calibrate_camera, calibrate_stereo
from calibration.poses import rotation_from_rvec
from calibration.projection_uncertainty import (
    boards_median_distance,
    camera_covariance,
    projection_uncertainty,
    stereo_camera_covariance,
)
from rig.errors import OutputPathError, RigFileError
from rig.io.camerafiles import camera_to_dict
from rig.io.projectionfields import stereo_projection_fields
from rig.io.rigfiles import save_json
from rig.monocular import CameraCalibration, camera_uncertainty_dict
from rig.pipeline import uncertainty_dict
from rig.quality.compare import run_compare
from rig.quality.compare import summary_lines as compare_lines
from rig.quality.uncertainty import run_uncertainty, summary_lines
from rig.stereo.rig import StereoRig
from rig.synth.paper_sim import chessboard_points, random_camera_board_poses, simulate_views

SIZE = (768, 576)
CAM = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=SIZE)
RIGHT = CameraModel(845, 798, 390, 284, dist=(0.18, 0.09, -0.0008, 0.0015), image_size=SIZE)
R_RL = rotation_from_rvec(np.deg2rad([0.5, -1.5, 0.3]))
T_RL = np.array([-0.12, 0.001, 0.002])
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _camera_file(path, seed, noise=0.3, n_views=10):
    """A camera.json of a noisy synthetic calibration, and its result and board points."""
    rng = np.random.default_rng(seed)
    obj, img, _, _ = simulate_views(CAM, n_views, noise, rng)
    res = calibrate_camera(obj, img, SIZE)
    views = [SimpleNamespace(object_points=X) for X in obj]
    cc = CameraCalibration(res, SimpleNamespace(views=views), {"model": "mao2004"},
                           camera_uncertainty_dict(res))
    path.write_text(json.dumps(camera_to_dict(cc)), encoding="utf-8")
    return res, obj


def _rig_file(path, seed, noise=0.3, n=10):
    rng = np.random.default_rng(seed)
    X = chessboard_points(9, 6, 0.04)
    obj, ul, ur = [], [], []
    while len(obj) < n:
        rv, tv = random_camera_board_poses(CAM, X, 1, rng, tilt_deg=(15, 50))
        X_left = X @ rotation_from_rvec(rv[0]).T + tv[0]
        b = RIGHT.project(X_left @ R_RL.T + T_RL)
        if (b < 5).any() or (b[:, 0] > SIZE[0] - 5).any() or (b[:, 1] > SIZE[1] - 5).any():
            continue
        obj.append(X)
        ul.append(CAM.project(X_left) + rng.normal(0, noise, (len(X), 2)))
        ur.append(b + rng.normal(0, noise, b.shape))
    st = calibrate_stereo(obj, ul, ur, SIZE)
    rig = StereoRig(st.left, st.right, st.R, st.T, meta={"model": "mao2004"},
                    uncertainty={**uncertainty_dict(st),
                                 "projection": stereo_projection_fields(st, obj)})
    save_json(rig, path)
    return st, obj


@pytest.fixture(scope="module")
def two_cameras(tmp_path_factory):
    d = tmp_path_factory.mktemp("quality")
    a, b = d / "a.json", d / "b.json"
    return (a, *_camera_file(a, 1)), (b, *_camera_file(b, 2))


def test_uncertainty_runner_writes_the_map_of_the_result(two_cameras, tmp_path):
    (path, res, obj), _ = two_cameras
    png, out = tmp_path / "unc.png", tmp_path / "unc.json"
    doc = run_uncertainty(path, out_paths=[png, out])
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size < 300_000
    assert json.loads(out.read_text()) == doc
    # the file's fields give the map of the result itself
    cc = camera_covariance(res)
    D = boards_median_distance(cc, obj)
    assert doc["distance"] == pytest.approx(D, rel=1e-9)
    centre = projection_uncertainty(cc, np.array([[(SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2]]), D)
    corners = projection_uncertainty(cc, np.array([[0, 0], [767, 0], [0, 575], [767, 575]]), D)
    assert doc["centre_px"] == pytest.approx(centre[0], rel=1e-9)
    assert doc["corner_px"] == pytest.approx(corners.max(), rel=1e-9)
    assert doc["corners_px"] == pytest.approx(list(corners), rel=1e-9)
    sig = np.array(doc["grid"]["sigma_px"], float)
    assert sig.shape == (len(doc["grid"]["v"]), len(doc["grid"]["u"]))
    assert doc["median_px"] == pytest.approx(np.nanmedian(sig))
    assert doc["centre_px"] < doc["median_covered_px"] < doc["corner_px"]
    # no "for 1 px of noise": the map is of the fit's own noise (a value such as 0.31 px may)
    assert doc["lens"] == "k1k2p1p2" and not re.search(r"(?<![\d.])1 px", summary_lines(doc)[0])
    # a given distance is used as given; infinity is written as null
    far = run_uncertainty(path, distance=float("inf"), out_paths=[tmp_path / "far.json"])
    assert far["distance"] is None and "infinity" in summary_lines(far)[0]
    at_inf = projection_uncertainty(cc, np.array([[0.0, 0.0]]), np.inf)[0]
    assert far["corners_px"][0] == pytest.approx(at_inf, rel=1e-9)


def test_compare_of_a_file_with_itself_is_zero(two_cameras, tmp_path):
    (path, _, _), _ = two_cameras
    doc = run_compare(path, path, [tmp_path / "self.json"])
    assert doc["max_px"] < 1e-6 and doc["rotation_deg"] < 1e-6
    assert 0.2 < doc["covered_fraction"] <= 1


def test_two_calibrations_of_one_camera_agree_within_their_uncertainty(two_cameras, tmp_path):
    """Two independent noisy calibrations of the same true camera: over the region both
    cover, their difference is of the size of the predicted σA + σB (the model is right)."""
    (a, _, _), (b, _, _) = two_cameras
    for distance in (None, 0.6):
        png = tmp_path / "diff.png"
        doc = run_compare(a, b, [png, tmp_path / "diff.json"], distance=distance)
        assert png.read_bytes()[:8] == PNG_MAGIC
        assert 0 < doc["median_px"] < doc["max_px"]
        assert doc["ratio"]["median"] < 1.5 and doc["ratio"]["within_2x"] > 0.9, doc["ratio"]
        assert "median" in compare_lines(doc)[0]


def test_rig_files_give_both_cameras(tmp_path):
    path = tmp_path / "rig.json"
    st, obj = _rig_file(path, 3)
    doc = run_uncertainty(path, out_paths=[tmp_path / "rig_unc.json", tmp_path / "rig.png"])
    assert set(doc["cameras"]) == {"left", "right"}
    for side in ("left", "right"):
        cc = stereo_camera_covariance(st, side)
        D = boards_median_distance(cc, obj)
        m = doc["cameras"][side]
        assert m["distance"] == pytest.approx(D, rel=1e-9)
        c = projection_uncertainty(cc, np.array([[383.5, 287.5]]), D)[0]
        assert m["centre_px"] == pytest.approx(c, rel=1e-9)
    one = run_uncertainty(path, out_paths=[tmp_path / "right.json"], camera="right")
    assert one["camera"] == "right"
    self_diff = run_compare(path, path, [tmp_path / "rig_diff.json"])
    assert all(m["max_px"] < 1e-6 for m in self_diff["cameras"].values())


def test_files_without_the_fields_say_to_calibrate_again(two_cameras, tmp_path):
    (path, _, _), _ = two_cameras
    doc = json.loads(path.read_text())
    del doc["uncertainty"]["projection"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    with pytest.raises(RigFileError, match="older version; calibrate again") as exc:
        run_uncertainty(old, out_paths=[tmp_path / "x.png"])
    assert "\n" not in str(exc.value) and str(old) in str(exc.value)
    with pytest.raises(RigFileError, match="calibrate again"):
        run_compare(path, old, [tmp_path / "x.json"])
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.json").exists()
    yaml = tmp_path / "cam.yaml"
    yaml.write_text("%YAML:1.0\n")
    with pytest.raises(RigFileError, match="only the project's JSON"):
        run_uncertainty(yaml, out_paths=[tmp_path / "x.png"])
    doc = json.loads(path.read_text())
    doc["uncertainty"]["projection"]["normal"]["B"] = [[1.0]]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(RigFileError, match="normal.B"):
        run_uncertainty(bad, out_paths=[tmp_path / "x.png"])


def test_outputs_are_checked_before_any_work(two_cameras, tmp_path):
    (path, _, _), _ = two_cameras
    with pytest.raises(OutputPathError, match="extension"):
        run_uncertainty(path, out_paths=[tmp_path / "map.txt"])
    with pytest.raises(OutputPathError, match="twice"):
        run_compare(path, path, [tmp_path / "d.png", tmp_path / "d.png"])
    with pytest.raises(OutputPathError, match="no output"):
        run_uncertainty(path, out_paths=[])


# beside the checkout (../shared), or beside the folder of a git worktree (../../shared)
UDACITY = next((d for d in (Path(__file__).resolve().parents[k] / "shared/data/udacity-camera-cal"
                            for k in (3, 4)) if d.is_dir()),
               Path(__file__).resolve().parents[3] / "shared/data/udacity-camera-cal")


@pytest.mark.skipif(not UDACITY.is_dir(), reason=f"the Udacity set is not at {UDACITY}")
def test_udacity_halves_agree_within_their_uncertainty_where_both_see(tmp_path):
    """Issue 19's check on real images: the odd and even views of the 18 same-size Udacity
    images, calibrated apart with the command line's defaults, differ over the region both
    cover by less than 2× the sum of their predicted uncertainties.  Measured: at infinity
    (after a 1.71° rotation) median 0.81 px, max 2.02 px, max ratio 0.52; outside the
    covered region, at the image corners, 2–9 px."""
    from rig.cli import main

    names = sorted((p.name for p in UDACITY.glob("*.jpg")
                    if p.name not in ("calibration7.jpg", "calibration15.jpg")),
                   key=lambda n: int(n[len("calibration"):-4]))
    outs = []
    for half in (0, 1):
        d = tmp_path / f"half{half}"
        d.mkdir()
        for n in names[half::2]:
            shutil.copy(UDACITY / n, d / n)
        outs.append(tmp_path / f"half{half}.json")
        assert main(["calibrate", "--images", str(d), "--board", "chessboard:9x6:0.025",
                     "--out", str(outs[-1]), "--quiet"]) == 0
    for out in outs:
        doc = run_uncertainty(out, out_paths=[tmp_path / "unc.json"])
        assert doc["lens"] == "k1k2p1p2" and doc["n_views"] == 9
        assert 0 < doc["centre_px"] < doc["median_covered_px"] < doc["corner_px"]
    diff = run_compare(outs[0], outs[1], [tmp_path / "diff.png", tmp_path / "diff.json"])
    assert diff["median_px"] < 1.5 and diff["ratio"]["all_within_2x"], diff["ratio"]
