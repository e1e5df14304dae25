"""Corners kept where the lens is strong: our detector against OpenCV's classic one.

For every image of a set where ``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` (5×5,
the flags of ``bench_detect_accuracy.py``) finds the whole board, the share of the board's
corners :func:`rig.targets.detect` keeps (each matched to OpenCV's corner of the same
place: a kept corner more than 1 px from it counts as a mismatch), the reasons of the
corners it drops (:func:`rig.detection.drops.reason_kind`) and the boards it misses.  Per
set, also the boards each finds at all and the time per frame of each (interleaved,
median of ``--repeats``), as a ratio ours / OpenCV.

Sets (each one skipped when its folder is missing):

- ``udacity``: ``../shared/data/udacity-camera-cal`` (20 real 1280×720 wide-lens views, 9×6).
- ``fisheye-left``, ``fisheye-right``: ``../shared/data/fisheye-stereo-960x600`` (29 real
  ~180° fisheye pairs, 9×6).
- ``synth-640``: rendered 640×480, k1 = −0.3, a 9×6 board at 0–50° tilt filling 15–40 % of
  the frame (a classic wide-lens set), with truth.
- ``synth-fisheye-160/180/190``: :func:`rig.synth.hard_views.hard_fisheye_views` (1280×1024,
  the bands 0–30°, 30–60°, 60–80° off-axis, 13×12 boards, blur, noise, JPEG 75) through a
  lens whose width spans 160°, 180° and 190°, with truth.

On rendered sets the errors of our kept corners against the renderer's truth (median, max,
corners beyond 0.5 px) and OpenCV's.  With ``--loo`` the real sets are calibrated leaving
one view out at a time (:func:`calibration.calibrate.calibrate_camera`, lens k1k2p1p2 for
udacity, fisheye for the fisheye sets, the 1280×720 views only) and each left-out view's
RMS is that of its pose alone with the trained intrinsics
(:func:`calibration.lens_selection.heldout_poses`): the median and mean over views, for our
corners and OpenCV's.

Measured 2026-12-22 (2 loaded cores; DETECTOR_VERSION 6 → 7): kept share udacity 89.7 → 99.5 %
(86 → 5 "off the prediction from its grid neighbours", 6 → 0 "too few verified neighbours"),
fisheye-left 96.5 → 100 %, fisheye-right 97.8 → 100 %, synth-640 100 → 100 %,
synth-fisheye-160 99.9 → 100 %, -180 100 → 100 %, -190 100 → 100 %; every board OpenCV finds
is found (and 3 + 1 + 3 real ones it misses).  Rendered sets: median 0.013–0.016 px, max
0.23 px, none beyond 0.5 px (OpenCV's: 0.048–0.053 px, max 0.45 px).  Leave-one-view-out on
the corners both versions keep: udacity mean 0.822 against 0.821 px, fisheye-left 0.161
against 0.161, fisheye-right 0.166 against 0.166 (OpenCV's corners: 0.912, 0.178, 0.211 on
their own).

Time, measured 2026-12-22 before and after the compiled per-corner loops and the search at
half size (:mod:`rig.targets.kernels`, DETECTOR_VERSION 7 → 8: corners within 5e-4 px of
7's, the same corners kept and dropped on every set, the same truth errors, and the same
held-out RMS as 7's to 3 decimals: udacity mean 0.875, fisheye-left 0.163, fisheye-right
0.169 px on each version's own corners), two runs of each in one session (before, after,
after, before) on 2 cores shared with four other sessions' test suites (load 10–14), ours /
OpenCV by this bench's interleaved median, wall (OpenCV's own threads; its wall time suffers
most from the load) and ``--cpu`` (CPU time, one OpenCV thread), the two runs' figures:
udacity 0.63, 0.67 → 0.17, 0.23× wall, 0.61, 0.69 → 0.22, 0.24× CPU; fisheye-left 1.50, 1.70
→ 0.34, 0.49×, 1.26, 1.44 → 0.44, 0.50×; fisheye-right 1.53, 1.59 → 0.45, 0.49×, 1.58, 1.61
→ 0.45, 0.42×; synth-640 4.67, 5.20 → 2.22, 1.98×, 5.03, 5.00 → 1.71, 1.83× (OpenCV: 2.9–3.7
ms CPU a frame on these easy 640×480 views, ours 5.0–5.6); synth-fisheye-160, -180, -190
wall 0.33, 0.45 → 0.16, 0.15×; 0.47, 0.48 → 0.25, 0.27×; 0.88, 0.81 → 0.29, 0.30×; CPU 0.41,
0.39 → 0.17, 0.17×; 0.57, 0.56 → 0.24, 0.26×; 0.76, 0.82 → 0.29, 0.31×.  Where ours spends a
frame now (CPU): fisheye-left ≈ 6.2 ms: the candidates at half size 1.5 (OpenCV's whole-
frame filters: blur, three second derivatives, dilation, peaks), the refinement and checks
2.9 (point symmetry 1.1, local maps 0.55, window planes 0.4, curvature 0.4, window sizes
0.25), the grid's seeds and growth 0.7, canonical order 0.25, sharpness 0.2, the rest Python
between the steps; udacity ≈ 9 ms (candidates 3.1, checks 3.5 of which window planes 1.0
over the large board's box); synth-640 ≈ 5.2 ms (checks 2.75, candidates 0.8).  Before
(CPU): udacity 24.6 ms (filters 8.2, growth 4.5, symmetry 2.7, curvature 2.7, local maps
2.0), fisheye-left 18.8 ms (filters 5.5, growth 4.8, symmetry 3.1).  The first detection of
a fresh install compiles the kernels (16.6 s CPU on the loaded machine), later processes
load numba's cache (0.3 s CPU).

    python tests/bench/bench_detect_wide.py [--sets udacity,fisheye-left,...] [--repeats 3]
        [--frames 24] [--loo] [--cpu] [--data ../shared/data] [--save ours.npz]
        [--against today.npz]

``--save`` keeps our corners of each set; ``--against`` such a file from another version of
the detector adds, with ``--loo``, that version's held-out RMS, and both scored on the corners
both keep (the same points: more corners kept at a sheet's bent border raise the RMS over
one's own corners without the calibration predicting any worse).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[2]), str(Path(__file__).resolve().parent)]

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from bench_detect_accuracy import classic_subpix, detect_times  # noqa: E402

from calibration.camera import CameraModel  # noqa: E402
from rig.detection.drops import reason_kind  # noqa: E402
from rig.targets import detect  # noqa: E402
from rig.targets.boards import parse_board  # noqa: E402

#: The shared data: ``../shared/data`` of the repository's root, or of its parent's (a
#: worktree under ``wt/``).
DATA = next((p / "shared" / "data" for p in Path(__file__).resolve().parents[2:5]
             if (p / "shared" / "data").is_dir()), Path("../shared/data"))
ALL_SETS = ("udacity", "fisheye-left", "fisheye-right", "synth-640", "synth-fisheye-160",
            "synth-fisheye-180", "synth-fisheye-190")


def fisheye_lens(fov_deg: float) -> CameraModel:
    """The hard fisheye camera (1280×1024, Kannala–Brandt) with its width spanning ``fov_deg``."""
    k = np.array([0.03, -0.006, 0.002, -0.0004])
    t = np.deg2rad(fov_deg / 2)
    f = 640.0 / (t * (1 + k @ t ** np.array([2, 4, 6, 8])))
    return CameraModel(f, f, 641.0, 509.0, dist=tuple(k), image_size=(1280, 1024),
                       lens="fisheye")


def synth_set(name: str, n: int, seed: int):
    """``(board, images, truths)`` of a rendered set, cached under /tmp as .npz."""
    from rig.synth.hard_views import HARD_BOARD, hard_chessboard_views, hard_fisheye_views

    cache = Path("/tmp/bench_detect_wide") / f"{name}-{n}-{seed}.npz"
    if name == "synth-640":
        spec = "chessboard:9x6:0.025"
    else:
        spec = HARD_BOARD
    if cache.exists():
        z = np.load(cache)
        return parse_board(spec), list(z["images"]), list(z["truth"])
    if name == "synth-640":
        views = hard_chessboard_views(n, seed=seed, board=spec, tilt_deg=(0.0, 50.0),
                                      area_fraction=(0.15, 0.4), blur_sigma=(0.3, 1.0))
    else:
        views = hard_fisheye_views(n, seed=seed, camera=fisheye_lens(float(name.split("-")[-1])))
    cache.parent.mkdir(exist_ok=True)
    images, truth = [v.image for v in views], [v.uv_true for v in views]
    np.savez_compressed(cache, images=np.array(images), truth=np.array(truth))
    return parse_board(spec), images, truth


def real_set(name: str, data: Path):
    """``(board, images, None, names)`` of a real set, or None when its folder is missing."""
    if name == "udacity":
        folder = data / "udacity-camera-cal"
        paths = sorted(folder.glob("calibration*.jpg"),
                       key=lambda p: int(p.stem.replace("calibration", "")))
    else:
        folder = data / "fisheye-stereo-960x600"
        side = name.split("-")[1]
        paths = sorted(folder.glob(f"{side}*.jpg"), key=lambda p: int(p.stem[len(side):]))
    if not paths:
        return None
    return (parse_board("chessboard:9x6:0.025"),
            [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths], None,
            [p.name for p in paths])


def best_order(uv_cv: np.ndarray, board, ref_uv: np.ndarray, ref_ids: np.ndarray):
    """OpenCV's corners (N, 2) re-ordered into the board's order under the grid symmetry
    that puts them nearest to ``ref_uv`` (the corners of ``ref_ids``)."""
    g = uv_cv.reshape(board.rows, board.cols, 2)
    cands = [g, g[::-1], g[:, ::-1], g[::-1, ::-1]]
    if board.rows == board.cols:
        cands += [c.transpose(1, 0, 2) for c in cands]
    cands = [c.reshape(-1, 2) for c in cands]
    return min(cands, key=lambda c: np.median(np.linalg.norm(c[ref_ids] - ref_uv, axis=1)))


def measure(board, images, truths):
    """Per image: ours, OpenCV's; the set's kept share, drops and truth errors."""
    n = board.n_points
    out = dict(cv_boards=0, our_boards=0, missed=[], kept=0, of=0, mismatch=0,
               drops=Counter(), err_ours=[], err_cv=[], corners_ours=[], corners_cv=[])
    for i, img in enumerate(images):
        d = detect(img, board)
        uv_cv = classic_subpix(img, board)
        out["our_boards"] += d.found
        truth = None if truths is None else truths[i]
        if d.found and truth is not None:
            out["err_ours"].append(np.linalg.norm(d.corners - truth[d.ids], axis=1))
        out["corners_ours"].append((d.corners, d.ids) if d.found else None)
        if uv_cv is None:
            out["corners_cv"].append(None)
            continue
        out["cv_boards"] += 1
        out["of"] += n
        if truth is not None:
            uv_cv = best_order(uv_cv, board, truth, np.arange(n))
            out["err_cv"].append(np.linalg.norm(uv_cv - truth, axis=1))
        elif d.found:
            uv_cv = best_order(uv_cv, board, d.corners, d.ids)
        out["corners_cv"].append((uv_cv, np.arange(n)))
        if not d.found:
            out["missed"].append(i)
            out["drops"][f"board not found: {reason_kind(d.reason)}"] += n
            continue
        out["kept"] += len(d.ids)
        out["mismatch"] += int(np.sum(np.linalg.norm(d.corners - uv_cv[d.ids], axis=1) > 1.0))
        for r in d.dropped_reasons:
            out["drops"][reason_kind(r)] += 1
        if len(d.ids) + len(d.dropped_ids) < n:
            out["drops"]["not found by the detector"] += n - len(d.ids) - len(d.dropped_ids)
    for k in ("err_ours", "err_cv"):
        out[k] = np.concatenate(out[k]) if out[k] else np.zeros(0)
    return out


def timing(board, images, repeats: int):
    """Median ms per frame of ours and OpenCV's, and the median of the per-repeat ratios."""
    t_ours, t_cv, ratios = detect_times(images, board, repeats)
    k = 1e3 / len(images)
    return k * statistics.median(t_ours), k * statistics.median(t_cv), statistics.median(ratios)


def cpu_timing(board, images, repeats: int):
    """:func:`timing` in CPU time of this process with one OpenCV thread (interleaved)."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        t_ours, t_cv, ratios = detect_times(images, board, repeats, time.process_time)
    finally:
        cv2.setNumThreads(threads)
    k = 1e3 / len(images)
    return k * statistics.median(t_ours), k * statistics.median(t_cv), statistics.median(ratios)


def leave_one_out(board, corners, size, lens: str, score=None):
    """Held-out RMS (px) of each view: its pose alone, intrinsics from the other views.

    ``corners`` per view ``(uv, ids)`` or None; ``score`` per view the ids to score the
    held-out view on (default: all of its own).
    """
    from calibration.calibrate import calibrate_camera
    from calibration.errors import CalibrationError
    from calibration.lens_selection import heldout_poses

    obj = board.object_points()
    keep = [i for i, c in enumerate(corners) if c is not None and len(c[1]) >= 8]
    rms = []
    for i in keep:
        train = [corners[j] for j in keep if j != i]
        uv, ids = corners[i]
        sel = np.ones(len(ids), bool) if score is None else np.isin(ids, score[i])
        if sel.sum() < 8:
            continue
        try:
            res = calibrate_camera([obj[c[1]] for c in train], [c[0] for c in train], size,
                                   lens=lens)
            rms.append(float(heldout_poses(res.camera, [obj[ids[sel]]], [uv[sel]])[2][0]))
        except CalibrationError as exc:
            print(f"  leave-one-out: view {i} failed ({exc})")
    return np.array(rms)


def _saved(path: Path | None, name: str):
    """A set's corners per view from ``--save``'s file, or None."""
    if path is None or not path.exists():
        return None
    z = np.load(path, allow_pickle=True)
    return list(z[name]) if name in z else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=",".join(ALL_SETS))
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--frames", type=int, default=24, help="views of each rendered set")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--loo", action="store_true", help="leave-one-view-out on the real sets")
    ap.add_argument("--cpu", action="store_true",
                    help="also the CPU time per frame with one OpenCV thread")
    ap.add_argument("--save", type=Path, default=None,
                    help="write our corners of every set to this .npz")
    ap.add_argument("--against", type=Path, default=None,
                    help="a --save file of another detector version: --loo also scores both "
                         "on the corners both keep")
    args = ap.parse_args()
    summary, saved = [], {}
    for name in args.sets.split(","):
        if name.startswith("synth"):
            board, images, truths = synth_set(name, args.frames, args.seed)
            names = None
        else:
            got = real_set(name, args.data)
            if got is None:
                print(f"{name}: no images under {args.data}, skipped")
                continue
            board, images, truths, names = got
        m = measure(board, images, truths)
        saved[name] = np.array(m["corners_ours"] + [None], dtype=object)[:-1]
        ms_ours, ms_cv, ratio = timing(board, images, args.repeats)
        share = m["kept"] / max(m["of"], 1)
        missed = ", ".join(names[i] if names else str(i) for i in m["missed"])
        print(f"\n{name}: {len(images)} images, {board.size_text}; boards found: ours "
              f"{m['our_boards']}, OpenCV {m['cv_boards']} (of OpenCV's, ours misses "
              f"{len(m['missed'])}{': ' + missed if missed else ''})")
        print(f"  kept {m['kept']} of the {m['of']} corners of OpenCV's boards: {100 * share:.1f} %"
              f" ({m['mismatch']} of them more than 1 px from OpenCV's)")
        for r, k in m["drops"].most_common():
            print(f"    {k:4d}× {r}")
        if truths is not None:
            for who in ("ours", "cv"):
                e = m["err_" + who]
                if len(e):
                    print(f"  vs truth, {'ours' if who == 'ours' else 'OpenCV'}: {len(e)} corners,"
                          f" median {np.median(e):.4f} px, max {e.max():.3f}, "
                          f"> 0.5 px {int((e > 0.5).sum())}")
        print(f"  time: ours {ms_ours:.1f} ms/frame, OpenCV {ms_cv:.1f} ms/frame, "
              f"ratio {ratio:.2f}×")
        cpu = ""
        if args.cpu:
            c_ours, c_cv, c_ratio = cpu_timing(board, images, args.repeats)
            print(f"  CPU time, one OpenCV thread: ours {c_ours:.1f} ms/frame, OpenCV "
                  f"{c_cv:.1f} ms/frame, ratio {c_ratio:.2f}×")
            cpu = f"{c_ratio:.2f}×"
        loo = ""
        if args.loo and truths is None:
            lens = "k1k2p1p2" if name == "udacity" else "fisheye"
            size = images[0].shape[::-1]
            same = [i for i, im in enumerate(images) if im.shape[::-1] == size]
            runs = {"ours": [m["corners_ours"][i] for i in same],
                    "OpenCV": [m["corners_cv"][i] for i in same]}
            other = _saved(args.against, name)
            if other is not None:
                runs[f"{args.against.name}"] = [other[i] for i in same]
            for who, corners in runs.items():
                rms = leave_one_out(board, corners, size, lens)
                print(f"  leave-one-view-out ({lens}), {who}: {len(rms)} views, held-out RMS "
                      f"median {np.median(rms):.3f} px, mean {rms.mean():.3f}")
                if who == "ours":
                    loo = f"{np.median(rms):.3f}"
            if other is not None:  # the same points scored: those both versions keep
                both = [np.intersect1d(a[1], b[1]) if a is not None and b is not None
                        else np.zeros(0, int) for a, b in zip(runs["ours"], runs[args.against.name],
                                                              strict=True)]
                for who in ("ours", args.against.name):
                    rms = leave_one_out(board, runs[who], size, lens, score=both)
                    print(f"  leave-one-view-out on the corners both keep, {who}: "
                          f"{len(rms)} views, median {np.median(rms):.3f} px, "
                          f"mean {rms.mean():.3f}")
        summary.append((name, share, m["our_boards"], m["cv_boards"], len(m["missed"]), ratio,
                        m["err_ours"], loo, cpu))
    if args.save:
        np.savez(args.save, **saved)
    print(f"\n{'set':20s} {'kept':>7s} {'boards':>9s} {'missed':>6s} {'time':>6s} "
          f"{'median':>7s} {'max':>6s} {'LOO':>6s} {'CPU':>6s}")
    for name, share, ours, cv, missed, ratio, e, loo, cpu in summary:
        med = f"{np.median(e):.4f}" if len(e) else "—"
        mx = f"{e.max():.3f}" if len(e) else "—"
        print(f"{name:20s} {100 * share:6.1f}% {ours:4d}/{cv:<4d} {missed:6d} {ratio:5.2f}× "
              f"{med:>7s} {mx:>6s} {loo:>6s} {cpu:>6s}")
    print("goals: kept ≥ 99 %, missed 0, time ≤ 0.50×, median ≤ 0.03 px, max ≤ 0.5 px")


if __name__ == "__main__":
    main()
