"""Free-running cameras 7.4 frames apart: what each way of pairing costs the rig.

Corners are exact projections of a smooth board path (rig.synth.motion) at each camera's own
instants plus 0.05 px noise, 120 frames at 30 fps, over several seeds.  Peers, measured in
the same run against a calibration of the same views recorded in sync:

- ``whole frames``: the best whole-frame shift (the coarse search alone, frame i with frame
  i + 7: a 0.4-frame leftover);
- ``auto``: :func:`rig.stereo.sync.estimate_offset` + :func:`rig.stereo.sync.pair_at_instants`.

Prints medians of the offset error, the baseline, rotation and fx errors, and the time of
the offset estimate.  Run: ``python tests/bench/bench_sync.py [--seeds 5]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from calibration import CalibrationError, calibrate_stereo
from calibration.poses import rvec_from_rotation
from rig.stereo.sync import Track, board_poses, body_velocities, estimate_offset, pair_at_instants
from rig.synth.motion import projected_track, smooth_board_path
from rig.synth.render import default_rig
from rig.targets.boards import parse_board

BOARD = parse_board("chessboard:9x6:0.035")
RIG = default_rig()
T_RIGHT_LEFT = np.eye(4)
T_RIGHT_LEFT[:3, :3], T_RIGHT_LEFT[:3, 3] = RIG.R, RIG.T


def track(path, camera, T_cam_left, instants, stamps, sigma, rng) -> Track:
    return projected_track(path, BOARD, camera, T_cam_left, instants, stamps, sigma, rng)


def calibrate(pairs):
    X = BOARD.object_points()
    sel = pairs[:: max(1, len(pairs) // 40)]
    return calibrate_stereo([X[p[1]] for p in sel], [p[2] for p in sel], [p[3] for p in sel],
                            RIG.left.image_size)


def errors(got, ref):
    if got is None:
        return np.nan, np.nan, np.nan
    return (100 * abs(np.linalg.norm(got.T) / np.linalg.norm(ref.T) - 1),
            np.degrees(np.linalg.norm(rvec_from_rotation(got.R @ ref.R.T))),
            100 * abs(got.left.fx / ref.left.fx - 1))


def run_seed(seed: int, frames: float = 7.4, fps: float = 30.0, n: int = 120,
             sigma: float = 0.05) -> dict:
    rng = np.random.default_rng(seed)
    path = smooth_board_path(RIG, BOARD, -1.0, n / fps + 1.0, fps, 10.0, seed=seed)
    s = np.arange(n) / fps
    left = track(path, RIG.left, np.eye(4), s, s, sigma, rng)
    right = track(path, RIG.right, T_RIGHT_LEFT, s - frames / fps, s, sigma, rng)
    in_sync = track(path, RIG.right, T_RIGHT_LEFT, s, s, sigma, rng)
    t0 = time.perf_counter()
    vel = []
    for tr, cam in ((left, RIG.left), (right, RIG.right)):
        rv, tv = board_poses(cam, [BOARD.object_points()[i] for i in tr.ids], tr.corners)
        vel.append(body_velocities(tr.times, rv, tv, 0.3))
    est = estimate_offset(*vel[0], *vel[1], period=1 / fps)
    t_est = time.perf_counter() - t0
    pairs, _ = pair_at_instants(left, right, est.offset)
    ref = calibrate([(k, ids, uv_l, in_sync.corners[k][ids]) for k, ids, uv_l, _ in pairs])
    shift = int(round(est.coarse * fps))
    whole = [(k, left.ids[k], left.corners[k], right.corners[k + shift]) for k, *_ in pairs
             if 0 <= k + shift < n and len(right.ids[k + shift])]
    out = {"auto": errors(calibrate(pairs), ref), "offset_err": abs(est.offset_frames - frames),
           "t_est": t_est}
    try:
        out["whole frames"] = errors(calibrate(whole), ref)
    except CalibrationError:
        out["whole frames"] = (np.nan, np.nan, np.nan)  # did not converge
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    runs = [run_seed(s) for s in range(args.seeds)]
    print(f"{args.seeds} seeds, 120 frames at 30 fps, 7.4 frames apart, 0.05 px noise")
    print(f"offset error: median {np.median([r['offset_err'] for r in runs]):.4f} frames, "
          f"estimate in median {np.median([r['t_est'] for r in runs]):.2f} s")
    print(f"{'pairing':<14}{'baseline %':>12}{'rotation °':>12}{'fx %':>10}  (medians vs sync)")
    for key in ("whole frames", "auto"):
        e = np.array([r[key] for r in runs])
        fails = int(np.isnan(e[:, 0]).sum())
        med = np.nanmedian(e, axis=0) if fails < len(e) else [np.nan] * 3
        print(f"{key:<14}{med[0]:>12.3f}{med[1]:>12.4f}{med[2]:>10.3f}"
              + (f"  ({fails} did not converge)" if fails else ""))
    a = np.nanmedian([r["auto"] for r in runs], axis=0)
    w = np.nanmedian([r["whole frames"] for r in runs], axis=0)
    print(f"ratio whole frames / auto: baseline {w[0] / a[0]:.0f}×, rotation {w[1] / a[1]:.0f}×")


if __name__ == "__main__":
    main()
