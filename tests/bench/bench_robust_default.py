"""Which loss and f_scale ``rig calibrate`` uses by default (run on demand:
``python tests/bench/bench_robust_default.py [--frames 30]``).

For each loss (linear, huber, soft_l1, cauchy) and f_scale (0.5, 1, 2 px) prints

1. a rendered sequence (``rig synth``'s left camera, detected by the project's detector):
   the error of fx, fy, cx, cy against the ground truth (px, the largest of the four) and the
   corners rejected — as detected, and with 3 % of the corners displaced by 5–20 px (a
   mis-detected corner);
2. the udacity images (the 18 of one size): the corners rejected and the 4-fold hold-out
   reprojection error (calibrate on three quarters of the views, PnP the others with the
   fitted camera, rms px): no ground truth, so the fit of unseen views is the measure.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from calibration import calibrate_camera  # noqa: E402
from rig.detection.camera_pass import detect_camera_sequence  # noqa: E402
from rig.io.frames import open_camera  # noqa: E402
from rig.synth.render import make_stereo_sequence, rig_from_truth_dict  # noqa: E402
from rig.targets.boards import parse_board  # noqa: E402

UDACITY = Path(__file__).resolve().parents[3] / "shared/data/udacity-camera-cal"
LOSSES = [("linear", 1.0)] + [(loss, f) for loss in ("huber", "soft_l1", "cauchy")
                              for f in (0.5, 1.0, 2.0)]


def displaced(img_pts, rng, share=0.03):
    """Copies with ``share`` of the corners moved 5–20 px in a random direction."""
    out = []
    for uv in img_pts:
        uv = uv.copy()
        k = rng.random(len(uv)) < share
        ang = rng.uniform(0, 2 * np.pi, k.sum())
        uv[k] += rng.uniform(5, 20, k.sum())[:, None] * np.c_[np.cos(ang), np.sin(ang)]
        out.append(uv)
    return out


def holdout_rms(obj, img, size, loss, f_scale, folds=4):
    """4-fold hold-out reprojection rms (px) of the views left out of each calibration."""
    err = []
    idx = np.arange(len(obj))
    for f in range(folds):
        test = idx[f::folds]
        train = np.setdiff1d(idx, test)
        res = calibrate_camera([obj[i] for i in train], [img[i] for i in train], size,
                               loss=loss, f_scale=f_scale)
        K, D = res.camera.to_opencv()
        for i in test:
            ok, rv, tv = cv2.solvePnP(obj[i], img[i], K, D)
            proj = cv2.projectPoints(obj[i], rv, tv, K, D)[0].reshape(-1, 2)
            err.append(np.sum((proj - img[i]) ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(err))))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        gt = make_stereo_sequence(Path(tmp), n_frames=args.frames, seed=0, progress=False)
        truth = rig_from_truth_dict(gt["rig"]).left
        det = detect_camera_sequence(open_camera(Path(tmp) / "left", "--images"),
                                     parse_board(gt["board"]), progress=False)
    obj = [v.object_points for v in det.views]
    img = [v.corners for v in det.views]
    bad = displaced(img, np.random.default_rng(0))
    print(f"rendered: {len(obj)} views; max |fx fy cx cy − truth| (px), corners rejected")
    print(f"{'loss':>8} {'f_scale':>7} {'clean err':>10} {'rej':>4} {'3% bad err':>11} {'rej':>4}")
    for loss, f in LOSSES:
        row = []
        for pts in (img, bad):
            r = calibrate_camera(obj, pts, det.image_size, loss=loss, f_scale=f)
            row += [np.max(np.abs(r.camera.params[:4] - truth.params[:4])), len(r.rejected)]
        print(f"{loss:>8} {f:>7g} {row[0]:>10.3f} {row[1]:>4d} {row[2]:>11.3f} {row[3]:>4d}")
    ud = tempfile.mkdtemp()
    for p in UDACITY.glob("*.jpg"):
        if cv2.imread(str(p)).shape[:2] == (720, 1280):
            (Path(ud) / p.name).write_bytes(p.read_bytes())
    det = detect_camera_sequence(open_camera(ud, "--images"),
                                 parse_board("chessboard:9x6:0.025"), progress=False)
    obj = [v.object_points for v in det.views]
    img = [v.corners for v in det.views]
    print(f"\nudacity: {len(obj)} views; rms, corners rejected, 4-fold hold-out rms (px)")
    print(f"{'loss':>8} {'f_scale':>7} {'rms':>7} {'rej':>4} {'hold-out':>9} {'fx':>9}")
    for loss, f in LOSSES:
        r = calibrate_camera(obj, img, det.image_size, loss=loss, f_scale=f)
        h = holdout_rms(obj, img, det.image_size, loss, f)
        print(f"{loss:>8} {f:>7g} {r.rms:>7.3f} {len(r.rejected):>4d} {h:>9.3f} "
              f"{r.camera.fx:>9.2f}")


if __name__ == "__main__":
    main()
