"""ROS bags: camera images by topic, stamped by their message headers (rosbags, no ROS install).

Reads ROS 1 ``.bag`` files and ROS 2 bags (a folder with ``metadata.yaml`` and sqlite3 or
mcap storage, or the storage file itself) through ``rosbags.highlevel.AnyReader``.
Messages are ``sensor_msgs/Image`` (``mono8``, ``mono16``, ``8UC1``, ``16UC1``, ``bgr8``,
``rgb8``, ``bgra8``, ``rgba8``, ``8UC3``/``8UC4`` (BGR/BGRA, as cv_bridge reads them), the
``bayer_*8`` encodings and 4:2:2 ``yuv422`` (UYVY, as
ROS names it), ``uyvy``, ``yuv422_yuy2``, ``yuyv``; every image is turned into 8-bit grey)
or ``sensor_msgs/CompressedImage`` (anything ``cv2.imdecode`` reads).  Frames are ordered
by header stamp, whatever order they arrived in; a repeated stamp keeps the first message.
A driver that leaves the header stamp at zero (more than ``MAX_REPEATED_STAMPS`` of the
messages repeat a stamp) is stamped by the bag's record times instead, and the summary
says so (``stamp_source``).

Writing (:func:`write_stereo_bag`, for the synthetic recordings): ROS 1 (``bag1``) or ROS 2
(``bag2``, sqlite3 or mcap storage), a raw ``mono8`` topic and a JPEG-compressed one.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from rig.errors import ImageSizeError, MissingFileError, SequenceError

__all__ = ["BagTopic", "bag_topic", "decode_image", "header_stamp_ns", "image_topics",
           "iter_topic_images", "raw_image_size", "write_stereo_bag"]

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")

_BAYER = {"bayer_rggb8": cv2.COLOR_BayerRG2GRAY, "bayer_bggr8": cv2.COLOR_BayerBG2GRAY,
          "bayer_gbrg8": cv2.COLOR_BayerGB2GRAY, "bayer_grbg8": cv2.COLOR_BayerGR2GRAY}
_COLOUR = {"bgr8": (3, cv2.COLOR_BGR2GRAY), "rgb8": (3, cv2.COLOR_RGB2GRAY),
           "bgra8": (4, cv2.COLOR_BGRA2GRAY), "rgba8": (4, cv2.COLOR_RGBA2GRAY),
           # OpenCV type names, which cv_bridge reads as BGR(A) (cv_bridge's own convention)
           "8UC3": (3, cv2.COLOR_BGR2GRAY), "8UC4": (4, cv2.COLOR_BGRA2GRAY),
           # 4:2:2 as USB cameras send it (usb_cam, v4l2_camera): ROS's "yuv422" is UYVY.
           "yuv422": (2, cv2.COLOR_YUV2GRAY_UYVY), "uyvy": (2, cv2.COLOR_YUV2GRAY_UYVY),
           "yuv422_yuy2": (2, cv2.COLOR_YUV2GRAY_YUY2), "yuyv": (2, cv2.COLOR_YUV2GRAY_YUY2)}

#: Header stamps are taken unless more than this fraction of a topic's messages repeat an
#: earlier one (drivers that leave the stamp at zero); the bag's record times are then used.
MAX_REPEATED_STAMPS = 0.1


@dataclass
class BagTopic:
    """One image topic of a bag, in header-stamp order.

    Attributes
    ----------
    bag : Path
    topic : str
    msgtype : str
    stamps_ns : array, shape (F,)
        Header stamps (ns), increasing.
    order : array, shape (F,)
        Position of each of those frames among the topic's messages in the bag.
    repeated : int
        Messages dropped for repeating an earlier stamp.
    keys : list of str
        SHA-1 of each of those frames' serialized message: its detection cache key.
    stamp_source : str
        ``"header stamps"``, or the bag's record times when the headers' stamps repeat
        (``MAX_REPEATED_STAMPS``), with the reason.
    """

    bag: Path
    topic: str
    msgtype: str
    stamps_ns: np.ndarray
    order: np.ndarray
    repeated: int = 0
    keys: list = field(default_factory=list)
    stamp_source: str = "header stamps"


def _reader(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise MissingFileError(f"the bag {path} does not exist")
    if path.name == "metadata.yaml":  # a ROS 2 bag named by its metadata: the bag's folder
        path = path.parent
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own error types per format
        raise SequenceError(f"cannot read the bag {path}: {exc}") from None
    return reader


def image_topics(path) -> list[tuple[str, str, int]]:
    """``(topic, message type, message count)`` of a bag's image topics, by topic name."""
    reader = _reader(Path(path))
    try:
        return sorted((c.topic, c.msgtype.rsplit("/", 1)[-1], int(c.msgcount))
                      for c in reader.connections if c.msgtype in IMAGE_TYPES)
    finally:
        reader.close()


def header_stamp_ns(raw, ros2: bool) -> int:
    """The header stamp (ns) of a serialized ``Image`` or ``CompressedImage`` message.

    Both types begin with ``std_msgs/Header``, so the stamp is read from the message's
    first bytes, without deserializing (copying) the image: indexing a topic costs no
    image decode, and each frame is decoded once, by :func:`iter_topic_images`.

    Parameters
    ----------
    raw : bytes
        The message as stored: ROS 2 CDR (a 4-byte encapsulation header whose second byte
        is 1 for little-endian, then ``int32 sec``, ``uint32 nanosec``) or ROS 1
        (little-endian ``uint32 seq``, ``uint32 secs``, ``uint32 nsecs``).
    ros2 : bool

    Returns
    -------
    int
    """
    if len(raw) < 12:
        raise SequenceError(f"{len(raw)} bytes, shorter than a message header (12)")
    if ros2:
        sec, nsec = struct.unpack_from("<iI" if raw[1] else ">iI", raw, 4)
    else:
        _, sec, nsec = struct.unpack_from("<III", raw, 0)
    return int(sec) * 1_000_000_000 + int(nsec)


def raw_image_size(raw, ros2: bool) -> tuple[int, int] | None:
    """``(width, height)`` of a serialized ``sensor_msgs/Image`` from its first bytes, or
    None where the message is too short to say (its decoding then has its say).

    After the header's stamp comes its ``frame_id`` (a ``uint32`` length, then the bytes:
    ROS 2 CDR counts the closing NUL and aligns what follows to 4 bytes from the end of
    the 4-byte encapsulation header), then ``uint32 height``, ``uint32 width``.
    """
    try:
        end = "<" if not ros2 or raw[1] else ">"
        (n,) = struct.unpack_from(end + "I", raw, 12)
        at = 16 + n
        if ros2:
            at = 4 + -(-(at - 4) // 4) * 4
        h, w = struct.unpack_from(end + "II", raw, at)
    except (struct.error, IndexError):
        return None
    return int(w), int(h)


def _check_one_size(path: Path, topic: str, sizes: list) -> None:
    """Refuse a topic whose ``Image`` messages are not all of one size (``sizes``: their
    ``(width, height)`` or None), naming the odd frames, before any is decoded: a frame of
    another size used to reach the calibration, which then did not converge."""
    known = [(i, sz) for i, sz in enumerate(sizes) if sz is not None]
    if not known:
        return
    counts: dict = {}
    for _, sz in known:
        counts[sz] = counts.get(sz, 0) + 1
    common = max(counts, key=counts.get)
    odd = [(i, sz) for i, sz in known if sz != common]
    if odd:
        listed = ", ".join(f"message {i} ({w}×{h})" for i, (w, h) in odd[:10])
        more = f" and {len(odd) - 10} more" if len(odd) > 10 else ""
        raise ImageSizeError(
            f"{path}: topic {topic}: {len(odd)} of {len(known)} images differ in size from "
            f"the other {common[0]}×{common[1]} ones: {listed}{more}; one camera's images "
            "must all have the same size: record the topic at one resolution")


def bag_topic(path, topic: str) -> BagTopic:
    """Index an image topic: its header stamps in order.

    Raises
    ------
    ImageSizeError
        A raw ``Image`` topic whose messages are not all of one size (read from the
        message bytes, :func:`raw_image_size`), naming the odd messages.
    SequenceError
        A message shorter than its header (named).  The topic is not in the bag (the
        message lists the bag's image topics and the others), it does not carry images,
        or it has no message (the message lists the image topics that have some).
    """
    path = Path(path)
    reader = _reader(path)
    try:
        names = {c.topic for c in reader.connections}
        if topic not in names and "/" + topic in names:
            topic = "/" + topic  # a relative name resolves in the root namespace, as in ROS
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            listing = ", ".join(f"{c.topic} ({c.msgtype})" for c in reader.connections)
            sub = sorted(c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES
                         and c.topic.startswith(topic.rstrip("/") + "/"))
            hint = f" (did you mean {', '.join(sub)}?)" if sub else ""
            raise SequenceError(f"{path} has no topic {topic!r}{hint}; it has: "
                                f"{listing or 'none'}")
        msgtype = conns[0].msgtype
        if msgtype not in IMAGE_TYPES:
            raise SequenceError(f"{path}: topic {topic} carries {msgtype}, not "
                                "sensor_msgs/Image or sensor_msgs/CompressedImage")
        stamps, recorded, keys, sizes = [], [], [], []
        raw_images = msgtype == IMAGE_TYPES[0]
        for i, (_, t_ns, raw) in enumerate(reader.messages(connections=conns)):
            try:
                stamps.append(header_stamp_ns(raw, reader.is2))
            except SequenceError as exc:
                raise SequenceError(f"{path}: topic {topic}, message {i}: {exc}; the bag is "
                                    "damaged: record it again or leave this topic out") from None
            recorded.append(t_ns)
            keys.append(hashlib.sha1(raw).hexdigest())
            sizes.append(raw_image_size(raw, reader.is2) if raw_images else None)
        if not stamps:
            others = ", ".join(f"{c.topic} ({c.msgcount})" for c in reader.connections
                               if c.msgtype in IMAGE_TYPES and c.msgcount)
            raise SequenceError(f"{path}: topic {topic} has no message; give an image topic "
                                f"that has some (messages): {others or 'none in this bag'}")
    finally:
        reader.close()
    _check_one_size(path, topic, sizes)
    stamps = np.asarray(stamps, dtype=np.int64)
    source = "header stamps"
    n_repeated = len(stamps) - len(np.unique(stamps))
    if n_repeated > MAX_REPEATED_STAMPS * len(stamps):
        stamps = np.asarray(recorded, dtype=np.int64)
        source = (f"bag record times ({n_repeated} of the {len(recorded)} header stamps "
                  "repeat an earlier one)")
    order = np.argsort(stamps, kind="stable")  # out-of-order arrival
    keep = np.concatenate([[True], np.diff(stamps[order]) > 0]) if len(order) else order
    return BagTopic(path, topic, msgtype, stamps[order][keep], order[keep],
                    int(len(order) - keep.sum()), [keys[int(o)] for o in order[keep]],
                    source)


def decode_image(msg, msgtype: str, where: str = "") -> np.ndarray:
    """An image message as an 8-bit grey image, shape (H, W).

    Raises
    ------
    SequenceError
        An unsupported encoding, undecodable data, an empty image or a row step shorter
        than its width in bytes (``step = 0``, an odd ``mono16`` step), fewer bytes than
        ``height × step`` (``where`` names the message).
    """
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if msgtype.endswith("CompressedImage"):
        try:
            img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        except cv2.error:
            img = None
        if img is None or img.size == 0:
            raise SequenceError(f"{where}: cannot decode the {str(msg.format)[:40]!r} image")
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3
                               else cv2.COLOR_BGRA2GRAY)
        return (img >> 8).astype(np.uint8) if img.dtype == np.uint16 else img
    h, w, step, enc = int(msg.height), int(msg.width), int(msg.step), str(msg.encoding)
    if enc in ("mono8", "8UC1") or enc in _BAYER:
        depth = 1
    elif enc in ("mono16", "16UC1"):
        depth = 2
    elif enc in _COLOUR:
        depth = _COLOUR[enc][0]
    else:
        raise SequenceError(f"{where}: image encoding {enc[:40]!r} is not supported (mono8, "
                            f"mono16, {', '.join(_COLOUR)}, {', '.join(_BAYER)})")
    if h < 1 or w < 1 or step < depth * w:
        raise SequenceError(
            f"{where}: a {w}×{h} {enc} image needs a row step of at least {depth * w} bytes "
            f"and a size of at least 1×1, got step {step}; the message is damaged")
    if h * step > len(data):
        raise SequenceError(f"{where}: {len(data)} bytes for a {w}×{h} image of step {step}")
    rows = data[: h * step].reshape(h, step)
    try:
        if depth == 1:
            img = np.ascontiguousarray(rows[:, :w])
            return cv2.cvtColor(img, _BAYER[enc]) if enc in _BAYER else img
        if depth == 2 and enc not in _COLOUR:
            img = rows[:, : 2 * w].copy().view(">u2" if msg.is_bigendian else "<u2")
            return (img.astype(np.uint16) >> 8).astype(np.uint8)
        ch, code = _COLOUR[enc]
        return cv2.cvtColor(np.ascontiguousarray(rows[:, : ch * w].reshape(h, w, ch)), code)
    except cv2.error as exc:  # a Bayer or 4:2:2 image of odd or 1-pixel size
        first = str(exc).strip().splitlines()[-1][:120]
        raise SequenceError(f"{where}: cannot convert the {w}×{h} {enc} image ({first})"
                            ) from None


def iter_topic_images(topic: BagTopic, wanted=None):
    """Yield ``(frame, grey image)`` of a topic, ``frame`` indexing ``topic.stamps_ns``.

    The bag is read once, in its own order; frames come out in that order.  Only the
    frames in ``wanted`` (a container of frame indices; default all) are deserialized and
    decoded.

    Raises
    ------
    SequenceError
        A message that cannot be deserialized or decoded, naming the bag, the topic, the
        message and the frame; :class:`rig.errors.ImageSizeError` for an image of another
        size than the topic's first (compressed topics: their sizes are known only once
        decoded; raw topics are checked by :func:`bag_topic`).
    """
    frame_of = {int(o): k for k, o in enumerate(topic.order)
                if wanted is None or k in wanted}
    if not frame_of:
        return
    reader = _reader(topic.bag)
    try:
        conns = [c for c in reader.connections if c.topic == topic.topic]
        size = None  # of the first image decoded: every other must have it
        for i, (c, _, raw) in enumerate(reader.messages(connections=conns)):
            k = frame_of.get(i)
            if k is None:
                continue
            where = f"{topic.bag}: topic {topic.topic}, message {i} (frame {k})"
            try:
                msg = reader.deserialize(raw, c.msgtype)
            except Exception as exc:  # rosbags raises struct, index, value and its own errors
                raise SequenceError(f"{where}: cannot read the message ({type(exc).__name__}); "
                                    "the bag is damaged: record it again") from None
            img = decode_image(msg, c.msgtype, where)
            if size is not None and img.shape != size:
                raise ImageSizeError(
                    f"{where}: a {img.shape[1]}×{img.shape[0]} image among {size[1]}×{size[0]} "
                    "ones; one camera's images must all have the same size: record the "
                    "topic at one resolution")
            size = img.shape
            yield k, img
    finally:
        reader.close()


def _messages(typestore, stamp_ns: int, image: np.ndarray, compressed: bool, ros1: bool,
              seq: int):
    T = typestore.types
    stamp = T["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000,
                                             nanosec=stamp_ns % 1_000_000_000)
    header = (T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id="cam") if ros1
              else T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam"))
    if compressed:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
        return T["sensor_msgs/msg/CompressedImage"](header=header, format="jpeg",
                                                    data=buf.ravel())
    h, w = image.shape
    return T["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding="mono8",
                                      is_bigendian=0, step=w,
                                      data=np.ascontiguousarray(image).ravel())


def write_stereo_bag(path, fmt: str, streams: dict, storage: str = "sqlite3") -> Path:
    """Write image streams to a ROS bag.

    Parameters
    ----------
    path : path
        ``.bag`` file (``bag1``) or a folder to create (``bag2``); must not exist.
    fmt : {"bag1", "bag2"}
    streams : dict
        ``{topic: (stamps_ns (F,), images (list of (H, W) uint8), compressed bool)}``, or
        with a fourth item, the receive times (ns, the bag's own stamps; default the header
        stamps): messages are written in receive-time order, so that a late receive time
        makes a frame arrive out of order.
    storage : {"sqlite3", "mcap"}
        ROS 2 storage plugin.

    Returns
    -------
    Path
    """
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if path.exists():
        raise SequenceError(f"{path} exists; the bag writer will not replace it")
    ros1 = fmt == "bag1"
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        ts = get_typestore(Stores.ROS1_NOETIC)
        serialize = ts.serialize_ros1
    elif fmt == "bag2":
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        writer = Writer(path, version=9, storage_plugin=plugin)
        ts = get_typestore(Stores.ROS2_HUMBLE)
        serialize = ts.serialize_cdr
    else:
        raise ValueError(f"fmt must be 'bag1' or 'bag2', got {fmt!r}")
    events = sorted((int(v[3][k] if len(v) > 3 else s), int(s), topic, k)
                    for topic, v in streams.items() for k, s in enumerate(v[0]))
    with writer:
        conns = {topic: writer.add_connection(
            topic, IMAGE_TYPES[1] if comp else IMAGE_TYPES[0], typestore=ts)
            for topic, (_, _, comp, *_) in streams.items()}
        for received, s, topic, k in events:
            _, images, comp, *_ = streams[topic]
            msg = _messages(ts, s, images[k], comp, ros1, k)
            writer.write(conns[topic], received, serialize(msg, msg.__msgtype__))
    return path
