"""Simulator-server benchmark: one guided move over the token-guarded websocket of
``python -m guidance.sim_server`` against the same move on an in-process virtual bus.

Run ``python tests/bench/bench_sim_server.py [--n 5]`` (not collected by pytest). The server
runs in a separate process on 127.0.0.1; both figures are medians of ``--n`` wall times of
``guide_to_target`` (``realtime=False``: SYNC as fast as the round trips allow).
"""

from __future__ import annotations

import argparse
import re
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from guidance import Puma560, guide_to_target  # noqa: E402
from guidance.bus import SIM_REMOTE  # noqa: E402


def _move_times(n: int, bus_config=None) -> list[float]:
    robot = Puma560()
    targets = [np.array([0.5, 0.1, 0.4]), np.array([0.45, -0.15, 0.5])]
    out = []
    for k in range(n):
        t = time.perf_counter()
        rep = guide_to_target(targets[k % 2], robot=robot, bus_config=bus_config,
                              realtime=False)
        out.append(time.perf_counter() - t)
        assert rep.success, rep.message
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=5)
    n = p.parse_args().n
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "guidance.sim_server", "--port", str(port)],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        if not select.select([proc.stdout], [], [], 60.0)[0]:
            raise SystemExit("the server did not start within 60 s")
        m = re.search(r"on (\S+) token (\S+)", proc.stdout.readline())
        remote = _move_times(n, {"interface": SIM_REMOTE, "channel": m.group(1),
                                 "token": m.group(2)})
    finally:
        proc.terminate()
        proc.wait(10)
    local = _move_times(n)
    print(f"in-process virtual bus: median {np.median(local):.3f} s per move (n = {n})")
    print(f"sim-remote websocket:   median {np.median(remote):.3f} s per move "
          f"({np.median(remote) / np.median(local):.2f}× the in-process move)")


if __name__ == "__main__":
    main()
