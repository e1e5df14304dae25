"""Benchmarks of calibrate_camera (run on demand: ``python tests/bench/bench_calibrate.py``).

Prints, each against a peer or a bound measured in the same run:

1. speed against ``cv2.calibrateCamera(flags=CALIB_FIX_K3)`` on identical correspondences at
   10, 20, 100, 500 and 1000 views of 70 points (interleaved repeats; ratio ours / OpenCV as
   the median of the per-repeat ratios, with its range), the time per view, whether the
   goal at 20 views (ratio ≤ 1) is met, and the peak memory of the 1000-view calibration;
2. accuracy at the physical limit: RMS error of fx, fy, Cx, Cy over 200 seeded trials
   against the Cramér–Rao bound σ²(JᵀJ)⁻¹ at the truth, and the reported 1σ against the
   observed spread;
3. robustness: share of 200 random trials (5–20 views) that reach the global optimum
   (the optimum found when starting from the truth), on the paper's and a wide-angle camera;
4. outliers: 3 % of the corners displaced by 5–20 px, robust loss on, fx against the
   outlier-free result in units of its σ, ours and OpenCV's.

Options: ``--quick`` (fewer repeats and trials), ``--only speed|crb|robust|outliers``.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from calibration import CameraModel, calibrate_camera  # noqa: E402
from calibration.refine import BundleProblem, Observations, refine  # noqa: E402
from rig.synth.paper_sim import (  # noqa: E402
    PAPER_CAMERA,
    WIDE_CAMERA,
    chessboard_points,
    opencv_calibrate,
    simulate_views,
)

NO_SKEW = CameraModel(850, 800, 380, 280, dist=(0.2, 0.1, 0.001, 0.002), image_size=(768, 576))
FREE = np.array([1, 1, 1, 1, 0, 1, 1, 1, 1], dtype=bool)


def bench_speed(quick: bool):
    import os

    import cv2

    cv2.setNumThreads(1)  # both single-threaded: the comparison is of algorithms
    print("\n== speed: calibrate_camera (mao2004) vs cv2.calibrateCamera(CALIB_FIX_K3), "
          "70 points per view, 0.5 px noise, both single-threaded")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; ratio = ours / "
          "OpenCV, the median of the per-repeat ratios (each repeat times both back to back)")
    print(f"{'views':>6} {'ours ms':>10} {'opencv ms':>10} {'ratio':>7} {'range':>11} "
          f"{'ours ms/view':>13} {'cv ms/view':>11}")
    rng = np.random.default_rng(0)
    rows = []
    for V in (10, 20, 100, 500, 1000):
        obj, img, *_ = simulate_views(PAPER_CAMERA, V, 0.5, rng)
        reps = (3 if V >= 500 else 7) if quick else (5 if V >= 500 else 21)
        calibrate_camera(obj, img, PAPER_CAMERA.image_size)  # warm-up of both
        opencv_calibrate(obj, img, PAPER_CAMERA.image_size)
        ours, cv = [], []
        for i in range(reps):  # interleaved, alternating which goes first, so that load on
            for which in ((0, 1) if i % 2 == 0 else (1, 0)):  # the machine hits both alike
                t = time.perf_counter()
                if which == 0:
                    calibrate_camera(obj, img, PAPER_CAMERA.image_size)
                    ours.append(time.perf_counter() - t)
                else:
                    opencv_calibrate(obj, img, PAPER_CAMERA.image_size)
                    cv.append(time.perf_counter() - t)
        ratios = np.array(ours) / np.array(cv)
        a, b, q = np.median(ours) * 1e3, np.median(cv) * 1e3, float(np.median(ratios))
        rows.append((V, a, b, q))
        print(f"{V:>6} {a:>10.1f} {b:>10.1f} {q:>7.2f} {ratios.min():>5.2f}–{ratios.max():<5.2f} "
              f"{a / V:>13.3f} {b / V:>11.3f}")
    q20 = next(q for V, _, _, q in rows if V == 20)
    print(f"goal at 20 views, ratio ≤ 1.00: {'met' if q20 <= 1.0 else 'NOT met'} ({q20:.2f})")
    per_view = [a / V for V, a, _, _ in rows]
    print(f"cost per view from 100 to 1000 views: {per_view[2]:.3f} → {per_view[4]:.3f} ms "
          f"(linear growth keeps it flat)")
    obj, img, *_ = simulate_views(PAPER_CAMERA, 1000, 0.5, np.random.default_rng(1))
    tracemalloc.start()
    calibrate_camera(obj, img, PAPER_CAMERA.image_size)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"peak memory allocated by calibrate_camera at 1000 views: {peak / 2**20:.0f} MiB")


def _jacobian_at_truth(camera, obj, rvecs, tvecs):
    obs = Observations.from_lists(obj, [np.zeros((len(X), 2)) for X in obj])
    p = BundleProblem(obs, camera.params, FREE)
    x = p.pack(camera.params, rvecs, tvecs)
    _, A, B, C, _, _ = p.normal_blocks(x)
    from calibration.refine import arrowhead_covariance

    cov, _ = arrowhead_covariance(A, B, C, 1.0)
    return cov


def bench_crb(quick: bool):
    print("\n== accuracy against the Cramér–Rao bound (mao2004 on the paper camera without "
          "skew, 10 fixed views, 200 seeded noise trials)")
    trials = 60 if quick else 200
    rng = np.random.default_rng(2)
    obj, img0, rv, tv = simulate_views(NO_SKEW, 10, 0.0, rng)
    cov1 = _jacobian_at_truth(NO_SKEW, obj, rv, tv)
    names = ("fx", "fy", "cx", "cy")
    for noise in (0.2, 1.0):
        crb = np.sqrt(np.diag(cov1)[:4]) * noise
        est, rep = [], []
        for _ in range(trials):
            img = [u + rng.normal(0, noise, u.shape) for u in img0]
            r = calibrate_camera(obj, img, NO_SKEW.image_size)
            est.append(r.camera.params[:4])
            rep.append([r.std[n] for n in names])
        est, rep = np.array(est), np.array(rep)
        rmse = np.sqrt(((est - NO_SKEW.params[:4]) ** 2).mean(axis=0))
        spread = est.std(axis=0, ddof=1)
        print(f"noise {noise} px: " + "  ".join(
            f"{n}: rmse/CRB {a / b:.3f}, reported/observed {np.median(s) / o:.3f}"
            for n, a, b, s, o in zip(names, rmse, crb, rep.T, spread, strict=True)))
        print(f"  (statistical resolution of {trials} trials: ±{100 / np.sqrt(2 * trials):.0f} %"
              " on a standard deviation)")


def bench_robust(quick: bool):
    print("\n== robustness: trials reaching the global optimum (5–20 views, 0.5 px)")
    trials = 60 if quick else 200
    for name, cam in (("paper", PAPER_CAMERA), ("wide-angle", WIDE_CAMERA)):
        rng = np.random.default_rng(3)
        ok = fail = 0
        worst = 0.0
        for _ in range(trials):
            V = int(rng.integers(5, 21))
            obj, img, rv, tv = simulate_views(cam, V, 0.5, rng)
            try:
                r = calibrate_camera(obj, img, cam.image_size)
            except Exception:  # noqa: BLE001 - counted as a failure
                fail += 1
                continue
            # the optimum reached from the truth (the global one for this data)
            p0 = cam.params.copy()
            p0[4] = 0.0
            ref = refine(Observations.from_lists(obj, img), p0, rv, tv, FREE)
            rel = (2 * 0.5 * r.rms**2 * sum(len(u) for u in img) - 2 * ref.cost) / (2 * ref.cost)
            worst = max(worst, rel)
            ok += rel < 1e-8
        print(f"{name}: {ok}/{trials} at the global optimum ({100 * ok / trials:.1f} %), "
              f"{fail} errors, worst relative cost excess {worst:.1e}")


def bench_outliers(quick: bool):
    print("\n== outliers: 3 % of corners displaced by 5–20 px (10 views, 0.3 px noise)")
    trials = 10 if quick else 30
    rng = np.random.default_rng(4)
    z_ours, z_cv = [], []
    for _ in range(trials):
        obj, img, *_ = simulate_views(NO_SKEW, 10, 0.3, rng, X_board=chessboard_points())
        clean = calibrate_camera(obj, img, NO_SKEW.image_size)
        bad = [u.copy() for u in img]
        flat = [(v, i) for v in range(len(bad)) for i in range(len(bad[v]))]
        for p in rng.choice(len(flat), int(0.03 * len(flat)), replace=False):
            v, i = flat[p]
            a = rng.uniform(0, 2 * np.pi)
            bad[v][i] += rng.uniform(5, 20) * np.array([np.cos(a), np.sin(a)])
        rob = calibrate_camera(obj, bad, NO_SKEW.image_size, loss="huber")
        cv = opencv_calibrate(obj, bad, NO_SKEW.image_size)
        z_ours.append((rob.camera.fx - clean.camera.fx) / clean.std["fx"])
        z_cv.append((cv.fx - clean.camera.fx) / clean.std["fx"])
    z_ours, z_cv = np.abs(z_ours), np.abs(z_cv)
    print(f"|Δfx|/σ, robust ours: median {np.median(z_ours):.2f}, max {z_ours.max():.2f}, "
          f"within 2σ in {np.mean(z_ours < 2) * 100:.0f} % of {trials} trials")
    print(f"|Δfx|/σ, OpenCV     : median {np.median(z_cv):.2f}, max {z_cv.max():.2f}, "
          f"within 2σ in {np.mean(z_cv < 2) * 100:.0f} % of {trials} trials")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=["speed", "crb", "robust", "outliers"])
    a = ap.parse_args()
    for name, fn in (("speed", bench_speed), ("crb", bench_crb), ("robust", bench_robust),
                     ("outliers", bench_outliers)):
        if a.only in (None, name):
            fn(a.quick)


if __name__ == "__main__":
    main()
