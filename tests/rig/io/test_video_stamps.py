"""A video's stamps are read from its packets without decoding it (rig.io.video.video_stamps):
the same stamps as decoding every frame, so a pass in time (--sync) decodes each video once,
in its detection."""

from __future__ import annotations

import cv2
import numpy as np

import rig.io.video as video
from rig.io.frames import open_camera
from rig.io.streams import camera_frames


def _write(path, n=12, fps=25.0):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (64, 48))
    for k in range(n):
        w.write(np.full((48, 64, 3), 10 * k, np.uint8))
    w.release()


def test_stamps_from_packets_are_the_decoded_frames_stamps_without_a_decode(tmp_path,
                                                                               monkeypatch):
    path = tmp_path / "v.mp4"
    _write(path)
    cap, decoded = cv2.VideoCapture(str(path)), []
    while cap.grab():
        decoded.append(cap.get(cv2.CAP_PROP_POS_MSEC) * 1e-3)
    cap.release()
    assert len(decoded) == 12 and np.allclose(np.diff(decoded), 1 / 25.0)

    grabs, capture = {"raw": 0, "decoded": 0}, cv2.VideoCapture

    class Counting:
        """cv2.VideoCapture counting its grab() calls with and without raw packets."""

        def __init__(self, *a):
            self._cap, self._raw = capture(*a), False

        def set(self, prop, value):
            ok = self._cap.set(prop, value)
            self._raw |= bool(ok and prop == cv2.CAP_PROP_FORMAT and value == -1)
            return ok

        def grab(self):
            grabs["raw" if self._raw else "decoded"] += 1
            return self._cap.grab()

        def __getattr__(self, name):
            return getattr(self._cap, name)

    monkeypatch.setattr(video.cv2, "VideoCapture", Counting)
    frames = camera_frames(open_camera(path, "left"), "left")
    assert frames.stamp_source == "container"
    np.testing.assert_allclose(frames.times, decoded, atol=1e-9)
    assert grabs == {"raw": 13, "decoded": 0}  # 12 packets and the end of the stream
