"""Free-running cameras on hand-held motion, rendered by OpenCV: what interpolation costs the rig.

Two cameras of :func:`rig.synth.render.default_rig` (768 × 576, 30 fps) watch a 9×6 board
moved by hand along four kinds of path (``handheld_render.hand_path``: smooth, jerky, fast,
rotating), rendered by the independent OpenCV renderer ``handheld_render.Renderer``
(projectPoints/remap, 2× supersampled, exposed over a quarter frame, 0.6 px optical blur,
2 grey levels of noise) and detected by the project's detector.  Three streams per run:
the left camera at ``k / 30`` s, the right camera free-running 7.4 frames later, and the
right camera *in sync* with the left (the reference: the same motion recorded with a
trigger).  Each free-running pair goes through the command's pass in time — a first
calibration, the board's velocities, :func:`rig.stereo.sync.estimate_offset` — then:

- ``before``: :func:`rig.stereo.sync.pair_at_instants` (quintic Lagrange, jerk check) at
  the motion's offset, as the command did first;
- ``no refine``: ``own`` at the motion's offset;
- ``own``: the offset refined by the stereo residuals
  (:func:`rig.detection.offset_refine.refine_offset`), then
  :func:`rig.detection.interpolation.pair_interpolated` (interpolant chosen per track by
  its held-out error, both cameras interpolated halfway between their frames, jerky
  instants and those too fast for the offset's σ left out) — each camera's own frames;
- ``cross all``: the same instants, each camera's corners fitted through its own frames and
  the other camera's mapped into it through the rig
  (:func:`rig.detection.cross_interpolation.pair_cross`), every pair kept, the covariance as
  the command had it (offset's σ, the frames the views share);
- ``cross`` (the command's): the same, the pairs faster than 1.5× the recording's median
  image speed left out (motion blur, :func:`rig.detection.cross_interpolation.blur_limit`)
  and the covariance raised to the views' residuals where they say more
  (:mod:`rig.stereo.residual_covariance`);
- ``sync``: the synchronized recording paired by index.

Each is calibrated (≤ 40 views evenly spread over its pairs, :func:`calibrate_stereo`) and
compared with the truth: rotation (°), baseline (%), left fx (%); also the RMS error (px)
of the pairs' disparities (right − left corners) against the true ones
(``cv2.projectPoints`` at the pairs' instants; the sync row's is the detector's own), and
the pairs kept.  Medians over seeds; the ratio free / sync is the goal's figure (≤ 1.5).
``rot/σ`` and ``base/σ``: RMS over the seeds of the error over the 1σ the result reports
(rotation ``|Δrvec| / |σ_rvec|``, baseline along T; 1 for an honest σ) with the offset's σ
in the covariance; the ``cross`` line below the table adds the noise the views share
through their frames (:func:`rig.stereo.interpolation_covariance.with_interpolation_noise`).
Detections are cached in ``--cache`` (default /tmp/bench_freerun), so a second run renders
nothing.

Measured (6 seeds, medians; the machine shared; ``÷ sync`` rotation and baseline, then
``disp. px``; the z columns are the errors over the 1σ with the shared frames' noise (and,
for ``cross``, the residuals'), RMS over the seeds and, in brackets, the median |z|)::

    path      own (each camera's)   cross all (before)            cross (after)
    smooth    0.79  1.01  0.0079    0.66  0.82  0.0056            0.73  0.54  0.0056
    jerky     2.23  2.66  0.0169    0.59  1.51  0.0065            1.26  0.45  0.0065
    fast      0.64  1.34  0.0084    0.72  0.79  0.0058            0.86  0.57  0.0057
    rotating  1.34  0.66  0.0091    0.77  0.64  0.0062            0.72  0.62  0.0062

    rot/σ, base/σ  cross all (before)          cross (after)              sync
    smooth         1.05 (1.01)  0.99 (0.62)    0.86 (0.87)  0.74 (0.38)   1.02  0.55
    jerky          0.57 (0.61)  0.94 (0.90)    1.02 (0.79)  0.26 (0.16)   1.12  1.06
    fast           0.90 (0.51)  1.59 (1.17)    0.80 (0.42)  0.88 (0.56)   0.48  0.97
    rotating       0.97 (0.71)  1.87 (0.73)    0.82 (0.74)  0.88 (0.63)   0.64  1.27

Per seed, base/σ before → after: fast +0.21 +2.29 −2.07 −0.26 −2.33 −0.18 → −0.12 +1.48
−0.97 −0.00 −1.20 −0.14; rotating −0.79 −3.62 −0.66 −0.48 +0.50 +2.54 → −0.78 −1.44 −0.48
+0.09 −0.37 +1.25.  Pairs kept (median) 108 → 102, 52 → 29, 66 → 60, 107 → 86; on jerky
paths the fast half of a stop-and-go (20–30 px a frame against 1–5 at the stops) is the
part left out, which costs its rotation (0.0024 → 0.0052°) and gives its baseline
(0.0043 → 0.0013 %).  Cross's absolute errors after: rotation 0.0022, 0.0052, 0.0018,
0.0033°, baseline 0.0008, 0.0013, 0.0025, 0.0043 %.

Seeds 6–7 (rendered after the limits were chosen on 0–5; fast and rotating only), before →
after: fast ÷ sync 1.07/0.68 → 1.41/0.85, z RMS 0.76/0.57 → 0.80/0.72; rotating 0.77/1.02
→ 0.85/0.65, z RMS 0.83/1.46 → 0.86/0.90.

Why the baseline's σ was too small on fast and rotating paths (``cross all``): not the
offset (its σ, 1e-5 frame, adds 0.0002° and nothing to the baseline), nor the first rig
(the pairs mapped through the true rig change the baseline by < 0.0005 %), nor the
interpolation's bias (true corners at the nodes: ≤ 0.002 %), nor the mapped frames' noise
(the mapped frames from the true corners, the own frames detected: the same error).  The
detector's errors against the mid-exposure truth are 0.0067, 0.0109, 0.0174, 0.0091 px RMS
(smooth, jerky, fast, rotating) where the board's rows say 0.0061–0.0065: the rest is smooth
over the board (an affine fit per frame takes 0.0026–0.0162 px of it) and in time (lag-one
correlation 0.11–0.81), the blurred board found where its exposure put it.  Split view by
view (each view's linear response to its corners' true errors, summing to the error to
1e-4 %), the fastest quarter of the views gives −0.035 of rotating seed 1's −0.031 % and
−0.0069 of fast seed 2's −0.0083 %; the same errors shuffled between frames, between corners
or drawn afresh with their RMS give 0.004 % (σ reported 0.0086 %).  The synchronized
recording shares it (rotating seed 1: −0.028 %, z −2.5).

Run: ``python tests/bench/bench_freerun.py [--seeds 3] [--kinds smooth,jerky,fast,rotating]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

# this worktree's packages, and the renderer beside this file
sys.path[:0] = [str(Path(__file__).resolve().parents[2]), str(Path(__file__).resolve().parent)]

from handheld_render import PATH_KINDS, Renderer, hand_path, true_corners  # noqa: E402

from calibration import CalibrationError, calibrate_stereo  # noqa: E402
from calibration.poses import rvec_from_rotation  # noqa: E402
from rig.detection.cross_interpolation import pair_cross  # noqa: E402
from rig.detection.interpolation import pair_interpolated  # noqa: E402
from rig.detection.offset_refine import refine_offset  # noqa: E402
from rig.detection.synchronized import _board_velocities  # noqa: E402
from rig.stereo.interpolation_covariance import with_interpolation_noise  # noqa: E402
from rig.stereo.offset_covariance import with_offset_uncertainty  # noqa: E402
from rig.stereo.sync import SyncError, Track, estimate_offset, pair_at_instants  # noqa: E402
from rig.synth.render import default_rig  # noqa: E402
from rig.targets.boards import parse_board  # noqa: E402
from rig.targets.detector import detect  # noqa: E402
from rig.targets.pairs import Corners, shared_corners  # noqa: E402

BOARD = parse_board("chessboard:9x6:0.035")
RIG = default_rig()
T_RIGHT_LEFT = np.eye(4)
T_RIGHT_LEFT[:3, :3], T_RIGHT_LEFT[:3, 3] = RIG.R, RIG.T
FPS, N_FRAMES, OFFSET_FRAMES = 30.0, 120, 7.4
EXPOSURE = 0.25 / FPS


def _render_stream(renderer, path, T_cam_left, instants, rng, n_sub):
    """Detections and true corners of one camera at ``instants`` (exposure mid-points)."""
    ids, corners, truth = [], [], []
    for t in instants:
        sub = t + EXPOSURE * ((np.arange(n_sub) + 0.5) / n_sub - 0.5)
        img = renderer.render(T_cam_left @ path(sub), noise=2.0, blur=0.6, rng=rng)
        d = detect(img, BOARD)
        ok = d.found
        ids.append(np.asarray(d.ids, np.int64) if ok else np.zeros(0, np.int64))
        corners.append(np.asarray(d.corners, float) if ok else np.zeros((0, 2)))
        truth.append(true_corners(renderer.camera, T_cam_left @ path(t)[0], BOARD))
    return ids, corners, np.stack(truth)


def recording(kind: str, seed: int, cache: Path, renderers) -> dict:
    """The three streams of one run (cached as .npz): ids/corners per frame, true corners."""
    f = cache / f"{kind}_{seed}.npz"
    if f.exists():
        z = np.load(f, allow_pickle=True)
        return {k: z[k].item() if z[k].dtype == object and z[k].shape == () else z[k]
                for k in z.files}
    rng = np.random.default_rng(1000 + seed)
    n = N_FRAMES
    path = _path(kind, seed)
    s = np.arange(n) / FPS
    speed = 25.0 if kind == "fast" else 10.0
    n_sub = int(np.clip(np.ceil(speed * EXPOSURE * FPS / 1.5), 2, 6))
    out = {}
    for name, (cam, T, inst) in {"left": ("left", np.eye(4), s),
                                 "right": ("right", T_RIGHT_LEFT, s - OFFSET_FRAMES / FPS),
                                 "sync": ("right", T_RIGHT_LEFT, s)}.items():
        ids, corners, truth = _render_stream(renderers[cam], path, T, inst, rng, n_sub)
        out[name] = {"ids": ids, "corners": corners}
        out[name + "_truth"] = truth
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(f, **{k: (np.array(v, dtype=object) if isinstance(v, dict) else v)
                   for k, v in out.items()})
    return out


def _track(stream) -> Track:
    return Track(np.arange(N_FRAMES) / FPS, list(stream["ids"]), list(stream["corners"]))


def _selected(pairs):
    return [pairs[i] for i in np.unique(np.linspace(0, len(pairs) - 1,
                                                    min(40, len(pairs))).astype(int))]


def calibrate(pairs):
    X = BOARD.object_points()
    sel = _selected(pairs)
    return calibrate_stereo([X[p[1]] for p in sel], [p[2] for p in sel], [p[3] for p in sel],
                            RIG.left.image_size)


def offset_share(result, pairs, shifts, std) -> tuple[float, float, object]:
    """1σ of the rotation (°): the noise's alone, and what the offset's σ adds to it; and
    the result with the offset's σ in its covariance."""
    X = BOARD.object_points()
    sel = _selected(pairs)
    widened, added = with_offset_uncertainty(
        result, [X[p[1]] for p in sel], [p[2] for p in sel], [p[3] for p in sel],
        [shifts[p[0]][1] for p in sel], std, [shifts[p[0]][0] for p in sel])
    return (float(np.degrees(np.linalg.norm(result.std["rvec"]))), added["rotation_deg"],
            widened)


def z_scores(got) -> np.ndarray:
    """(rotation, baseline) errors over their 1σ: the rotation's as ``|Δrvec| / |σ_rvec|``
    (RMS 1 for a true covariance), the baseline's along T."""
    d_rv = rvec_from_rotation(got.R @ RIG.R.T)
    T = np.asarray(got.T, float).reshape(3)
    u = T / np.linalg.norm(T)
    cov_T = np.asarray(got.covariance)[-3:, -3:]
    return np.array([np.linalg.norm(d_rv) / np.linalg.norm(got.std["rvec"]),
                     (np.linalg.norm(T) - np.linalg.norm(RIG.T)) / np.sqrt(u @ cov_T @ u)])


def errors(got):
    """(rotation °, baseline %, fx %) against the truth, NaN when it failed."""
    if got is None:
        return np.full(3, np.nan)
    return np.array([np.degrees(np.linalg.norm(rvec_from_rotation(got.R @ RIG.R.T))),
                     100 * abs(np.linalg.norm(got.T) / np.linalg.norm(RIG.T) - 1),
                     100 * abs(got.left.fx / RIG.left.fx - 1)])


def _disparity_rms(pairs, instants, path) -> float:
    """RMS error (px per coordinate) of the pairs' disparities ``uv_right − uv_left``
    against the true ones at the pairs' instants (what the extrinsics are made of)."""
    d = []
    for k, ids, uv_l, uv_r in pairs:
        T = path(instants[k])[0]
        true = (true_corners(RIG.right, T_RIGHT_LEFT @ T, BOARD)
                - true_corners(RIG.left, T, BOARD))[ids]
        d.append((uv_r - uv_l) - true)
    return float(np.sqrt(np.mean(np.concatenate(d) ** 2))) if d else np.nan


def pairing_methods():
    """name → f(left Track, right Track, estimate, refined) -> (pairs, instants, shifts,
    (each pair's own frames and weights, both cameras' noise) or None);
    ``estimate`` the motion's offset and σ, ``refined`` the stereo residuals' (offset s,
    σ s, the last pass's calibration)."""
    def before(lt, rt, est, fine):
        pairs, _ = pair_at_instants(lt, rt, est[0])
        return pairs, {p[0]: lt.times[p[0]] for p in pairs}, None, None

    def own(lt, rt, off_std, **kw):
        pairs, _, info = pair_interpolated(lt, rt, *off_std,
                                           object_points=BOARD.object_points(), **kw)
        return pairs, info.instants, info.velocity, None

    def cross(lt, rt, est, fine, max_speed_px=None, residuals=True):
        pairs, _, info = pair_cross(lt, rt, fine[0], fine[1], BOARD.object_points(),
                                    RIG.left.image_size, stereo=fine[2],
                                    iterations=1 if fine[2] is not None else 2,
                                    max_speed_px=max_speed_px)
        return pairs, info.instants, info.velocity, (
            info.cross.weights, (info.choice_left.noise_px, info.choice.noise_px),
            residuals, info.cross.n_blurred)

    return {"before": before,
            "no refine": lambda lt, rt, est, fine: own(lt, rt, est),
            "own": lambda lt, rt, est, fine: own(lt, rt, fine[:2]),
            "cross all": lambda lt, rt, est, fine: cross(lt, rt, est, fine, np.inf, False),
            "cross": cross}


def _path(kind: str, seed: int):
    return hand_path(kind, BOARD, RIG.left, seed, FPS, -1.0, N_FRAMES / FPS + 1.0)


def run(kind: str, seed: int, cache: Path, renderers) -> dict:
    rec = recording(kind, seed, cache, renderers)
    path = _path(kind, seed)
    left, right, sync = _track(rec["left"]), _track(rec["right"]), _track(rec["sync"])
    out = {}
    sync_pairs = [(k, *shared_corners(Corners(left.ids[k], left.corners[k]),
                                      Corners(sync.ids[k], sync.corners[k])))
                  for k in range(N_FRAMES) if len(left.ids[k]) and len(sync.ids[k])]
    try:
        res = calibrate(sync_pairs)
        out["sync"] = (errors(res), len(sync_pairs),
                       _disparity_rms(sync_pairs, {p[0]: left.times[p[0]] for p in sync_pairs},
                                      path))
        out["z_sync"] = z_scores(res)
        out["res_sync"] = (res, sync_pairs)
    except CalibrationError:
        out["sync"] = (errors(None), len(sync_pairs), np.nan)
    size = SimpleNamespace(image_size=RIG.left.image_size)
    t0 = time.perf_counter()
    try:
        t_l, v_l = _board_velocities(size, left, BOARD, "left")
        t_r, v_r = _board_velocities(size, right, BOARD, "right")
        est = estimate_offset(t_l, v_l, t_r, v_r, 1 / FPS)
    except SyncError as exc:
        print(f"  {kind} seed {seed}: {exc}")
        return out
    out["offset_err"] = abs(est.offset_frames - OFFSET_FRAMES)
    out["offset_std"] = est.std_frames
    out["t_offset"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    got = refine_offset(left, right, est.offset, est.std, BOARD.object_points(),
                        RIG.left.image_size)
    fine = (got.offset, got.std, got.stereo)
    out["t_refine"] = time.perf_counter() - t0
    out["refined_err"] = abs(got.offset * FPS - OFFSET_FRAMES)
    out["refined_std"] = got.std * FPS
    for name, pair in pairing_methods().items():
        t0 = time.perf_counter()
        pairs, instants, shifts, shared = pair(left, right, (est.offset, est.std), fine)
        t_pair = time.perf_counter() - t0
        try:
            res = calibrate(pairs)
            e = errors(res)
            if shifts is not None:
                *out["sigma_" + name], widened = offset_share(
                    res, pairs, shifts, fine[1] if name != "no refine" else est.std)
                out["z_" + name] = z_scores(widened)
            if shared is not None:
                sel = _selected(pairs)
                X = BOARD.object_points()
                widened, added = with_interpolation_noise(
                    widened, [X[p[1]] for p in sel], [p[2] for p in sel],
                    [p[3] for p in sel], [p[1] for p in sel],
                    [shared[0].get(p[0]) for p in sel], shared[1], residuals=shared[2])
                out["n_blurred_" + name] = shared[3]
                out["z_" + name + " shared"] = z_scores(widened)
                out["res_" + name] = (widened, pairs)
                out["sigma_" + name].append(added["rotation_deg_after"])
        except CalibrationError:
            e = errors(None)
        out[name] = (e, len(pairs), _disparity_rms(pairs, instants, path))
        out["t_" + name] = t_pair
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--kinds", default=",".join(PATH_KINDS))
    ap.add_argument("--cache", type=Path, default=Path("/tmp/bench_freerun"))
    args = ap.parse_args()
    renderers = {"left": Renderer(RIG.left, BOARD), "right": Renderer(RIG.right, BOARD)}
    kinds = args.kinds.split(",")
    print(f"{N_FRAMES} frames at {FPS:g} fps, right {OFFSET_FRAMES} frames after the left, "
          f"OpenCV renderer; medians over {args.seeds} seeds; errors against the truth")
    print(f"{'path':<9}{'pairing':<10}{'rotation °':>11}{'baseline %':>11}{'fx %':>8}"
          f"{'pairs':>7}{'disp. px':>10}{'÷ sync rot':>11}{'÷ sync base':>12}"
          f"{'rot/σ':>7}{'base/σ':>8}")
    for kind in kinds:
        runs = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            t0 = time.perf_counter()
            runs.append(run(kind, seed, args.cache, renderers))
            r = runs[-1]
            print(f"  ({kind} seed {seed}: {time.perf_counter() - t0:.1f} s, offset error "
                  f"{r.get('offset_err', np.nan):.4f} ± {r.get('offset_std', np.nan):.4f} "
                  f"frames from the motion, {r.get('refined_err', np.nan):.5f} ± "
                  f"{r.get('refined_std', np.nan):.5f} refined in "
                  f"{r.get('t_refine', np.nan):.1f} s)", flush=True)
        ref = np.nanmedian([r["sync"][0] for r in runs], axis=0)
        for name in ["sync", *pairing_methods()]:
            got = [r[name] for r in runs if name in r]
            if not got:
                continue
            e = np.nanmedian([g[0] for g in got], axis=0)
            # RMS over the seeds of the errors over the 1σ the result reports
            z = [r["z_" + name] for r in runs if "z_" + name in r]
            z = np.sqrt(np.mean(np.square(z), axis=0)) if z else np.full(2, np.nan)
            print(f"{kind:<9}{name:<10}{e[0]:>11.4f}{e[1]:>11.4f}{e[2]:>8.4f}"
                  f"{np.median([g[1] for g in got]):>7.0f}"
                  f"{np.nanmedian([g[2] for g in got]):>10.4f}"
                  f"{e[0] / ref[0]:>11.2f}{e[1] / ref[1]:>12.2f}{z[0]:>7.2f}{z[1]:>8.2f}",
                  flush=True)
        for name in ("cross all", "cross"):
            sig = [r["sigma_" + name] for r in runs if "sigma_" + name in r]
            if not sig:
                continue
            sig = np.median(sig, axis=0)
            zs = np.array([r["z_" + name + " shared"] for r in runs
                           if "z_" + name + " shared" in r])
            z, zm = np.sqrt(np.mean(zs ** 2, axis=0)), np.median(np.abs(zs), axis=0)
            print(f"{kind:<9}{name}: rotation 1σ {sig[0]:.4f}° from the corners' noise, "
                  f"{sig[1]:.4f}° from the offset's σ (median refined offset σ "
                  f"{np.median([r.get('refined_std', np.nan) for r in runs]):.5f} frames), "
                  f"{sig[2]:.4f}° with the frames the views share"
                  f"{' and the residuals' if name == 'cross' else ''}: rot/σ RMS {z[0]:.2f} "
                  f"(median |z| {zm[0]:.2f}), base/σ RMS {z[1]:.2f} (median {zm[1]:.2f}); "
                  f"per seed base/σ {' '.join(f'{v:+.2f}' for v in zs[:, 1])}; pairs left "
                  f"out for blur (median) "
                  f"{np.median([r.get('n_blurred_' + name, 0) for r in runs]):.0f}",
                  flush=True)


if __name__ == "__main__":
    main()
