"""Stereo sequences: pairing, rejections, caching, selection and the errors, on rendered
sequences whose ground truth is known."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from calibration.poses import rvec_from_rotation
from rig.detection.selection import ROS_RANGES, select_views
from rig.detection.stereo_pass import detect_stereo_sequence
from rig.errors import (
    BoardNotFoundError,
    ImageSizeError,
    MissingFileError,
    SequenceError,
    TooFewPairsError,
    VideoDecodeError,
)
from rig.io.frames import natural_key, open_stereo
from rig.synth.render import make_stereo_sequence
from rig.targets.boards import parse_board

N = 8


def stereo_pass(left, right=None, board="chessboard:9x6:0.025", *, side_by_side=False, **kw):
    """The stereo pass on inputs resolved and a board parsed as the pipeline does."""
    return detect_stereo_sequence(open_stereo(left, right, side_by_side=side_by_side),
                                  parse_board(board), **kw)


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    gt = make_stereo_sequence(root, n_frames=N, seed=7, noise=1.0, progress=False)
    return root, gt


def _copy(seq, dst, step=5, n_right=N):
    """Copy as cam/left{5k}.png and cam/right{5k}.png (natural order ≠ lexical order)."""
    root, _ = seq
    dst.mkdir(parents=True, exist_ok=True)
    for i in range(N):
        shutil.copy(root / "left" / f"{i:04d}.png", dst / f"left{step * i}.png")
        if i < n_right:
            shutil.copy(root / "right" / f"{i:04d}.png", dst / f"right{step * i}.png")
    return dst


def test_natural_key():
    names = ["left10.png", "left2.png", "left1.png", "Left3.png"]
    assert sorted(names, key=natural_key) == ["left1.png", "left2.png", "Left3.png",
                                              "left10.png"]


def test_globs_natural_pairing_and_unpaired(seq, tmp_path):
    root, gt = seq
    d = _copy(seq, tmp_path / "cap", n_right=N - 1)
    res = stereo_pass(str(d / "left*.png"), str(d / "right*.png"), board=gt["board"],
                                 progress=False, workers=2)
    assert res.n_pairs == N - 1
    assert res.unpaired == [("left", N - 1, str(d / f"left{5 * (N - 1)}.png"))]
    board = parse_board(gt["board"])
    for v in res.views:
        assert v.names[0].endswith(f"left{5 * v.frame}.png")
        M = np.asarray(gt["frames"][v.frame]["T_leftcam_board"])
        uv = _left_truth(gt, M, board)
        assert np.sqrt(np.mean(np.sum((v.left - uv[v.ids]) ** 2, axis=1))) < 0.15
        np.testing.assert_allclose(v.object_points, board.object_points()[v.ids])
        assert v.left.shape == v.right.shape == (len(v.ids), 2)


def _left_truth(gt, M, board):
    from calibration.camera import CameraModel

    cam = CameraModel.from_dict(gt["rig"]["left"])
    return cam.project_points(board.object_points(), rvec_from_rotation(M[:3, :3]), M[:3, 3])


def test_rejections_with_reasons(seq, tmp_path):
    root, gt = seq
    d = _copy(seq, tmp_path / "cap")
    img = cv2.imread(str(d / "right10.png"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(d / "right10.png"), cv2.GaussianBlur(img, (0, 0), 3.0))
    cv2.imwrite(str(d / "left15.png"), np.full_like(img, 115))
    res = stereo_pass(str(d / "left*"), str(d / "right*"), board=gt["board"],
                                 progress=False, workers=2)
    reasons = dict(res.rejected)
    assert set(reasons) == {2, 3}
    assert reasons[2].startswith("right: blurred (variance of Laplacian")
    assert reasons[3].startswith("left: no 9×6 chessboard found")
    assert res.usable == [0, 1, 4, 5, 6, 7]
    # Blur check off: the blurred pair is usable again.
    res2 = stereo_pass(str(d / "left*"), str(d / "right*"), board=gt["board"],
                                  progress=False, workers=1, blur_threshold=None)
    assert [f for f, _ in res2.rejected] == [3]


def test_cache_second_run_detects_nothing(seq, tmp_path):
    root, gt = seq
    out = tmp_path / "out"
    kw = dict(board=gt["board"], out_dir=out, progress=False, workers=2)
    r1 = stereo_pass(root / "left", root / "right", **kw)
    assert r1.n_detected == N and (out / "detections_cache.json").is_file()
    r2 = stereo_pass(root / "left", root / "right", **kw)
    assert r2.n_detected == 0
    for a, b in zip(r1.views, r2.views, strict=True):
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.right, b.right)
    # Other detector settings are another cache key.
    r3 = stereo_pass(root / "left", root / "right", blur_threshold=50.0, **kw)
    assert r3.n_detected == N
    # A changed file is detected again, the others come from the cache.
    seq2 = tmp_path / "seq2"
    shutil.copytree(root, seq2)
    img = cv2.imread(str(seq2 / "left" / "0002.png"), cv2.IMREAD_GRAYSCALE)
    img[0, 0] ^= 1
    cv2.imwrite(str(seq2 / "left" / "0002.png"), img)
    r4 = stereo_pass(seq2 / "left", seq2 / "right", **kw)
    assert r4.n_detected == 1


def test_parallel_equals_serial(seq):
    root, gt = seq
    a = stereo_pass(root / "left", root / "right", board=gt["board"],
                               progress=False, workers=1)
    b = stereo_pass(root / "left", root / "right", board=gt["board"],
                               progress=False, workers=2)
    assert [v.frame for v in a.views] == [v.frame for v in b.views]
    for va, vb in zip(a.views, b.views, strict=True):
        np.testing.assert_allclose(va.left, vb.left, atol=1e-6)


def test_selection_cap_and_coverage(seq):
    root, gt = seq
    res = stereo_pass(root / "left", root / "right", board=gt["board"],
                                 progress=False, workers=1, max_views=3)
    assert len(res.views) == 3 and len(res.usable) == N
    cov = res.coverage
    assert cov["n_views"] == 3
    for cam in ("left", "right"):
        assert set(cov[cam]) == {"X", "Y", "size", "skew"}
        for v in cov[cam].values():
            assert 0 <= v["min"] <= v["max"] and 0 <= v["progress"] <= 1
        # The measures themselves, not over their ranges: X and Y are the board's centre
        # over the image size, skew is at most 1, and progress is the span over ROS's range.
        size = res.image_size_left if cam == "left" else res.image_size_right
        uv = np.array([(v.left if cam == "left" else v.right) for v in res.views])
        centre = uv.mean(axis=1) / np.asarray(size, float)
        assert cov[cam]["X"]["min"] <= centre[:, 0].min() + 0.05
        assert cov[cam]["X"]["max"] >= centre[:, 0].max() - 0.05
        assert cov[cam]["X"]["max"] <= 1 and cov[cam]["Y"]["max"] <= 1
        assert cov[cam]["skew"]["max"] <= 1
        for name, rng in ROS_RANGES.items():
            c = cov[cam][name]
            assert c["progress"] == pytest.approx(min(1.0, (c["max"] - c["min"]) / rng))
    # Left X of the kept views spans at least as much as any 3 frames in time order.
    f = np.array([[0.0, 0], [1, 0], [0, 1], [1, 1], [0.5, 0.5], [0.51, 0.5], [0.49, 0.5]])
    assert set(select_views(f, 4)) == {0, 1, 2, 3}
    assert len(select_views(f, 10)) == len(f)


def test_errors(seq, tmp_path):
    root, gt = seq
    with pytest.raises(MissingFileError, match="does not exist"):
        stereo_pass(tmp_path / "nope", root / "right", board=gt["board"],
                               progress=False)
    with pytest.raises(MissingFileError, match="matches no file"):
        stereo_pass(str(tmp_path / "x*.png"), root / "right", board=gt["board"],
                               progress=False)
    with pytest.raises(SequenceError, match="right camera"):
        stereo_pass(root / "left", board=gt["board"], progress=False)
    # Unreadable image, named.
    d = _copy(seq, tmp_path / "bad")
    (d / "left10.png").write_bytes(b"not a png")
    with pytest.raises(MissingFileError, match="left10.png .*: remove it from the input"):
        stereo_pass(str(d / "left*"), str(d / "right*"), board=gt["board"],
                               progress=False, workers=2)
    # Different image sizes in one camera.
    d = _copy(seq, tmp_path / "sizes")
    img = cv2.imread(str(d / "right5.png"), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(d / "right5.png"), cv2.resize(img, (640, 480)))
    with pytest.raises(ImageSizeError, match=r"^1 of 8 right images differ in size from the "
                       r"other 768×576 ones: \S*right5.png \(640×480\); .*move these files"):
        stereo_pass(str(d / "left*"), str(d / "right*"), board=gt["board"],
                               progress=False, workers=1)
    # Fewer than 3 usable pairs.
    d = tmp_path / "two"
    _copy(seq, d)
    for i in range(2, N):
        (d / f"left{5 * i}.png").unlink()
        (d / f"right{5 * i}.png").unlink()
    with pytest.raises(TooFewPairsError, match="only 2 usable pairs"):
        stereo_pass(str(d / "left*"), str(d / "right*"), board=gt["board"],
                               progress=False, workers=1)
    # A board that matches nothing: the message says what was seen.
    with pytest.raises(BoardNotFoundError, match=r"no frame had a 10×7 chessboard") as e:
        stereo_pass(str(d / "left*"), str(d / "right*"),
                               board="chessboard:10x7:0.035", progress=False, workers=2)
    assert "9×6 chessboard" in str(e.value)
    # A file that is no video.
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 1000)
    with pytest.raises(MissingFileError, match="bad.mp4"):
        stereo_pass(bad, bad, board=gt["board"], progress=False)


def test_two_videos_of_different_lengths(tmp_path):
    gt = make_stereo_sequence(tmp_path / "v", n_frames=4, seed=3, fmt="avi", progress=False)
    # Shorten the right video to 3 frames.
    cap = cv2.VideoCapture(str(tmp_path / "v" / "right.avi"))
    wr = cv2.VideoWriter(str(tmp_path / "v" / "right3.avi"), cv2.VideoWriter_fourcc(*"MJPG"),
                         10, (768, 576), True)
    for _ in range(3):
        ok, frame = cap.read()
        assert ok
        wr.write(frame)
    wr.release()
    cap.release()
    res = stereo_pass(tmp_path / "v" / "left.avi", tmp_path / "v" / "right3.avi",
                                 board=gt["board"], out_dir=tmp_path / "out", progress=False,
                                 workers=2)
    assert res.n_pairs == 3 and len(res.views) == 3
    assert [(s, i) for s, i, _ in res.unpaired] == [("left", 3)]
    again = stereo_pass(tmp_path / "v" / "left.avi", tmp_path / "v" / "right3.avi",
                                   board=gt["board"], out_dir=tmp_path / "out", progress=False)
    assert again.n_detected == 0
    cache = json.loads((tmp_path / "out" / "detections_cache.json").read_text())
    assert sorted(cache["videos"].values()) == [3, 4]


def test_a_huge_frame_is_refused_before_detection(seq, tmp_path, monkeypatch):
    # before: an 8000×8000 frame in a 640×480 sequence was detected (31 s, 2.9 GB) first
    import rig.detection.workers as workers

    root, gt = seq
    d = _copy(seq, tmp_path / "huge")
    big = np.full((4000, 4000), 128, np.uint8)
    detected = []
    real_detect = workers.detect
    monkeypatch.setattr(workers, "detect",
                        lambda img, *a: detected.append(img.shape) or real_detect(img, *a))
    # a PNG, and a JPEG under a .png name: both read from their headers
    for ext in (".png", ".jpg"):
        (d / "left15.png").write_bytes(cv2.imencode(ext, big)[1].tobytes())
        with pytest.raises(ImageSizeError, match=r"^1 of 8 left images differ in size from "
                           r"the other 768×576 ones: \S*left15.png \(4000×4000\)"):
            stereo_pass(str(d / "left*.png"), str(d / "right*.png"),
                                   board=gt["board"], progress=False, workers=1)
        assert detected == []
    # a format whose header is not read here: refused after decoding, before detection
    (d / "left15.png").unlink()
    cv2.imwrite(str(d / "left15.tif"), big)
    with pytest.raises(ImageSizeError, match=r"^1 of 8 left images differ in size from the "
                       r"other 768×576 ones: \S*left15.tif \(4000×4000\)"):
        stereo_pass(str(d / "left*"), str(d / "right*.png"), board=gt["board"],
                               progress=False, workers=1)
    assert (4000, 4000) not in detected


@pytest.fixture(scope="module")
def avi_seq(tmp_path_factory):
    src = tmp_path_factory.mktemp("avi")
    return src, make_stereo_sequence(src, n_frames=5, seed=3, fmt="avi", progress=False)


@pytest.mark.parametrize("fraction", [0.8, 0.95, 0.99])
def test_a_truncated_avi_drops_its_partial_frame(avi_seq, tmp_path, fraction):
    # before: the half-decoded last frame was used (its board 176 px off) and the run failed
    # with "did not converge", naming no frame
    src, gt = avi_seq
    data = (src / "left.avi").read_bytes()
    cut = tmp_path / "left_cut.avi"
    cut.write_bytes(data[:int(len(data) * fraction)])
    cap = cv2.VideoCapture(str(cut))
    decoded = 0
    while cap.grab():
        decoded += 1
    cap.release()
    res = stereo_pass(cut, src / "right.avi", board=gt["board"], progress=False,
                                 workers=1, cache=False)
    dropped = [(f, r) for f, r in res.rejected if "cut short" in r]
    assert len(dropped) == 1
    f, reason = dropped[0]
    assert f == decoded - 1 and str(cut) in reason and f"frame {f} is cut short" in reason
    assert f not in res.usable and res.usable == list(range(decoded - 1))
    # the frames kept agree with the ground truth: the partial frame is the only one lost
    for v in res.views:
        assert v.left.shape[0] == 54


def test_a_video_shorter_than_its_header_says_drops_its_last_frame(avi_seq, tmp_path):
    from rig.io.video import avi_complete_frames, truncated_frames

    src, _ = avi_seq
    assert avi_complete_frames(src / "left.avi") == (5, None)
    assert truncated_frames(src / "left.avi", 5, 5) is None
    fake = tmp_path / "left.mkv"  # not an AVI: only the header's frame count is known
    fake.write_bytes(b"\x1aE\xdf\xa3" + b"\x00" * 100)
    t = truncated_frames(fake, 3, 5)
    assert t.first == 2 and "ends after 3 of the 5 frames" in t.reason
    assert truncated_frames(fake, 5, 5) is None and truncated_frames(fake, 3, 0) is None


def test_every_odd_size_is_named_in_the_stereo_pass_too(seq, tmp_path):
    """The stereo pass lists every odd file, by the one-camera pass's rule (the most common
    size is the reference): it named the first odd file only, measured against whichever
    file came first — here an odd one."""
    d = _copy(seq, tmp_path / "odd")
    for name in ("left0.png", "left20.png"):
        img = cv2.imread(str(d / name), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(d / name), cv2.resize(img, (769, 577)))
    with pytest.raises(ImageSizeError) as e:
        stereo_pass(str(d / "left*"), str(d / "right*"), board=seq[1]["board"],
                               progress=False, workers=1)
    msg = str(e.value)
    assert msg.startswith("2 of 8 left images differ in size from the other 768×576 ones: ")
    assert "left0.png (769×577)" in msg and "left20.png (769×577)" in msg
    assert "left5.png" not in msg and "\n" not in msg


@pytest.mark.parametrize("fraction", [1.0, 0.5, 0.8, 0.95, 0.99])
@pytest.mark.parametrize("fmt", ["avi", "mp4"])
def test_frames_counted_from_packets_as_decoding_counts_them(tmp_path_factory, tmp_path,
                                                             fraction, fmt):
    """The frame count read from the encoded packets (no decoding) is the count of frames
    that decode, whole or cut short (the oracle: grab() with decoding)."""
    from rig.io.video import video_length

    src = tmp_path_factory.getbasetemp() / f"count_{fmt}"
    if not (src / f"left.{fmt}").is_file():
        make_stereo_sequence(src, n_frames=7, seed=3, fmt=fmt, progress=False)
    data = (src / f"left.{fmt}").read_bytes()
    cut = tmp_path / f"cut.{fmt}"
    cut.write_bytes(data[:int(len(data) * fraction)])
    cap = cv2.VideoCapture(str(cut))
    decoded = 0
    while cap.isOpened() and cap.grab():
        decoded += 1
    cap.release()
    if decoded == 0:  # an mp4 cut before its index does not open at all
        with pytest.raises((MissingFileError, VideoDecodeError)):
            video_length(cut)
        return
    assert video_length(cut) == decoded


def test_a_pair_sharing_fewer_corners_than_a_found_board_is_rejected():
    """Both views found, but only a handful of corners in common: the pair is rejected with
    its count (a 3600-pair recording had one sharing 4 of 54; the view selection, which
    seeks extremes, kept it and the stereo refinement did not converge)."""
    from types import SimpleNamespace

    from rig.detection.usable import usable_views
    from rig.targets import Detection, DetectorSettings
    from rig.targets.saddles import MIN_CHESSBOARD_CORNERS

    board = parse_board("chessboard:9x6:0.035")
    uv = board.object_points()[:, :2] * 1000 + 50  # any pixels: only the ids matter here

    def found(ids):
        ids = np.asarray(ids, dtype=np.int64)
        return Detection(uv[ids], ids, True, image_size=(640, 480))

    n = MIN_CHESSBOARD_CORNERS
    results = {0: (found(range(54)), found(range(54))),  # whole boards
               1: (found(range(54)), found(range(n))),  # just enough in common
               2: (found(range(1, 54)), found(list(range(n)))),  # one fewer in common
               3: (found(range(0, 54, 2)), found(range(1, 54, 2)))}  # none in common
    name = SimpleNamespace(name=lambda i: f"frame{i}")
    views, rejected, n_l, n_r = usable_views(SimpleNamespace(left=name, right=name), results,
                                              4, {}, board, DetectorSettings())
    assert [v.frame for v in views] == [0, 1] and n_l == n_r == 4
    assert len(views[1].ids) == n
    assert rejected == [(2, f"only {n - 1} corners seen in both views"),
                        (3, "only 0 corners seen in both views")]
