"""Where the free-running baseline's error comes from, on the hand-held bench's renders.

For each path and seed of ``bench_freerun.py`` (its cached renders, every pair kept):

- the detections' errors against the mid-exposure truth: RMS, what the board's rows say
  (:func:`rig.detection.interpolation.spatial_noise`), the part an affine fit per frame
  takes (smooth over the board), the lag-one correlation between frames (smooth in time);
- the baseline's error split view by view (each view's first-order response to its
  corners' true errors, :func:`rig.stereo.residual_covariance.view_influences`), summed by
  quartile of the views' image speed, slow to fast;
- the spread of the baseline's error with the same detection errors shuffled between
  frames, between corners, or drawn afresh with their RMS (no structure left), against the
  1σ the command reports (``cross``, every pair kept).

Measured (figures in ``bench_freerun.py``'s docstring): the structured part of the errors,
the fastest views' most of all, is the error the noise model left out.

Run: ``python tests/bench/bench_freerun_causes.py [--seeds 3] [--kinds fast,rotating]
[--shuffles 8]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[2]), str(Path(__file__).resolve().parent)]

import bench_freerun as bf  # noqa: E402

from rig.detection.cross_interpolation import pair_cross  # noqa: E402
from rig.detection.interpolation import spatial_noise  # noqa: E402
from rig.detection.offset_refine import refine_offset  # noqa: E402
from rig.stereo.residual_covariance import view_influences  # noqa: E402
from rig.stereo.sync import Track  # noqa: E402

X = bf.BOARD.object_points()


def error_structure(track: Track, truth: np.ndarray) -> tuple:
    """(RMS, board rows' σ, affine part RMS, lag-one correlation) of a track's errors."""
    full = [k for k, i in enumerate(track.ids) if len(i) == len(X)]
    E = np.stack([track.corners[k] - truth[k] for k in full])
    A = np.c_[np.ones(len(X)), X[:, :2]]
    smooth = np.einsum("ij,fjd->fid", A @ np.linalg.pinv(A), E)
    nxt = [j for j, k in enumerate(full[:-1]) if full[j + 1] == k + 1]
    a, b = E[nxt], E[[j + 1 for j in nxt]]
    return (float(np.sqrt(np.mean(E ** 2))), spatial_noise(track, X),
            float(np.sqrt(np.mean(smooth ** 2))),
            float(np.sum(a * b) / np.sqrt(np.sum(a ** 2) * np.sum(b ** 2))))


def _with_errors(track: Track, truth, errors) -> Track:
    return Track(track.times, list(track.ids),
                 [truth[k][i] + e for k, (i, e) in enumerate(zip(track.ids, errors,
                                                                 strict=True))])


def shuffled(track: Track, truth, mode: str, rng) -> list:
    """The track's errors shuffled between full frames ("time"), between the corners of each
    frame ("space"), or drawn afresh with their RMS ("iid")."""
    E = [c - truth[k][i] for k, (i, c) in enumerate(zip(track.ids, track.corners,
                                                          strict=True))]
    full = [k for k, i in enumerate(track.ids) if len(i) == len(X)]
    out = list(E)
    if mode == "time":
        for a, b in zip(full, rng.permutation(full), strict=True):
            out[a] = E[b]
    elif mode == "space":
        for k in full:
            out[k] = E[k][rng.permutation(len(X))]
    else:
        s = np.sqrt(np.mean(np.concatenate([E[k] for k in full]) ** 2))
        out = [rng.normal(0, s, e.shape) for e in E]
    return out


def _baseline_pct(res) -> float:
    return 100 * (np.linalg.norm(res.T) / np.linalg.norm(bf.RIG.T) - 1)


def one(kind: str, seed: int, cache: Path, n_shuffles: int) -> None:
    rec = bf.recording(kind, seed, cache, None)
    path = bf._path(kind, seed)
    L, R = bf._track(rec["left"]), bf._track(rec["right"])
    for name, tr in (("left", L), ("right", R)):
        rms, rows, smooth, lag1 = error_structure(tr, rec[name + "_truth"])
        print(f"  {kind} {seed} {name}: errors {rms:.4f} px RMS, the rows say {rows:.4f}, "
              f"affine per frame {smooth:.4f}, lag-one correlation {lag1:.2f}")
    got = refine_offset(L, R, bf.OFFSET_FRAMES / bf.FPS, 1e-4, X, bf.RIG.left.image_size)

    def cross(left, right):
        pairs, _, info = pair_cross(left, right, got.offset, got.std, X,
                                    bf.RIG.left.image_size, stereo=got.stereo, iterations=1,
                                    max_speed_px=np.inf)
        return pairs, info, bf.calibrate(pairs)

    pairs, info, res = cross(L, R)
    sel = bf._selected(pairs)
    E = np.zeros((len(sel), 4, max(len(p[1]) for p in sel)))
    for v, (k, ids, a, b) in enumerate(sel):
        M = path(info.instants[k])[0]
        E[v, :2, :len(ids)] = (a - bf.true_corners(bf.RIG.left, M, bf.BOARD)[ids]).T
        E[v, 2:, :len(ids)] = (b - bf.true_corners(bf.RIG.right, bf.T_RIGHT_LEFT @ M,
                                                   bf.BOARD)[ids]).T
    g = view_influences(res, [X[p[1]] for p in sel], [p[2] for p in sel],
                        [p[3] for p in sel], errors=E)
    T = np.asarray(res.T, float).reshape(3)
    d_base = 100 * g[:, -3:] @ (T / np.linalg.norm(T)) / np.linalg.norm(bf.RIG.T)
    speed = np.array([info.cross.speed_px[p[0]] for p in sel])
    quarters = np.array_split(np.argsort(speed), 4)
    print(f"  {kind} {seed}: baseline error {_baseline_pct(res):+.4f} % (first order "
          f"{d_base.sum():+.4f}); by speed quartile, slow → fast: "
          + " ".join(f"{d_base[q].sum():+.4f}" for q in quarters)
          + f" (speeds {speed[quarters[0]].max():.1f} | {speed[quarters[1]].max():.1f} | "
            f"{speed[quarters[2]].max():.1f} | ≤ {speed.max():.1f} px per frame)")
    rng = np.random.default_rng(seed)
    spread = {}
    for mode in ("time", "space", "iid"):
        b = []
        for _ in range(n_shuffles):
            lt, rt = (_with_errors(tr, rec[n + "_truth"], shuffled(tr, rec[n + "_truth"],
                                                                    mode, rng))
                      for tr, n in ((L, "left"), (R, "right")))
            b.append(_baseline_pct(cross(lt, rt)[2]))
        spread[mode] = float(np.std(b, ddof=1))
    print(f"  {kind} {seed}: baseline's spread with the errors shuffled between frames "
          f"{spread['time']:.4f} %, between corners {spread['space']:.4f} %, drawn afresh "
          f"{spread['iid']:.4f} %", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--kinds", default="fast,rotating")
    ap.add_argument("--shuffles", type=int, default=8)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/bench_freerun"))
    args = ap.parse_args()
    for kind in args.kinds.split(","):
        for seed in range(args.seeds):
            one(kind, seed, args.cache, args.shuffles)


if __name__ == "__main__":
    main()
