"""The command line's outputs and exit codes: a failed or killed run replaces no file and
leaves no temporary file, outputs are checked before any work, a broken pipe ends quietly,
known errors exit 2 in one line and bugs exit 1 with their traceback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import rig.cli.synth
import rig.io.rigfiles
from calibration.errors import TooFewViewsError
from guidance.errors import Unreachable
from rig.cli import main
from rig.errors import CliError, RigFileError
from rig.io.correspondences import write_correspondences
from rig.io.rigfiles import load_rig
from rig.synth.paper_sim import PAPER_CAMERA, simulate_views
from rig.viz.readback import has_footer, read_recording
from rig.viz.recording import Recording

REPO = Path(__file__).resolve().parents[2]
BOARD = "chessboard:9x6:0.035"


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A synthetic sequence and the files of one good calibration of it."""
    tmp = tmp_path_factory.mktemp("outputs")
    seq = tmp / "seq"
    assert main(["synth", "--out", str(seq), "--frames", "5", "--seed", "5", "--quiet"]) == 0
    good = tmp / "good"
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", BOARD, "--out", str(good / "rig.yaml"), "--out",
                 str(good / "rig.json"), "--camera-info", str(good / "ros"), "--recording",
                 str(good / "cal.rrd"), "--quiet"]) == 0
    return seq, good


def _snapshot(directory: Path, cache: bool = True) -> dict[str, bytes]:
    """Every file below ``directory`` (temporary files included) and its content; without
    the detection cache (which a run may extend) unless ``cache``."""
    return {str(p.relative_to(directory)): p.read_bytes()
            for p in sorted(directory.rglob("*")) if p.is_file()
            and (cache or "detections_cache.json" not in p.name)}


@pytest.fixture()
def previous(calibrated, tmp_path):
    """A folder holding a previous run's rig.yaml, rig.json, ros/ and cal.rrd."""
    seq, good = calibrated
    out = tmp_path / "out"
    for name, data in _snapshot(good).items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_bytes(data)
    return seq, out


def _calibrate_args(seq, out, *extra) -> list[str]:
    return ["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
            "--board", BOARD, "--out", str(out / "rig.yaml"), "--out", str(out / "rig.json"),
            "--camera-info", str(out / "ros"), "--recording", str(out / "cal.rrd"),
            "--quiet", *extra]


# -- outputs checked before any work ---------------------------------------------------------


@pytest.mark.parametrize("bad, message", [
    (["--out", "{out}/rig.txt"], "rig.txt: unknown extension '.txt'"),
    (["--camera-info", "{out}/rig.yaml"], "--camera-info {out}/rig.yaml is an existing file"),
    (["--out", "{out}/rig.yaml"], "rig.yaml would be written twice"),
    (["--recording", "{out}/cal.txt"], "--recording {out}/cal.txt: unknown extension"),
    (["--out", "{out}/rig.yaml/sub.json"], "rig.yaml is a file, not a directory"),
    (["--out", "{out}/ros"], "unknown extension '(none)'"),
])
def test_bad_output_fails_before_work_and_replaces_nothing(previous, capsys, bad, message):
    seq, out = previous
    before = _snapshot(out)
    args = _calibrate_args(seq, out) + [a.format(out=out) for a in bad]
    t0 = time.perf_counter()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message.format(out=out) in err and len(err.strip().splitlines()) == 1, err
    assert _snapshot(out) == before  # nothing replaced, no temporary file, no cache written
    assert time.perf_counter() - t0 < 5.0


def test_other_commands_check_their_outputs_first(calibrated, tmp_path, capsys):
    _, good = calibrated
    afile = tmp_path / "afile"
    afile.write_text("keep")
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("600,500,550,500\n")
    cases = [
        (["triangulate", "--rig", str(good / "rig.yaml"), "--points", str(pairs),
          "--recording", str(tmp_path / "t.rrd.txt")], "unknown extension '.txt'"),
        (["triangulate", "--rig", str(good / "rig.yaml"), "--points", str(pairs),
          "--out", str(tmp_path)], "is a directory"),
        (["calibrate-points", str(pairs), "--out", str(tmp_path / "r.txt")],
         "unknown extension '.txt'; use .json"),
        (["synth", "--out", str(afile)], "is an existing file, not a directory"),
        (["synth", "--out", str(tmp_path / "s"), "--side-by-side"], "--format mp4"),
        (["synth", "--out", str(tmp_path / "s"), "--frames", "0"], "--frames must be ≥ 1"),
        (["experiment", "paper-sim", "--out", str(afile)], "is an existing file"),
        (["experiment", "paper-sim", "--trials", "0", "--out", str(tmp_path / "e")],
         "--trials must be ≥ 1"),
        (["experiment", "paper-sim", "--min-images", "6", "--max-images", "4",
          "--out", str(tmp_path / "e")], "--max-images 4 is below"),
        (["guide", "--target", "0.5", "0.1", "0.4", "--log", str(afile / "x.asc")],
         "is a file, not a directory"),
        (["guide", "--target", "0.5", "0.1", "0.4", "--log", str(tmp_path / "x.log")],
         "use .asc or .blf"),
        (["demo", "--out", str(afile)], "is an existing file"),
    ]
    for args, message in cases:
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, (args, err)
    assert afile.read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "pairs.csv"]


# -- a failed or killed run replaces nothing -------------------------------------------------


def test_failure_between_two_writes_replaces_neither(previous, monkeypatch, capsys):
    """rig.yaml written, then rig.json fails: before, rig.yaml was already replaced."""
    seq, out = previous
    before = _snapshot(out, cache=False)

    def disk_full(rig, path):
        raise OSError(28, "No space left on device (simulated)")

    monkeypatch.setattr(rig.io.rigfiles, "save_json", disk_full)
    assert main(_calibrate_args(seq, out, "--max-views", "5")) == 1  # a bare OSError: a bug
    assert "No space left" in capsys.readouterr().err
    assert _snapshot(out, cache=False) == before


def test_sigterm_while_writing_removes_temporaries_and_replaces_nothing(previous):
    """A real SIGTERM between writing rig.yaml and rig.json: exit 143, the previous files
    intact and no temporary file left."""
    seq, out = previous
    before = _snapshot(out, cache=False)
    ready = out.parent / "ready"
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(REPO)!r})
        import rig.io.rigfiles
        from pathlib import Path
        from rig.cli import main

        def slow_json(rig, path):
            Path({str(ready)!r}).touch()
            time.sleep(60)

        rig.io.rigfiles.save_json = slow_json
        sys.exit(main({_calibrate_args(seq, out)!r}))
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not ready.exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err.decode()
    assert b"terminated (SIGTERM)" in err and b"Traceback" not in err
    assert _snapshot(out, cache=False) == before


def test_failed_triangulation_recording_keeps_the_good_files(calibrated, tmp_path,
                                                              monkeypatch, capsys):
    _, good = calibrated
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("600,500,550,500\n650,450,600,452\n")
    csv, rrd = tmp_path / "points.csv", tmp_path / "tri.rrd"
    args = ["triangulate", "--rig", str(good / "rig.json"), "--points", str(pairs),
            "--out", str(csv), "--recording", str(rrd)]
    assert main(args) == 0
    before = _snapshot(tmp_path)
    assert has_footer(rrd)

    def broken(self, *a, **k):
        raise RuntimeError("logging failed (simulated)")

    monkeypatch.setattr(Recording, "log_ellipsoids", broken)
    pairs.write_text("610,500,560,500\n")
    assert main(args) == 1
    assert "simulated" in capsys.readouterr().err
    assert _snapshot(tmp_path) == {**before, "pairs.csv": pairs.read_bytes()}
    assert len(read_recording(rrd)["/points/triangulated"]["Points3D:positions"][0]) == 2


def test_recording_block_that_raises_keeps_the_previous_file(tmp_path):
    path = tmp_path / "r.rrd"
    with Recording(path) as rec:
        rec.log_points3d("p", [[1.0, 2.0, 3.0]])
    before = path.read_bytes()
    with pytest.raises(ValueError, match="boom"), Recording(path) as rec:
        rec.log_points3d("p", [[4.0, 5.0, 6.0]])
        raise ValueError("boom")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.rrd"]


# -- broken pipe, exit codes -----------------------------------------------------------------


def test_broken_pipe_ends_quietly_after_writing(tmp_path):
    """``rig calibrate-points … | head -0``: the outputs are written, exit 0, no traceback."""
    obj, img, *_ = simulate_views(PAPER_CAMERA, 5, 0.2, np.random.default_rng(1))
    pts = tmp_path / "pts.json"
    write_correspondences(pts, obj, img, PAPER_CAMERA.image_size)
    res = tmp_path / "res.json"
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the first line
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "calibrate-points", str(pts),
                           "--model", "both", "--out", str(res)], stdout=w,
                          stderr=subprocess.PIPE, cwd=REPO, timeout=120)
    os.close(w)
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stderr == b""
    doc = json.loads(res.read_text())
    assert abs(doc["mao2004"]["camera"]["fx"] - PAPER_CAMERA.fx) < 5


@pytest.mark.parametrize("make, code", [
    (lambda: CliError("bad option"), 2),
    (lambda: RigFileError("x.yaml: bad", "x.yaml"), 2),
    (lambda: TooFewViewsError("need 3 views"), 2),
    (lambda: Unreachable("too far"), 2),
    (lambda: ValueError("a bug"), 1),
    (lambda: OSError("a bug"), 1),
    (lambda: KeyError("a bug"), 1),
], ids=["cli", "rigfile", "calibration", "guidance", "ValueError", "OSError", "KeyError"])
def test_exit_codes(monkeypatch, capsys, make, code):
    def raising(args):
        raise make()

    monkeypatch.setattr(rig.cli.synth, "cmd_synth", raising)
    assert main(["synth", "--out", "unused"]) == code
    err = capsys.readouterr().err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and "rig synth: error:" in err
    else:
        assert "Traceback" in err and "internal error" in err


def test_environment_errors_name_the_path(calibrated, tmp_path, capsys):
    _, good = calibrated
    cut = tmp_path / "cut.yaml"
    cut.write_bytes((good / "rig.yaml").read_bytes()[:700])
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("600,500,550,500\n")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    cases = [
        (["triangulate", "--rig", str(cut), "--points", str(pairs)], "cut.yaml"),
        (["triangulate", "--rig", str(tmp_path), "--points", str(pairs)], str(tmp_path)),
        (["triangulate", "--rig", str(tmp_path / "no.json"), "--points", str(pairs)],
         "no.json does not exist"),
        (["triangulate", "--rig", str(good / "rig.yaml"), "--points", str(tmp_path)],
         f"{tmp_path}: "),
        (["triangulate", "--rig", str(good / "rig.yaml"), "--points", str(binary)],
         "binary.csv: "),
        (["guide", "--target", "0.5", "0.1", "0.4", "--interface", "nosuchinterface"],
         "unknown CAN interface 'nosuchinterface'"),
    ]
    for args, message in cases:
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, (args, err)


@pytest.mark.slow  # the pose search gives up after its full budget (~25 s of CPU)
def test_board_no_pose_can_show_is_one_line(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "big"), "--board", "chessboard:40x30:0.1",
                 "--frames", "2", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "use a smaller board" in err and len(err.strip().splitlines()) == 1


def test_no_cache(calibrated, tmp_path, capsys):
    seq, _ = calibrated
    out = tmp_path / "nc"
    out.mkdir()
    (out / "detections_cache.json").write_text("{ damaged")
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", BOARD, "--out", str(out / "rig.json"), "--no-cache"]) == 0
    captured = capsys.readouterr()
    assert "warning" not in captured.err and "(5 detected" in captured.out
    assert (out / "detections_cache.json").read_text() == "{ damaged"
    assert load_rig(out / "rig.json").baseline > 0


def test_failed_experiment_figure_keeps_the_previous_csv(tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib")
    import rig.synth.paper_sim

    out = tmp_path / "sim"
    args = ["experiment", "paper-sim", "--trials", "1", "--min-images", "4", "--max-images",
            "4", "--max-noise", "0.0", "--noise-step", "0.5", "--out", str(out), "--quiet"]
    assert main(args) == 0
    before = _snapshot(out)
    assert sorted(before) == ["fig2_images.png", "fig3_noise.png", "paper_sim.csv"]

    def no_figures(outputs, *a, **k):
        outputs.path(out / "fig2_images.png").write_bytes(b"half a figure")
        raise MemoryError("simulated")

    monkeypatch.setattr(rig.synth.paper_sim, "_plot", no_figures)
    assert main([*args[:3], "2", *args[4:]]) == 1  # another CSV, if it were written
    assert "simulated" in capsys.readouterr().err
    assert _snapshot(out) == before
