"""Damaged and odd bag messages: each ends in one SequenceError naming the bag, the topic
and the message (step 0, a mono16 step too short for its width, a message shorter than its
header, random bytes, a frame of another size among the topic's)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rig.errors import ImageSizeError, SequenceError
from rig.io.bags import (
    bag_topic,
    decode_image,
    header_stamp_ns,
    iter_topic_images,
    raw_image_size,
    write_stereo_bag,
)

T = "sensor_msgs/msg/Image"


def _image(h=4, w=6, step=6, encoding="mono8", n=None):
    return SimpleNamespace(height=h, width=w, step=step, encoding=encoding, is_bigendian=0,
                           data=np.arange(n if n is not None else h * step, dtype=np.uint8))


def test_step_zero_and_short_mono16_step_are_refused():
    with pytest.raises(SequenceError, match=r"m: a 6×4 mono8 image needs a row step of at "
                                            r"least 6 bytes .* got step 0"):
        decode_image(_image(step=0), T, "m")
    # mono16 of width 6 needs 12 bytes a row; an odd step of 7 used to fail in numpy's view
    with pytest.raises(SequenceError, match="needs a row step of at least 12 bytes"):
        decode_image(_image(step=7, encoding="mono16"), T, "m")
    # an odd step that is long enough is only row padding
    img = decode_image(_image(step=13, encoding="mono16"), T, "m")
    assert img.shape == (4, 6)
    with pytest.raises(SequenceError, match="size of at least 1×1"):
        decode_image(_image(h=0), T, "m")
    with pytest.raises(SequenceError, match="cannot decode"):
        decode_image(SimpleNamespace(format="jpeg", data=b"\xff\xd8garbage"),
                     "sensor_msgs/msg/CompressedImage", "m")


def test_a_message_shorter_than_its_header():
    with pytest.raises(SequenceError, match="shorter than a message header"):
        header_stamp_ns(b"\x00\x01\x00", ros2=True)
    assert raw_image_size(b"\x00\x01\x00\x00", ros2=True) is None


def _bag_of(path, raws, topic="/cam"):
    """A ROS 1 bag whose image topic holds these serialized messages as they are."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as w:
        conn = w.add_connection(topic, T, typestore=ts)
        for k, raw in enumerate(raws):
            w.write(conn, 10**9 + k * 33_000_000, raw)
    return path


def _mono8_raw(h, w, stamp_s):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    t = ts.types
    header = t["std_msgs/msg/Header"](
        seq=0, stamp=t["builtin_interfaces/msg/Time"](sec=stamp_s, nanosec=0), frame_id="c")
    msg = t["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding="mono8",
                                     is_bigendian=0, step=w, data=np.zeros(h * w, np.uint8))
    return bytes(ts.serialize_ros1(msg, msg.__msgtype__))


def test_a_truncated_message_is_refused_naming_topic_and_message(tmp_path):
    raws = [_mono8_raw(4, 6, 1), b"\x01\x02\x03"]
    bag = _bag_of(tmp_path / "short.bag", raws)
    with pytest.raises(SequenceError, match=r"short.bag: topic /cam, message 1: 3 bytes, "
                                            "shorter than a message header"):
        bag_topic(bag, "/cam")


def test_random_bytes_are_refused_when_decoded(tmp_path):
    rng = np.random.default_rng(3)
    raws = [_mono8_raw(4, 6, 1), bytes(rng.integers(0, 256, 40, dtype=np.uint8))]
    t = bag_topic(_bag_of(tmp_path / "noise.bag", raws), "/cam")
    with pytest.raises(SequenceError, match=r"noise.bag: topic /cam, message \d \(frame \d\)"):
        dict(iter_topic_images(t))


def test_a_frame_of_another_size_is_refused_before_decoding(tmp_path):
    raws = [_mono8_raw(4, 6, 1), _mono8_raw(4, 6, 2), _mono8_raw(5, 6, 3), _mono8_raw(4, 6, 4)]
    with pytest.raises(ImageSizeError, match=r"topic /cam: 1 of 4 images differ in size from "
                                             r"the other 6×4 ones: message 2 \(6×5\)"):
        bag_topic(_bag_of(tmp_path / "sizes.bag", raws), "/cam")


@pytest.mark.parametrize("fmt", ["bag1", "bag2"])
def test_raw_image_size_reads_both_serializations(tmp_path, fmt):
    grey = np.zeros((7, 9), np.uint8)
    path = tmp_path / ("b.bag" if fmt == "bag1" else "b2")
    write_stereo_bag(path, fmt, {"/a": (np.array([10**9, 2 * 10**9]), [grey, grey], False)})
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        sizes = [raw_image_size(raw, r.is2) for _, _, raw in r.messages()]
    assert sizes == [(9, 7), (9, 7)]


def test_compressed_frames_of_another_size_are_refused_when_decoded(tmp_path):
    a, b = np.zeros((8, 10), np.uint8), np.zeros((9, 10), np.uint8)
    path = write_stereo_bag(tmp_path / "c.bag", "bag1",
                            {"/c": (np.array([1, 2, 3]) * 10**9, [a, b, a], True)})
    with pytest.raises(ImageSizeError, match=r"topic /c, message 1 \(frame 1\): a 10×9 image "
                                             r"among 10×8 ones"):
        dict(iter_topic_images(bag_topic(path, "/c")))
