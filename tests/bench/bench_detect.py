"""Detection throughput: the parallel stereo pass vs a plain single-process loop.

Renders ``--frames`` synthetic 768×576 stereo pairs (the default rig and board), then times
``detect_stereo_sequence`` (worker threads over the cores, no cache, classic chessboard
detector) against a loop of ``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` over the
same images in this process, ``--repeats`` times each, and prints the median ratio
(goal: ≥ 1.8× on 2 cores).

    python tests/bench/bench_detect.py [--frames 40] [--repeats 5] [--workers N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import cv2  # noqa: E402

from rig.detection.stereo_pass import detect_stereo_sequence  # noqa: E402
from rig.io.frames import open_stereo  # noqa: E402
from rig.synth.render import make_stereo_sequence  # noqa: E402
from rig.targets import DetectorSettings  # noqa: E402
from rig.targets.boards import parse_board  # noqa: E402


def plain_loop(paths: list[Path]) -> float:
    t = time.perf_counter()
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 60, 1e-4)
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(
            img, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            | cv2.CALIB_CB_FAST_CHECK)
        if ok:
            cv2.cornerSubPix(img, c, (11, 11), (-1, -1), crit)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        gt = make_stereo_sequence(tmp, n_frames=args.frames, seed=0, noise=1.0)
        left, right = Path(tmp) / "left", Path(tmp) / "right"
        paths = sorted(left.glob("*.png")) + sorted(right.glob("*.png"))
        settings = DetectorSettings(chessboard_method="classic")
        # Warm-up (pool start, caches) outside the timings.
        detect_stereo_sequence(open_stereo(left, right), parse_board(gt["board"]),
                               settings=settings, cache=False, progress=False, workers=args.workers)
        plain_loop(paths[:4])
        ratios = []
        for r in range(args.repeats):
            t_plain = plain_loop(paths)
            t = time.perf_counter()
            res = detect_stereo_sequence(open_stereo(left, right), parse_board(gt["board"]),
                                         settings=settings, cache=False, progress=False,
                                         workers=args.workers)
            t_par = time.perf_counter() - t
            ratios.append(t_plain / t_par)
            print(f"repeat {r}: plain loop {t_plain:.3f} s, parallel pass {t_par:.3f} s "
                  f"({len(res.usable)} usable pairs), ratio {ratios[-1]:.2f}×")
        print(f"{len(paths)} images of 768×576, {cv2.getNumberOfCPUs()} cores: "
              f"median ratio {statistics.median(ratios):.2f}× (goal ≥ 1.8× on 2 cores)")


if __name__ == "__main__":
    main()
