"""Observed tool-tip errors of ``rig demo`` against its predicted 1σ, over many seeds.

Each seed runs the whole demo (its own scene, noise and visits) and reads ``report.json``:
per target the true tool-tip error open loop and after the closed loop, and the predicted
1σ of each (``tool_tip_sigma_mm``: ``norm`` = √tr Σ, the RMS the error's norm should have).
Prints per seed and over all targets: the observed RMS of the errors, the RMS of the
predicted ``norm``s and their ratio (1 = the prediction holds; the brief asks for ±25 %),
open and closed loop, and the worst errors.

Per base axis the error vectors are read from the report's move: open loop
``goal_base − true_base`` (the tip goes to the goal within the arrival tolerance, 0.1 mm at
most, µm in practice), closed loop ``reached_base − true_base``; both leave out the last
settle's repeatability (``robot.repeatability``: ~0.02 mm against errors of tenths), which
the norms (the true tip's) include.

Measured (2026-12-21, ``--small``, seeds 1–32 less 9 and 22, whose registration visits the
collision check refuses: 30 seeds, 90 targets, 40 of them corrected by the closed loop;
the machine at load 20–35 on 2 cores, ~5 min a seed): observed RMS / predicted 1σ, per
base axis x, y, z and the norm, open loop 0.99, 0.86, 0.96, **0.95** (90 % over seeds
0.85–1.05), closed loop 0.89, 0.91, 0.85, **0.88** (0.75–1.00); the targets' triangulation
alone (camera frame, against the truth) 1.27: the calibrated rig's own error, which the
prediction leaves out, is absorbed by the registration made with the same rig.

Run: ``python tests/bench/bench_tool_tip.py [--seeds 30] [--first 1] [--small]
[--save runs.jsonl] [--load runs.jsonl]`` (``--small``: 14 frames, 8 visits, 3 targets per
run, for a loaded machine; ``--save`` appends each seed's moves as it finishes, ``--load``
prints the table of saved runs without running any).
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
from rig.errors import StageError  # noqa: E402
from rig.io.rigfiles import jsonable  # noqa: E402
from tests.conftest import small_demo_config  # noqa: E402

#: The corner noise (px) of the σ in the ``triangulation`` of rows saved before the report
#: propagated the pooled noise (those rows have no ``sigma_base_mm``).
TRIANGULATION_PIXEL_SIGMA = 0.3


def seed_rows(seed: int, rep: dict) -> list[dict]:
    """One row per move of a demo report: the observed errors (mm; norms and per-axis
    vectors, see the module's docstring) and the predicted 1σ (``tool_tip_sigma_mm``)."""
    rows = []
    for m in rep["guidance"]["moves"]:
        sig = m["tool_tip_sigma_mm"]
        true = np.asarray(m["true_base"], float)
        rows.append({"seed": seed, "target": m["target"],
                     "open_mm": m["open_loop_error_mm"], "closed_mm": m["tool_tip_error_mm"],
                     "open_xyz_mm": (1000 * (np.asarray(m["goal_base"], float) - true)).tolist(),
                     "closed_xyz_mm": (1000 * (np.asarray(m["reached_base"], float)
                                               - true)).tolist(),
                     "sigma_open": sig["open_loop"], "sigma_closed": sig.get("closed_loop"),
                     "corrections": m["corrections"], "loop_status": m["loop_status"],
                     # the parts: the target's triangulation (camera frame; its σ at the
                     # pooled noise, in rows saved before at the demo's 0.3 px) and the
                     # registration
                     "triangulation": rep["triangulation"].get(str(m["target"]),
                                                               rep["triangulation"].get(
                                                                   m["target"])),
                     "pixel_sigma_open": sig.get("pixel_sigma_open"),
                     "registration": rep["registration"]})
    return rows


def _patient_drives(seconds: float = 30.0) -> None:
    """Wall-clock timeouts of the simulated drives and of the commander raised to
    ``seconds``: on a loaded machine (2 cores, a dozen busy processes) a second without CPU
    faults the drives (EMCY 0x8700 SYNC_LOST at the first move) and ends the seed's run,
    though nothing this bench measures depends on real time."""
    from functools import partialmethod

    from guidance import commander, sim

    sim.SimulatedPuma560.__init__ = partialmethod(sim.SimulatedPuma560.__init__,
                                                  sync_timeout=seconds)
    commander.DriveCommander.__init__ = partialmethod(
        commander.DriveCommander.__init__, feedback_timeout=seconds, sdo_timeout=seconds / 6)


def _run_seed(out: Path, cfg: Path, seed: int, tries: int = 2) -> dict | None:
    """The demo's report for ``seed``, or None when every try failed.  A stage can fail on
    a loaded machine for want of CPU (the simulated drives fault when no SYNC came for a
    second of wall-clock time); the run is deterministic in its seed, so a retry repeats
    it."""
    for k in range(tries):
        try:
            return run_demo(out, config=cfg, progress=False, log=lambda *a: None, seed=seed,
                            force=k > 0)
        except StageError as exc:
            print(f"seed {seed}: try {k + 1} failed ({exc})", flush=True)
    return None


def _rms(v, axis=None) -> np.ndarray:
    return np.sqrt(np.mean(np.square(np.asarray(v, float)), axis=axis))


def _seed_bootstrap(rows: list[dict], err: str, key: str, n: int = 2000,
                    seed: int = 0) -> tuple[float, float]:
    """5th and 95th percentiles of the norm's observed/predicted ratio over resamples of
    whole seeds (a seed's targets share its registration: they are not independent)."""
    seeds = sorted({r["seed"] for r in rows})
    by = {s: ([r[err] for r in rows if r["seed"] == s],
              [r[key]["norm"] for r in rows if r["seed"] == s]) for s in seeds}
    rng = np.random.default_rng(seed)
    ratios = []
    for _ in range(n):
        pick = rng.choice(seeds, len(seeds))
        o = np.concatenate([by[s][0] for s in pick])
        q = np.concatenate([by[s][1] for s in pick])
        ratios.append(_rms(o) / _rms(q))
    return tuple(float(v) for v in np.percentile(ratios, [5, 95]))


def table(rows: list[dict]) -> str:
    """Observed RMS against the RMS of the predicted 1σ (per base axis and the norm's),
    open and closed loop (the latter over the targets whose loop measured a gap and moved
    by it: a loop that stopped before its first correction left the open-loop error)."""
    lines = [f"{len(rows)} targets over {len({r['seed'] for r in rows})} seeds",
             f"{'':12s}{'n':>5s} {'x':>20s} {'y':>20s} {'z':>20s} {'norm':>20s}   worst",
             f"{'':18s}" + "  obs / pred  ratio " * 4]
    for name, err, key in (("open loop", "open", "sigma_open"),
                           ("closed loop", "closed", "sigma_closed")):
        sel = [r for r in rows if r[key] and (err == "open" or r["corrections"] > 0)]
        if not sel:
            continue
        obs = np.r_[_rms([r[f"{err}_xyz_mm"] for r in sel], axis=0),
                    _rms([r[f"{err}_mm"] for r in sel])]
        pred = np.r_[_rms([r[key]["xyz"] for r in sel], axis=0),
                     _rms([r[key]["norm"] for r in sel])]
        lo, hi = _seed_bootstrap(sel, f"{err}_mm", key)
        lines.append(f"{name:12s}{len(sel):5d} " + " ".join(
            f"{o:6.3f} / {q:6.3f} {o / q:5.2f}" for o, q in zip(obs, pred, strict=True))
            + f"   {max(r[f'{err}_mm'] for r in sel):.3f} mm   norm ratio 90 %: "
            f"{lo:.2f}–{hi:.2f}")
    tri = [r for r in rows if r.get("triangulation") and r.get("pixel_sigma_open")]
    if tri:  # the part of the open loop: the target's triangulation, camera frame
        obs = _rms([r["triangulation"]["error_mm"] for r in tri])
        pred = _rms([_triangulation_sigma_norm(r) for r in tri])
        lines.append(f"{'triangulation':12s}{len(tri):5d} {'':62s}{obs:6.3f} / {pred:6.3f} "
                     f"{obs / pred:5.2f}   (the targets' norm, camera frame)")
    return "\n".join(lines)


def _triangulation_sigma_norm(row: dict) -> float:
    """√tr Σ (mm) of a target's triangulation at the pooled corner noise: the report's
    ``sigma_mm`` is at that noise (it carries ``sigma_base_mm`` beside it); rows saved
    before that were at :data:`TRIANGULATION_PIXEL_SIGMA` and are scaled."""
    t = row["triangulation"]
    norm = float(np.linalg.norm(t["sigma_mm"]))
    return norm if "sigma_base_mm" in t else \
        norm * row["pixel_sigma_open"] / TRIANGULATION_PIXEL_SIGMA


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first", type=int, default=1)
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--save", type=Path, help="append each seed's rows (JSON lines)")
    ap.add_argument("--load", type=Path, help="print the table of saved rows; run nothing")
    args = ap.parse_args(argv)
    if args.load:
        rows = [json.loads(line) for line in args.load.read_text().splitlines() if line]
        print(table(rows))
        return 0
    _patient_drives()
    rows, failed = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cfg = (small_demo_config(tmp, frames=14, visits=8, count=3) if args.small
               else small_demo_config(tmp))
        for seed in range(args.first, args.first + args.seeds):
            t0 = time.perf_counter()
            rep = _run_seed(tmp / f"s{seed}", cfg, seed)
            if rep is None:
                failed.append(seed)
                continue
            new = seed_rows(seed, rep)
            rows += new
            if args.save:
                with args.save.open("a") as f:
                    f.writelines(json.dumps(jsonable(r)) + "\n" for r in new)
            print(f"seed {seed}: " + ", ".join(
                f"{r['open_mm']:.3f}→{r['closed_mm']:.3f} mm (1σ {r['sigma_open']['norm']:.3f}"
                f"/{(r['sigma_closed'] or {}).get('norm', np.nan):.3f})" for r in new)
                + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    print(f"\n(load average {os.getloadavg()[0]:.1f}; seeds that failed twice, left out: "
          f"{failed or 'none'})")
    print(table(rows))
    closed = np.array([r["closed_mm"] for r in rows])
    print(f"all targets after the loop: RMS {_rms(closed):.3f} mm, worst {closed.max():.3f}"
          f" mm, within 0.5 mm: {(closed <= 0.5).sum()}/{len(closed)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
