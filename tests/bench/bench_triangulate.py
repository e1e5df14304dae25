"""Throughput and accuracy of StereoRig.triangulate vs cv2.undistortPoints + triangulatePoints.

A synthetic rig (two distorted cameras, 12 cm baseline), N points at 0.5–2 m seen in both
images, 0.3 px Gaussian pixel noise.  Prints points/s of both, the throughput ratio, and the
RMS / max 3-D error of both against the truth, with and without noise.

Timing: after one warm-up call of each, ``--runs`` repeats each time both, one after the
other (alternating which goes first), so that both see the same machine load; the ratio is
the median of the per-repeat ratios, the times the medians of each.  The load average is
printed: the machine may be shared.

Run: ``python tests/bench/bench_triangulate.py [--n 100000] [--runs 11]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from calibration.camera import CameraModel  # noqa: E402
from calibration.poses import rotation_from_rvec  # noqa: E402
from rig.stereo.rig import StereoRig  # noqa: E402

SIZE = (1280, 1024)


def make_rig() -> StereoRig:
    left = CameraModel(1250.0, 1245.0, 645.0, 515.0, dist=(-0.25, 0.08, 0.001, -0.0008),
                       image_size=SIZE)
    right = CameraModel(1260.0, 1255.0, 630.0, 505.0, dist=(-0.22, 0.06, -0.0005, 0.0007),
                        image_size=SIZE)
    return StereoRig(left, right, rotation_from_rvec([0.01, -0.05, 0.003]),
                     [-0.12, 0.002, 0.001])


def make_points(rig: StereoRig, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out, have = [], 0
    while have < n:
        z = rng.uniform(0.5, 2.0, 2 * n)
        X = np.c_[rng.uniform(-0.45, 0.45, 2 * n) * z, rng.uniform(-0.35, 0.35, 2 * n) * z, z]
        ul, ur = rig.project(X)
        ok = np.all((ul > 0) & (ul < SIZE) & (ur > 0) & (ur < SIZE), axis=1)
        out.append(X[ok])
        have += ok.sum()
    return np.concatenate(out)[:n]


def cv2_triangulate(rig: StereoRig, ul: np.ndarray, ur: np.ndarray) -> np.ndarray:
    M1, D1 = rig.left.to_opencv()
    M2, D2 = rig.right.to_opencv()
    xl = cv2.undistortPoints(ul.reshape(-1, 1, 2), M1, D1).reshape(-1, 2)
    xr = cv2.undistortPoints(ur.reshape(-1, 1, 2), M2, D2).reshape(-1, 2)
    Xh = cv2.triangulatePoints(np.c_[np.eye(3), np.zeros(3)], np.c_[rig.R, rig.T], xl.T, xr.T)
    return (Xh[:3] / Xh[3]).T


def interleaved(fn_a, fn_b, runs: int) -> tuple[np.ndarray, np.ndarray, object, object]:
    """Times (s) of ``runs`` calls of each function, interleaved, and their last results."""
    out_a, out_b = fn_a(), fn_b()  # warm-up
    t_a, t_b = np.empty(runs), np.empty(runs)
    for i in range(runs):
        for which in ((0, 1) if i % 2 == 0 else (1, 0)):
            fn, times = ((fn_a, t_a), (fn_b, t_b))[which]
            t0 = time.perf_counter()
            out = fn()
            times[i] = time.perf_counter() - t0
            if which == 0:
                out_a = out
            else:
                out_b = out
    return t_a, t_b, out_a, out_b


def errors(X_est: np.ndarray, X_true: np.ndarray) -> str:
    e = np.linalg.norm(X_est - X_true, axis=1)
    return f"RMS {np.sqrt(np.mean(e**2)):.4e} m  max {np.max(e):.4e} m"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="points (default 100000)")
    ap.add_argument("--runs", type=int, default=11,
                    help="interleaved timed repeats, median (default 11)")
    ap.add_argument("--sigma", type=float, default=0.3, help="pixel noise (default 0.3 px)")
    args = ap.parse_args(argv)

    rig = make_rig()
    X = make_points(rig, args.n)
    ul, ur = rig.project(X)
    rng = np.random.default_rng(1)
    ul_n = ul + rng.normal(0, args.sigma, ul.shape)
    ur_n = ur + rng.normal(0, args.sigma, ur.shape)

    load = os.getloadavg()
    ts_rig, ts_cv, tri, X_cv = interleaved(
        lambda: rig.triangulate(ul_n, ur_n, pixel_sigma=args.sigma),
        lambda: cv2_triangulate(rig, ul_n, ur_n), args.runs)
    t_rig, t_cv = float(np.median(ts_rig)), float(np.median(ts_cv))
    ratios = ts_cv / ts_rig
    ratio = float(np.median(ratios))
    load = max(load[0], os.getloadavg()[0])
    print(f"{args.n} points, {args.runs} interleaved repeats (medians), pixel noise "
          f"{args.sigma} px, load average {load:.2f} on {os.cpu_count()} CPUs")
    print(f"  StereoRig.triangulate        {args.n / t_rig:12,.0f} points/s  "
          f"({t_rig * 1e3:.1f} ms, {tri.iterations} GN iterations)")
    print(f"  cv2 undistort+triangulate    {args.n / t_cv:12,.0f} points/s  ({t_cv * 1e3:.1f} ms)")
    print(f"  throughput ratio StereoRig / cv2 = {ratio:.3f} (median of the repeats; range "
          f"{ratios.min():.3f}–{ratios.max():.3f}; StereoRig takes {1 / ratio:.2f}× the time)")
    print("accuracy with noise:")
    print(f"  StereoRig  {errors(tri.X_left, X)}  (predicted RMS {tri.rms_predicted:.4e} m)")
    print(f"  cv2        {errors(X_cv, X)}")
    print("accuracy without noise:")
    print(f"  StereoRig  {errors(rig.triangulate(ul, ur).X_left, X)}")
    print(f"  cv2        {errors(cv2_triangulate(rig, ul, ur), X)}")


if __name__ == "__main__":
    main()
