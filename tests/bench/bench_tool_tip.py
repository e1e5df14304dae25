"""Observed tool-tip errors of ``rig demo`` against its predicted 1σ, over many seeds.

Each seed runs the whole demo (its own scene, noise and visits) and reads ``report.json``:
per target the true tool-tip error open loop and after the closed loop, and the predicted
1σ of each (``tool_tip_sigma_mm``: ``norm`` = √tr Σ, the RMS the error's norm should have).
Prints per seed and over all targets: the observed RMS of the errors, the RMS of the
predicted ``norm``s and their ratio (1 = the prediction holds; the brief asks for ±25 %),
open and closed loop, and the worst errors.

Run: ``python tests/bench/bench_tool_tip.py [--seeds 30] [--first 1] [--small]``
(``--small``: 14 frames, 8 visits, 3 targets per run, for a loaded machine).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from rig.demo import run_demo  # noqa: E402
from tests.conftest import small_demo_config  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first", type=int, default=1)
    ap.add_argument("--small", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cfg = (small_demo_config(tmp, frames=14, visits=8, count=3) if args.small
               else small_demo_config(tmp))
        for seed in range(args.first, args.first + args.seeds):
            t0 = time.perf_counter()
            rep = run_demo(tmp / f"s{seed}", config=cfg, progress=False, log=lambda *a: None,
                           seed=seed)
            for m in rep["guidance"]["moves"]:
                sig = m["tool_tip_sigma_mm"]
                rows.append((seed, m["open_loop_error_mm"], m["tool_tip_error_mm"],
                             sig["open_loop"]["norm"],
                             sig.get("closed_loop", {}).get("norm", np.nan),
                             m["corrections"], m["loop_status"]))
            print(f"seed {seed}: " + ", ".join(
                f"{r[1]:.3f}→{r[2]:.3f} mm (1σ {r[3]:.3f}/{r[4]:.3f})" for r in rows
                if r[0] == seed) + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    a = np.array([r[1:5] for r in rows], float)
    closed = np.isfinite(a[:, 3])
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    print(f"\n{len(rows)} targets over {args.seeds} seeds (load average "
          f"{os.getloadavg()[0]:.1f})")
    print(f"open loop:   observed RMS {rms(a[:, 0]):.3f} mm, predicted {rms(a[:, 2]):.3f} mm, "
          f"ratio {rms(a[:, 0]) / rms(a[:, 2]):.2f}, worst {a[:, 0].max():.3f} mm")
    if closed.any():
        print(f"closed loop ({closed.sum()} targets seen): observed RMS "
              f"{rms(a[closed, 1]):.3f} mm, predicted {rms(a[closed, 3]):.3f} mm, ratio "
              f"{rms(a[closed, 1]) / rms(a[closed, 3]):.2f}, worst {a[closed, 1].max():.3f} mm")
    print(f"all targets after the loop: RMS {rms(a[:, 1]):.3f} mm, worst {a[:, 1].max():.3f}"
          f" mm, within 0.5 mm: {(a[:, 1] <= 0.5).sum()}/{len(a)}")
    json.dump([list(r) for r in rows], sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
