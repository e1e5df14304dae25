"""Stereo calibration against OpenCV (run on demand: ``python tests/bench/bench_stereo.py``).

On a synthetic rig (the demo's cameras, 0.12 m baseline) with Gaussian corner noise, for
seeded trials of V views of a 9×6 board:

- time of ``calibrate_stereo`` (two-stage calibration of each camera + joint refinement)
  against OpenCV's pipeline on identical corners (``calibrateCamera`` ×2 then
  ``stereoCalibrate(CALIB_USE_INTRINSIC_GUESS | CALIB_FIX_K3)``): median ratio;
- the stereo RMS of both (OpenCV's is the same quantity: √(Σ‖r‖² / 2N) over both images);
- baseline and rotation errors against the truth, ours and OpenCV's.

Options: ``--trials N`` (default 20), ``--views V`` (default 40), ``--noise PX`` (0.3).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from calibration import calibrate_stereo  # noqa: E402
from calibration.poses import rotation_from_rvec, rvec_from_rotation  # noqa: E402
from rig.synth.paper_sim import chessboard_points, random_camera_board_poses  # noqa: E402
from rig.synth.render import default_rig  # noqa: E402


def views(rig, n, noise, rng):
    X = chessboard_points(9, 6, 0.035)
    obj, ul, ur = [], [], []
    while len(obj) < n:
        rv, tv = random_camera_board_poses(rig.left, X, 1, rng, tilt_deg=(10, 55), fill=(0.3, 0.7))
        Xl = X @ rotation_from_rvec(rv[0]).T + tv[0]
        a, b = rig.left.project(Xl), rig.right.project(Xl @ rig.R.T + rig.T)
        w, h = rig.right.image_size
        if (b < 5).any() or (b[:, 0] > w - 5).any() or (b[:, 1] > h - 5).any():
            continue
        obj.append(X)
        ul.append(a + rng.normal(0, noise, a.shape))
        ur.append(b + rng.normal(0, noise, b.shape))
    return obj, ul, ur


def opencv_stereo(obj, ul, ur, size):
    import cv2

    o = [x.astype(np.float32) for x in obj]
    fl = [u.astype(np.float32) for u in ul]
    fr = [u.astype(np.float32) for u in ur]
    _, K1, D1, *_ = cv2.calibrateCamera(o, fl, size, None, None, flags=cv2.CALIB_FIX_K3)
    _, K2, D2, *_ = cv2.calibrateCamera(o, fr, size, None, None, flags=cv2.CALIB_FIX_K3)
    rms, K1, D1, K2, D2, R, T, *_ = cv2.stereoCalibrate(
        o, fl, fr, K1, D1, K2, D2, size,
        flags=cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    return rms, R, T.ravel()


def main():
    import cv2

    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--views", type=int, default=40)
    ap.add_argument("--noise", type=float, default=0.3)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    rig = default_rig()
    rng = np.random.default_rng(0)
    t_ours, t_cv, rms_ratio, e_b, e_r, e_b_cv, e_r_cv = [], [], [], [], [], [], []
    for _ in range(a.trials):
        obj, ul, ur = views(rig, a.views, a.noise, rng)
        t = time.perf_counter()
        res = calibrate_stereo(obj, ul, ur, rig.left.image_size)
        t_ours.append(time.perf_counter() - t)
        t = time.perf_counter()
        rms_cv, R_cv, T_cv = opencv_stereo(obj, ul, ur, rig.left.image_size)
        t_cv.append(time.perf_counter() - t)
        rms_ratio.append(res.rms / rms_cv)
        e_b.append(100 * abs(res.baseline - rig.baseline) / rig.baseline)
        e_b_cv.append(100 * abs(np.linalg.norm(T_cv) - rig.baseline) / rig.baseline)
        e_r.append(np.rad2deg(np.linalg.norm(rvec_from_rotation(res.R @ rig.R.T))))
        e_r_cv.append(np.rad2deg(np.linalg.norm(rvec_from_rotation(R_cv @ rig.R.T))))
    print(f"== stereo calibration, {a.trials} trials of {a.views} views, {a.noise} px noise")
    print(f"time: ours {1e3 * np.median(t_ours):.1f} ms, OpenCV {1e3 * np.median(t_cv):.1f} ms, "
          f"median ratio {np.median(np.array(t_ours) / np.array(t_cv)):.2f}")
    print(f"stereo rms ours / OpenCV: median {np.median(rms_ratio):.6f}, max "
          f"{np.max(rms_ratio):.6f}")
    print(f"baseline error %: ours median {np.median(e_b):.4f} max {np.max(e_b):.4f} | "
          f"OpenCV median {np.median(e_b_cv):.4f} max {np.max(e_b_cv):.4f}")
    print(f"rotation error °: ours median {np.median(e_r):.4f} max {np.max(e_r):.4f} | "
          f"OpenCV median {np.median(e_r_cv):.4f} max {np.max(e_r_cv):.4f}")


if __name__ == "__main__":
    main()
