"""The report folder of ``rig calibrate`` (stereo and ``--images``): every file, the per-view
chart's numbers against the calibration's, the coverage verdict, ``--exclude`` and
``--skip-odd-sizes``, and ``index.html`` loaded in headless Chromium."""

import csv
import json
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from calibration.camera import CameraModel
from rig.cli import main
from rig.io.atomic import OutputSet
from rig.io.sizes import LeftOut
from rig.pipeline import calibrate_rig
from rig.report.coverage import EMPTY_SHARE, coverage_verdict, thirds_in_view
from rig.report.data import CameraData
from rig.report.write import write_report

BOARD = "chessboard:9x6:0.035"
STEREO_FILES = {"index.html", "report.json", "per_view_errors.png", "per_view_errors.csv",
                "coverage.png", "undistorted.png", "rectified.png",
                *(f"residual_{k}_{c}.png" for k in ("field", "histogram")
                  for c in ("left", "right"))}
CAMERA_FILES = {"index.html", "report.json", "per_view_errors.png", "per_view_errors.csv",
                "coverage.png", "undistorted.png", "residual_field_camera.png",
                "residual_histogram_camera.png"}


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    seq = tmp_path_factory.mktemp("report") / "seq"
    assert main(["synth", "--out", str(seq), "--frames", "12", "--seed", "3", "--quiet"]) == 0
    return seq


@pytest.fixture(scope="module")
def stereo(seq):
    out = seq.parent / "cal"
    out.mkdir()
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", BOARD, "--out", str(out / "rig.json"), "--quiet"]) == 0
    return out


def test_stereo_report_holds_every_file(stereo):
    report = stereo / "report"
    assert {p.name for p in report.iterdir()} == STEREO_FILES
    doc = json.loads((report / "report.json").read_text())
    # the calibration's uncertainty map, written beside its outputs, is linked from the report
    assert (stereo / "uncertainty.png").is_file()
    assert set(doc["files"]) == STEREO_FILES - {"index.html", "report.json",
                                                "per_view_errors.csv"} | {"../uncertainty.png"}
    page = (report / "index.html").read_text()
    for name in doc["files"]:
        assert f"src='{name}'" in page
    assert "http" not in page and "<script" not in page  # nothing from elsewhere
    for name in doc["files"]:
        img = cv2.imread(str(report / name))
        assert img is not None and min(img.shape[:2]) > 100, name


def _csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_per_view_chart_numbers_are_the_calibrations(seq, tmp_path):
    # in-process: the calibration's own per_view_rms against what the report charts
    rc = calibrate_rig(seq / "left", seq / "right", BOARD, out_dir=tmp_path, progress=False)
    cv2.imwrite(str(tmp_path / "uncertainty.png"), np.zeros((8, 8), np.uint8))  # linked if there
    with OutputSet() as outputs:
        doc = write_report(rc, tmp_path / "report", outputs, rc.summary())
    rows = _csv_rows(tmp_path / "report" / "per_view_errors.csv")
    assert rows[0] == ["view", "rms_left_px", "rms_right_px"]
    assert doc["files"][-1] == "../uncertainty.png"
    chart = np.array([[float(x) for x in r[1:]] for r in rows[1:]])
    np.testing.assert_allclose(chart, rc.stereo.per_view_rms, atol=1e-6)
    np.testing.assert_array_equal(doc["per_view_rms_px"]["left"], rc.stereo.per_view_rms[:, 0])
    assert [r[0] for r in rows[1:]] == [f"#{v.frame} {v.names[0].split('/')[-1]}"
                                        for v in rc.detections.views]
    for v in doc["coverage"].values():  # the verdict names the empty thirds, and only those
        empty = (np.array(v["thirds"]) < EMPTY_SHARE * np.sum(v["thirds"])) & v["in_view"]
        assert (v["verdict"] == "enough") == (not empty.any() and min(v["progress"].values())
                                              >= 0.3)
    # the summary's worst frame, the chart's label and --exclude name one frame: excluding
    # the worst by its number (and another by its file name) removes exactly those two
    worst = rows[1 + int(np.argmax(rc.stereo.per_view_rms.max(axis=1)))][0]
    assert ("worst frames (rms left/right px): " + worst + " (") in rc.summary()
    number = worst.split()[0]  # "#k", k the 0-based index into the sorted inputs
    k = int(number[1:])
    assert rc.detections.views[[v.frame for v in rc.detections.views].index(k)].names[0] \
        .endswith(worst.split()[1])
    other = next(v for v in rc.detections.views if v.frame != k)
    name = other.names[1].split("/")[-1]
    left_out = calibrate_rig(seq / "left", seq / "right", BOARD, out_dir=tmp_path,
                             progress=False, left_out=LeftOut((number, name)))
    assert [v.frame for v in left_out.detections.views] == \
        [v.frame for v in rc.detections.views if v.frame not in (k, other.frame)]
    assert (k, f"left out by --exclude {number}") in left_out.detections.rejected
    assert f"rejected frame {k}: left out by --exclude {number}" in \
        left_out.detections.summary()


def _camera(corners, progress=1.0, size=(640, 480)):
    cov = {k: {"min": 0.0, "max": 1.0, "progress": progress} for k in ("X", "Y", "size", "skew")}
    return CameraData("camera", size, ["#1 a"], np.zeros(1), corners,
                      [np.zeros_like(c) for c in corners], set(), cov,
                      CameraModel(500, 500, 320, 240))


def test_coverage_verdict_left_half_and_spread():
    rng = np.random.default_rng(1)
    left_half = [rng.uniform([0, 0], [320, 480], (54, 2)) for _ in range(10)]
    v = coverage_verdict(_camera(left_half))
    assert v["verdict"].startswith("add views at") and "the right third" in v["verdict"]
    assert v["empty_regions"] == ["the right third"]
    spread = [rng.uniform([0, 0], [640, 480], (54, 2)) for _ in range(10)]
    assert coverage_verdict(_camera(spread))["verdict"] == "enough"
    # a fisheye's image corners lie beyond its image circle: never asked for
    fish = CameraModel(227.0, 227.0, 480.0, 300.0, dist=np.zeros(4), lens="fisheye")
    np.testing.assert_array_equal(thirds_in_view(fish, (960, 600)),
                                  [[False, True, False], [True, True, True], [False, True, False]])
    plus = [c[(np.abs(c[:, 0] - 480) < 160) | (np.abs(c[:, 1] - 300) < 100)]  # no image corner
            for c in (rng.uniform([0, 0], [960, 600], (400, 2)) for _ in range(10))]
    cam = _camera(plus, size=(960, 600))
    assert coverage_verdict(cam)["verdict"] == \
        "add views at top left, top right, bottom left, bottom right"  # a pinhole lens
    cam.camera = fish
    assert coverage_verdict(cam)["verdict"] == "enough"
    # the ROS bars count too: views all alike in size and tilt ask for more
    v = coverage_verdict(_camera(spread, progress=0.1))
    assert "nearer and farther" in v["verdict"] and "tilted" in v["verdict"]


def test_camera_report_exclude_and_skip_odd_sizes(seq, tmp_path, capsys):
    images = tmp_path / "images"
    shutil.copytree(seq / "left", images)
    files = sorted(images.iterdir())
    odd = [files[2], files[7]]
    for p in odd:  # two images of another size, as in the Udacity set
        cv2.imwrite(str(p), cv2.resize(cv2.imread(str(p)), (641, 481)))
    out = tmp_path / "cal"
    args = ["calibrate", "--images", str(images), "--board", BOARD, "--out",
            str(out / "camera.json"), "--quiet"]
    assert main(args) != 0
    assert "--skip-odd-sizes" in capsys.readouterr().err
    assert not out.exists()  # refused before any work, nothing written
    assert main([*args, "--skip-odd-sizes", "--exclude", f"0,{files[5].name}"]) == 0
    text = capsys.readouterr().out
    for p in odd:
        assert f"({p}): 641×481, not the " in text and "--skip-odd-sizes" in text
    used = json.loads((out / "camera.json").read_text())["meta"]["frames_used"]
    assert len(used) == len(files) - 4
    assert not {str(p) for p in [*odd, files[0], files[5]]} & set(used)
    report = out / "report"
    assert {p.name for p in report.iterdir()} == CAMERA_FILES
    doc = json.loads((report / "report.json").read_text())
    assert doc["views"][0] == f"#1 {files[1].name}" and len(doc["views"]) == len(used)
    # the summary's and the report's numbers are the frames' indices into the sorted files
    for label in doc["views"]:
        k, name = label[1:].split(" ", 1)
        assert files[int(k)].name == name
    assert f"rejected frame 0 ({files[0]}): left out by --exclude 0" in text
    # the chart's numbers are those the calibration wrote
    unc = json.loads((out / "camera.json").read_text())["uncertainty"]
    rows = _csv_rows(report / "per_view_errors.csv")
    np.testing.assert_allclose([float(r[1]) for r in rows[1:]], unc["per_view_rms_px"],
                               atol=1e-6)
    (tmp_path / "a_file").write_text("")
    assert main([*args, "--report", str(tmp_path / "a_file")]) != 0  # before any work
    assert "--report" in capsys.readouterr().err
    assert main([*args, "--skip-odd-sizes", "--exclude", "99"]) != 0
    assert "--exclude 99: no frame" in capsys.readouterr().err
    assert main([*args, "--skip-odd-sizes", "--no-report", "--report", str(tmp_path / "r")]) == 0
    assert not (tmp_path / "r").exists()


CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(n)), None)
_CHECK = ("<script>window.addEventListener('load',()=>{const im=[...document.images];"
          "const bad=im.filter(i=>!(i.complete&&i.naturalWidth>0)).map(i=>i.getAttribute('src'));"
          "const d=document.createElement('div');d.id='imgcheck';d.textContent='images '+"
          "im.length+' broken ['+bad.join(',')+']';document.body.appendChild(d);});</script>")


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary (apt-get install chromium)")
def test_index_html_loads_every_image_in_headless_chromium(stereo, tmp_path):
    report = stereo / "report"
    page = (report / "index.html").read_text()
    check = report / "imgcheck.html"  # the page as is, plus a script that counts its images
    check.write_text(page.replace("</body>", _CHECK + "</body>"))
    try:
        run = subprocess.run(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
             "--virtual-time-budget=5000", "--dump-dom", check.as_uri()],
            capture_output=True, text=True, timeout=60)
    finally:
        check.unlink()
    n = page.count("<img ")
    assert n == len(json.loads((report / "report.json").read_text())["files"])
    assert f"images {n} broken []" in run.stdout, run.stdout[-2000:] + run.stderr[-2000:]


def test_left_out_pairs_by_number_name_and_size(tmp_path):
    from rig.io.frames import open_stereo

    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        for i in range(6):
            size = (12, 9) if (side, i) == ("right", 3) else (16, 8)
            cv2.imwrite(str(tmp_path / side / f"{side}{i}.png"), np.zeros(size[::-1], np.uint8))
    src = open_stereo(tmp_path / "left", tmp_path / "right")
    assert LeftOut(("0", "#2", "right4.png")).pairs(src, 6, {}) == {
        0: "left out by --exclude 0", 2: "left out by --exclude #2",
        4: "left out by --exclude right4.png"}
    odd = LeftOut((), odd_sizes=True).pairs(src, 6, {})
    assert odd == {3: "right: 12×9, not the 16×8 of the others: left out by --skip-odd-sizes"}
    with pytest.raises(ValueError, match="--skip-odd-sizes"):
        LeftOut().frames(src.right.names, [(12, 9) if i == 3 else (16, 8) for i in range(6)])
    with pytest.raises(ValueError, match=r"--exclude 6: no frame has that number \(0..5\)"):
        LeftOut(("6",)).pairs(src, 6, {})
