"""The shared real fisheye rig (../shared/data/fisheye-stereo-960x600), calibrated as a new
user would (``--lens fisheye``), rectified with OpenCV ALONE from the written rig.yaml:
``cv2.fisheye.initUndistortRectifyMap`` with its K, D, R1, P1, the board found again in the
rectified images by ``cv2.findChessboardCorners`` + ``cornerSubPix``.  The board keeps ≥ 0.3×
its original size and the two cameras' corners lie on the same rows within 1 px RMS."""

from __future__ import annotations

import glob
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]
DATA = next((p for p in (ROOT.parent / "shared" / "data" / "fisheye-stereo-960x600",
                         ROOT.parent.parent / "shared" / "data" / "fisheye-stereo-960x600")
             if p.is_dir()), None)
PATTERN = (9, 6)
CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)

# slow: a calibration of 29 real pairs and 116 detections (about 20 s on a shared machine)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(DATA is None, reason="the shared fisheye set is not at "
                                 "../shared/data/fisheye-stereo-960x600")]


def _corners(image: np.ndarray) -> np.ndarray | None:
    """OpenCV's classic detector and cornerSubPix (5×5): (54, 2) or None."""
    found, c = cv2.findChessboardCorners(image, PATTERN, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                         | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    return cv2.cornerSubPix(image, c, (5, 5), (-1, -1), CRITERIA).reshape(-1, 2)


def _span(c: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((c - c.mean(axis=0)) ** 2, axis=1))))


def opencv_rectified_figures(yaml_path: Path, pairs: list[tuple[str, str]]) -> dict:
    """Board size ratio (median of rectified span / original span) and the RMS of the row
    difference of the corners found in both rectified images, maps from the file alone."""
    fs = cv2.FileStorage(str(yaml_path), cv2.FILE_STORAGE_READ)
    m = {k: fs.getNode(k).mat() for k in ("M1", "D1", "M2", "D2", "R1", "R2", "P1", "P2")}
    fs.release()
    # The rectified size: twice the principal point + 1 (the files put it at the centre).
    size = (int(round(2 * m["P1"][0, 2] + 1)), int(round(2 * m["P1"][1, 2] + 1)))
    maps = [cv2.fisheye.initUndistortRectifyMap(m[f"M{i}"], m[f"D{i}"], m[f"R{i}"],
                                                m[f"P{i}"], size, cv2.CV_32FC1)
            for i in (1, 2)]
    ratios, dy = [], []
    for names in pairs:
        images = [cv2.imread(n, cv2.IMREAD_GRAYSCALE) for n in names]
        rect = [cv2.remap(im, *mp, cv2.INTER_LINEAR) for im, mp in zip(images, maps,
                                                                         strict=True)]
        orig = [_corners(im) for im in images]
        found = [_corners(im) for im in rect]
        for o, r in zip(orig, found, strict=True):
            if o is not None and r is not None:
                ratios.append(_span(r) / _span(o))
        if found[0] is not None and found[1] is not None:
            dy.append(found[1][:, 1] - found[0][:, 1])
    dy = np.concatenate(dy) if dy else np.array([np.nan])
    return {"size": size, "board_ratio": float(np.median(ratios)) if ratios else 0.0,
            "row_rms_px": float(np.sqrt(np.mean(dy ** 2))), "pairs_found": len(dy) // 54,
            "views_found": len(ratios)}


def _pairs() -> list[tuple[str, str]]:
    left = sorted(glob.glob(str(DATA / "left*.jpg")))
    return [(p, p.replace("left", "right")) for p in left]


@pytest.fixture(scope="module")
def written_rig(tmp_path_factory):
    from rig.io.rigfiles import save_rig
    from rig.pipeline import calibrate_rig

    out = tmp_path_factory.mktemp("fisheye-real")
    rc = calibrate_rig(str(DATA / "left*.jpg"), str(DATA / "right*.jpg"),
                       "chessboard:9x6:0.02423", out_dir=out, progress=False, cache=False,
                       lens="fisheye", workers=1)
    save_rig(rc.rig, out / "rig.yaml")
    return rc, out / "rig.yaml"


def test_written_rectification_of_the_real_fisheye_rig_works_with_opencv_alone(written_rig):
    rc, path = written_rig
    fig = opencv_rectified_figures(path, _pairs())
    assert fig["pairs_found"] >= 20
    assert fig["board_ratio"] >= 0.3
    assert fig["row_rms_px"] <= 1.0
    # and the calibration's own figure is reported, in a view of sane scale
    vd = rc.vertical_disparity
    assert vd["reported"] and vd["board_scale"] >= 0.3 and vd["rms"] <= 1.0
