"""EuRoC ``data.csv`` stamp files that are no such file, and frame rates no camera has:
one SequenceError naming the file and line (or the option), never a traceback."""

from __future__ import annotations

import numpy as np
import pytest

from rig.errors import SequenceError
from rig.io.frames import open_camera
from rig.io.streams import camera_frames, read_euroc_csv


@pytest.mark.parametrize("content,message", [
    (b"#timestamp [ns],filename\n" + b"9" * 400 + b",a.png\n",
     r"data.csv:2: expected 'timestamp_ns,filename' .* \(406 characters\)"),
    (b"1000,a.png\n\xff\xfe,b.png\n", r"data.csv is not UTF-8 text \(byte 0xff\)"),
    (b"1_000,a.png\n", r"data.csv:1: expected 'timestamp_ns,filename'"),
    ("١٢,a.png\n".encode(), r"data.csv:1: expected"),  # digits of another script
    (b"1," + b"a" * 200_000 + b"\n", r"data.csv is no CSV file \(field larger"),
    (b"99999999999999999999,a.png\n", r"data.csv:1: .* at most 19 digits"),  # over int64
])
def test_bad_stamp_files(tmp_path, content, message):
    path = tmp_path / "data.csv"
    path.write_bytes(content)
    with pytest.raises(SequenceError, match=message):
        read_euroc_csv(path)


def test_good_stamp_file_reads_exactly(tmp_path):
    path = tmp_path / "data.csv"
    path.write_bytes(b"\xef\xbb\xbf#timestamp [ns],filename\n"
                     b"1403636579813555456,b.png\n1403636579763555584,a.png\n")
    assert read_euroc_csv(path) == [(1403636579763555584, "a.png"),
                                    (1403636579813555456, "b.png")]


@pytest.mark.parametrize("fps", [float("inf"), float("nan"), 0.0, -30.0, 1e300])
def test_frame_rates_no_camera_has(tmp_path, fps):
    import cv2

    for k in range(3):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(SequenceError, match=r"the left frame rate \(--fps\) must be above 0"):
        camera_frames(open_camera(tmp_path, "left"), "left", fps)
    assert len(camera_frames(open_camera(tmp_path, "left"), "left", 25.0).times) == 3
