"""ROS bags through rosbags: encodings, stamps, arrival order, and calibration from a bag
against the same frames from files (the synthetic ground truth)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from rig.cli import main
from rig.errors import SequenceError
from rig.io.bags import bag_topic, decode_image, iter_topic_images, write_stereo_bag
from rig.io.rigfiles import load_rig
from rig.synth.motion import make_free_running_sequence

BOARD = "chessboard:9x6:0.035"


@pytest.fixture(scope="module")
def grey():
    """A smooth 8-bit test image (odd width, so that row padding shows)."""
    y, x = np.mgrid[0:31, 0:45]
    return ((x * 5 + y * 3) % 256).astype(np.uint8)


def _raw(img: np.ndarray, encoding: str, pad: int = 3, bigendian: int = 0):
    h = img.shape[0]
    data = np.ascontiguousarray(img).view(np.uint8).reshape(h, -1)
    step = data.shape[1] + pad
    rows = np.zeros((h, step), np.uint8)
    rows[:, : data.shape[1]] = data
    return SimpleNamespace(height=h, width=img.shape[1], step=step, encoding=encoding,
                           is_bigendian=bigendian, data=rows.ravel())


def test_every_encoding_decodes_to_the_same_grey(grey):
    bgr = cv2.merge([grey, (grey // 2).astype(np.uint8), (255 - grey).astype(np.uint8)])
    truth_bgr = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    T = "sensor_msgs/msg/Image"
    np.testing.assert_array_equal(decode_image(_raw(grey, "mono8"), T), grey)
    np.testing.assert_array_equal(decode_image(_raw(bgr, "bgr8"), T), truth_bgr)
    np.testing.assert_array_equal(decode_image(_raw(bgr[..., ::-1], "rgb8"), T), truth_bgr)
    wide = grey.astype(np.uint16) * 256 + 77
    np.testing.assert_array_equal(decode_image(_raw(wide, "mono16"), T), grey)
    np.testing.assert_array_equal(
        decode_image(_raw(wide.astype(">u2"), "mono16", bigendian=1), T), grey)
    bayer = np.zeros((32, 46), np.uint8)  # an RGGB mosaic of a flat grey: grey back
    bayer[:] = 120
    assert np.abs(decode_image(_raw(bayer, "bayer_rggb8"), T).astype(int) - 120).max() <= 1
    ok, jpg = cv2.imencode(".png", grey)
    comp = SimpleNamespace(format="png", data=jpg.ravel())
    np.testing.assert_array_equal(decode_image(comp, "sensor_msgs/msg/CompressedImage"), grey)
    # 4:2:2 as USB cameras send it: luma in every other byte (UYVY: odd bytes, YUYV: even).
    chroma = ((np.arange(grey.shape[1]) * 37) % 256).astype(np.uint8)[None].repeat(31, 0)
    uyvy = np.stack([chroma, grey], axis=-1)
    yuyv = np.stack([grey, chroma], axis=-1)
    for enc, img in (("yuv422", uyvy), ("uyvy", uyvy), ("yuyv", yuyv), ("yuv422_yuy2", yuyv)):
        even = img[:, :44]  # 4:2:2 needs an even width
        np.testing.assert_array_equal(decode_image(_raw(even, enc), T), grey[:, :44])
    with pytest.raises(SequenceError, match="encoding '32FC1' is not supported"):
        decode_image(_raw(grey, "32FC1"), T, "x")


@pytest.mark.parametrize("fmt,storage", [("bag1", "sqlite3"), ("bag2", "sqlite3"),
                                         ("bag2", "mcap")])
def test_frames_come_back_in_stamp_order(tmp_path, grey, fmt, storage):
    """Written with one frame received late: read back by header stamp, images intact."""
    images = [np.roll(grey, 3 * k, axis=1) for k in range(6)]
    stamps = np.arange(6, dtype=np.int64) * 40_000_000 + 10**18
    received = stamps.copy()
    received[2] += 130_000_000  # arrives after frame 5
    path = tmp_path / ("b.bag" if fmt == "bag1" else "b2")
    write_stereo_bag(path, fmt, {"/a": (stamps, images, False, received),
                                 "/b": (stamps, images, True)}, storage=storage)
    t = bag_topic(path, "/a")
    np.testing.assert_array_equal(t.stamps_ns, stamps)
    assert list(t.order) == [0, 1, 5, 2, 3, 4]  # frame 2 is the bag's last message
    got = dict(iter_topic_images(t))
    for k in range(6):
        np.testing.assert_array_equal(got[k], images[k])
    got_b = dict(iter_topic_images(bag_topic(path, "/b")))  # JPEG: close, not equal
    assert max(np.abs(got_b[k].astype(int) - images[k]).mean() for k in range(6)) < 2
    with pytest.raises(SequenceError, match=r"no topic '/c'; it has: /a \(sensor_msgs/msg/Image"):
        bag_topic(path, "/c")


@pytest.mark.parametrize("fmt", ["bag1", "bag2"])
def test_header_stamps_left_at_zero_fall_back_to_record_times(tmp_path, grey, fmt):
    # Some drivers never set header.stamp: every frame would repeat stamp 0 and all but
    # one would be dropped as repeats; the bag's own record times order them instead.
    images = [np.roll(grey, 3 * k, axis=1) for k in range(5)]
    received = np.arange(5, dtype=np.int64) * 33_000_000 + 10**18
    path = tmp_path / ("z.bag" if fmt == "bag1" else "z2")
    write_stereo_bag(path, fmt, {"/a": (np.zeros(5, np.int64), images, False, received)})
    t = bag_topic(path, "/a")
    np.testing.assert_array_equal(t.stamps_ns, received)
    assert t.stamp_source.startswith("bag record times (4 of the 5 header stamps")
    got = dict(iter_topic_images(t))
    for k in range(5):
        np.testing.assert_array_equal(got[k], images[k])


@pytest.mark.parametrize("fmt", ["bag1", "bag2"])
def test_bag_calibrates_as_the_same_frames_from_files(tmp_path, fmt, capsys):
    """A raw left topic, a JPEG right topic, one dropped and one late right frame: the rig
    from the bag matches the rig from the PNG folders of the same frames."""
    seq = tmp_path / "seq"
    gt = make_free_running_sequence(seq, n_frames=30, fps=30.0, fmt=fmt, supersample=1,
                                    seed=5, progress=False, drop_right=[10], late_right=[20])
    bag = seq / gt["files"]["bag"]
    out = tmp_path / "bag"
    assert main(["calibrate", "--bag", str(bag), "--topics", *gt["files"]["topics"], "--board",
                 BOARD, "--out", str(out / "rig.json"), "--quiet"]) == 0
    doc = json.loads((out / "rig.json").read_text())
    assert doc["meta"]["sync"]["mode"] == "stamps"
    assert 10 in dict(doc["meta"]["frames_rejected"])  # its right partner was dropped
    assert 10 not in doc["meta"]["frames_used"]
    files = tmp_path / "files"
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", BOARD, "--out", str(files / "rig.json"), "--quiet"]) == 0
    a, b = load_rig(out / "rig.json"), load_rig(files / "rig.json")
    assert abs(a.baseline / b.baseline - 1) <= 0.002
    assert abs(a.left.fx / b.left.fx - 1) <= 0.003 and abs(a.right.fx / b.right.fx - 1) <= 0.003
    from calibration.poses import rvec_from_rotation

    assert np.degrees(np.linalg.norm(rvec_from_rotation(a.R @ b.R.T))) <= 0.05
    capsys.readouterr()
    assert main(["calibrate", "--bag", str(bag), "--topics", "/cam0/image_raw", "/nope",
                 "--board", BOARD, "--out", str(tmp_path / "x.json"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no topic '/nope'; it has: /cam0/image_raw" in err and len(err.splitlines()) == 1


def test_an_empty_topic_names_the_topics_that_have_images(tmp_path, grey, capsys):
    """A bag written with rosbags directly (not the project's writer), an image topic with
    no message: one line, exit 2, listing the image topics with messages (it only said the
    topic was empty), and nothing written."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    Image = ts.types["sensor_msgs/msg/Image"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    path = tmp_path / "cams.bag"
    with Writer(path) as w:
        live = w.add_connection("/cam0/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        w.add_connection("/cam1/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        for k in range(3):
            msg = Image(header=Header(seq=k, stamp=Time(sec=100 + k, nanosec=0), frame_id="c"),
                        height=grey.shape[0], width=grey.shape[1], encoding="mono8",
                        is_bigendian=0, step=grey.shape[1], data=grey.ravel())
            w.write(live, (100 + k) * 10**9, ts.serialize_ros1(msg, "sensor_msgs/msg/Image"))
    out = tmp_path / "out"
    assert main(["calibrate", "--bag", str(path), "--topics", "/cam0/image_raw",
                 "/cam1/image_raw", "--board", BOARD, "--out", str(out / "rig.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "topic /cam1/image_raw has no message" in err
    assert "give an image topic that has some (messages): /cam0/image_raw (3)" in err
    assert not out.exists()
