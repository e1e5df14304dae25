"""Video frames read grey from the decoder's luma (``rig.io.video.open_grey``): the same grey
as ``cv2.cvtColor`` of the decoded BGR frame for the codecs OpenCV writes (mp4v and XVID,
limited-range luma: exactly; MJPG, full range: to a grey level, its own rounding), within
the tolerance for a colour scene, and read through BGR where the luma is not the grey (the
table's check refuses it)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rig.io.video import (
    GREY_SHARE,
    GREY_TOLERANCE,
    GreyCapture,
    _fitted_mapping,
    grey_mapping,
    open_grey,
)
from tests.rig.io.test_video_seek import _decoded, _write


def _read(cap, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        ok, img = cap.read()
        assert ok
        out.append(img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    cap.release()
    return out


@pytest.mark.parametrize(("fourcc", "ext"), [("mp4v", ".mp4"), ("XVID", ".avi"),
                                             ("MJPG", ".avi")])
def test_a_grey_video_reads_the_bgr_paths_grey_from_its_luma(tmp_path, fourcc, ext, capfd):
    n = 40
    path = tmp_path / f"v{ext}"
    _write(path, fourcc, n)
    ref = _decoded(path, n)
    cap = open_grey(path, threads=1)
    assert isinstance(cap, GreyCapture)  # the luma is the grey: no BGR conversion
    got = _read(cap, n)
    tolerance = 1 if fourcc == "MJPG" else 0
    for i in range(n):
        assert got[i].shape == ref[i].shape and got[i].dtype == np.uint8
        assert np.abs(got[i].astype(int) - ref[i]).max() <= tolerance, i
    assert "WARN" not in capfd.readouterr().err  # the backend's format warning held back


def test_a_colour_video_reads_within_the_tolerance(tmp_path):
    n = 20
    path = tmp_path / "c.mp4"
    _write(path, "mp4v", n, colour=True)
    ref = _decoded(path, n)
    got = _read(open_grey(path), n)
    for a, b in zip(got, ref, strict=True):
        close = np.abs(a.astype(int) - b) <= GREY_TOLERANCE
        assert close.mean() >= GREY_SHARE


def test_a_luma_that_is_not_the_grey_is_refused():
    rng = np.random.default_rng(0)
    y = rng.integers(16, 236, size=(64, 96)).astype(np.uint8)
    grey = np.clip(np.round((y.astype(float) - 16) * 255 / 219), 0, 255).astype(np.uint8)
    lut = _fitted_mapping(y, grey)
    assert lut is not None and np.array_equal(lut[y], grey)  # the limited range, mapped
    # a grey that the luma does not determine (another channel mixed in): no table
    other = np.clip(grey.astype(int) + rng.integers(-40, 40, size=y.shape), 0, 255)
    assert _fitted_mapping(y, other.astype(np.uint8)) is None


def test_a_file_that_is_not_a_video_has_no_mapping(tmp_path):
    path = tmp_path / "x.mp4"
    path.write_bytes(b"not a video")
    with pytest.raises(Exception, match="cannot open the video"):
        grey_mapping(path)
