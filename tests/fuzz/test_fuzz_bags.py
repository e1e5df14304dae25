"""Fuzz: ROS bag image messages (:mod:`rig.io.bags`): every encoding, height, width, step,
byte order and truncation of a raw ``Image``, any bytes as a ``CompressedImage``, any bytes
as a serialized message's header, and whole bags of damaged messages."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from hypothesis import strategies as st

from rig.io.bags import (
    _BAYER,
    _COLOUR,
    bag_topic,
    decode_image,
    header_stamp_ns,
    iter_topic_images,
    raw_image_size,
)
from tests.fuzz.fuzzing import BUDGETS, check_parser

ENCODINGS = ["mono8", "8UC1", "mono16", "16UC1", *_COLOUR, *_BAYER, "32FC1", "", "MONO8",
             "mono8\x00", "bgr8 "]
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
_DEPTH = {**{e: 1 for e in ("mono8", "8UC1", *_BAYER)}, "mono16": 2, "16UC1": 2,
          **{e: ch for e, (ch, _) in _COLOUR.items()}}
_sizes = st.one_of(st.integers(0, 24), st.sampled_from([2**16, 2**31 - 1, 2**32 - 1]))


@st.composite
def raw_images(draw):
    enc = draw(st.sampled_from(ENCODINGS))
    h, w = draw(_sizes), draw(_sizes)
    depth = _DEPTH.get(enc, 1)
    step = draw(st.one_of(st.integers(0, depth * min(w, 24) + 7), _sizes))
    full = h * step if h * step < 4096 else 64
    n = draw(st.one_of(st.just(full), st.integers(0, full + 8)))
    data = np.frombuffer(draw(st.binary(min_size=n, max_size=n)), np.uint8)
    return SimpleNamespace(height=h, width=w, step=step, encoding=enc,
                           is_bigendian=draw(st.integers(0, 1)), data=data)


@pytest.mark.parametrize("profile", BUDGETS)
def test_raw_image(profile):
    def parse(msg):
        return msg, decode_image(msg, IMAGE, "bag:/topic#0")

    def valid(result):
        msg, img = result
        assert img.dtype == np.uint8 and img.shape == (msg.height, msg.width)
        assert msg.step >= _DEPTH[msg.encoding] * msg.width

    check_parser(profile, raw_images(), parse, valid)


_PNG = cv2.imencode(".png", (np.arange(48, dtype=np.uint8) * 5).reshape(6, 8))[1].tobytes()


@pytest.mark.parametrize("profile", BUDGETS)
def test_compressed_image(profile):
    def parse(data):
        return decode_image(SimpleNamespace(format="png", data=np.frombuffer(data, np.uint8)),
                            COMPRESSED, "bag:/topic#0")

    def valid(img):
        assert img.dtype == np.uint8 and img.ndim == 2 and img.size > 0

    contents = st.one_of(st.binary(max_size=64),
                         st.integers(0, len(_PNG)).map(lambda k: _PNG[:k]),
                         st.tuples(st.integers(0, len(_PNG) - 1), st.integers(0, 255)).map(
                             lambda t: _PNG[:t[0]] + bytes([t[1]]) + _PNG[t[0] + 1:]))
    check_parser(profile, contents, parse, valid)


@pytest.mark.parametrize("profile", BUDGETS)
def test_message_header(profile):
    def parse(args):
        raw, ros2 = args
        return header_stamp_ns(raw, ros2), raw_image_size(raw, ros2)

    def valid(result):
        stamp, size = result
        assert isinstance(stamp, int) and abs(stamp) < 2**64 * 10**9
        assert size is None or (len(size) == 2 and all(0 <= v < 2**32 for v in size))

    check_parser(profile, st.tuples(st.binary(max_size=40), st.booleans()), parse, valid)


def _serialized(h, w, stamp_s):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    t = ts.types
    header = t["std_msgs/msg/Header"](
        seq=0, stamp=t["builtin_interfaces/msg/Time"](sec=stamp_s, nanosec=0), frame_id="c")
    msg = t["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding="mono8",
                                     is_bigendian=0, step=w,
                                     data=np.full(h * w, 7 * stamp_s % 256, np.uint8))
    return bytes(ts.serialize_ros1(msg, msg.__msgtype__))


@st.composite
def damaged_messages(draw):
    """Three serialized mono8 images (6×4) of which some are cut short, have bytes
    replaced, or are replaced by random bytes or an image of another size."""
    out = []
    for k in range(3):
        raw = _serialized(4, 6, k + 1)
        op = draw(st.sampled_from(["keep", "keep", "cut", "flip", "random", "resize"]))
        if op == "cut":
            raw = raw[:draw(st.integers(0, len(raw) - 1))]
        elif op == "flip":
            i = draw(st.integers(0, len(raw) - 1))
            raw = raw[:i] + draw(st.binary(min_size=1, max_size=4)) + raw[i + 1:]
        elif op == "random":
            raw = draw(st.binary(max_size=80))
        elif op == "resize":
            raw = _serialized(draw(st.integers(1, 6)), draw(st.integers(1, 8)), k + 1)
        out.append(raw)
    return out


@pytest.mark.parametrize("profile", BUDGETS)
def test_bag_of_damaged_messages(profile, tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    counter = iter(range(10**9))

    def parse(raws):
        path = tmp_path / f"b{next(counter)}.bag"
        with Writer(path) as w:
            conn = w.add_connection("/cam", IMAGE, typestore=ts)
            for k, raw in enumerate(raws):
                w.write(conn, 10**9 + k, raw)
        t = bag_topic(path, "/cam")
        return t, dict(iter_topic_images(t))

    def valid(result):
        t, images = result
        assert sorted(images) == list(range(len(t.stamps_ns)))
        assert len({img.shape for img in images.values()}) <= 1
        assert all(img.dtype == np.uint8 and img.ndim == 2 for img in images.values())

    # a bag written and read per example: 40 in the default run (about 2 s)
    check_parser(profile, damaged_messages(), parse, valid, max_examples=40)
