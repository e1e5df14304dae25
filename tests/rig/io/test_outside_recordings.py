"""Recordings as outside tools write them (not this project's writers): stamps in file names
as TUM RGB-D and frame grabbers name them, an EuRoC data.csv saved by a spreadsheet, images
in OpenCV's type names (``8UC3``), a bag of two free-running cameras written with rosbags'
own writer, and ``--prescreen`` on a bag."""

from __future__ import annotations

import json
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from rig.cli import main
from rig.errors import SequenceError
from rig.io.bags import decode_image
from rig.io.frames import open_camera
from rig.io.rigfiles import load_rig
from rig.io.streams import camera_frames, name_stamps, read_euroc_csv
from rig.rig_checks import calibration_failure
from rig.synth.motion import make_free_running_sequence
from rig.synth.render import rig_from_truth_dict

BOARD = "chessboard:9x6:0.035"


def _write_frames(folder, names):
    folder.mkdir(parents=True)
    img = np.full((8, 10), 128, np.uint8)
    for n in names:
        cv2.imwrite(str(folder / n), img)


@pytest.mark.parametrize("pattern", ["{sec}.png", "left_{k:06d}_{sec}.png", "cam0-{ns}.png"])
def test_stamps_in_file_names_as_outside_tools_write_them(tmp_path, pattern):
    """TUM RGB-D's seconds (``1305031102.175304.png``), a grabber's index and stamp
    (``left_000123_1403636579.763555.png``), a prefixed nanosecond stamp: the stamps are
    read from the names (they were the index over an assumed 30 fps), in stamp order."""
    truth_ns = 1_403_636_579_763_555_000 + np.arange(6) * 40_000_000  # 25 fps, µs exact
    names = [pattern.format(sec=f"{s // 10**9}.{s % 10**9 // 1000:06d}", ns=s, k=k)
             for k, s in enumerate(truth_ns)]
    _write_frames(tmp_path / "cam", names[::-1])
    frames = camera_frames(open_camera(tmp_path / "cam", "left"), "left")
    unit = "ns" if "{ns}" in pattern else "s"
    assert frames.stamp_source == f"file names, {unit} since the epoch"
    # to the microsecond (float64 seconds of an epoch stamp hold 0.24 µs)
    np.testing.assert_allclose(frames.times, truth_ns * 1e-9, rtol=0, atol=1e-6)
    assert frames.times[1] - frames.times[0] == pytest.approx(0.04, abs=1e-6)
    assert [p.name for p in frames.paths] == names


def test_names_that_are_no_stamps_stay_frame_numbers(tmp_path):
    assert name_stamps(["frame0001", "frame0002"]) is None
    assert name_stamps(["000000001", "000000002"]) is None  # 1 ns apart: an index
    assert name_stamps(["12-00-59.9", "12-01-00.0"]) is None  # a clock time's seconds
    _write_frames(tmp_path / "cam", [f"frame{k:04d}.jpg" for k in range(1, 5)])
    frames = camera_frames(open_camera(tmp_path / "cam", "left"), "left", fps=25.0)
    assert frames.stamp_source == "index / 25 fps"
    np.testing.assert_allclose(frames.times, np.arange(4) / 25.0)


#: 2023-11-14 22:13:20 UTC, in s.
EPOCH_S = 1_700_000_000


def _stamps(n, fps, per_second, start):
    """``n`` integer stamps at ``fps`` in a unit of ``1/per_second`` s, from ``start`` (in
    that unit), each rounded to the unit as a recorder writes it."""
    return [start + round(k * per_second / fps) for k in range(n)]


@pytest.mark.parametrize("unit, per_second, pattern", [
    ("ms", 10**3, "{}.png"),             # Android / web-cam grabbers
    ("µs", 10**6, "image_{}.png"),       # industrial SDKs
    ("ns", 10**9, "{}.png"),             # EuRoC
])
@pytest.mark.parametrize("fps", [30.0, 25.0])
def test_integer_stamps_are_read_in_their_own_unit(tmp_path, unit, per_second, pattern, fps):
    """Integer stamps since the epoch in ms (13 digits), µs (16) and ns (19) at 30 and
    25 fps: each read in its unit, exactly, and the unit named.  ms and µs were taken for
    ns: steps of 33 ns or 33 µs, the names frame numbers at an assumed 30 fps."""
    written = _stamps(12, fps, per_second, EPOCH_S * per_second + 33)
    names = [pattern.format(v) for v in written]
    _write_frames(tmp_path / "cam", names[::-1])
    frames = camera_frames(open_camera(tmp_path / "cam", "left"), "left")
    assert frames.stamp_source == f"file names, {unit} since the epoch"
    truth_ns = np.array(written, dtype=np.int64) * (10**9 // per_second)
    np.testing.assert_array_equal(name_stamps([n[:-4] for n in names])[0], truth_ns)
    assert [p.name for p in frames.paths] == names
    # the median frame step is the camera's period, to the unit's rounding (and to the
    # 0.24 µs of float64 seconds since the epoch)
    assert np.median(np.diff(frames.times)) == pytest.approx(1 / fps, abs=1e-6 + 1 / per_second)


def test_ns_since_boot_stays_ns_whatever_its_digits(tmp_path):
    """ns since boot, 10 s (11 digits) and an hour (13 digits: an ms date in 2084 too, but
    a 9 h step in ms) after boot, at 30 fps: ns, as before."""
    for boot_s in (10, 3600):
        written = _stamps(8, 30.0, 10**9, boot_s * 10**9)
        assert len(str(written[0])) == (11 if boot_s == 10 else 13)
        stamps, unit = name_stamps([str(v) for v in written])
        assert unit == "ns since boot"
        np.testing.assert_array_equal(stamps, written)
    # seconds with a decimal point since a start: exact, no date
    stamps, unit = name_stamps(["12.5", "12.54", "12.58"])
    assert unit == "s since boot" and list(stamps) == [12_500_000_000, 12_540_000_000,
                                                       12_580_000_000]


def test_integer_seconds_and_slow_stills_in_ms(tmp_path):
    """Whole seconds since the epoch (10 digits, a still every 2 s) and ms stills 3 s apart
    (a hand-held capture): read in s and ms (both were frame numbers, 2 ns / 3 µs apart)."""
    stamps, unit = name_stamps([f"shot_{EPOCH_S + 2 * k}" for k in range(5)])
    assert unit == "s since the epoch"
    np.testing.assert_array_equal(stamps, (EPOCH_S + 2 * np.arange(5)) * 10**9)
    stamps, unit = name_stamps([str(EPOCH_S * 1000 + 3000 * k + k % 2) for k in range(5)])
    assert unit == "ms since the epoch"
    np.testing.assert_array_equal(np.diff(stamps), [3_001_000_000, 2_999_000_000] * 2)


def test_names_that_read_in_two_units_are_refused_naming_the_folder(tmp_path):
    """16 digits a frame every 3 s as µs since the epoch, or at 333 fps as ns 19.7 days
    after boot: no step decides; one line naming the folder and data.csv.  A data.csv
    beside them says which (ns here: 333 fps)."""
    written = [EPOCH_S * 10**6 + 3_000_000 * k for k in range(6)]
    _write_frames(tmp_path / "cam", [f"{v}.png" for v in written])
    with pytest.raises(SequenceError) as err:
        camera_frames(open_camera(tmp_path / "cam", "left"), "left")
    msg = str(err.value)
    assert msg.startswith(str(tmp_path / "cam")) and "\n" not in msg
    assert "µs since the epoch (a frame every 3 s)" in msg
    assert "ns since boot (a frame every 3 ms)" in msg and "data.csv" in msg
    (tmp_path / "cam" / "data.csv").write_text(
        "#timestamp [ns],filename\n" + "".join(f"{v},{v}.png\n" for v in written))
    frames = camera_frames(open_camera(tmp_path / "cam", "left"), "left")
    assert frames.stamp_source == "data.csv"
    np.testing.assert_allclose(np.diff(frames.times), 0.003, rtol=0, atol=1e-6)
    # the same digits a frame every 200 ms: µs (as ns, 5000 fps)
    stamps, unit = name_stamps([str(EPOCH_S * 10**6 + 200_000 * k) for k in range(6)])
    assert unit == "µs since the epoch" and np.all(np.diff(stamps) == 200_000_000)


def test_ms_folders_of_free_running_cameras_name_sync_auto(tmp_path, capsys):
    """Two grabbers' folders named in ms since the epoch, 30 and 25 fps, the right starting
    46.7 ms later: paired by stamp they are two instants a median 6.7 ms apart, refused in
    one line naming --sync auto.  The names were frame numbers (33 ns apart), both put in
    time at an assumed 30 fps and paired by index without a word."""
    t0 = EPOCH_S * 1000
    left = _stamps(30, 30.0, 1000, t0)
    right = _stamps(25, 25.0, 1000, t0 + 47)
    _write_frames(tmp_path / "left", [f"{v}.png" for v in left])
    _write_frames(tmp_path / "right", [f"{v}.png" for v in right])
    # from the written stamps: each left frame's nearest right stamp within half a left
    # period (the median step of the ms-rounded stamps, 33 ms), the median distance (s)
    tl, tr = np.array(left) * 1e-3, np.array(right) * 1e-3
    period = np.median(np.diff(tl))
    near = [np.min(np.abs(tr - t)) for t in tl]
    skew = np.median([d for d in near if d <= 0.5 * period])
    code = main(["calibrate", "--left", str(tmp_path / "left"), "--right",
                 str(tmp_path / "right"), "--board", BOARD, "--out",
                 str(tmp_path / "rig.json"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert 0.006 < skew < 0.0075  # the 6.7 ms of the true instants, to the ms rounding
    assert f"median of {skew * 1e3:.1f} ms ({skew / period:.2f} left frames; 30.3 and 25 fps)" \
        in err
    assert "give --sync auto" in err
    assert not (tmp_path / "rig.json").exists()


def test_euroc_data_csv_from_a_spreadsheet(tmp_path):
    """A byte-order mark and CRLF line endings (a data.csv saved on Windows) read as the
    plain file: the BOM made the header line a bad row."""
    path = tmp_path / "data.csv"
    path.write_bytes("\ufeff#timestamp [ns],filename\r\n20,b.png\r\n10,a.png\r\n"
                     .encode("utf-8"))
    assert read_euroc_csv(path) == [(10, "a.png"), (20, "b.png")]


def test_opencv_type_names_decode_as_cv_bridge_reads_them():
    """``8UC3``/``8UC4`` (what drivers that fill the message from a cv::Mat publish) are
    BGR/BGRA to cv_bridge: the same grey as ``bgr8``/``bgra8`` (they were refused)."""
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, (7, 9, 3), dtype=np.uint8)
    bgra = np.dstack([bgr, np.full((7, 9), 255, np.uint8)])
    for img, enc, code in ((bgr, "8UC3", cv2.COLOR_BGR2GRAY),
                           (bgra, "8UC4", cv2.COLOR_BGRA2GRAY)):
        h, w, ch = img.shape
        rows = np.zeros((h, w * ch + 5), np.uint8)  # padded rows
        rows[:, : w * ch] = img.reshape(h, -1)
        msg = SimpleNamespace(height=h, width=w, step=w * ch + 5, encoding=enc,
                              is_bigendian=0, data=rows.ravel())
        np.testing.assert_array_equal(decode_image(msg, "sensor_msgs/msg/Image", "m"),
                                      cv2.cvtColor(img, code))


def _rosbags_bag(path, streams):
    """A ROS 2 bag written with rosbags' own writer: ``{topic: stamps_ns}`` of tiny mono8
    images (JPEG CompressedImage on a ``…/compressed`` topic), and an IMU topic beside."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    events = []
    for topic, stamps in streams.items():
        for s in stamps:
            header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                sec=int(s) // 10**9, nanosec=int(s) % 10**9), frame_id="cam")
            if topic.endswith("/compressed"):
                jpeg = cv2.imencode(".jpg", np.zeros((4, 6), np.uint8))[1].ravel()
                events.append((int(s), topic, T["sensor_msgs/msg/CompressedImage"](
                    header=header, format="mono8; jpeg compressed mono8", data=jpeg)))
                continue
            events.append((int(s), topic, T["sensor_msgs/msg/Image"](
                header=header, height=4, width=6, encoding="mono8", is_bigendian=0, step=6,
                data=np.zeros(24, np.uint8))))
    v = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.81)
    imu = T["sensor_msgs/msg/Imu"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1,
                                                                             nanosec=0),
                                        frame_id="imu"),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.zeros(9), angular_velocity=v,
        angular_velocity_covariance=np.zeros(9), linear_acceleration=v,
        linear_acceleration_covariance=np.zeros(9))
    events.append((10**9, "/imu", imu))
    with Writer(path, version=9) as w:
        conns = {}
        for t, topic, msg in sorted(events, key=lambda e: e[0]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=ts)
            w.write(conns[topic], t, ts.serialize_cdr(msg, msg.__msgtype__))
    return path


def test_a_bag_of_free_running_cameras_names_sync_auto(tmp_path, capsys):
    """30 and 25 fps topics paired by header stamp by default pair two instants a median
    6.7 ms apart: refused in one line naming --sync auto (the pass went on to a stereo
    refinement that 'did not converge', blaming frames), before any image is decoded."""
    t0 = 1_700_000_000 * 10**9
    bag = _rosbags_bag(tmp_path / "free", {
        "/stereo/left/image_raw": t0 + np.arange(30) * 33_333_333,
        "/stereo/right/image_raw": t0 + 46_700_000 + np.arange(25) * 40_000_000})
    code = main(["calibrate", "--bag", str(bag), "--topics", "/stereo/left/image_raw",
                 "/stereo/right/image_raw", "--board", BOARD, "--out",
                 str(tmp_path / "rig.json"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "median of 6.7 ms (0.20 left frames; 30 and 25 fps)" in err
    assert "give --sync auto" in err and "--sync stamps (--sync none)" in err
    assert not (tmp_path / "rig.json").exists()


def test_euroc_folders_at_one_rate_and_another_phase_name_sync_auto(tmp_path, capsys):
    """Two EuRoC cameras at 30 fps, the right one 12.3 ms (0.37 frames) later on the same
    clock: index pairing paired two instants of a moving board without a word; it is
    refused, naming --sync auto (before any detection)."""
    t0 = 1_403_636_579 * 10**9
    for cam, lag in (("cam0", 0), ("cam1", 12_300_000)):
        stamps = t0 + lag + np.arange(20) * 33_333_333
        _write_frames(tmp_path / "mav0" / cam / "data", [f"{s}.png" for s in stamps])
        (tmp_path / "mav0" / cam / "data.csv").write_bytes(
            ("#timestamp [ns],filename\r\n" + "".join(f"{s},{s}.png\r\n" for s in stamps))
            .encode())
    code = main(["calibrate", "--left", str(tmp_path / "mav0" / "cam0"), "--right",
                 str(tmp_path / "mav0" / "cam1"), "--board", BOARD, "--out",
                 str(tmp_path / "rig.json"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "median of 12.3 ms (0.37 left frames; 30 and 30 fps)" in err
    assert "give --sync auto" in err


def test_assumed_frame_rates_are_named_when_the_calibration_fails():
    """Streams without stamps put in time at an assumed 30 fps (the right one ran at 25):
    the failure names the assumption and --fps-right, not frames to blame."""
    from calibration import CalibrationError

    det = SimpleNamespace(views=[], sync={
        "mode": "auto", "stamps_left": "index / 30 fps assumed (no stamps; give --fps)",
        "stamps_right": "index / 30 fps assumed (no stamps; give --fps)"})
    msg = str(calibration_failure(CalibrationError("did not converge"), det, "mao2004"))
    assert "stamps that were assumed" in msg and "--fps-right" in msg


def test_prescreen_on_a_bag_samples_stamp_pairs(tmp_path):
    """--prescreen on a bag (it was refused: 'cannot be combined with --sync stamps', a
    --sync the user had not given): about PAIRS of the stamp pairs are detected, the
    dropped right frame's left partner never counts, and the rig is the truth's."""
    seq = tmp_path / "seq"
    gt = make_free_running_sequence(seq, n_frames=24, fps=30.0, fmt="bag2", supersample=1,
                                    seed=5, progress=False, drop_right=[10], late_right=[20])
    out = tmp_path / "out" / "rig.json"
    assert main(["calibrate", "--bag", str(seq / gt["files"]["bag"]), "--topics",
                 *gt["files"]["topics"], "--board", BOARD, "--prescreen", "12", "--out",
                 str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["meta"]["sync"]["prescreen"].startswith(
        "--prescreen: 12 of the 23 stamp pairs sampled (one in 2)")
    assert len(doc["meta"]["frames_used"]) <= 12
    rig, truth = load_rig(out), rig_from_truth_dict(gt["rig"])
    assert abs(rig.baseline / truth.baseline - 1) < 0.01
    assert abs(rig.left.fx / truth.left.fx - 1) < 0.01


def test_pairs_of_two_instants_are_warned_about(tmp_path):
    """Free-running cameras whose stamps agree (each its own clock, as two videos'
    containers): nothing in the stamps shows the 0.4-frame offset, but the rig's rms is
    many times each camera's own; the warning names --sync auto.  The same board path
    seen at one instant draws no warning."""
    from rig.pipeline import calibrate_rig

    warned = {}
    for name, offset in (("free", 0.4 / 30.0), ("synced", 0.0)):
        make_free_running_sequence(tmp_path / name, n_frames=16, fps=30.0, offset=offset,
                                   supersample=1, seed=3, progress=False)
        rc = calibrate_rig(tmp_path / name / "left", tmp_path / name / "right", BOARD,
                           progress=False, cache=False)
        warned[name] = [w for w in rc.warnings if "give --sync auto" in w]
        if name == "free":
            assert rc.stereo.rms > 5 * max(rc.stereo.mono_left.rms, rc.stereo.mono_right.rms)
    assert len(warned["free"]) == 1 and warned["synced"] == []


def test_a_bag_named_as_ros_users_name_it(tmp_path, capsys):
    """The bag by its metadata.yaml, topics without the leading slash, the raw topic of an
    image_transport pair where only /compressed was recorded, and no --topics at all."""
    from rig.io.bags import bag_topic

    t0 = 1_700_000_000 * 10**9
    bag = _rosbags_bag(tmp_path / "b", {
        "/stereo/left/image_raw": t0 + np.arange(5) * 33_333_333,
        "/stereo/right/image_raw/compressed": t0 + np.arange(4) * 33_333_333})
    t = bag_topic(bag / "metadata.yaml", "stereo/left/image_raw")  # 'unrecognized .yaml'
    assert t.topic == "/stereo/left/image_raw" and len(t.stamps_ns) == 5
    base = ["calibrate", "--bag", str(bag), "--board", BOARD, "--out",
            str(tmp_path / "rig.json"), "--quiet"]
    assert main(base + ["--topics", "/stereo/left/image_raw", "/stereo/right/image_raw"]) == 2
    err = capsys.readouterr().err
    assert "no topic '/stereo/right/image_raw' (did you mean " \
           "/stereo/right/image_raw/compressed?)" in err
    assert main(base) == 2
    err = capsys.readouterr().err
    assert err.strip().endswith(
        "has: /stereo/left/image_raw (Image, 5 messages), /stereo/right/image_raw/compressed "
        "(CompressedImage, 4 messages)") and "/imu" not in err


def test_us_and_ms_folders_of_free_running_cameras_sync_auto(tmp_path):
    """A 30 fps camera named in µs since the epoch (``image_<µs>.png``) and a 25 fps one in
    ms, 0.31 s apart, no data.csv: ``--sync auto`` finds the true offset (s) and rig.json
    names each side's unit.  Both were frame numbers at an assumed 30 fps, and the
    calibration failed ('did not converge', the 25 fps stream put out of time)."""
    seq = tmp_path / "seq"
    gt = make_free_running_sequence(seq, n_frames=32, fps=30.0, fps_right=25.0, offset=0.31,
                                    supersample=1, seed=4, progress=False)
    for side, ns_per_unit, pattern in (("left", 1000, "image_{}.png"), ("right", 10**6,
                                                                          "{}.png")):
        (seq / side / "data.csv").unlink()
        for f in gt["frames"][side]:
            s = f["stamp_ns"]
            (seq / side / f"{s}.png").rename(seq / side / pattern.format(
                round(s / ns_per_unit)))
    out = tmp_path / "rig.json"
    assert main(["calibrate", "--left", str(seq / "left"), "--right", str(seq / "right"),
                 "--board", BOARD, "--sync", "auto", "--out", str(out), "--quiet"]) == 0
    sync = json.loads(out.read_text())["meta"]["sync"]
    assert sync["stamps_left"] == "file names, µs since the epoch"
    assert sync["stamps_right"] == "file names, ms since the epoch"
    assert sync["fps_left"] == pytest.approx(30.0, rel=1e-4)
    assert sync["fps_right"] == pytest.approx(25.0, rel=1e-6)
    # the stamps rounded to 1 ms on the right: the offset to a fraction of that
    assert sync["offset_s"] == pytest.approx(gt["sync"]["offset_s"], abs=1e-3)
    rig, truth = load_rig(out), rig_from_truth_dict(gt["rig"])
    assert abs(rig.baseline / truth.baseline - 1) < 0.01
