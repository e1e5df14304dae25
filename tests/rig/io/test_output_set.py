"""rig.io.atomic's output set: all temporaries, then all renames; SIGTERM cleans up."""

from __future__ import annotations

import os
import signal
import time

import pytest

from rig.errors import OutputDirectoryMissingError, OutputPathError, Terminated
from rig.io.atomic import OutputSet, check_output_dir, check_output_file, sigterm_raises


def _listing(directory) -> list[str]:
    return sorted(os.listdir(directory))


def test_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    b.write_text("old b")
    with pytest.raises(RuntimeError, match="second"), OutputSet() as outputs:
        outputs.path(a).write_text("new a")
        outputs.path(b).write_text("half of b")
        raise RuntimeError("second writer failed")
    assert (a.read_text(), b.read_text()) == ("old a", "old b")
    assert _listing(tmp_path) == ["a.txt", "b.txt"]
    with OutputSet() as outputs:
        outputs.path(a).write_text("new a")
        assert a.read_text() == "old a"  # nothing is renamed before the end of the set
        outputs.path(tmp_path / "sub" / "c.txt", make_parents=True).write_text("new c")
    assert outputs.destinations == [] and a.read_text() == "new a"
    assert (tmp_path / "sub" / "c.txt").read_text() == "new c"
    assert _listing(tmp_path) == ["a.txt", "b.txt", "sub"]


def test_sigterm_inside_a_set_removes_its_temporaries(tmp_path):
    dest = tmp_path / "rig.json"
    dest.write_text("previous")
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated), OutputSet() as outputs:
        outputs.path(dest).write_text("new")
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # interrupted by the handler
    assert dest.read_text() == "previous" and _listing(tmp_path) == ["rig.json"]
    assert signal.getsignal(signal.SIGTERM) is before
    with sigterm_raises():
        assert signal.getsignal(signal.SIGTERM) is not before
    assert signal.getsignal(signal.SIGTERM) is before


def test_bad_destinations(tmp_path):
    with OutputSet() as outputs:
        with pytest.raises(OutputDirectoryMissingError, match="missing.*does not exist"):
            outputs.path(tmp_path / "missing" / "x.txt")
        with pytest.raises(OutputPathError, match="is a directory"):
            outputs.path(tmp_path)
        outputs.path(tmp_path / "x.txt").write_text("x")
        with pytest.raises(OutputPathError, match="written twice"):
            outputs.path(tmp_path / "." / "x.txt")
    assert _listing(tmp_path) == ["x.txt"]


def test_checks_before_work(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("keep")
    assert check_output_file(tmp_path / "new" / "deeper" / "r.yaml", "--out", (".yaml",))
    assert check_output_dir(tmp_path / "new" / "dir", "--out")
    with pytest.raises(OutputPathError, match=r"--out .*r\.txt: unknown extension '\.txt'"):
        check_output_file(tmp_path / "r.txt", "--out", (".yaml", ".json"))
    with pytest.raises(OutputPathError, match="afile is a file, not a directory"):
        check_output_file(afile / "r.yaml", "--out")
    with pytest.raises(OutputPathError, match="is a directory; give a file name"):
        check_output_file(tmp_path, "--out")
    with pytest.raises(OutputPathError, match="is an existing file, not a directory"):
        check_output_dir(afile, "--out")
    assert _listing(tmp_path) == ["afile"]  # nothing created by a check


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_read_only_directory_is_refused_before_work(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OutputPathError, match="no permission to write in"):
            check_output_file(ro / "r.yaml", "--out")
    finally:
        ro.chmod(0o755)
