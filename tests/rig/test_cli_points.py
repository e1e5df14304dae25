"""``rig calibrate-points`` and ``rig experiment`` from the command line."""

import csv
import json

import numpy as np
import pytest

from rig.cli import main
from rig.io.correspondences import read_correspondences, write_correspondences
from rig.synth.paper_sim import PAPER_CAMERA, simulate_views


def test_calibrate_points_on_zhangs_folder(zhang_data, tmp_path, capsys):
    from tests.conftest import ZHANG_DIR

    out = tmp_path / "res.json"
    # the paper's model holds the board flat (every calibration estimates its warp otherwise)
    assert main(["calibrate-points", str(ZHANG_DIR), "--model", "both", "--views", "1-5",
                 "--flat-board", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "832.9568" in text and "832.4998" in text  # Table 1, all five views
    doc = json.loads(out.read_text())
    assert abs(doc["mao2004"]["camera"]["fx"] - 832.957) < 0.005
    assert abs(doc["zhang2000"]["camera"]["skew"] - 0.204513) < 1e-4


def test_json_round_trip_and_calibration(tmp_path, capsys):
    obj, img, *_ = simulate_views(PAPER_CAMERA, 6, 0.0, np.random.default_rng(3))
    path = tmp_path / "pts.json"
    write_correspondences(path, obj, img, PAPER_CAMERA.image_size)
    c = read_correspondences(path)
    assert c.image_size == (768, 576)
    np.testing.assert_array_equal(c.image_points[2], img[2])
    assert main(["calibrate-points", str(path), "--model", "zhang2000"]) == 0
    assert "fx" in capsys.readouterr().out


def test_bad_file_is_named(tmp_path, capsys):
    p = tmp_path / "broken.json"
    p.write_text('{"image_size": [640, 480], "views": [{"object_points": [[0, 0, 0]]}]}')
    assert main(["calibrate-points", str(p)]) == 2
    err = capsys.readouterr().err
    assert "broken.json" in err and "image_points" in err
    assert main(["calibrate-points", str(tmp_path / "nope.json")]) == 2
    assert "nope.json: no such file" in capsys.readouterr().err


def test_experiment_writes_csv_and_figures(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "sim"
    assert main(["experiment", "paper-sim", "--trials", "2", "--min-images", "4",
                 "--max-images", "6", "--max-noise", "0.5", "--noise-step", "0.5",
                 "--out", str(out), "--quiet"]) == 0
    with open(out / "paper_sim.csv") as f:
        rows = list(csv.DictReader(f))
    # (2 image counts + 2 noise levels) × 2 trials × 3 methods
    assert len(rows) == 24
    assert {r["method"] for r in rows} == {"mao2004", "zhang2000", "opencv"}
    assert {r["sweep"] for r in rows} == {"images", "noise"}
    noiseless = [r for r in rows if r["method"] == "mao2004" and float(r["noise_px"]) == 0.0]
    # the paper's camera has γ = 0.1 that mao2004 does not model: a small bias only
    assert all(float(r["err_fx"]) < 0.5 for r in noiseless)
    assert (out / "fig2_images.png").stat().st_size > 10_000
    assert (out / "fig3_noise.png").stat().st_size > 10_000


@pytest.fixture
def six_views(tmp_path):
    obj, img, *_ = simulate_views(PAPER_CAMERA, 6, 0.1, np.random.default_rng(5))
    path = tmp_path / "pts.json"
    write_correspondences(path, obj, img, PAPER_CAMERA.image_size)
    return path


@pytest.mark.parametrize("views, says", [
    ("1-99999999", "views are numbered 1..6, got '1-99999999'"),  # was 38 s and a 1 GB line
    ("0-3", "views are numbered 1..6"),
    ("3-1", "runs backwards"),
    ("1,2,2", "given more than once"),
    ("1;2", "is not a view number or range"),
    ("9" * 5000, "is not a view number or range"),
])
def test_views_are_checked_before_expansion_and_errors_stay_short(six_views, capsys, views,
                                                                  says):
    import time

    t0 = time.perf_counter()
    assert main(["calibrate-points", str(six_views), "--views", views]) == 2
    err = capsys.readouterr().err
    assert time.perf_counter() - t0 < 2.0
    assert says in err and len(err) < 400


@pytest.mark.parametrize("f_scale", ["nan", "-1", "0"])
def test_f_scale_is_validated(six_views, capsys, f_scale):
    assert main(["calibrate-points", str(six_views), "--loss", "huber",
                 "--f-scale", f_scale]) == 2
    # refused by the option's type (rig.cli.numbers.loss_scale), before the file is read
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rig calibrate-points: error: --f-scale must be "
                                               "a finite decimal number" if f_scale == "nan"
                                               else "rig calibrate-points: error: --f-scale "
                                               "must be ≥ 1e-06 px"), err


def test_calibrate_points_is_robust_by_default(tmp_path, capsys):
    """As ``rig calibrate``: huber at 1 px unless ``--loss linear``, said in the output and
    the JSON; a point moved 15 px is rejected (it was kept: the default was linear) and the
    focal length stays at the truth, where the linear loss is pulled off it."""
    obj, img, *_ = simulate_views(PAPER_CAMERA, 6, 0.2, np.random.default_rng(5))
    img[2][17] += [15.0, -9.0]
    path = tmp_path / "pts.json"
    write_correspondences(path, obj, img, PAPER_CAMERA.image_size)
    capsys.readouterr()
    assert main(["calibrate-points", str(path), "--out", str(tmp_path / "r.json")]) == 0
    assert "loss huber (f_scale 1 px, the default" in capsys.readouterr().out
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["loss"]["robust"] and doc["loss"]["loss"] == "huber"
    assert [r[:2] for r in doc["mao2004"]["rejected"]] == [[2, 17]]
    robust_fx = doc["mao2004"]["camera"]["fx"]
    assert main(["calibrate-points", str(path), "--loss", "linear",
                 "--out", str(tmp_path / "l.json")]) == 0
    assert "loss linear (no outlier rejection)" in capsys.readouterr().out
    lin = json.loads((tmp_path / "l.json").read_text())
    assert lin["mao2004"]["rejected"] == [] and not lin["loss"]["robust"]
    fx = PAPER_CAMERA.params[0]
    assert abs(robust_fx - fx) < 0.5 * abs(lin["mao2004"]["camera"]["fx"] - fx)
