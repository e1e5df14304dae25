"""Sparse frames of a video sought (``rig.io.frames.frames_of``): the same pixels as a decode
from the start, for the codecs OpenCV writes (key frames every 12 frames for mp4v and XVID,
every frame for MJPG), and a decode from the start where the backend will not seek; one
decoder thread (the stereo pass's captures) decodes the same pixels.  The frames are read
grey from the decoder's luma (``rig.io.video.open_grey``): the BGR path's grey exactly for
mp4v and XVID, to a grey level for MJPG (its full-range luma rounds on its own)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import rig.io.frames as frames_mod
from rig.io.frames import frames_of, open_camera
from rig.io.video import SEEK_AHEAD


def _write(path, fourcc: str, n: int, colour: bool = False) -> None:
    """A video whose frames differ (a moving gradient and a square, so that P-frames hold
    changes); ``colour``: the blue and red channels gradients of their own."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30.0, (96, 64))
    assert w.isOpened()
    yy, xx = np.mgrid[0:64, 0:96]
    for i in range(n):
        img = ((xx * 2 + yy + 3 * i) % 256).astype(np.uint8)
        img[10:30, (i % 60):(i % 60) + 20] = 255 - 4 * (i % 50)
        bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if colour:
            bgr[..., 0] = (xx + 5 * i) % 200
            bgr[..., 2] = (3 * yy + i) % 180 + 40
        w.write(bgr)
    w.release()


def _decoded(path, n: int) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    for _ in range(n):
        ok, img = cap.read()
        assert ok
        out.append(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    cap.release()
    return out


@pytest.mark.parametrize(("fourcc", "ext"), [("mp4v", ".mp4"), ("XVID", ".avi"),
                                             ("MJPG", ".avi")])
def test_sought_frames_are_the_decoded_ones(tmp_path, fourcc, ext):
    n = 3 * SEEK_AHEAD + 40
    path = tmp_path / f"v{ext}"
    _write(path, fourcc, n)
    ref = _decoded(path, n)
    wanted = {3, SEEK_AHEAD + 30, SEEK_AHEAD + 31, 2 * SEEK_AHEAD + 37, n - 1}
    got = dict(frames_of(open_camera(path, "left"), wanted))
    assert sorted(got) == sorted(wanted)
    tolerance = 1 if fourcc == "MJPG" else 0
    for i in wanted:
        assert np.abs(got[i].astype(int) - ref[i]).max() <= tolerance, i
        # not the neighbours' pixels: the frames differ from one to the next (3 levels)
        assert np.abs(got[i].astype(int) - ref[i - 1]).max() > 1


def test_a_capture_that_lands_elsewhere_is_decoded_from_the_start(tmp_path, monkeypatch):
    n = 2 * SEEK_AHEAD + 10
    path = tmp_path / "v.mp4"
    _write(path, "mp4v", n)
    ref = _decoded(path, n)
    monkeypatch.setattr(frames_mod, "seek_frame", lambda cap, frame: False)
    got = dict(frames_of(open_camera(path, "left"), {n - 2, 1}))
    assert np.array_equal(got[n - 2], ref[n - 2]) and np.array_equal(got[1], ref[1])


def test_one_decoder_thread_decodes_the_same_frames(tmp_path):
    from rig.io.video import open_capture

    path = tmp_path / "v.mp4"
    _write(path, "mp4v", 40)
    ref = _decoded(path, 40)
    cap = open_capture(path, threads=1)
    assert cap.get(cv2.CAP_PROP_N_THREADS) == 1
    for i in range(40):
        ok, img = cap.read()
        assert ok and np.array_equal(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), ref[i]), i
    cap.release()
