"""A long stereo recording calibrated with pre-screening, against exhaustive detection.

The recording: two 30 fps mp4 streams (3600 pairs, 2 minutes) of the default synthetic rig
scaled to 1024×768 (``--width``; :func:`scaled_rig`) watching a board on a smooth path
(:func:`rig.synth.motion.make_free_running_sequence`, what ``rig synth --motion smooth
--format mp4`` runs, here without supersampling so that 3600 frames render in tens of
minutes), rendered once and cached under ``/tmp/rig_bench_long/``.

Peers, measured in the same run, alternately: ``exhaustive`` (every pair detected, ``rig
calibrate --prescreen all``, the default before issue 23), ``prescreen``
(:mod:`rig.detection.prescreen`, ``rig calibrate --prescreen PAIRS`` at ``--budget``) and
``default`` (``rig calibrate`` as it is: pre-screened above 2560 pairs,
:func:`rig.detection.prescreen.auto_prescreen`), all through
:func:`rig.pipeline.calibrate_rig` without the detection cache; and ``command``, the
default command end to end as a user's first run (``python -m rig calibrate`` in a fresh
folder: rig.yaml, the cache, the uncertainty map, the report folder;
:func:`measure_command`), one line of its own. Prints a
table: the wall time of each (median over ``--repeats``) and its ratio to exhaustive
detection's; the CPU time (user + system, all threads, with the worker processes': on an
idle machine the run needs about that over the cores); the pairs detected and usable; the σ
of fx (both cameras) and of the baseline with their ratios to exhaustive detection's (the
goal: within 10 %); the errors of fx, baseline and rotation against the ground truth; and
the load average before and after (the machine is shared). Then the issue's goals, met or
not.

Run: ``python tests/bench/bench_long_recording.py`` (minutes: exhaustive detection of 3600
pairs; the goals: ≤ 30 s for the pre-screened calibration on 2 cores, ≤ 15 s for the default
command, issue 23), ``--quick`` (600 pairs), ``--only default command``.  Measured once
before issue 23 (2 shared cores, load average 3.5–4.7): the default 20.8 s (CPU 27.0 s: 13.5 s
over 2 cores), 50 pairs verified, errors fx −0.046 %, baseline −0.004 %, rotation 0.007°; exhaustive
192.5 s, fx +0.036 %, baseline −0.002 %, rotation 0.008°.

After issue 23 item 5's speed-ups (``--only exhaustive default command``, load average 10.4
before, 14.7 after, on 2 cores: walls meaningless, CPU times inflated by the contention):
exhaustive 1529.7 s wall, CPU 255.0 s, σ fx 0.345 / 0.325 px, σ baseline 12.0 µm, errors fx
−0.005 / −0.013 %, baseline +0.003 %, rotation 0.033°; default (``calibrate_rig``) 141.8 s
wall (×0.093), CPU 27.9 s (13.9 s over 2 cores; 34.8 s before), σ ×0.81 / ×0.84 / ×0.82 of
exhaustive's, errors fx −0.038 / −0.037 %, baseline −0.008 %, rotation 0.0098°; command end to
end 131.7 s wall (×0.086), CPU 31.2 s (15.6 s over 2 cores; 43.2 s before, measured at the
same load one after the other), the same errors, 16 files.  Per stage, CPU s before → after:
decoding and the caller's share of the scan pass 12.3 → 9.8, the workers' 1200 rough
detections 17.5 → 14.6, view design 1.4 → 0.7, halves 1.2 (after the joint solve) → 1.0
(beside it), uncertainty map 2.5 → 1.4 (beside the report), report previews 2.8 → 0.2
(docs/benchmarks.md has the table).

Then the CPU outside the detector (docs/benchmarks.md's second table), ``--only command``
three times each, alternately, at load average 9–13 (medians): CPU 29.1 → 28.5 s (wall 90.9
→ 88.1 s at that load; at load 2.5–4.8 before 26.7 s, after 27.0 and 24.6 s, walls 36.1
against 39.4 and 31.2 s), the same errors (fx −0.038 / −0.037 %, baseline −0.008 %,
rotation 0.0098°) and 16 files; per stage, same session: joint solve 0.73 → 0.36 s (the noise
model's fit batched, no noise model of the single-camera stage's own), halves 1.02 → 0.73
s, the uncertainty map's figure 0.98 → 0.71 s (margins by hand), a sampled frame's read
0.84 → 0.43 ms (grey from the decoder's luma, ×1200).

The view design (issue 23 item 2), measured on a machine at load average 9–18 on 2 cores
(walls meaningless there; CPU times): every pair detected, the design (``exhaustive``)
σ fx 0.208 / 0.199 px against the coverage spread's (``spread``) 0.346 / 0.334 (×0.60),
σ baseline 8.4 against 13.2 µm, errors fx −0.015 / −0.011 % against +0.036 / +0.031 %,
baseline −0.005 against −0.002 %, rotation 0.016° against 0.008°; pre-screened (``default``
against ``default-spread``) σ fx 0.253 against 0.335 px (×0.76), fx −0.046 against −0.012 %,
baseline −0.004 against −0.020 %, rotation 0.007° against 0.004°.  The default command
(pre-screened) took 34.8 s of CPU (17.4 s over 2 cores; 33.2 s before issue 23's item 5
remainder), wall 124.6 s at that load.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

from calibration.poses import rvec_from_rotation  # noqa: E402
from rig.detection.prescreen import Prescreen  # noqa: E402
from rig.io.rigfiles import load_opencv  # noqa: E402
from rig.pipeline import calibrate_rig  # noqa: E402
from rig.rig_report import baseline_std  # noqa: E402
from rig.stereo.rig import StereoRig  # noqa: E402
from rig.synth.motion import make_free_running_sequence  # noqa: E402
from rig.synth.render import default_rig, rig_from_truth_dict  # noqa: E402

BOARD = "chessboard:9x6:0.035"
CACHE = Path("/tmp/rig_bench_long")


def scaled_rig(width: int) -> StereoRig:
    """The default synthetic rig (768×576) with its images ``width / 768`` times larger.

    Focal lengths and principal points scale with the image; the distortion (in normalized
    coordinates) and the extrinsics do not: the same cameras with a finer sensor.
    """
    rig = default_rig()
    s = width / rig.left.image_size[0]

    def cam(c):
        return replace(c, fx=s * c.fx, fy=s * c.fy, cx=s * c.cx, cy=s * c.cy,
                       image_size=(int(round(s * c.image_size[0])),
                                   int(round(s * c.image_size[1]))))

    return StereoRig(cam(rig.left), cam(rig.right), rig.R, rig.T)


def recording(n_frames: int, seed: int, width: int = 1024) -> Path:
    """The cached recording of ``n_frames`` pairs of :func:`scaled_rig` (rendered on first
    use); the board moves 10 px per frame at 768 px wide (13.3 px at 1024)."""
    out = CACHE / f"smooth_{n_frames}_seed{seed}_w{width}"
    if not (out / "ground_truth.json").is_file():  # written last: a complete recording
        t = time.perf_counter()
        make_free_running_sequence(out, n_frames=n_frames, fps=30.0, fmt="mp4", supersample=1,
                                   board=BOARD, rig=scaled_rig(width),
                                   speed_px=10.0 * width / 768, seed=seed, progress=True)
        print(f"rendered {n_frames} pairs to {out} in {time.perf_counter() - t:.0f} s")
    return out


def cpu_seconds() -> float:
    """CPU time of this process and its ended worker processes (user + system, all
    threads; the detection pass's workers are waited for when it ends)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def measure(out: Path, prescreen: Prescreen | str, workers: int | None, truth,
            keep: Path | None = None, views: str = "design") -> dict:
    """One calibration of the recording: wall time, σ and errors.

    No detection cache is read but ``keep``'s: with ``keep`` (a folder) the detections are
    written to a cache there (costs a fraction of a second), and read from it when it holds
    them (the ``spread`` peer reads the ``exhaustive`` one's).
    """
    t, cpu = time.perf_counter(), cpu_seconds()
    try:
        rc = calibrate_rig(out / "left.mp4", out / "right.mp4", BOARD, progress=False,
                           workers=workers, prescreen=prescreen, cache=keep is not None,
                           out_dir=keep, views=views)
    except (ValueError, np.linalg.LinAlgError) as exc:  # reported, the peer still measured
        return {"wall": time.perf_counter() - t, "cpu": cpu_seconds() - cpu,
                "error": f"{type(exc).__name__}: {exc}"}
    wall, cpu = time.perf_counter() - t, cpu_seconds() - cpu
    s, r = rc.stereo, rc.rig
    b, b_true = float(np.linalg.norm(s.T)), truth.baseline
    return {"wall": wall, "cpu": cpu, "detected": rc.detections.n_detected,
            "usable": len(rc.detections.usable), "kept": len(rc.detections.views),
            "timings": dict(rc.timings),
            "sd_fx_l": s.std["left.fx"], "sd_fx_r": s.std["right.fx"], "sd_b": baseline_std(s),
            "e_fx_l": 100 * (r.left.fx / truth.left.fx - 1),
            "e_fx_r": 100 * (r.right.fx / truth.right.fx - 1),
            "e_b": 100 * (b / b_true - 1),
            "e_rot": float(np.degrees(np.linalg.norm(rvec_from_rotation(r.R @ truth.R.T))))}


def measure_command(out: Path, truth) -> dict:
    """The default command end to end, as a user's first run: ``python -m rig calibrate
    --left … --right … --board …`` in a fresh folder (no detection cache to read; writing
    rig.yaml, detections_cache.json, the uncertainty map and the report folder).  Its wall
    and CPU time (the child's with its workers', ``RUSAGE_CHILDREN``), the summary's
    ``timings:`` line, and the errors of its ``rig.yaml`` against the truth."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_long_cmd_"))
    root = Path(__file__).resolve().parents[2]
    r0, t = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "rig", "calibrate", "--left",
                           str(out / "left.mp4"), "--right", str(out / "right.mp4"), "--board",
                           BOARD], cwd=tmp, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(root)})
    wall, r1 = time.perf_counter() - t, resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
    try:
        if proc.returncode:
            return {"wall": wall, "cpu": cpu, "error": (proc.stderr.strip().splitlines()
                                                        or ["failed"])[-1]}
        r = load_opencv(tmp / "rig.yaml")
        line = next((x for x in proc.stdout.splitlines() if x.startswith("timings: ")), "")
        b, b_true = float(np.linalg.norm(r.T)), truth.baseline
        return {"wall": wall, "cpu": cpu,
                "timings": {k: float(v) for k, v in re.findall(r"([a-z ]+?) ([0-9.]+) s",
                                                                line[len("timings: "):])},
                "files": sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file()),
                "e_fx_l": 100 * (r.left.fx / truth.left.fx - 1),
                "e_fx_r": 100 * (r.right.fx / truth.right.fx - 1),
                "e_b": 100 * (b / b_true - 1),
                "e_rot": float(np.degrees(np.linalg.norm(rvec_from_rotation(r.R @ truth.R.T))))}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def command_line(r: dict, ref_wall: float | None) -> str:
    """The command's figures in one line (its ratio to exhaustive detection's wall)."""
    if "error" in r:
        return f"command: {r['wall']:.1f} s ({r['error']})"
    cores = min(2, os.cpu_count() or 1)
    ratio = f" (×{r['wall'] / ref_wall:.3f} of exhaustive)" if ref_wall else ""
    return (f"command (rig calibrate, default, end to end): wall {r['wall']:.1f} s{ratio}, "
            f"CPU {r['cpu']:.1f} s ({r['cpu'] / cores:.1f} s over {cores} cores); stages "
            + ", ".join(f"{k.strip()} {v:.1f}" for k, v in r["timings"].items())
            + f"; errors fx {r['e_fx_l']:+.3f} / {r['e_fx_r']:+.3f} %, baseline "
            f"{r['e_b']:+.3f} %, rotation {r['e_rot']:.4f}°; {len(r['files'])} files")


#: The issue's goals: wall ≤ 30 s; against the truth |baseline| ≤ 0.05 %, rotation ≤ 0.02°,
#: |fx| ≤ 0.1 %; σ of fx and baseline within 10 % of exhaustive detection's.
GOALS = {"wall": 30.0, "e_b": 0.05, "e_rot": 0.02, "e_fx": 0.1, "sd_ratio": 1.10}
#: Issue 23 item 5: the default command's wall time.
DEFAULT_WALL = 15.0
#: The peers: ``--prescreen`` (``"budget"``: ``--budget``) and ``--views``.  ``spread`` is
#: ``rig calibrate``'s default before issue 23 (every pair, ROS's coverage spread); its
#: detections are read from ``exhaustive``'s cache when both run.
PEERS = {"exhaustive": ("all", "design"), "spread": ("all", "spread"),
         "prescreen": ("budget", "design"), "default": ("auto", "design"),
         "default-spread": ("auto", "spread"), "command": None}
#: Issue 23 item 2: the design's σ of fx at most this fraction of the spread's.
DESIGN_SD_RATIO = 0.70


def design_verdict(design: dict, spread: dict) -> str:
    """The view design against the coverage spread: σ of fx (both cameras) ≥ 30 % lower,
    errors against the truth no worse (within 0.01 % and 0.002°, the runs' noise)."""
    if "error" in design or "error" in spread:
        return "  a run failed"
    checks = []
    for cam in ("l", "r"):
        rat = design[f"sd_fx_{cam}"] / spread[f"sd_fx_{cam}"]
        checks.append((f"σ fx {cam.upper()} ×{rat:.3f} of the spread's ≤ ×{DESIGN_SD_RATIO:g}",
                       rat <= DESIGN_SD_RATIO))
    for key, tol, unit in (("e_fx_l", 0.01, "%"), ("e_fx_r", 0.01, "%"), ("e_b", 0.01, "%"),
                           ("e_rot", 0.002, "°")):
        a, b = abs(design[key]), abs(spread[key])
        checks.append((f"|{key[2:]}| {a:.4f}{unit} ≤ the spread's {b:.4f}{unit} + {tol:g}",
                       a <= b + tol))
    return "\n".join(f"  {'met' if ok else 'NOT met':7s}  {text}" for text, ok in checks)


def table(runs: dict, n: int) -> str:
    """The bench's table: one row per peer, medians of the wall time, the last run's
    detection counts, σ (with the ratio to exhaustive detection's) and truth errors."""
    ref = runs["exhaustive"][-1]
    ref = None if "error" in ref else ref
    ref_wall = statistics.median(r["wall"] for r in runs["exhaustive"])
    head = (f"{'peer':10s} {'wall s':>7s} {'×exh':>6s} {'CPU s':>6s} {'fr/s':>6s} "
            f"{'detected':>8s} "
            f"{'usable':>6s} {'σfx L px':>13s} {'σfx R px':>13s} {'σb µm':>12s} "
            f"{'fx L %':>7s} {'fx R %':>7s} {'b %':>7s} {'rot °':>6s}")
    lines = [head, "-" * len(head)]
    for name, rs in runs.items():
        wall = statistics.median(r["wall"] for r in rs)
        r = rs[-1]
        cpu = statistics.median(r["cpu"] for r in rs)
        row = f"{name:10s} {wall:7.1f} {wall / ref_wall:6.3f} {cpu:6.1f} {n / wall:6.0f} "
        if "error" in r:
            lines.append(row + r["error"])
            continue

        def sd(key, scale=1.0, fmt=".4f", r=r):
            rat = f"×{r[key] / ref[key]:.2f}" if ref else ""
            return f"{scale * r[key]:{fmt}} {rat:>5s}"

        lines.append(row + f"{r['detected']:8d} {r['usable']:6d} {sd('sd_fx_l'):>13s} "
                     f"{sd('sd_fx_r'):>13s} {sd('sd_b', 1e6, '.1f'):>12s} "
                     f"{r['e_fx_l']:+7.3f} {r['e_fx_r']:+7.3f} {r['e_b']:+7.3f} "
                     f"{r['e_rot']:6.3f}")
    return "\n".join(lines)


def verdict(runs: dict, peer: str = "prescreen", goal_wall: float = GOALS["wall"]) -> str:
    """A pre-screened calibration (``peer``) against the issue's goals (:data:`GOALS`, the
    wall time ``goal_wall``)."""
    r = runs[peer][-1]
    if "error" in r:
        return f"{peer} failed"
    wall = statistics.median(x["wall"] for x in runs[peer])
    ref = runs["exhaustive"][-1]
    cores = min(2, os.cpu_count() or 1)  # the 2 cores
    idle = statistics.median(x["cpu"] for x in runs[peer]) / cores
    checks = [(f"wall {wall:.1f} s ≤ {goal_wall:g} s", wall <= goal_wall),
              (f"CPU time / {cores} cores {idle:.1f} s ≤ {goal_wall:g} s (the wall time on "
               "an idle machine, at best)", idle <= goal_wall),
              (f"|baseline| {abs(r['e_b']):.3f} % ≤ {GOALS['e_b']:g} %",
               abs(r["e_b"]) <= GOALS["e_b"]),
              (f"rotation {r['e_rot']:.4f}° ≤ {GOALS['e_rot']:g}°", r["e_rot"] <= GOALS["e_rot"]),
              (f"|fx| {max(abs(r['e_fx_l']), abs(r['e_fx_r'])):.3f} % ≤ {GOALS['e_fx']:g} %",
               max(abs(r["e_fx_l"]), abs(r["e_fx_r"])) <= GOALS["e_fx"])]
    if "error" not in ref and "sd_b" in r and "sd_b" in ref:  # the command prints no σ file
        worst = max(r[k] / ref[k] for k in ("sd_fx_l", "sd_fx_r", "sd_b"))
        checks.append((f"σ ≤ ×{GOALS['sd_ratio']:.2f} of exhaustive's (worst ×{worst:.3f})",
                       worst <= GOALS["sd_ratio"]))
    return "\n".join(f"  {'met' if ok else 'NOT met':7s}  {text}" for text, ok in checks)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="600 pairs instead of 3600")
    ap.add_argument("--frames", type=int, help="pairs in the recording (overrides --quick)")
    ap.add_argument("--width", type=int, default=1024,
                    help="image width (the default rig scaled; 1024: 1024×768, the issue's)")
    ap.add_argument("--budget", type=int, default=Prescreen().budget)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int)
    ap.add_argument("--only", choices=tuple(PEERS), nargs="+",
                    help="measure these peers only (no ratio without exhaustive)")
    ap.add_argument("--keep", type=Path,
                    help="write each run's detections to a fresh cache under this folder")
    args = ap.parse_args(argv)
    n = args.frames or (600 if args.quick else 3600)
    out = recording(n, args.seed, args.width)
    truth = rig_from_truth_dict(json.loads((out / "ground_truth.json").read_text())["rig"])
    load0 = os.getloadavg()
    peers = {k: (Prescreen(budget=args.budget) if p[0] == "budget" else p[0], p[1])
             if p else None for k, p in PEERS.items()}
    if args.only:
        peers = {k: peers[k] for k in args.only}
    runs: dict[str, list[dict]] = {k: [] for k in peers}
    shared = Path(tempfile.mkdtemp(prefix="bench_long_"))
    for k in range(args.repeats):  # alternately, so that a load change hits both
        for name, peer in peers.items():
            if peer is None:  # the command, end to end
                runs[name].append(measure_command(out, truth))
                print(command_line(runs[name][-1], None), flush=True)
                continue
            pre, views = peer
            keep = None
            if args.keep:
                keep = args.keep / f"{name}_{k}"
                shutil.rmtree(keep, ignore_errors=True)  # nothing to read from
            if name in ("exhaustive", "spread") and "exhaustive" in peers \
                    and "spread" in peers:  # one exhaustive detection for both
                keep = shared / f"exhaustive_{k}"
            runs[name].append(measure(out, pre, args.workers, truth, keep, views))
            r = runs[name][-1]
            print(f"{name}: {r['wall']:.1f} s" + (f" ({r['error']})" if "error" in r else
                  f", stages {', '.join(f'{k} {v:.1f}' for k, v in r['timings'].items())}"),
                  flush=True)
    shutil.rmtree(shared, ignore_errors=True)
    load1 = os.getloadavg()
    w, h = truth.left.image_size
    print(f"{n} pairs of {w}×{h} ({out}), {os.cpu_count()} cores; load average before "
          f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after {load1[0]:.2f} {load1[1]:.2f} "
          f"{load1[2]:.2f}")
    command = runs.pop("command", None)
    if "exhaustive" not in runs and runs:
        runs = {"exhaustive": next(iter(runs.values())), **runs}
    if runs:
        print(table(runs, n))
    if command:
        ref = [r["wall"] for r in runs.get("exhaustive", []) if "error" not in r]
        print(command_line(command[-1] | {"wall": statistics.median(r["wall"] for r in command),
                                          "cpu": statistics.median(r["cpu"] for r in command)},
                           statistics.median(ref) if ref else None))
        print("goals (issue 23, item 5: the default command, end to end):")
        print(verdict({"command": command, "exhaustive": runs.get("exhaustive", command)},
                      "command", DEFAULT_WALL))
    if "prescreen" in runs:
        print("goals (issue 9, item 4):")
        print(verdict(runs))
    if "default" in runs:
        print("goals (issue 23, item 5: the default command):")
        print(verdict(runs, "default", DEFAULT_WALL))
    for design, spread in (("exhaustive", "spread"), ("default", "default-spread")):
        if design in runs and spread in runs:
            print(f"goals (issue 23, item 2: {design} against {spread}):")
            print(design_verdict(runs[design][-1], runs[spread][-1]))


if __name__ == "__main__":
    main()
