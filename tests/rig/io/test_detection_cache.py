"""The detection cache: two runs into one folder keep each other's entries, a malformed
cache is rebuilt with a one-line warning naming it (never a traceback)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from rig.detection.stereo_pass import detect_stereo_sequence
from rig.io.corner_cache import CACHE_NAME
from rig.io.frames import open_stereo
from rig.synth.render import make_stereo_sequence
from rig.targets.boards import parse_board

N = 6
REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("cache_synth")
    gt = make_stereo_sequence(root, n_frames=N, seed=11, noise=1.0, progress=False)
    return root, gt

def stereo_pass(left, right=None, board="chessboard:9x6:0.025", *, side_by_side=False, **kw):
    """The stereo pass on inputs resolved and a board parsed as the pipeline does."""
    return detect_stereo_sequence(open_stereo(left, right, side_by_side=side_by_side),
                                  parse_board(board), **kw)



def _halves(seq, tmp_path) -> list[Path]:
    """Two sequences of N/2 frames each (different files, so different cache keys)."""
    root, _ = seq
    dirs = []
    for k, frames in enumerate((range(0, N // 2), range(N // 2, N))):
        d = tmp_path / f"half{k}"
        for side in ("left", "right"):
            (d / side).mkdir(parents=True)
            for i in frames:
                shutil.copy(root / side / f"{i:04d}.png", d / side / f"{i:04d}.png")
        dirs.append(d)
    return dirs


def test_two_concurrent_runs_keep_both_sets_of_entries(seq, tmp_path):
    """Two processes detect different sequences into one cache at the same time: the cache
    ends with the entries of both (before the lock, the last writer won)."""
    _, gt = seq
    cache = tmp_path / "shared" / CACHE_NAME
    go = tmp_path / "go"
    procs = []
    for k, d in enumerate(_halves(seq, tmp_path)):
        script = textwrap.dedent(f"""
            import sys, time
            from pathlib import Path
            sys.path.insert(0, {str(REPO)!r})
            from rig.detection.stereo_pass import detect_stereo_sequence
            from rig.io.frames import open_stereo
            from rig.targets.boards import parse_board
            Path({str(tmp_path / f"ready{k}")!r}).touch()
            while not Path({str(go)!r}).exists():
                time.sleep(0.005)
            r = detect_stereo_sequence(open_stereo({str(d / "left")!r}, {str(d / "right")!r}),
                                       parse_board({gt["board"]!r}), cache_path={str(cache)!r},
                                       progress=False, workers=1, min_pairs=1)
            assert r.n_detected == {N // 2}, r.n_detected
        """)
        procs.append(subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE))
    deadline = time.monotonic() + 120
    while not all((tmp_path / f"ready{k}").exists() for k in range(2)):
        assert all(p.poll() is None for p in procs), [p.stderr.read() for p in procs]
        assert time.monotonic() < deadline
        time.sleep(0.02)
    go.touch()
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()
    store = json.loads(cache.read_text())
    assert len(store["pairs"]) == N
    # And every entry serves: a run over each half detects nothing.
    for d in _halves(seq, tmp_path / "again"):
        r = stereo_pass(d / "left", d / "right", board=gt["board"],
                                   cache_path=cache, progress=False, workers=1, min_pairs=1)
        assert r.n_detected == 0


def _fresh(seq, tmp_path):
    root, gt = seq
    return stereo_pass(root / "left", root / "right", board=gt["board"],
                                  out_dir=tmp_path / "fresh", progress=False, workers=1)


def _corrupt_entries(text: str) -> str:
    """Valid JSON, but each pair entry broken in another way."""
    store = json.loads(text)
    breakers = [
        lambda e: e.pop("left"),
        lambda e: e["left"].update(ids=[10_000] * len(e["left"]["ids"])),
        lambda e: e["right"].update(corners=e["right"]["corners"][:-2]),
        lambda e: e["left"].update(corners="not a list"),
        lambda e: e["right"].update(image_size=None),
        lambda e: e["left"].update(ids=[0] * len(e["left"]["ids"])),
    ]
    for k, entry in enumerate(store["pairs"].values()):
        if k < len(breakers):
            breakers[k](entry)
    store["videos"]["bogus"] = "many"
    return json.dumps(store)


@pytest.mark.parametrize("damage", [
    lambda t: "",
    lambda t: t[: len(t) // 2],
    lambda t: "\x00\xff garbage",
    lambda t: "[1, 2, 3]",
    lambda t: json.dumps({"version": 1, "pairs": [], "videos": {}}),
    lambda t: json.dumps({"version": 99, "pairs": {}}),
    _corrupt_entries,
], ids=["empty", "truncated", "binary", "list", "pairs-list", "version", "entries"])
def test_malformed_cache_is_rebuilt_with_a_warning(seq, tmp_path, capsys, damage):
    root, gt = seq
    out = tmp_path / "out"
    kw = dict(board=gt["board"], out_dir=out, progress=False, workers=1)
    stereo_pass(root / "left", root / "right", **kw)
    cache = out / CACHE_NAME
    cache.write_bytes(damage(cache.read_text()).encode("latin-1"))
    capsys.readouterr()
    r = stereo_pass(root / "left", root / "right", **kw)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(lines) == 1 and str(cache) in lines[0], err
    fresh = _fresh(seq, tmp_path)
    assert r.frames == fresh.frames
    for a, b in zip(r.views, fresh.views, strict=True):
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.ids, b.ids)
    # The rebuilt cache is whole again: the next run detects nothing and warns nothing.
    r2 = stereo_pass(root / "left", root / "right", **kw)
    assert r2.n_detected == 0 and "warning" not in capsys.readouterr().err
