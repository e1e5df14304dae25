"""IK benchmark: guidance.Puma560 against roboticstoolbox-python's ikine_LM.

Run ``python tests/bench/bench_ik.py [--n 1000] [--seed 0]`` (not collected by pytest).
The goals are full poses made by FK of random joint vectors within the limits. Targets:
100 % solved within the limits, errors < 1e-9 m and 1e-9 rad, median time per full-pose
solve <= 0.2 ms, batch throughput >= 20 000 goals/s. roboticstoolbox is optional
(``pip install roboticstoolbox-python``); without it only our figures are printed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from guidance import Puma560  # noqa: E402
from guidance.dh import ALPHA, Q_MAX, Q_MIN, A, D, dh_fk  # noqa: E402


def errors(Q: np.ndarray, G: np.ndarray):
    """Position (m) and rotation (rad) errors of FK(Q) against goals G (N, 4, 4)."""
    T = dh_fk(Q)
    pe = np.linalg.norm(T[:, :3, 3] - G[:, :3, 3], axis=1)
    f = np.linalg.norm(T[:, :3, :3] - G[:, :3, :3], axis=(1, 2)) / (2 * np.sqrt(2))
    return pe, 2 * np.arcsin(np.minimum(f, 1.0))


def summary(name, Q, ok, G, times):
    ok = ok & np.all(np.isfinite(Q), axis=1)
    Qs = np.where(ok[:, None], Q, 0.0)
    within = ok & np.all((Qs >= Q_MIN - 1e-12) & (Qs <= Q_MAX + 1e-12), axis=1)
    pe, re = errors(Qs, G)
    good = within & (pe < 1e-9) & (re < 1e-9)
    print(f"{name:>22}: solved within limits {100 * within.mean():6.2f} %, "
          f"err < 1e-9 {100 * good.mean():6.2f} %, max pos err {pe[ok].max():.2e} m, "
          f"max rot err {re[ok].max():.2e} rad, median {1e3 * np.median(times):.4f} ms/solve")
    return {"within": within.mean(), "good": good.mean(), "pe": pe[ok].max(),
            "re": re[ok].max(), "median": float(np.median(times))}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    Qtrue = rng.uniform(Q_MIN, Q_MAX, (a.n, 6))
    G = dh_fk(Qtrue)
    robot = Puma560(safe_workspace=None)
    q_cur = robot.qn

    # Single solves.
    for i in range(20):  # warm-up
        robot.ik(G[i], q_cur)
    Q = np.full((a.n, 6), np.nan)
    ok = np.zeros(a.n, bool)
    times = np.zeros(a.n)
    for i in range(a.n):
        t0 = time.perf_counter()
        try:
            Q[i] = robot.ik(G[i], q_cur).q
            ok[i] = True
        except Exception:  # noqa: BLE001 - counted as a failure
            pass
        times[i] = time.perf_counter() - t0
    ours = summary("guidance Puma560.ik", Q, ok, G, times)

    # Batch.
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        b = robot.ik_batch(G, q_cur)
        best = min(best, time.perf_counter() - t0)
    summary("guidance ik_batch", b.q, b.success, G, np.full(a.n, best / a.n))
    rate = a.n / best
    print(f"{'batch throughput':>22}: {rate:,.0f} goals/s ({1e6 * best / a.n:.2f} us/goal)")
    print(f"\ntargets: 100 % within limits -> {100 * ours['within']:.2f} %, errors < 1e-9 -> "
          f"{100 * ours['good']:.2f} %, median <= 0.2 ms -> {1e3 * ours['median']:.4f} ms "
          f"({'met' if ours['median'] <= 2e-4 else 'NOT met'}), batch >= 20000/s -> "
          f"{rate:,.0f}/s ({'met' if rate >= 2e4 else 'NOT met'})")

    try:
        import roboticstoolbox as rtb
        from spatialmath import SE3
    except Exception as e:  # noqa: BLE001
        print(f"\nroboticstoolbox-python not importable ({type(e).__name__}: {e}); "
              "only our figures are reported (pip install roboticstoolbox-python)")
        return
    links = [rtb.RevoluteDH(d=D[i], a=A[i], alpha=ALPHA[i], qlim=[Q_MIN[i], Q_MAX[i]])
             for i in range(6)]
    rb = rtb.DHRobot(links, name="puma560-issue-table")
    assert np.abs(rb.fkine(Qtrue[0]).A - G[0]).max() < 1e-12, "rtb model differs from ours"
    Qr = np.full((a.n, 6), np.nan)
    okr = np.zeros(a.n, bool)
    tr = np.zeros(a.n)
    for i in range(a.n):
        Tg = SE3(G[i], check=False)
        t0 = time.perf_counter()
        s = rb.ikine_LM(Tg, q0=q_cur, tol=1e-14, joint_limits=True)
        tr[i] = time.perf_counter() - t0
        if s.success:
            Qr[i], okr[i] = s.q, True
    theirs = summary("rtb ikine_LM", Qr, okr, G, tr)
    print(f"\nratios (rtb / ours): median time {theirs['median'] / ours['median']:.1f}x, "
          f"solved within limits {theirs['within'] / max(ours['within'], 1e-12):.3f}, "
          f"max pos err {theirs['pe'] / max(ours['pe'], 1e-300):.3g}, "
          f"rtb single-solve time / our batch time per goal "
          f"{theirs['median'] / (best / a.n):.0f}x")


if __name__ == "__main__":
    main()
