"""The splined lens against mrcal's ``LENSMODEL_SPLINED_STEREOGRAPHIC`` on the Udacity set.

Both calibrate the same corners (this project's detection of the 18 images of one size,
1280 × 720, 9 × 6 board) with a 16 × 9 grid: ours through ``calibrate_camera(lens=
"splined")`` (huber loss, the command line's default), mrcal's through
``mrcal-calibrate-cameras`` (its own outlier rejection and board warp), run by the Debian
python3 that ``apt-get install mrcal python3-mrcal`` provides.  Printed for each: the RMS as
this project reports it (√ mean |r|² per point), as mrcal reports it (per coordinate), the
points kept, the core (fx, fy, cx, cy) and the seconds.

Measured 2026-12-22 (loaded 2-core machine; mrcal seeded with our fx, 1168 px):

==========================  ===========================  ===========================
                            ours (splined-16x9)          mrcal (Nx=16 Ny=9, fov 72°)
==========================  ===========================  ===========================
points kept                 871 of 871                   784 of 871 (87 outliers)
RMS per point (ours)        0.664 px                     0.775 px (its inliers)
RMS per coordinate (mrcal)  0.470 px                     0.548 px (its inliers)
core fx, fy, cx, cy         1168.0 1171.4 695.3 410.2    1260.5 1262.1 687.9 419.8
seconds (wall)              23.0                         29.0
==========================  ===========================  ===========================

Seeded with ``--focal 1150`` mrcal kept 778 points at 0.687 px per point (0.486 per
coordinate): its result depends on its seed through its outlier rejection.  The issue's
"0.59 px" of mrcal is per coordinate, the measure in which ours is 0.470 px.

Run: ``python tests/bench/bench_splined_mrcal.py [--knots 16x9]``
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from calibration import calibrate_camera  # noqa: E402
from calibration.splined import grid_of, parse_knots  # noqa: E402

UDACITY = Path("/work/shared/data/udacity-camera-cal")
SQUARE = 0.025

_MRCAL_RESIDUALS = r"""
import json, sys, mrcal, numpy as np
m = mrcal.cameramodel(sys.argv[1])
oi = m.optimization_inputs()
x = mrcal.optimizer_callback(**oi, no_jacobian=True, no_factorization=True)[1]
w = oi["observations_board"][..., 2].ravel()
r = x[:2 * w.size].reshape(-1, 2)[w > 0] / w[w > 0, None]
print(json.dumps({"kept": int((w > 0).sum()), "rms_point": float(np.sqrt((r**2).sum(1).mean())),
                  "rms_coordinate": float(np.sqrt((r**2).mean())),
                  "core": [float(v) for v in m.intrinsics()[1][:4]]}))
"""


def detections():
    """Object points, corners, image size and file names of the 18 same-size images."""
    from rig.detection.camera_pass import detect_camera_sequence
    from rig.io.frames import open_camera
    from rig.io.sizes import LeftOut
    from rig.targets import DetectorSettings
    from rig.targets.boards import parse_board

    det = detect_camera_sequence(open_camera(str(UDACITY), "--images"),
                                 parse_board(f"chessboard:9x6:{SQUARE}"), out_dir=None,
                                 max_views=40, progress=False, cache=False,
                                 settings=DetectorSettings(partial_chessboard=True),
                                 left_out=LeftOut((), True))
    v = det.views
    return ([x.object_points for x in v], [x.corners for x in v], det.image_size,
            [Path(x.name).name for x in v])


def mrcal_fit(objs, imgs, names, lens_name, focal):
    """mrcal-calibrate-cameras on the same corners: the dict of :data:`_MRCAL_RESIDUALS`."""
    g = grid_of(lens_name)
    fov = float(lens_name.split("fov")[1].split("x")[0])
    with tempfile.TemporaryDirectory() as tmp:
        lines = ["# filename x y level"]
        for X, uv, name in zip(objs, imgs, names, strict=True):
            at = {tuple(k): q for k, q in zip(np.round(X[:, :2] / SQUARE).astype(int), uv,
                                              strict=True)}
            lines += [f"{name} {at[i, j][0]:.4f} {at[i, j][1]:.4f} 0" if (i, j) in at
                      else f"{name} - - -" for j in range(6) for i in range(9)]
            (Path(tmp) / name).symlink_to(UDACITY / name)
        (Path(tmp) / "corners.vnl").write_text("\n".join(lines) + "\n")
        model = (f"LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx={g.nx}_Ny={g.ny}_"
                 f"fov_x_deg={round(fov)}")
        t0 = time.perf_counter()
        subprocess.run(["mrcal-calibrate-cameras", "--corners-cache", "corners.vnl",
                        "--lensmodel", model, "--focal", f"{focal:.0f}", "--object-spacing",
                        str(SQUARE), "--object-width-n", "9", "--object-height-n", "6",
                        "--outdir", tmp, "*.jpg"], cwd=tmp, check=True, capture_output=True)
        seconds = time.perf_counter() - t0
        out = subprocess.run(["/usr/bin/python3", "-c", _MRCAL_RESIDUALS,
                              str(Path(tmp) / "camera-0.cameramodel")], check=True,
                             capture_output=True, text=True).stdout
    return {**json.loads(out), "seconds": seconds, "model": model}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--knots", type=parse_knots, default=(16, 9))
    args = ap.parse_args()
    objs, imgs, size, names = detections()
    t0 = time.perf_counter()
    res = calibrate_camera(objs, imgs, size, lens=f"splined-{args.knots[0]}x{args.knots[1]}",
                           loss="huber")
    seconds = time.perf_counter() - t0
    r = np.concatenate(res.residuals)
    kept = res.n_points
    print(f"ours  {res.camera.lens}: {kept} points kept, RMS {res.rms:.3f} px per point, "
          f"{np.sqrt(np.mean(r**2)):.3f} px per coordinate, core "
          f"{res.camera.params[:4].round(1).tolist()}, {seconds:.1f} s")
    if shutil.which("mrcal-calibrate-cameras") is None:
        print("mrcal: not installed (apt-get install mrcal python3-mrcal)")
        return 0
    m = mrcal_fit(objs, imgs, names, res.camera.lens, res.camera.fx)
    print(f"mrcal {m['model']}: {m['kept']} points kept, RMS {m['rms_point']:.3f} px per "
          f"point, {m['rms_coordinate']:.3f} px per coordinate, core "
          f"{np.round(m['core'], 1).tolist()}, {m['seconds']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
