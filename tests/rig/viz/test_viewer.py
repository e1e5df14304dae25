"""Tests of rig.viz.viewer: the rerun executable, ``rrd verify``, a spawned local viewer."""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from rig.viz.readback import has_footer, read_recording
from rig.viz.recording import Recording
from rig.viz.viewer import verify_rrd


def test_rrd_verify(tmp_path, rerun_cli):
    path = tmp_path / "verify.rrd"
    with Recording(path) as rec:
        rec.log_points3d("p", [[1.0, 2.0, 3.0]])
        rec.log_scalar("s", 1.0, t=0.0)
    out = verify_rrd(path)
    assert "verified" in out
    assert has_footer(path)


def _listening_sockets(pid: int) -> list[tuple[str, int]]:
    """(local address, port) of the TCP sockets in LISTEN state owned by ``pid``."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # 0A = LISTEN
                addr, port = cols[1].split(":")
                out.append((addr, int(port, 16)))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_no_port_without_spawn(tmp_path):
    with Recording(tmp_path / "quiet.rrd") as rec:
        rec.log_points3d("p", [[0.0, 0.0, 0.0]])
        rec.flush()
        assert _listening_sockets(os.getpid()) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_spawned_viewer_listens_on_loopback_only(tmp_path, rerun_cli):
    """spawn=True starts `rerun --bind 127.0.0.1 --port P` and tees to it and the file.

    The viewer needs a GPU even headless, so the test runs the same executable and code path
    with `--serve-grpc` (gRPC server only) appended.
    """
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rec = Recording(tmp_path / "spawned.rrd", spawn=True, port=port,
                    viewer_args=("--serve-grpc",))
    try:
        with rec:
            assert rec.viewer_process is not None
            socks = _listening_sockets(rec.viewer_process.pid)
            assert ("0100007F", port) in socks  # 127.0.0.1:port
            assert all(addr == "0100007F" for addr, _port in socks), socks
            assert _listening_sockets(os.getpid()) == []
            rec.log_points3d("p", [[1.0, 2.0, 3.0]])
        np.testing.assert_allclose(
            read_recording(tmp_path / "spawned.rrd")["p"]["Points3D:positions"][-1],
            [[1.0, 2.0, 3.0]])
    finally:
        rec.viewer_process.terminate()
        rec.viewer_process.wait(10)


def test_file_is_complete_when_the_viewer_dies(tmp_path, rerun_cli):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rec = Recording(tmp_path / "orphan.rrd", spawn=True, port=port,
                    viewer_args=("--serve-grpc",))
    rec.log_scalar("x", 1.0, frame=0)
    rec.flush()
    rec.viewer_process.kill()
    rec.viewer_process.wait(10)
    rec.log_scalar("x", 2.0, frame=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "the viewer did not receive …"
        rec.close(timeout=10)
    assert has_footer(tmp_path / "orphan.rrd")
    values = read_recording(tmp_path / "orphan.rrd")["x"]["Scalars:scalars"]
    assert [float(v[0]) for v in values] == [1.0, 2.0]
