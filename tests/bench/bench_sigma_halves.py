"""How honest the reported σ is on real images: the halves' z with the corners' noise model
against σ² (JᵀJ)⁻¹ of one pooled σ, in one run (on demand:
``python tests/bench/bench_sigma_halves.py [--data DIR] [--lens k1k2p1p2 …]``).

For the shared real sets (Udacity's 18 same-size wide-lens images; the fisheye rig's left
and right cameras alone on its pairs, and as a rig; Zhang's 5 views, too few for halves:
the σ ratio only) each set is calibrated on its even and on its odd views with the command
line's defaults (mao2004, huber) and each parameter's ``z = (a − b) / √(σa² + σb²)`` printed twice:

- ``naive``: σ² (JᵀJ)⁻¹ with the pooled residual σ (what the σ was before
  :mod:`calibration.noise_model`);
- ``honest``: the sandwich of the fitted noise model (per-view levels, correlated
  neighbours), what ``calibrate_camera`` / ``calibrate_stereo`` report.

An honest σ gives an rms z near 1 and |z| > 3 about once in 370 parameters.  Also printed:
the noise model of the full set (per-view σ range, correlated share, kernel length) and the
ratio of the honest to the naive σ of fx, cx, cy.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from calibration import calibrate_camera, calibrate_stereo  # noqa: E402
from calibration.camera import intrinsic_names  # noqa: E402
from calibration.refine import arrowhead_covariance  # noqa: E402
from rig.detection.camera_pass import detect_camera_sequence  # noqa: E402
from rig.detection.stereo_pass import detect_stereo_sequence  # noqa: E402
from rig.io.frames import open_camera, open_stereo  # noqa: E402
from rig.synth.render import make_stereo_sequence, rig_from_truth_dict  # noqa: E402
from rig.targets import DetectorSettings  # noqa: E402
from rig.targets.boards import parse_board  # noqa: E402

DATA = Path(__file__).resolve().parents[3] / "shared/data"


def _naive(result) -> np.ndarray:
    A, B, C = result.normal_blocks
    return np.sqrt(np.diag(arrowhead_covariance(A, B, C, result.sigma**2)[0]))


def _values(result, stereo: bool):
    """Names, values, honest σ and naive σ of the free parameters (a rig: with T)."""
    sd_naive = _naive(result)
    sd = np.sqrt(np.diag(result.covariance))
    if not stereo:
        names = list(result.free_names)
        p = dict(zip(intrinsic_names(result.camera.lens), result.camera.params, strict=True))
        return names, np.array([p[n] for n in names]), sd, sd_naive
    names, vals = [], []
    for n in result.covariance_names:
        side, key = n.split(".")
        if side in ("left", "right"):
            cam = getattr(result, side)
            vals.append(dict(zip(intrinsic_names(cam.lens), cam.params, strict=True))[key])
        elif side == "T":
            vals.append(result.T["xyz".index(key)])
        else:
            vals.append(np.nan)  # the rotation vector: not compared
        names.append(n)
    return names, np.array(vals), sd, sd_naive


def halves(solve, n: int, stereo: bool) -> dict:
    """The z of each parameter by both σ."""
    a = _values(solve(slice(0, n, 2)), stereo)
    b = _values(solve(slice(1, n, 2)), stereo)
    keep = np.isfinite(a[1])
    out = {}
    for which, k in (("honest", 2), ("naive", 3)):
        z = (a[1] - b[1]) / np.hypot(a[k], b[k])
        z = z[keep]
        names = np.array(a[0])[keep]
        w = int(np.argmax(np.abs(z)))
        out[which] = (float(np.sqrt(np.mean(z**2))), float(z[w]), str(names[w]))
    return out


def _line(name: str, lens: str, doc: dict) -> str:
    h, nv = doc["honest"], doc["naive"]
    return (f"{name:15s} {lens:11s} naive: rms z {nv[0]:.2f}, worst {nv[1]:+.2f} ({nv[2]})   "
            f"honest: rms z {h[0]:.2f}, worst {h[1]:+.2f} ({h[2]})")


def _noise_line(name: str, result) -> str:
    n = result.noise
    ratio = np.sqrt(np.diag(result.covariance)) / _naive(result)
    return (f"{name:15s} noise: per-view σ {n.levels.min():.2f}–{n.levels.max():.2f} px "
            f"(pooled {result.sigma:.2f}), correlated share {np.round(n.weights, 2).tolist()}, "
            f"{n.kernel} ℓ {n.length / n.spacing:.1f} spacings, ρ(1) "
            f"{n.neighbour_correlation():.2f}; σ honest/naive fx {ratio[0]:.2f} cx "
            f"{ratio[2]:.2f} cy {ratio[3]:.2f}")


def detect(images, board: str, cache: Path, partial: bool):
    """One camera's views as the command line detects them (a cut-off board kept)."""
    return detect_camera_sequence(open_camera(images, "--images"), parse_board(board),
                                  out_dir=cache, max_views=40, progress=False, cache=True,
                                  settings=DetectorSettings(partial_chessboard=partial))


def rendered(out: Path, frames: int) -> None:
    """The renderer's left camera, detected by the project's detector: the halves' z and
    each intrinsic's error against the truth in units of the naive and the honest σ."""
    gt = make_stereo_sequence(out, n_frames=frames, seed=0, progress=False)
    truth = rig_from_truth_dict(gt["rig"]).left
    det = detect(out / "left", gt["board"], out, True)
    obj, img = [v.object_points for v in det.views], [v.corners for v in det.views]
    print(_line("rendered left", "k1k2p1p2", halves(partial(
        _mono, obj, img, det.image_size, "k1k2p1p2"), len(obj), False)), flush=True)
    r = calibrate_camera(obj, img, det.image_size, loss="huber")
    names, vals, sd, sd_naive = _values(r, False)
    t = dict(zip(intrinsic_names(truth.lens), truth.params, strict=True))
    err = vals - np.array([t[n] for n in names])
    print(f"{'rendered left':15s} error/σ against the truth: naive "
          + " ".join(f"{n} {e / s:+.1f}" for n, e, s in zip(names, err, sd_naive, strict=True))
          + "; honest " + " ".join(f"{n} {e / s:+.1f}" for n, e, s in zip(names, err, sd,
                                                                           strict=True)))
    print(_noise_line("rendered left", r), flush=True)


def _mono(obj, img, size, lens, sl):
    return calibrate_camera(obj[sl], img[sl], size, loss="huber", lens=lens)


def _rig(obj, left, right, size, lens, sl):
    return calibrate_stereo(obj[sl], left[sl], right[sl], size, loss="huber", lens=lens)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--lens", nargs="+", default=["k1k2p1p2"])
    ap.add_argument("--rendered", type=int, default=24, metavar="FRAMES",
                    help="also a rendered sequence of this many frames (0: none)")
    args = ap.parse_args(argv)
    if not (args.data / "udacity-camera-cal").is_dir():
        ap.error(f"no shared data at {args.data}: pass --data DIR (the folder holding "
                 "udacity-camera-cal, fisheye-stereo-960x600 and zhang2000)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ud = tmp / "udacity"
        ud.mkdir()
        for p in sorted((args.data / "udacity-camera-cal").glob("*.jpg")):
            if p.name not in ("calibration7.jpg", "calibration15.jpg"):  # 1281×721
                shutil.copy(p, ud / p.name)
        fish = args.data / "fisheye-stereo-960x600"
        for side in ("left", "right"):
            (tmp / side).mkdir()
            for p in fish.glob(f"{side}*.jpg"):
                shutil.copy(p, tmp / side / p.name)
        # the rig's pairs as the command line detects them; each camera alone on the same views
        det = detect_stereo_sequence(open_stereo(tmp / "left", tmp / "right"),
                                     parse_board("chessboard:9x6:0.02423"), out_dir=tmp,
                                     progress=False)
        both = det.views
        uv = detect(ud, "chessboard:9x6:0.025", ud, True)
        sets = {"udacity": ([v.object_points for v in uv.views], [v.corners for v in uv.views],
                            uv.image_size)}
        for side in ("left", "right"):
            sets[f"fisheye {side}"] = ([v.object_points for v in both],
                                       [getattr(v, side) for v in both], det.image_size_left)
        for lens in args.lens:
            for name, (obj, img, size) in sets.items():
                doc = halves(partial(_mono, obj, img, size, lens), len(obj), False)
                print(_line(name, lens, doc), flush=True)
            views = ([v.object_points for v in both], [v.left for v in both],
                     [v.right for v in both])
            doc = halves(partial(_rig, *views, det.image_size_left, lens), len(both), True)
            print(_line("fisheye rig", lens, doc), flush=True)
        for name, (obj, img, size) in sets.items():
            print(_noise_line(name, calibrate_camera(obj, img, size, loss="huber")))
        if args.rendered:
            rendered(tmp / "rendered", args.rendered)
        z = args.data / "zhang2000"
        M = np.loadtxt(z / "Model.txt").reshape(-1, 2)
        X = np.column_stack([M, np.zeros(len(M))])
        img = [np.loadtxt(z / f"data{k}.txt").reshape(-1, 2) for k in range(1, 6)]
        print(_noise_line("zhang2000", calibrate_camera([X] * 5, img, (640, 480),
                                                        loss="huber")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
