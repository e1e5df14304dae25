"""Chessboard corner accuracy on hard synthetic views, against OpenCV's detectors.

Renders ``--frames`` seeded views of :mod:`rig.synth.hard_views` (640×480, k1 = −0.3,
60–70° tilt, a 13×12 board filling about a quarter of the frame, blur, noise, JPEG 75) and
measures every returned corner against the renderer's truth for :func:`rig.targets.detect`
(corners matched by their ids: an ordering mistake counts as an error),
``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` (11×11 window) and
``cv2.findChessboardCornersSB`` (NORMALIZE | EXHAUSTIVE | ACCURACY) (OpenCV's corners matched
under the grid symmetry that fits them best: their order is not judged).  Times ``detect``
against classic + cornerSubPix over the first ``--time-frames`` frames, interleaved, median
of ``--repeats``.  Prints a table of the goals; with ``--udacity DIR`` also the views and
corners each detector returns on the real wide-lens set and the calibration RMS each gives
(``cv2.calibrateCamera``, k1 k2 p1 p2, the views of the nominal 1280×720 size).

``--lens fisheye`` measures the same on :func:`rig.synth.hard_views.hard_fisheye_views`
instead (1280×1024, 180° across the width, Kannala–Brandt; as many boards with their centre
0–30°, 30–60° and 60–80° off-axis; 10–60° tilt, squares of 8–20 px, the same blur, noise and
JPEG), and adds the table by band: views found by the board centre's angle off-axis,
corner errors by each corner's own angle (its truth pixel's ray).

With ``--opencv-pairs DIR`` (OpenCV's ``samples/data``, real 640×480 9×6 pairs) it also
counts the images and pairs each finds and gives ``cv2.stereoCalibrate``'s RMS with the
``stereo_calib`` sample's flags from our corners and from the sample's own (classic +
``cornerSubPix`` with its 11 half-window).  Measured 2026-12-21: ours 26/26 images, 13/13
pairs, 0.4416 px; the sample's 26/26, 13/13, 0.6050 px.

    python tests/bench/bench_detect_accuracy.py [--frames 300] [--seed 0] [--repeats 5]
        [--udacity ../shared/data/udacity-camera-cal] [--lens fisheye]
        [--opencv-pairs opencv/samples/data]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from rig.synth.hard_views import (  # noqa: E402
    FISHEYE_BANDS,
    HARD_BOARD,
    hard_camera,
    hard_chessboard_views,
    hard_fisheye_camera,
    hard_fisheye_views,
)
from rig.targets import detect  # noqa: E402
from rig.targets.boards import parse_board  # noqa: E402
from rig.targets.saddles import verified_corners  # noqa: E402

CRIT = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY


def classic_subpix(img, board):
    """OpenCV's classic detector + cornerSubPix (5×5): corners (N, 2) in its order, or None."""
    ok, c = cv2.findChessboardCorners(
        img, (board.cols, board.rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH
        | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK)
    if not ok:
        return None
    return cv2.cornerSubPix(img, c, (5, 5), (-1, -1), CRIT).reshape(-1, 2).astype(float)


def sb(img, board):
    ok, c = cv2.findChessboardCornersSB(img, (board.cols, board.rows), flags=SB_FLAGS)
    return c.reshape(-1, 2).astype(float) if ok else None


def errors_any_order(uv, uv_true, board):
    """Errors (N,) of a full grid under the grid re-ordering that fits the truth best."""
    g = uv.reshape(board.rows, board.cols, 2)
    cands = [g, g[::-1], g[:, ::-1], g[::-1, ::-1]]
    errs = [np.linalg.norm(c.reshape(-1, 2) - uv_true, axis=1) for c in cands]
    return min(errs, key=np.median)


def stats(e):
    if len(e) == 0:
        return dict(n=0, median=np.nan, p99=np.nan, p999=np.nan, max=np.nan, over=0)
    return dict(n=len(e), median=np.median(e), p99=np.percentile(e, 99),
                p999=np.percentile(e, 99.9), max=e.max(), over=int((e > 0.5).sum()))


def band_of(deg):
    """Index into ``FISHEYE_BANDS`` of angles off-axis (degrees); the last band is open."""
    return np.clip(np.searchsorted([b[1] for b in FISHEYE_BANDS], deg, side="right"), 0,
                   len(FISHEYE_BANDS) - 1)


def accuracy(views, board, camera):
    """Views found, corner errors and the off-axis band of each, per detector.

    Returns
    -------
    found : dict name -> array of bool, shape (V,)
    errs, bands : dict name -> array, shape (M,)
        Errors (pixels) of the returned corners and the band of each (its truth's ray).
    dropped : Counter of the reasons ``detect`` dropped corners for; n_dropped : int
    """
    names = ("detect", "classic+subpix", "SB")
    found = {k: np.zeros(len(views), bool) for k in names}
    errs = {k: [] for k in names}
    bands = {k: [] for k in names}
    dropped = Counter()
    n_dropped = 0
    for i, v in enumerate(views):
        rays = camera.rays(v.uv_true)
        corner_band = band_of(np.degrees(np.arccos(np.clip(rays[:, 2], -1, 1))))
        d = detect(v.image, board)
        n_dropped += len(d.dropped_ids)
        for r in d.dropped_reasons:
            dropped[r.split(" (")[0]] += 1
        if d.found:
            found["detect"][i] = True
            errs["detect"].append(np.linalg.norm(d.corners - v.uv_true[d.ids], axis=1))
            bands["detect"].append(corner_band[d.ids])
        for name, fn in (("classic+subpix", classic_subpix), ("SB", sb)):
            uv = fn(v.image, board)
            if uv is not None:
                found[name][i] = True
                errs[name].append(errors_any_order(uv, v.uv_true, board))
                bands[name].append(corner_band)
    cat = {k: np.concatenate(e) if e else np.zeros(0) for k, e in errs.items()}
    cat_bands = {k: np.concatenate(e) if e else np.zeros(0, int) for k, e in bands.items()}
    return found, cat, cat_bands, dropped, n_dropped


def print_bands(views, found, errs, bands):
    """The views found by the band of the board centre, corner errors by the corner's band."""
    view_band = band_of(np.array([v.off_axis_deg for v in views]))
    print(f"\n{'band (off-axis)':16s} {'detector':15s} {'views':>8s} {'corners':>8s} "
          f"{'median':>8s} {'p99':>7s} {'p99.9':>7s} {'max':>7s} {'>0.5px':>7s}")
    for b, (lo, hi) in enumerate(FISHEYE_BANDS):
        label = f"{lo:.0f}–{hi:.0f}°" + ("+" if b == len(FISHEYE_BANDS) - 1 else "")
        in_band = view_band == b
        for k in found:
            s = stats(errs[k][bands[k] == b])
            print(f"{label:16s} {k:15s} {int(found[k][in_band].sum()):3d}/{int(in_band.sum()):<4d}"
                  f"{s['n']:8d} {s['median']:8.4f} {s['p99']:7.3f} {s['p999']:7.3f} "
                  f"{s['max']:7.3f} {s['over']:7d}")


def detect_times(images, board, repeats: int, clock=time.perf_counter):
    """Seconds of a pass over ``images`` by OpenCV's detector and by ours, the two interleaved
    in each of ``repeats`` repeats: (ours, OpenCV's, ours / OpenCV's), one entry per repeat;
    by ``clock`` (wall; ``time.process_time`` for this process's CPU)."""
    t_ours, t_cv, ratios = [], [], []
    for _ in range(repeats):
        t = clock()
        for im in images:
            classic_subpix(im, board)
        t_cv.append(clock() - t)
        t = clock()
        for im in images:
            detect(im, board)
        t_ours.append(clock() - t)
        ratios.append(t_ours[-1] / t_cv[-1])
    return t_ours, t_cv, ratios


def timing(views, board, repeats):
    imgs = [v.image for v in views]
    t_ours, t_cv, ratios = detect_times(imgs, board, repeats)
    n = len(imgs)
    # The refinement and checks alone, on the grids SB finds (SB's own order is a grid order).
    grids = [(im, g.reshape(board.rows, board.cols, 2)) for im in imgs
             if (g := sb(im, board)) is not None]
    t_refine = []
    for _ in range(repeats):
        t = time.perf_counter()
        for im, g in grids:
            verified_corners(im, g)
        t_refine.append((time.perf_counter() - t) / max(len(grids), 1))
    return (statistics.median(ratios), 1e3 * statistics.median(t_ours) / n,
            1e3 * statistics.median(t_cv) / n, 1e3 * statistics.median(t_refine))


def udacity(folder: Path):
    board = parse_board("chessboard:9x6:1")
    obj = board.object_points().astype(np.float32)
    rows = []
    calib = {"detect": ([], []), "classic+subpix": ([], []), "SB": ([], [])}
    for p in sorted(folder.glob("*.jpg"), key=lambda q: int(q.stem.replace("calibration", ""))):
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        nominal = img.shape == (720, 1280)
        d = detect(img, board)
        res = {"detect": (d.corners, d.ids) if d.found else None}
        for name, fn in (("classic+subpix", classic_subpix), ("SB", sb)):
            uv = fn(img, board)
            res[name] = None if uv is None else (uv, np.arange(board.n_points))
        rows.append((p.name, img.shape[::-1], {k: 0 if r is None else len(r[1])
                                               for k, r in res.items()}, d.dropped_reasons))
        for k, r in res.items():
            if r is not None and nominal and len(r[1]) >= 8:
                calib[k][0].append(obj[r[1]])
                calib[k][1].append(r[0].astype(np.float32))
    rms = {}
    for k, (o, i) in calib.items():
        if len(o) >= 3:
            rms[k] = (cv2.calibrateCamera(o, i, (1280, 720), None, None,
                                          flags=cv2.CALIB_FIX_K3)[0], len(o))
    return rows, rms


#: cv2.stereoCalibrate's flags in OpenCV's samples/cpp/stereo_calib.cpp.
STEREO_CALIB_FLAGS = (cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST
                      | cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_SAME_FOCAL_LENGTH
                      | cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_FIX_K3 | cv2.CALIB_FIX_K4
                      | cv2.CALIB_FIX_K5)


def sample_subpix(img, board):
    """The stereo_calib sample's corners: classic (adaptive, normalize) + cornerSubPix with
    its Size(11, 11) half-window, or None."""
    ok, c = cv2.findChessboardCorners(img, (board.cols, board.rows),
                                      flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                      | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 0.01)
    return cv2.cornerSubPix(img, c, (11, 11), (-1, -1), crit).reshape(-1, 2).astype(float)


def opencv_pairs(folder: Path):
    """OpenCV's sample stereo pairs (``left01.jpg`` … ``right14.jpg``, 9×6): images and pairs
    each detector finds, and ``cv2.stereoCalibrate``'s RMS with the sample's flags from each
    one's corners (a pair's corners that both views have).  The images are in
    ``opencv/samples/data`` of OpenCV's source (e.g. the opencv-python sdist)."""
    board = parse_board("chessboard:9x6:1")
    obj = board.object_points().astype(np.float32)
    fns = {"detect": lambda im: (lambda d: (d.corners, d.ids) if d.found else None)(
               detect(im, board)),
           "stereo_calib sample": lambda im: (lambda uv: None if uv is None else
                                              (uv, np.arange(board.n_points)))(
               sample_subpix(im, board))}
    out = {}
    lefts = sorted(folder.glob("left[0-9]*.jpg"))
    for name, fn in fns.items():
        o, pl, pr, n_img = [], [], [], 0
        for lp in lefts:
            rp = lp.with_name(lp.name.replace("left", "right"))
            a, b = fn(cv2.imread(str(lp), 0)), fn(cv2.imread(str(rp), 0))
            n_img += (a is not None) + (b is not None)
            if a is None or b is None:
                continue
            common, ia, ib = np.intersect1d(a[1], b[1], return_indices=True)
            o.append(obj[common])
            pl.append(a[0][ia].astype(np.float32))
            pr.append(b[0][ib].astype(np.float32))
        rms = float("nan")
        if len(o) >= 3:
            size = cv2.imread(str(lefts[0]), 0).shape[::-1]
            k0, k1 = (cv2.initCameraMatrix2D(o, p, size, 0) for p in (pl, pr))
            rms = cv2.stereoCalibrate(
                o, pl, pr, k0, np.zeros(8), k1, np.zeros(8), size, flags=STEREO_CALIB_FLAGS,
                criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-5))[0]
        out[name] = (n_img, 2 * len(lefts), len(o), len(lefts), rms)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--time-frames", type=int, default=40)
    ap.add_argument("--udacity", type=Path, default=None)
    ap.add_argument("--opencv-pairs", type=Path, default=None,
                    help="a folder with OpenCV's sample stereo pairs (left01.jpg …)")
    ap.add_argument("--lens", choices=("pinhole", "fisheye"), default="pinhole",
                    help="the hard set: pinhole (640×480, k1 = −0.3) or fisheye (module doc)")
    args = ap.parse_args()
    board = parse_board(HARD_BOARD)
    t0 = time.perf_counter()
    fisheye = args.lens == "fisheye"
    camera = hard_fisheye_camera() if fisheye else hard_camera()
    views = (hard_fisheye_views if fisheye else hard_chessboard_views)(args.frames,
                                                                       seed=args.seed)
    print(f"rendered {len(views)} hard {args.lens} views in {time.perf_counter() - t0:.0f} s "
          f"({HARD_BOARD}, seed {args.seed})")
    found_v, errs, bands, dropped, n_dropped = accuracy(views, board, camera)
    found = {k: int(f.sum()) for k, f in found_v.items()}
    print(f"\n{'detector':16s} {'views':>7s} {'corners':>8s} {'median':>8s} {'p99':>7s} "
          f"{'p99.9':>7s} {'max':>7s} {'>0.5px':>7s}")
    for k in found:
        s = stats(errs[k])
        print(f"{k:16s} {found[k]:4d}/{len(views):<3d}{s['n']:8d} {s['median']:8.4f} "
              f"{s['p99']:7.3f} {s['p999']:7.3f} {s['max']:7.3f} {s['over']:7d}")
    if fisheye:
        print_bands(views, found_v, errs, bands)
    print(f"detect dropped {n_dropped} corners: "
          + ", ".join(f"{n}× {r}" for r, n in dropped.most_common()))
    ratio, ms_ours, ms_cv, ms_refine = timing(views[:args.time_frames], board, args.repeats)
    print(f"time over {min(args.time_frames, len(views))} frames, median of {args.repeats} "
          f"interleaved repeats: detect {ms_ours:.1f} ms/frame, classic+subpix "
          f"{ms_cv:.1f} ms/frame, ratio {ratio:.2f}×; of detect, the refinement and checks "
          f"(verified_corners) {ms_refine:.1f} ms/board")
    s = stats(errs["detect"])
    goals = [
        ("median error ≤ 0.03 px", f"{s['median']:.4f}", s["median"] <= 0.03),
        ("99.9th percentile ≤ 0.3 px", f"{s['p999']:.3f}", s["p999"] <= 0.3),
        ("no returned corner > 0.5 px", f"{s['over']} (max {s['max']:.3f})", s["over"] == 0),
        ("views ≥ classic+subpix", f"{found['detect']} vs {found['classic+subpix']}",
         found["detect"] >= found["classic+subpix"]),
        ("views ≥ SB", f"{found['detect']} vs {found['SB']}", found["detect"] >= found["SB"]),
        ("time ≤ 1.0× classic+subpix", f"{ratio:.2f}×", ratio <= 1.0),
    ]
    print(f"\n{'goal':30s} {'measured':>22s}  met")
    for g, m, ok in goals:
        print(f"{g:30s} {m:>22s}  {'yes' if ok else 'NO'}")
    if args.udacity:
        rows, rms = udacity(args.udacity)
        print(f"\nudacity ({args.udacity}): corners returned per image")
        print(f"{'image':20s} {'size':>9s} {'detect':>7s} {'classic':>8s} {'SB':>5s}  dropped")
        tot = Counter()
        for name, size, n, why in rows:
            tot.update({k: int(v > 0) for k, v in n.items()})
            tot.update({k + " corners": v for k, v in n.items()})
            print(f"{name:20s} {size[0]:4d}×{size[1]:<4d} {n['detect']:7d} "
                  f"{n['classic+subpix']:8d} {n['SB']:5d}  {'; '.join(why[:2])}")
        for k in ("detect", "classic+subpix", "SB"):
            r = rms.get(k)
            print(f"{k:16s} views {tot[k]:2d}, corners {tot[k + ' corners']:5d}, calibration "
                  + (f"RMS {r[0]:.3f} px over {r[1]} views of 1280×720" if r else "—"))
    if args.opencv_pairs:
        print(f"\nOpenCV's sample pairs ({args.opencv_pairs}), cv2.stereoCalibrate with the "
              "stereo_calib sample's flags")
        for k, (n_img, of_img, n_pairs, of_pairs, rms) in opencv_pairs(
                args.opencv_pairs).items():
            print(f"{k:20s} images {n_img}/{of_img}, pairs {n_pairs}/{of_pairs}, "
                  f"RMS {rms:.4f} px")


if __name__ == "__main__":
    main()
