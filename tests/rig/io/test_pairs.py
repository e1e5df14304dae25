"""The pixel-pairs CSV of ``rig triangulate --points``: headers, typos, non-finite and
far-outside values, each named by file:line, against a synthetic rig's projections."""

import numpy as np
import pytest

from rig.cli import main
from rig.errors import PixelPairsFileError
from rig.io.pairs import read_pixel_pairs
from rig.io.rigfiles import save_rig
from rig.synth.render import default_rig

X_TRUE = np.array([[0.05, -0.02, 0.9], [-0.1, 0.05, 1.1], [0.0, 0.0, 0.7]])


@pytest.fixture(scope="module")
def rig_and_rows(tmp_path_factory):
    rig = default_rig()
    path = tmp_path_factory.mktemp("pairs") / "rig.json"
    save_rig(rig, path)
    uv_l, uv_r = rig.project(X_TRUE)
    rows = [",".join(f"{v:.6f}" for v in np.r_[a, b]) for a, b in zip(uv_l, uv_r, strict=True)]
    return rig, path, rows


def _triangulate(rig_path, csv, capsys):
    rc = main(["triangulate", "--rig", str(rig_path), "--points", str(csv)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_header_is_skipped_and_ids_follow_the_rows(rig_and_rows, tmp_path, capsys):
    _, rig_path, rows = rig_and_rows
    csv = tmp_path / "p.csv"
    csv.write_text("# pairs\nu_left,v_left,u_right,v_right\n" + "\n".join(rows) + "\n")
    rc, out, _ = _triangulate(rig_path, csv, capsys)
    assert rc == 0
    got = np.array([[float(v) for v in line.split(",")[:4]] for line in out.splitlines()[1:]])
    np.testing.assert_array_equal(got[:, 0], [0, 1, 2])
    np.testing.assert_allclose(got[:, 1:4], X_TRUE, atol=1e-4)


def test_a_typo_in_the_first_data_line_is_no_header(rig_and_rows, tmp_path, capsys):
    # before: '2OO' made the line a header, dropped in silence, and the ids shifted
    _, rig_path, rows = rig_and_rows
    csv = tmp_path / "p.csv"
    first = rows[0].split(",")
    csv.write_text(",".join(["2OO"] + first[1:]) + "\n" + "\n".join(rows[1:]) + "\n")
    rc, out, err = _triangulate(rig_path, csv, capsys)
    assert rc == 2 and out == ""
    assert f"{csv}:1: expected 4 numbers" in err and "'2OO" in err
    # a header only on the first line: words on line 2 are an error too
    csv.write_text(rows[0] + "\nu_left,v_left,u_right,v_right\n")
    with pytest.raises(PixelPairsFileError, match=r"p\.csv:2: expected 4 numbers"):
        read_pixel_pairs(csv)


@pytest.mark.parametrize("value", ["1e308", "nan", "inf", "-1e400"])
def test_non_finite_or_absurd_values_name_the_line(rig_and_rows, tmp_path, capsys, value):
    # before: 1e308 gave a row of NaN and exit 0
    _, rig_path, rows = rig_and_rows
    csv = tmp_path / "p.csv"
    bad = rows[1].split(",")
    bad[2] = value
    csv.write_text("\n".join([rows[0], ",".join(bad), rows[2]]) + "\n")
    rc, out, err = _triangulate(rig_path, csv, capsys)
    assert rc == 2 and out == ""
    assert f"{csv}:2:" in err and ("u_right is" in err or "the right pixel" in err)


def test_points_far_outside_the_image_are_refused(rig_and_rows, tmp_path, capsys):
    # before: 1e5 px outside the image triangulated to X ≈ 1e10 m, flagged as in front
    rig, rig_path, rows = rig_and_rows
    w, h = rig.left.image_size
    csv = tmp_path / "p.csv"
    bad = rows[2].split(",")
    bad[0] = f"{w + 1e5:.1f}"
    csv.write_text("\n".join([rows[0], rows[1], ",".join(bad)]) + "\n")
    rc, _, err = _triangulate(rig_path, csv, capsys)
    assert rc == 2
    assert f"{csv}:3: the left pixel" in err and f"{w}×{h}" in err
    # just within one image size beyond the border: still read
    ok = rows[2].split(",")
    ok[0] = f"{2 * w - 1:.1f}"
    csv.write_text("\n".join([rows[0], ",".join(ok)]) + "\n")
    pairs = read_pixel_pairs(csv, image_sizes=(rig.left.image_size, rig.right.image_size))
    assert pairs.uv_left[1, 0] == 2 * w - 1 and list(pairs.lines) == [1, 2]


def test_error_lines_stay_short(tmp_path):
    csv = tmp_path / "p.csv"
    csv.write_text("1,2,x" * 100_000 + "\n")
    with pytest.raises(PixelPairsFileError) as exc:
        read_pixel_pairs(csv)
    assert len(str(exc.value)) < 400 and "characters)" in str(exc.value)


def test_a_rig_without_baseline_is_refused(tmp_path, capsys):
    # a rig file of the same sequence twice (baseline 2.5e-14 m) put every point at (0, 0, 0)
    # with σ = 0, exit 0
    from rig.stereo.rig import StereoRig

    good = default_rig()
    flat = StereoRig(good.left, good.left, np.eye(3), np.array([2.5e-14, 0.0, 0.0]))
    save_rig(flat, tmp_path / "flat.json")
    uv_l, _ = good.project(X_TRUE)
    csv = tmp_path / "p.csv"
    csv.write_text("\n".join(f"{u},{v},{u},{v}" for u, v in uv_l) + "\n")
    rc, out, err = _triangulate(tmp_path / "flat.json", csv, capsys)
    assert rc == 2 and out == "" and "baseline 2.5e-14 m cannot resolve depth" in err
