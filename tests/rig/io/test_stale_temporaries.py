"""Temporaries left by a run killed mid-write (SIGKILL: no handler runs) are removed by the
next run that writes into their directory; those of a running writer are kept."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from rig.io import atomic
from rig.io.atomic import TEMP_NAME, atomic_write_text, sweep_stale_temporaries

REPO = Path(__file__).resolve().parents[3]


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_sigkill_during_the_writes_leaves_nothing_after_the_next_run(tmp_path):
    """A run killed between creating its five temporaries and renaming them: the next
    write into the folder removes all five, and the destinations keep their content."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "rig.yaml").write_text("previous")
    script = textwrap.dedent(f"""
        import os, signal
        from rig.io.atomic import OutputSet
        s = OutputSet()
        s.__enter__()
        for name in ("rig.yaml", "rig.json", "left.yaml", "right.yaml", "report.json"):
            s.path({str(out)!r} + "/" + name).write_text("half")
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True)
    assert proc.returncode == -signal.SIGKILL
    left = sorted(p.name for p in out.iterdir() if TEMP_NAME.match(p.name))
    assert len(left) == 5, left
    atomic._SWEPT.discard(str(out.resolve()))  # a new run: this process has not swept it
    atomic_write_text(out / "summary.txt", "new run")
    assert sorted(p.name for p in out.iterdir()) == ["rig.yaml", "summary.txt"]
    assert (out / "rig.yaml").read_text() == "previous"


def test_only_stale_temporaries_of_this_tool_are_removed(tmp_path):
    dead = tmp_path / f".rig.yaml.{_dead_pid()}-0123abcd.tmp.yaml"
    mine = tmp_path / f".rig.json.{os.getpid()}-0123abcd.tmp.json"
    parent = tmp_path / f".a.csv.{os.getppid()}-0123abcd.tmp.csv"  # alive, started before
    other = tmp_path / ".rig.yaml.swp"  # not this tool's naming
    old_style = tmp_path / ".rig.yaml.0123abcd.tmp.yaml"  # no pid: whose it is is unknown
    for p in (dead, mine, parent, other, old_style):
        p.write_text("x")
    # a living process started after its temporary was last written: the id was reused
    young = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        reused = tmp_path / f".b.png.{young.pid}-0123abcd.tmp.png"
        reused.write_text("x")
        hour_ago = time.time() - 3600
        os.utime(reused, (hour_ago, hour_ago))
        removed = sweep_stale_temporaries(tmp_path)
    finally:
        young.kill()
        young.wait()
    assert sorted(removed) == sorted([dead, reused])
    assert all(p.exists() for p in (mine, parent, other, old_style))
