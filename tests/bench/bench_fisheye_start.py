"""The fisheye start where it is hardest: 160–190° lenses, every board far off-axis.

For each lens (a Kannala–Brandt camera, 1280 × 1024, whose image width spans 160°, 175° or
190°: fx = 640 px / θ_half) and each seeded trial, 5–8 views of a 10 × 7 chessboard whose
centres all lie ``--min-off-axis`` to ``--max-off-axis`` degrees off the optical axis (none
near the centre, where the fisheye is nearly a pinhole and eq. (12) works), 0.3 px noise.
A trial converges when ``calibrate_camera(lens="fisheye")`` returns without an error at the
optimum that the refinement reaches when started at the truth, or at one the data cannot
tell from it (a cost at most Δχ² = 1, ½ σ² px², above it and fx within its 1σ: with few
views this far off-axis the cost has such neighbouring minima); a wrong minimum that fits
is a miss too.  Trials whose views do not
determine the focal length even from the truth (1 px of noise moving fx by more than 25 %)
are counted apart: no start can be blamed there.  ``cv2.fisheye.calibrate``
(``CALIB_RECOMPUTE_EXTRINSIC | CALIB_FIX_SKEW``) on the same points, converged when its fx
is within 0.5 px of the truth-started optimum, for reference.

Measured 2026-12-22 (load ~21 on 2 CPUs), ``--trials 40 --min-off-axis 55 --max-off-axis 89
--views 3 6 --distance 0.5 1.2 --tilt 50`` (trials whose fx the truth-started refinement does
not determine left out):

====  ==========================  ===========  ==========================
lens  ours, before the fallback   ours         cv2.fisheye.calibrate
====  ==========================  ===========  ==========================
160°  (20 trials: 19/19)          39/39        8/39
175°  (20 trials: 17/18)          37/37        2/37
190°  (20 trials: 17/18)          36/37        2/37
====  ==========================  ===========  ==========================

Before, trial 2 of 175° and 190° stopped with "the refinement put the board … behind the
camera" in stage 1's refinement on the centre points; stage 1 now falls back to all points.
The one miss left (190°, trial 28, 5 views) ends at a neighbouring minimum Δχ² = 1.5 above
the truth-started one, fx 373.5 against 364.8 ± 13.8 px: the data barely tell them apart.

Run: ``python tests/bench/bench_fisheye_start.py [--trials 40] [--min-off-axis 45]
[--max-off-axis 88] [--views 5 8] [--distance 0.15 0.35] [--tilt 30] [--fov 160 175 190]``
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

from calibration import CalibrationError, CameraModel, calibrate_camera  # noqa: E402
from rig.synth.paper_sim import off_axis_views  # noqa: E402

SIZE = (1280, 1024)
DIST = (0.03, -0.006, 0.002, -0.0004)


def lens_camera(fov_deg: float) -> CameraModel:
    """A fisheye whose image width spans ``fov_deg`` (equidistant-like, mild coefficients)."""
    half = np.deg2rad(fov_deg / 2)
    k1, k2, k3, k4 = DIST
    theta_d = half * (1 + k1 * half**2 + k2 * half**4 + k3 * half**6 + k4 * half**8)
    f = (SIZE[0] / 2) / theta_d
    return CameraModel(f, f * 1.002, 641.0, 509.0, dist=DIST, image_size=SIZE, lens="fisheye")


def reference(cam: CameraModel, obj, img, flat_board: bool):
    """The refinement started at the truth (poses from the true rays): its result, or None
    where the views do not determine the focal length."""
    from calibration.board_warp import BoardWarp
    from calibration.calibrate import _check_focal_determined, free_parameters
    from calibration.errors import DegenerateConfigurationError
    from calibration.refine import Observations, covariance_blocks, refine
    from calibration.stage1 import poses_from_rays

    obs = Observations.from_lists(obj, img)
    rv, tv = poses_from_rays(obs.X, cam.rays(obs.uv.reshape(-1, 2)).reshape(obs.X.shape),
                             obs.mask)
    warp = None if flat_board else BoardWarp.of(obs.X, obs.mask)
    try:
        res = refine(obs, cam.params, rv, tv, free_parameters("mao2004", "fisheye"),
                     lens="fisheye", warp=warp)
        _check_focal_determined(covariance_blocks(obs, res, 1.0, warp)[0], res.params)
    except (CalibrationError, DegenerateConfigurationError):
        return None
    return res


def opencv_fisheye(obj, img, size):
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    try:
        rms, K, *_ = cv2.fisheye.calibrate([X[:, None] for X in obj], [u[:, None] for u in img],
                                           size, None, None, flags=flags, criteria=crit)
    except cv2.error:
        return None
    return float(K[0, 0]), float(rms)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--min-off-axis", type=float, default=45.0)
    ap.add_argument("--max-off-axis", type=float, default=88.0)
    ap.add_argument("--fov", type=float, nargs="+", default=[160.0, 175.0, 190.0])
    ap.add_argument("--noise", type=float, default=0.3)
    ap.add_argument("--views", type=int, nargs=2, default=[5, 8], metavar=("MIN", "MAX"))
    ap.add_argument("--distance", type=float, nargs=2, default=[0.15, 0.35],
                    metavar=("NEAR", "FAR"), help="board distance (m; the board is 225 mm)")
    ap.add_argument("--tilt", type=float, default=30.0, help="board tilt, rms degrees")
    ap.add_argument("--flat-board", action="store_true", help="hold the board flat")
    a = ap.parse_args()
    print(f"== fisheye start: boards {a.min_off_axis:g}–{a.max_off_axis:g}° off-axis, "
          f"{a.views[0]}–{a.views[1]} views, {a.trials} trials per lens; load "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    for fov in a.fov:
        cam = lens_camera(fov)
        ours = cv = undetermined = 0
        missed, seconds = [], []
        for trial in range(a.trials):
            rng = np.random.default_rng(1000 + trial)
            n = int(rng.integers(a.views[0], a.views[1] + 1))
            obj, img = off_axis_views(cam, rng, n, a.max_off_axis, a.min_off_axis,
                                      tuple(a.distance), a.tilt)
            img = [u + rng.normal(0, a.noise, u.shape) for u in img]
            ref = reference(cam, obj, img, a.flat_board)
            if ref is None:
                undetermined += 1
                continue
            t0 = time.perf_counter()
            try:
                r = calibrate_camera(obj, img, SIZE, lens="fisheye", flat_board=a.flat_board)
                ok = (abs(r.camera.fx - ref.params[0]) < r.std["fx"]
                      and 0.5 * r.rms**2 * r.n_points <= ref.cost + 0.5 * a.noise**2)
                why = (f"fx {r.camera.fx:.2f}, from the truth {ref.params[0]:.2f} (truth "
                       f"{cam.fx:.1f}); rms {r.rms:.3f} px")
            except CalibrationError as exc:
                ok, why = False, str(exc)[:100]
            seconds.append(time.perf_counter() - t0)
            ours += ok
            if not ok:
                missed.append(f"trial {trial} ({n} views): {why}")
            c = opencv_fisheye(obj, img, SIZE)
            cv += c is not None and abs(c[0] - ref.params[0]) < 0.5
        m = a.trials - undetermined
        print(f"{fov:5.0f}° (fx {cam.fx:.1f}): ours {ours}/{m}, cv2.fisheye {cv}/{m} "
              f"({undetermined} trials left out: fx not determined even from the truth); "
              f"ours {np.median(seconds):.2f} s median")
        for m in missed:
            print("   missed", m)


if __name__ == "__main__":
    main()
