"""The view design (``rig calibrate --views design``, the default) against ROS's coverage
spread (``--views spread``) on the real sets: σ of fx and of the baseline, and the error on
the views left out.

Each set is detected once (every usable view); then ``--max-views N`` views are chosen by
each selection (:func:`rig.detection.selection.choose_views`), calibrated as ``rig
calibrate`` does (robust loss, the set's lens), and every usable view *not* chosen is held
out: its pose alone is fitted with the calibrated intrinsics
(:func:`calibration.lens_selection.heldout_poses`, the held-out measure of ``--lens auto``)
and its reprojection RMS is its held-out error.  Printed per set and selection: σ fx
(and, for one camera, σ cx, cy), σ of the baseline (a rig), the mean held-out RMS over the
views left out and its standard error.

- ``udacity-camera-cal`` (one camera, 20 images 1280×720 of which 2 of another size are left
  out, wide lens ``k1k2p1p2k3``),
  ``--max-views`` 8 and 12;
- ``fisheye-stereo-960x600`` (29 pairs, ``--lens fisheye``), ``--max-views`` 10 and 15;
- ``zhang2000`` (5 views of points, no board to detect): leave-one-out over the 5 views,
  each 4-view subset's σ fx and the error of its left-out view, and the subset the mono
  design keeps (:func:`rig.detection.view_design.a_optimal_order` on
  :func:`~rig.detection.view_design.camera_view_information`).

Run: ``python tests/bench/bench_view_design.py`` (a minute or two).  Measured once (loaded
machine; the figures do not depend on it):

- udacity, 18 usable: 8 views, design σ fx 2.64 px against the spread's 3.55 (−26 %), σ cx
  3.31 / 3.24, σ cy 2.37 / 2.75, held-out error 0.670 ± 0.093 against 0.817 ± 0.102 px;
  12 views, σ fx 2.40 / 3.15 (−24 %), held-out 0.589 ± 0.128 against 1.009 ± 0.090 px.
- fisheye, 29 pairs: 10 pairs, σ fx L/R 0.562/0.544 against 0.507/0.455 px (the design
  worse: its stand-in, OpenCV's pinhole model, is poor for a 180° lens), σ baseline 122 /
  125 µm, held-out L 0.163 / 0.206, R 0.199 / 0.179 px; 15 pairs, σ fx 0.456/0.457 against
  0.600/0.585 px (−24 %), σ baseline 98.5 / 142.9 µm (−31 %), held-out L 0.164 / 0.181,
  R 0.177 / 0.179 px.
- zhang2000: the design keeps views 1–4: σ fx 1.669 px (the second lowest of the five
  4-view subsets; 1.537 without view 1), and its left-out view has the lowest held-out
  error of the five (0.207 px; 0.207–0.543).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from calibration import CalibrationError, calibrate_camera, calibrate_stereo  # noqa: E402
from calibration.lens_selection import heldout_poses  # noqa: E402
from rig.detection.camera_pass import detect_camera_sequence  # noqa: E402
from rig.detection.selection import choose_views, selection_features  # noqa: E402
from rig.detection.stereo_pass import detect_stereo_sequence  # noqa: E402
from rig.detection.view_design import (  # noqa: E402
    a_optimal_order,
    camera_view_information,
    camera_weights,
)
from rig.io.correspondences import read_correspondences  # noqa: E402
from rig.io.frames import open_camera, open_stereo  # noqa: E402
from rig.io.sizes import LeftOut  # noqa: E402
from rig.rig_report import baseline_std  # noqa: E402
from rig.targets import DetectorSettings  # noqa: E402
from rig.targets.boards import parse_board  # noqa: E402

DATA = Path("/work/shared/data")


def heldout(camera, views) -> tuple[float, float]:
    """Mean held-out RMS (px) of ``views`` ((obj, uv) pairs) and its standard error."""
    if not views:
        return float("nan"), float("nan")
    _, _, rms = heldout_poses(camera, [o for o, _ in views], [u for _, u in views])
    se = np.std(rms, ddof=1) / np.sqrt(len(rms)) if len(rms) > 1 else float("nan")
    return float(np.mean(rms)), float(se)


def mono_set(path: Path, board_spec: str, lens: str, budgets) -> None:
    board = parse_board(board_spec)
    with tempfile.TemporaryDirectory() as tmp:
        det = detect_camera_sequence(open_camera(path, "--images"), board, out_dir=tmp,
                                     max_views=10**6, progress=False,
                                     settings=DetectorSettings(partial_chessboard=True),
                                     left_out=LeftOut(odd_sizes=True))
    usable = det.views
    feats = np.array([selection_features(board, v.ids, v.corners, det.image_size)
                      for v in usable])
    print(f"{path.name}: {len(usable)} usable views, lens {lens}")
    for n in budgets:
        for choice in ("design", "spread"):
            keep, how = choose_views(board, usable, feats, n, choice, (det.image_size,))
            kept = [usable[k] for k in keep]
            out = [(v.object_points, v.corners) for k, v in enumerate(usable)
                   if k not in set(keep)]
            r = calibrate_camera([v.object_points for v in kept], [v.corners for v in kept],
                                 det.image_size, lens=lens, loss="huber")
            e, se = heldout(r.camera, out)
            print(f"  {n:3d} views {choice:7s} ({how}): σ fx {r.std['fx']:.3f} px, "
                  f"σ cx {r.std['cx']:.3f}, σ cy {r.std['cy']:.3f} px; held-out "
                  f"({len(out)} views) {e:.4f} ± {se:.4f} px")


def stereo_set(folder: Path, board_spec: str, lens: str, budgets) -> None:
    board = parse_board(board_spec)
    left = sorted(folder.glob("left*.jpg"), key=lambda p: int(p.stem[4:]))
    right = sorted(folder.glob("right*.jpg"), key=lambda p: int(p.stem[5:]))
    det = detect_stereo_sequence(open_stereo(left, right), board, cache=False,
                                 max_views=10**6, progress=False)
    usable = det.views
    sizes = (det.image_size_left, det.image_size_right)
    feats = np.array([np.concatenate([selection_features(board, v.ids, v.left, sizes[0]),
                                      selection_features(board, v.ids, v.right, sizes[1])])
                      for v in usable])
    print(f"{folder.name}: {len(usable)} usable pairs, lens {lens}")
    for n in budgets:
        for choice in ("design", "spread"):
            keep, how = choose_views(board, usable, feats, n, choice, sizes)
            kept = [usable[k] for k in keep]
            out = [v for k, v in enumerate(usable) if k not in set(keep)]
            try:
                s = calibrate_stereo([v.object_points for v in kept], [v.left for v in kept],
                                     [v.right for v in kept], sizes[0], lens=lens,
                                     loss="huber")
            except CalibrationError as exc:
                print(f"  {n:3d} pairs {choice:7s}: failed: {exc}")
                continue
            e_l = heldout(s.left, [(v.object_points, v.left) for v in out])
            e_r = heldout(s.right, [(v.object_points, v.right) for v in out])
            print(f"  {n:3d} pairs {choice:7s} ({how}): σ fx L {s.std['left.fx']:.3f} "
                  f"R {s.std['right.fx']:.3f} px, σ baseline {1e6 * baseline_std(s):.1f} µm; "
                  f"held-out ({len(out)} pairs) L {e_l[0]:.4f} ± {e_l[1]:.4f}, "
                  f"R {e_r[0]:.4f} ± {e_r[1]:.4f} px")


def zhang_set() -> None:
    corr = read_correspondences(DATA / "zhang2000")
    obj, img, size = corr.object_points, corr.image_points, corr.image_size
    V = len(obj)
    o32 = [np.asarray(o, np.float32) for o in obj]
    u32 = [np.asarray(u, np.float32) for u in img]
    _, K, dist, *_ = cv2.calibrateCamera(o32, u32, tuple(size), None, None)
    infos = np.stack([camera_view_information(o, u, (K, dist.reshape(-1)[:5]))
                      for o, u in zip(obj, img, strict=True)])
    design = set(a_optimal_order(infos, V - 1, camera_weights(K)).tolist())
    print(f"zhang2000: {V} views, leave-one-out (4 views calibrated, the 5th held out)")
    for out in range(V):
        keep = [k for k in range(V) if k != out]
        r = calibrate_camera([obj[k] for k in keep], [img[k] for k in keep], size)
        e, _ = heldout(r.camera, [(obj[out], img[out])])
        mark = "  <- the design's" if set(keep) == design else ""
        print(f"  view {out + 1} left out: σ fx {r.std['fx']:.3f} px, σ cx {r.std['cx']:.3f}"
              f" px; its held-out RMS {e:.4f} px{mark}")


def main() -> None:
    mono_set(DATA / "udacity-camera-cal", "chessboard:9x6:0.025", "k1k2p1p2k3", (8, 12))
    stereo_set(DATA / "fisheye-stereo-960x600", "chessboard:9x6:0.02423", "fisheye", (10, 15))
    zhang_set()


if __name__ == "__main__":
    main()
