"""Wall time of ``rig demo`` and of the renderer, against the goals (run on demand).

Runs the whole demo ``--repeats`` times on the shipped scenario (seeds ``--seed``,
``--seed + 1``, …) and prints the median total and per-stage times against the goal of the
README / issue 11 (the whole demo under 2 minutes on 2 cores), then the median time of one
768×576 render with 3×3 supersampling against the classic detector's time on the same image
(the renderer is the demo's largest cost after detection).

    python tests/bench/bench_demo.py [--repeats 3] [--frames N] [--seed 7]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import cv2  # noqa: E402

from rig.demo import run_demo  # noqa: E402
from rig.synth.render import DEFAULT_BOARD, default_rig, random_board_poses, render_board  # noqa: E402
from rig.targets.boards import parse_board  # noqa: E402

GOAL_S = 120.0


def bench_demo(repeats: int, frames: int | None, seed: int) -> None:
    totals, stages = [], {}
    for k in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            report = run_demo(Path(tmp) / "out", frames=frames, progress=False,
                              log=lambda *a, **kw: None, seed=seed + k)
        t = report["timings_s"]
        totals.append(t["total"])
        for name, v in t.items():
            if name != "total":
                stages.setdefault(name, []).append(v)
        print(f"  run {k + 1}: seed {seed + k}, {t['total']:.1f} s")
    print(f"\n== rig demo ({repeats} runs, load average {os.getloadavg()[0]:.1f})")
    for name, v in stages.items():
        print(f"  {name:<28} median {statistics.median(v):7.2f} s")
    med = statistics.median(totals)
    print(f"  {'total':<28} median {med:7.2f} s   goal < {GOAL_S:.0f} s: "
          f"{'met' if med < GOAL_S else 'NOT met'}")


def bench_render(repeats: int) -> None:
    rig = default_rig()
    board = parse_board(DEFAULT_BOARD)
    M = random_board_poses(rig, board, 1, seed=0)[0]
    img = render_board(rig.left, M, board)  # warms the per-camera sample cache
    render, detect = [], []
    for _ in range(repeats):  # interleaved, so that load hits both alike
        t = time.perf_counter()
        render_board(rig.left, M, board)
        render.append(time.perf_counter() - t)
        t = time.perf_counter()
        cv2.findChessboardCorners(img, (9, 6))
        detect.append(time.perf_counter() - t)
    r, d = statistics.median(render), statistics.median(detect)
    print(f"\n== 768×576 render, 3×3 supersampling: median {r * 1e3:.0f} ms; "
          f"findChessboardCorners on it {d * 1e3:.0f} ms; ratio {r / d:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args()
    bench_render(max(5, a.repeats))
    bench_demo(a.repeats, a.frames, a.seed)


if __name__ == "__main__":
    main()
