"""A long stereo recording calibrated with pre-screening, against exhaustive detection.

The recording: two 30 fps mp4 streams of the default synthetic rig (768×576) watching a
board on a smooth path (:func:`rig.synth.motion.make_free_running_sequence`, what
``rig synth --motion smooth --format mp4`` runs, here without supersampling so that 3600
frames render in minutes), rendered once and cached under ``/tmp/rig_bench_long/``.

Peers, measured in the same run, alternately: ``exhaustive`` (every pair detected, as
``rig calibrate``) and ``prescreen`` (:mod:`rig.io.prescreen`, ``rig calibrate
--prescreen``), both through :func:`rig.pipeline.calibrate_rig` without the detection
cache.  Prints the wall time of each (median over ``--repeats``) and their ratio, the pairs
detected, the σ of fx (both cameras) and of the baseline with their ratios to exhaustive
detection's (the goal: within 10 %), the errors against the ground truth, and the load
average before and after (the machine is shared).

Run: ``python tests/bench/bench_long_recording.py`` (2 minutes, 3600 pairs; the goal is
≤ 30 s for the pre-screened calibration on 2 cores) or ``--quick`` (20 s, 600 pairs).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

from rig.io.prescreen import Prescreen  # noqa: E402
from rig.pipeline import baseline_std, calibrate_rig  # noqa: E402
from rig.synth.motion import make_free_running_sequence  # noqa: E402

BOARD = "chessboard:9x6:0.035"
CACHE = Path("/tmp/rig_bench_long")


def recording(n_frames: int, seed: int) -> Path:
    """The cached recording of ``n_frames`` pairs (rendered on first use)."""
    out = CACHE / f"smooth_{n_frames}_seed{seed}"
    if not (out / "ground_truth.json").is_file():  # written last: a complete recording
        t = time.perf_counter()
        make_free_running_sequence(out, n_frames=n_frames, fps=30.0, fmt="mp4", supersample=1,
                                   board=BOARD, seed=seed, progress=True)
        print(f"rendered {n_frames} pairs to {out} in {time.perf_counter() - t:.0f} s")
    return out


def measure(out: Path, prescreen: Prescreen | None, workers: int | None) -> dict:
    t = time.perf_counter()
    try:
        rc = calibrate_rig(out / "left.mp4", out / "right.mp4", BOARD, progress=False,
                           workers=workers, prescreen=prescreen)
    except (ValueError, np.linalg.LinAlgError) as exc:  # reported, the peer still measured
        return {"wall": time.perf_counter() - t, "error": f"{type(exc).__name__}: {exc}"}
    wall = time.perf_counter() - t
    s = rc.stereo
    return {"wall": wall, "detected": rc.detections.n_detected,
            "usable": len(rc.detections.usable), "sd_fx_l": s.std["left.fx"],
            "sd_fx_r": s.std["right.fx"], "sd_b": baseline_std(s), "fx_l": s.left.fx,
            "fx_r": s.right.fx, "b": float(np.linalg.norm(s.T))}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="600 pairs instead of 3600")
    ap.add_argument("--frames", type=int, help="pairs in the recording (overrides --quick)")
    ap.add_argument("--budget", type=int, default=Prescreen().budget)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int)
    args = ap.parse_args(argv)
    n = args.frames or (600 if args.quick else 3600)
    out = recording(n, args.seed)
    truth = json.loads((out / "ground_truth.json").read_text())["rig"]
    truth_b = float(np.linalg.norm(truth["T"]))
    load0 = os.getloadavg()
    runs: dict[str, list[dict]] = {"exhaustive": [], "prescreen": []}
    for _ in range(args.repeats):
        runs["exhaustive"].append(measure(out, None, args.workers))
        runs["prescreen"].append(measure(out, Prescreen(budget=args.budget), args.workers))
    load1 = os.getloadavg()
    print(f"{n} pairs of {out}, {os.cpu_count()} cores; load average before "
          f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after {load1[0]:.2f} {load1[1]:.2f} "
          f"{load1[2]:.2f}")
    ref_wall = statistics.median(r["wall"] for r in runs["exhaustive"])
    ref = runs["exhaustive"][-1]
    ref = None if "error" in ref else ref

    def ratio(r, key):
        return f" (×{r[key] / ref[key]:.3f})" if ref else ""

    for name, rs in runs.items():
        wall = statistics.median(r["wall"] for r in rs)
        r = rs[-1]
        print(f"{name:10s} wall {wall:6.1f} s (median of {len(rs)}; ×{wall / ref_wall:.3f} of "
              f"exhaustive), {n / wall:6.0f} frames/s" + (
                  f": {r['error']}" if "error" in r else
                  f", {r['detected']} pairs detected, {r['usable']} usable"))
        if "error" in r:
            continue
        print(f"{'':10s} σ fx left {r['sd_fx_l']:.4f} px{ratio(r, 'sd_fx_l')}, right "
              f"{r['sd_fx_r']:.4f} px{ratio(r, 'sd_fx_r')}, baseline {1e6 * r['sd_b']:.1f} µm"
              f"{ratio(r, 'sd_b')}")
        print(f"{'':10s} error fx left {r['fx_l'] - truth['left']['fx']:+.3f} px, right "
              f"{r['fx_r'] - truth['right']['fx']:+.3f} px, baseline "
              f"{1e6 * (r['b'] - truth_b):+.1f} µm")

if __name__ == "__main__":
    main()
