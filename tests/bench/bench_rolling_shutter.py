"""Rolling shutter: the line delay and the intrinsics with and without the model.

Two sets, each as medians over seeds:

- ``exact``: corners solved exactly on their implicit rows
  (:func:`rig.synth.rolling_shutter.rolling_shutter_views`: a turning, moving, accelerating
  board, 10 px per frame at 30 fps, 0.1 px of noise) by a 1280 × 720 camera, 20 views, the
  velocities and accelerations from the neighbouring frames k ± 1 (eq. (3)'s central
  difference, eq. (6)), with their noise (eq. (5)) — no rendering, no detector;
- ``render``: the project's renderer, each row at its own instant
  (:func:`rig.synth.motion.make_free_running_sequence` with ``line_delay``), the default
  rig's left camera (768 × 576), 60 frames of its smooth path at 10 px per frame, detected
  and calibrated as ``rig calibrate --images … --rolling-shutter`` does
  (:func:`rig.monocular.calibrate_camera_images`); the same motion rendered on a global
  shutter beside it.  Renders are kept in ``--cache`` (default /tmp/bench_rolling_shutter).

Figures: the line delay's error (%) and its 1σ (µs/row), z = error / σ; fx's error (px) with
the model, without it, and on the global shutter (calibrated with the model: its delay and
σ, which should be within 3σ of 0).

Run: ``python tests/bench/bench_rolling_shutter.py [--seeds 3] [--sets exact,render]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[2])]

from calibration import CameraModel, calibrate_camera  # noqa: E402
from calibration.rolling_shutter import (  # noqa: E402
    ImageVelocities,
    view_velocities,
    view_velocity_noise,
)
from rig.monocular import calibrate_camera_images  # noqa: E402
from rig.synth.motion import make_free_running_sequence  # noqa: E402
from rig.synth.render import default_rig  # noqa: E402
from rig.synth.rolling_shutter import rolling_shutter_views  # noqa: E402

DELAY_US = 30.0
FPS = 30.0
HD = CameraModel(900, 900, 640, 360, dist=(-0.25, 0.08, 0.0, 0.0), image_size=(1280, 720))
BOARD = "chessboard:9x6:0.035"


def exact_row(seed: int) -> dict:
    """One seed of the ``exact`` set."""
    out = {}
    for name, d in (("rolling", DELAY_US), ("global", 0.0)):
        obj, frames, _, _ = rolling_shutter_views(HD, 20, 1e-6 * d,
                                                  np.random.default_rng(seed), fps=FPS)
        ids = np.arange(len(obj[0]))
        around = [[(ids, f[0]), (ids, f[1]), (ids, f[2])] for f in frames]
        dw, d2w = np.array([-FPS / 2, 0.0, FPS / 2]), np.array([1.0, -2.0, 1.0]) * FPS**2
        vel = ImageVelocities([view_velocities(ids, f[1], a, dw) for f, a in
                               zip(frames, around, strict=True)],
                              [view_velocity_noise(ids, f[1], a, dw) for f, a in
                               zip(frames, around, strict=True)],
                              [view_velocities(ids, f[1], a, d2w) for f, a in
                               zip(frames, around, strict=True)])
        img = [f[1] for f in frames]
        out[name] = calibrate_camera(obj, img, HD.image_size, image_velocities=vel)
        if name == "rolling":
            out["none"] = calibrate_camera(obj, img, HD.image_size)
    return _figures(out, HD)


def render_row(seed: int, cache: Path) -> dict:
    """One seed of the ``render`` set."""
    rig = default_rig()
    out = {}
    for name, d in (("rolling", DELAY_US), ("global", 0.0)):
        folder = cache / f"seed{seed}_{name}"
        if not (folder / "ground_truth.json").exists():
            make_free_running_sequence(folder, n_frames=60, fps=FPS, speed_px=10.0,
                                       line_delay=1e-6 * d, cameras=("left",), seed=seed,
                                       progress=False)
        kw = dict(progress=False, cache=True, out_dir=folder, halves=False)
        out[name] = calibrate_camera_images(folder / "left", BOARD, rolling_shutter=True,
                                            **kw).result
        if name == "rolling":
            out["none"] = calibrate_camera_images(folder / "left", BOARD, **kw).result
    return _figures(out, rig.left)


def _figures(res: dict, truth: CameraModel) -> dict:
    rs, gs = res["rolling"].rolling_shutter, res["global"].rolling_shutter
    err = rs.line_delay - DELAY_US
    return {"delay_err_pct": 100 * err / DELAY_US, "delay_std": rs.std, "z": err / rs.std,
            "fx_model": res["rolling"].camera.fx - truth.fx,
            "fx_none": res["none"].camera.fx - truth.fx,
            "fx_global": res["global"].camera.fx - truth.fx,
            "fx_std": res["rolling"].std["fx"],
            "global_delay": gs.line_delay, "global_std": gs.std}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--sets", default="exact,render")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/bench_rolling_shutter"))
    args = ap.parse_args()
    for which in args.sets.split(","):
        t0 = time.perf_counter()
        rows = [exact_row(s) if which == "exact" else render_row(s, args.cache)
                for s in range(args.seeds)]
        med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
        absmed = {k: float(np.median([abs(r[k]) for r in rows]))
                  for k in ("delay_err_pct", "fx_model", "fx_none", "fx_global", "z")}
        z = np.array([r["z"] for r in rows])
        print(f"\n{which}: {args.seeds} seeds, line delay {DELAY_US:g} µs/row "
              f"({time.perf_counter() - t0:.0f} s)")
        for i, r in enumerate(rows):
            print(f"  seed {i}: delay {r['delay_err_pct']:+.2f} % (σ {r['delay_std']:.2f} "
                  f"µs/row, z {r['z']:+.1f}); fx error model {r['fx_model']:+.3f} px, none "
                  f"{r['fx_none']:+.3f}, global {r['fx_global']:+.3f} (σ {r['fx_std']:.3f}); "
                  f"global delay {r['global_delay']:+.2f} ± {r['global_std']:.2f}")
        print(f"  median |delay error| {absmed['delay_err_pct']:.2f} % (σ "
              f"{med['delay_std']:.2f} µs/row, median |z| {absmed['z']:.1f}, RMS z "
              f"{np.sqrt(np.mean(z**2)):.2f}, worst {z[np.argmax(abs(z))]:+.2f}); median |fx "
              f"error| model {absmed['fx_model']:.3f} px, none {absmed['fx_none']:.3f}, "
              f"global {absmed['fx_global']:.3f}; ratio model / global "
              f"{absmed['fx_model'] / max(absmed['fx_global'], 1e-12):.2f}, none / model "
              f"{absmed['fx_none'] / max(absmed['fx_model'], 1e-12):.1f}")


if __name__ == "__main__":
    main()
