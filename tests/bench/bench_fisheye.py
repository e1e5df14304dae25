"""The two-stage fisheye calibration against cv2.fisheye.calibrate on a ~180° fisheye.

A Kannala–Brandt camera (768 × 576, fx 245: the image's width spans 180°) sees a 10 × 7
chessboard in 12 views per trial, the board centres up to 75° off-axis (tilted to face the
camera within ±30°); 0.3 px Gaussian noise.  On each of 20 seeded trials both calibrate the
same points: ours (``calibrate_camera(lens="fisheye")``, stage 1 at the equidistant ideal on
the centre points) and OpenCV's (``cv2.fisheye.calibrate`` with
``CALIB_RECOMPUTE_EXTRINSIC | CALIB_FIX_SKEW``).  A run converges when it returns without an
error and its RMS is below 1 px.  Printed: our convergence count (goal 20/20), OpenCV's, and
on the trials where OpenCV converges the |fx| and |k1| errors of both (medians, and the
trials where ours is no worse, to 1e-6 px in fx and 1e-6 in k1 — a thousandth of their
errors — since both reach the same optimum to their solvers' tolerances; the largest
difference of the two estimates is printed too).

``--camera circular`` is a circular fisheye (a 190° image circle of about 1000 px inside a
1280 × 1024 frame): OpenCV's fisheye start, f = max(w, h) / π (a 180° lens across the
width), is then 35 % off.  Measured 2026-12-21, boards up to 85° off-axis, 20 trials:

=================================  =========  ===========================
camera, views                      ours       cv2.fisheye.calibrate
=================================  =========  ===========================
wide, 12 (default 75°: 20/20)      20/20      19/20
wide, 5                            20/20      20/20 (ours 19/20 before
                                              the ray-space start)
circular, 12                       20/20      0/20
circular, 6                        20/20      0/20
=================================  =========  ===========================

Where both converge, the same optimum (fx and k1 differences below 1e-6).

Run: ``python tests/bench/bench_fisheye.py [--trials 20] [--views 12] [--off-axis 75]
[--camera wide|circular]``
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from calibration import CalibrationError, CameraModel, calibrate_camera  # noqa: E402
from rig.synth.paper_sim import off_axis_views  # noqa: E402

CAMERA = CameraModel(245.0, 245.4, 383.0, 289.0, dist=(0.03, -0.006, 0.002, -0.0004),
                     image_size=(768, 576), lens="fisheye")
#: ``--camera circular``: a 190° image circle of about 1000 px inside a 1280 × 1024 frame.
CIRCULAR = CameraModel(301.6, 301.9, 641.0, 509.0, dist=(0.02, -0.004, 0.001, -0.0002),
                       image_size=(1280, 1024), lens="fisheye")


def opencv_fisheye(obj, img):
    """cv2.fisheye.calibrate: (fx, k1, rms), or None when it raises."""
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, K, D, _, _ = cv2.fisheye.calibrate([X[:, None] for X in obj],
                                                [u[:, None] for u in img], CAMERA.image_size,
                                                None, None, flags=flags, criteria=crit)
    except cv2.error:
        return None
    return float(K[0, 0]), float(D.ravel()[0]), float(rms)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--noise", type=float, default=0.3)
    ap.add_argument("--off-axis", type=float, default=75.0, help="largest board angle (deg)")
    ap.add_argument("--camera", choices=("wide", "circular"), default="wide",
                    help="wide: 768×576, 180° across the width; circular: a 190° image "
                         "circle inside 1280×1024 (module doc)")
    a = ap.parse_args()
    global CAMERA
    if a.camera == "circular":
        CAMERA = CIRCULAR
    what = ("768×576: 180° across the width" if a.camera == "wide"
            else "1280×1024, a 190° image circle of 1000 px")
    print(f"== fisheye (fx {CAMERA.fx}, {what}), {a.views} views per "
          f"trial, boards up to {a.off_axis:g}° off-axis, {a.noise} px noise; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    ours_ok = cv_ok = 0
    rows = []
    for trial in range(a.trials):
        rng = np.random.default_rng(100 + trial)
        obj, img = off_axis_views(CAMERA, rng, a.views, a.off_axis)
        img = [u + rng.normal(0, a.noise, u.shape) for u in img]
        try:
            # the board held flat as OpenCV holds it: the same problem, the same optimum
            res = calibrate_camera(obj, img, CAMERA.image_size, lens="fisheye",
                                   flat_board=True)
            ours = (res.camera.fx, res.camera.dist[0], res.rms) if res.rms < 1.0 else None
        except CalibrationError as exc:
            print(f"trial {trial}: ours failed: {exc}")
            ours = None
        cv = opencv_fisheye(obj, img)
        cv = cv if cv is not None and cv[2] < 1.0 else None
        ours_ok += ours is not None
        cv_ok += cv is not None
        if ours is not None and cv is not None:
            rows.append((abs(ours[0] - CAMERA.fx), abs(cv[0] - CAMERA.fx),
                         abs(ours[1] - CAMERA.dist[0]), abs(cv[1] - CAMERA.dist[0]),
                         abs(ours[0] - cv[0]), abs(ours[1] - cv[1])))
    print(f"converged: ours {ours_ok}/{a.trials} (goal {a.trials}/{a.trials}), "
          f"cv2.fisheye.calibrate {cv_ok}/{a.trials}")
    if rows:
        e = np.array(rows)
        no_worse_f = int(np.sum(e[:, 0] <= e[:, 1] + 1e-6))
        no_worse_k = int(np.sum(e[:, 2] <= e[:, 3] + 1e-6))
        print(f"on the {len(e)} trials where both converge: |fx error| median ours "
              f"{np.median(e[:, 0]):.4f} px, OpenCV {np.median(e[:, 1]):.4f} px; ours no worse "
              f"on {no_worse_f}/{len(e)}")
        print(f"  |k1 error| median ours {np.median(e[:, 2]):.2e}, OpenCV "
              f"{np.median(e[:, 3]):.2e}; ours no worse on {no_worse_k}/{len(e)}")
        print(f"  largest difference ours − OpenCV: fx {e[:, 4].max():.1e} px, k1 "
              f"{e[:, 5].max():.1e}")


if __name__ == "__main__":
    main()
