"""The detection cache on the paths put in time (``--sync``, ``--bag``), and a bag decoded once.

Oracles: the number of detector calls and message deserializations (counted through
monkeypatch), the first run's calibration (a cached run reproduces it exactly), the
synthetic ground truth, and rosbags' own deserializer for the header stamps read from the
message bytes.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

import rig.detection.workers as workers
from rig.io.bags import header_stamp_ns
from rig.pipeline import calibrate_rig
from rig.synth.motion import make_free_running_sequence
from rig.synth.render import rig_from_truth_dict

BOARD = "chessboard:9x6:0.035"


@pytest.fixture
def counted(monkeypatch):
    """Counts of ``detect`` calls on the stream path and of bag message deserializations."""
    from rosbags.highlevel import AnyReader

    counts: Counter = Counter()
    real_detect, real_deserialize = workers.detect, AnyReader.deserialize

    def detect(*args, **kwargs):
        counts["detect"] += 1
        return real_detect(*args, **kwargs)

    def deserialize(self, raw, typ):
        counts["deserialize"] += 1
        return real_deserialize(self, raw, typ)

    monkeypatch.setattr(workers, "detect", detect)
    monkeypatch.setattr(AnyReader, "deserialize", deserialize)
    return counts


def _same_rig(a, b):
    for cam in ("left", "right"):
        ca, cb = getattr(a.rig, cam), getattr(b.rig, cam)
        assert (ca.fx, ca.fy, ca.cx, ca.cy) == (cb.fx, cb.fy, cb.cx, cb.cy)
        np.testing.assert_array_equal(ca.dist, cb.dist)
    np.testing.assert_array_equal(a.rig.R, b.rig.R)
    np.testing.assert_array_equal(a.rig.T, b.rig.T)


def _near_truth(rc, gt, tol: float):
    truth = rig_from_truth_dict(gt["rig"])
    assert abs(rc.rig.baseline / truth.baseline - 1) < tol
    assert abs(rc.rig.left.fx / truth.left.fx - 1) < tol


def test_a_free_running_video_pair_is_detected_once(tmp_path, counted):
    """``--sync auto`` on two mp4 streams: the second run into the same folder takes every
    frame from the cache (the detector is not called) and gives the same rig."""
    seq = tmp_path / "seq"
    gt = make_free_running_sequence(seq, n_frames=45, fps=30.0, offset=7.4 / 30.0, fmt="mp4",
                                    supersample=1, seed=4, progress=False)
    n_right = len(gt["frames"]["right"])
    kw = dict(board=BOARD, sync="auto", out_dir=tmp_path / "out", progress=False, workers=1)
    first = calibrate_rig(seq / "left.mp4", seq / "right.mp4", **kw)
    assert counted["detect"] == 45 + n_right
    assert first.detections.n_detected == 45 + n_right
    assert first.detections.cache_path == tmp_path / "out" / "detections_cache.json"
    assert abs(first.detections.sync["offset_frames"] - 7.4) <= 0.05
    _near_truth(first, gt, 0.01)
    counted.clear()
    second = calibrate_rig(seq / "left.mp4", seq / "right.mp4", **kw)
    assert counted["detect"] == 0 and second.detections.n_detected == 0
    assert second.detections.sync["offset_s"] == first.detections.sync["offset_s"]
    _same_rig(first, second)
    counted.clear()  # without the cache everything is detected again
    calibrate_rig(seq / "left.mp4", seq / "right.mp4", **dict(kw, cache=False))
    assert counted["detect"] == 45 + n_right


@pytest.mark.parametrize("fmt", ["bag1", "bag2"])
def test_a_bag_is_decoded_once_and_cached(tmp_path, counted, fmt):
    """Each message of a bag is deserialized once (the index reads the stamps from the
    message bytes); a second calibration from the cache deserializes and detects nothing."""
    seq = tmp_path / "seq"
    gt = make_free_running_sequence(seq, n_frames=24, fps=30.0, fmt=fmt, supersample=1,
                                    seed=5, progress=False, drop_right=[10], late_right=[20])
    bag, topics = seq / gt["files"]["bag"], gt["files"]["topics"]
    n_messages = 24 + 23  # one right frame dropped
    kw = dict(board=BOARD, bag=bag, topics=topics, out_dir=tmp_path / "out", progress=False,
              workers=1)  # detect() counted in this process
    first = calibrate_rig(None, None, **kw)
    assert counted == {"deserialize": n_messages, "detect": n_messages}
    _near_truth(first, gt, 0.01)
    counted.clear()
    second = calibrate_rig(None, None, **kw)
    assert counted == {} and second.detections.n_detected == 0
    _same_rig(first, second)


@pytest.mark.parametrize("little_endian", [True, False])
def test_header_stamps_from_the_message_bytes_match_rosbags(little_endian):
    """The stamp read from a message's first bytes is the one rosbags' deserializer finds,
    in both CDR byte orders and in ROS 1, for both image types."""
    from rosbags.typesys import Stores, get_typestore

    for store, ros2 in ((Stores.ROS2_HUMBLE, True), (Stores.ROS1_NOETIC, False)):
        if not ros2 and not little_endian:
            continue  # ROS 1 has one byte order
        ts = get_typestore(store)
        T = ts.types
        for sec, nsec in ((1_700_000_000, 123_456_789), (0, 999_999_999), (5, 0)):
            stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
            header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam") if ros2 else \
                T["std_msgs/msg/Header"](seq=7, stamp=stamp, frame_id="cam")
            msgs = [T["sensor_msgs/msg/CompressedImage"](header=header, format="jpeg",
                                                         data=np.arange(5, dtype=np.uint8)),
                    T["sensor_msgs/msg/Image"](header=header, height=1, width=3,
                                               encoding="mono8", is_bigendian=0, step=3,
                                               data=np.arange(3, dtype=np.uint8))]
            for msg in msgs:
                if ros2:
                    raw = ts.serialize_cdr(msg, msg.__msgtype__, little_endian=little_endian)
                    back = ts.deserialize_cdr(raw, msg.__msgtype__)
                else:
                    raw = ts.serialize_ros1(msg, msg.__msgtype__)
                    back = ts.deserialize_ros1(raw, msg.__msgtype__)
                want = back.header.stamp.sec * 1_000_000_000 + back.header.stamp.nanosec
                assert header_stamp_ns(raw, ros2) == want == sec * 1_000_000_000 + nsec
