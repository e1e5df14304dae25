"""Pre-screening of long recordings (rig.detection.prescreen) against exhaustive detection."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from rig.detection.prescreen import Prescreen, StillGate, prescreen_stride, thumbnail
from rig.detection.stereo_pass import detect_stereo_sequence
from rig.io.frames import open_stereo
from rig.pipeline import calibrate_rig
from rig.rig_report import baseline_std
from rig.synth.motion import make_free_running_sequence
from rig.targets.boards import parse_board

BOARD = "chessboard:9x6:0.035"


def stereo_pass(left, right=None, board="chessboard:9x6:0.025", *, side_by_side=False, **kw):
    """The stereo pass on inputs resolved and a board parsed as the pipeline does."""
    return detect_stereo_sequence(open_stereo(left, right, side_by_side=side_by_side),
                                  parse_board(board), **kw)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 2-second 30 fps smooth recording (mp4), the board moving 20 px per frame."""
    out = tmp_path_factory.mktemp("prescreen")
    gt = make_free_running_sequence(out, n_frames=60, fps=30.0, fmt="mp4", supersample=1,
                                    speed_px=20.0, board=BOARD, seed=1, progress=False)
    return out, gt


def test_stride_covers_the_budget():
    assert prescreen_stride(3600, 320) == 12
    assert prescreen_stride(100, 320) == 1
    assert prescreen_stride(321, 320) == 2
    # the sampled pairs never exceed the budget
    for n, b in ((3600, 320), (1000, 7), (5, 5)):
        assert len(range(0, n, prescreen_stride(n, b))) <= b


def test_still_gate_skips_unchanged_pairs():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (96, 128), dtype=np.uint8)
    noisy = np.clip(img + rng.normal(0, 1.0, img.shape), 0, 255).astype(np.uint8)
    moved = np.roll(img, 8, axis=1)
    gate = StillGate(1.0, 8)
    assert gate.moved(img, img)            # the first pair always goes through
    assert not gate.moved(noisy, img)      # sensor noise alone is no motion
    assert gate.moved(img, moved)          # one view changed
    assert not gate.moved(img, moved)      # ... and is the new reference
    assert thumbnail(img, 8).shape == (12, 16)
    assert StillGate(0.0, 8).moved(img, img) and StillGate(0.0, 8).moved(img, img)


def test_still_pairs_of_an_image_folder_are_not_detected(recording, tmp_path):
    """A board held still for 5 frames: only its first frame is detected."""
    out, _ = recording
    import cv2

    cap = [cv2.VideoCapture(str(out / f"{s}.mp4")) for s in ("left", "right")]
    for side, c in zip(("left", "right"), cap, strict=True):
        (tmp_path / side).mkdir()
        frames = [cv2.cvtColor(c.read()[1], cv2.COLOR_BGR2GRAY) for _ in range(4)]
        names = [0, 0, 0, 0, 0, 1, 2, 3]  # frame 0 held for 5 frames, then motion
        for k, f in enumerate(names):
            cv2.imwrite(str(tmp_path / side / f"{k:03d}.png"), frames[f])
        c.release()
    det = stereo_pass(tmp_path / "left", tmp_path / "right", BOARD, cache=False,
                                 progress=False, prescreen=Prescreen(budget=8))
    assert det.usable == [0, 5, 6, 7]
    assert det.n_skipped == 4 and det.n_detected == 4
    assert "4 skipped by the pre-screening" in det.summary()
    shutil.rmtree(tmp_path / "left")


def test_prescreening_keeps_the_calibration_within_exhaustive_sigma(recording):
    out, gt = recording
    left, right = out / "left.mp4", out / "right.mp4"
    # as on a long recording, both keep fewer views than the pre-screening detects; the
    # exhaustive pass spread over coverage, as before the design was the default
    full = calibrate_rig(left, right, BOARD, progress=False, max_views=10, views="spread")
    fast = calibrate_rig(left, right, BOARD, progress=False, max_views=10,
                         prescreen=Prescreen(budget=20))
    assert fast.detections.n_detected <= 20 < full.detections.n_detected == 60
    d = fast.detections
    # of the 20 sampled pairs, 10 views and 3 spares were verified (the rest scanned only)
    assert d.n_detected == 13 == len(d.usable) + len(d.rejected) and d.n_unverified == 7
    assert d.n_skipped == 60 - 20
    truth_T = np.asarray(gt["rig"]["T"], float).reshape(3)
    for name, cam in (("left", "left"), ("right", "right")):
        truth_fx = gt["rig"][cam]["fx"]
        f_full = getattr(full.stereo, cam).fx
        f_fast = getattr(fast.stereo, cam).fx
        sd_full = full.stereo.std[f"{name}.fx"]
        # the pre-screened estimate lies within the exhaustive one's 3σ of it, and of the
        # truth; its σ is below the exhaustive one's: its views are chosen for precision
        # (rig.detection.view_design; 0.53 of it here, 0.58 with the coverage spread)
        assert abs(f_fast - f_full) <= 3 * sd_full
        assert abs(f_fast - truth_fx) <= 3 * (sd_full + fast.stereo.std[f"{name}.fx"])
        assert fast.stereo.std[f"{name}.fx"] <= sd_full
    b_full, b_fast = (np.linalg.norm(r.stereo.T) for r in (full, fast))
    sb_full = baseline_std(full.stereo)
    assert abs(b_fast - b_full) <= 3 * sb_full
    assert abs(b_fast - np.linalg.norm(truth_T)) <= 3 * (sb_full + baseline_std(fast.stereo))
    # 0.59 of it, 1.14 with the coverage spread of the views (before)
    assert baseline_std(fast.stereo) <= sb_full


def test_prescreen_with_sync_auto_samples_the_streams(recording):
    # it was refused; now the streams are sampled (rig.detection.sync_prescreen): the
    # recording is synchronized, its offset 0
    out, _ = recording
    rc = calibrate_rig(out / "left.mp4", out / "right.mp4", BOARD, progress=False,
                       sync="auto", prescreen=Prescreen(budget=40), halves=False)
    d = rc.detections
    assert "pre-screened" in d.sync["text"] and d.n_skipped > 0
    assert abs(d.sync["offset_frames"]) <= max(0.05, 3 * d.sync["std_frames"])


def test_bad_budget_is_refused():
    with pytest.raises(ValueError, match="budget must be ≥ 1"):
        Prescreen(budget=0)


def test_cli_prescreen(recording, tmp_path, capsys):
    from rig.cli import main

    out, _ = recording
    args = ["calibrate", "--left", str(out / "left.mp4"), "--right", str(out / "right.mp4"),
            "--board", BOARD, "--quiet", "--max-views", "10"]
    assert main(args + ["--out", str(tmp_path / "bad.yaml"), "--prescreen", "0"]) == 2
    assert "--prescreen 0: give the number of pairs" in capsys.readouterr().err
    assert not (tmp_path / "bad.yaml").exists()
    assert main(args + ["--out", str(tmp_path / "rig.json"), "--prescreen", "20"]) == 0
    text = capsys.readouterr().out
    assert "skipped by the pre-screening" in text and (tmp_path / "rig.json").is_file()


def _video_frames(path, frames):
    import cv2

    cap, out = cv2.VideoCapture(str(path)), {}
    for i in range(max(frames) + 1):
        ok, img = cap.read()
        assert ok
        if i in frames:
            out[i] = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    cap.release()
    return out


def test_views_are_chosen_on_rough_corners_and_fully_detected(recording, tmp_path):
    # the pre-screening scans the sampled pairs for the board's rough corners only and
    # verifies the views the selection picks: they are what a full detection gives
    from rig.targets import DetectorSettings, detect
    from rig.targets.boards import parse_board

    out, _ = recording
    det = stereo_pass(out / "left.mp4", out / "right.mp4", BOARD, progress=False,
                                 max_views=6, prescreen=Prescreen(budget=30),
                                 out_dir=tmp_path)
    assert len(det.views) == 6 and det.n_unverified == 30 - 8 and det.n_detected == 8
    assert "22 with the board scanned but not needed by the view selection" in det.summary()
    board, settings = parse_board(BOARD), DetectorSettings(coarse_first=True)
    frames = {v.frame for v in det.views}
    for side in ("left", "right"):
        imgs = _video_frames(out / f"{side}.mp4", frames)
        for v in det.views:
            d = detect(imgs[v.frame], board, settings)
            k = np.searchsorted(d.ids, v.ids)
            assert np.array_equal(d.ids[k], v.ids)
            assert np.abs(d.corners[k] - getattr(v, side)).max() <= 1e-9
    # the same views again from the cache, which holds the verified pairs only
    again = stereo_pass(out / "left.mp4", out / "right.mp4", BOARD,
                                   progress=False, max_views=6,
                                   prescreen=Prescreen(budget=30), out_dir=tmp_path)
    assert again.frames == det.frames
    assert all(np.array_equal(a.left, b.left) for a, b in zip(again.views, det.views,
                                                              strict=True))


def test_views_past_the_crops_memory_are_decoded_again(recording, monkeypatch):
    # with no memory for the scan's crops, the chosen pairs are decoded a second time:
    # the same views, the same corners
    from rig.detection import stereo_pass as stereo_pass_module

    out, _ = recording
    kw = dict(board=BOARD, progress=False, max_views=6, prescreen=Prescreen(budget=30),
              cache=False)
    cropped = stereo_pass(out / "left.mp4", out / "right.mp4", **kw)
    monkeypatch.setattr(stereo_pass_module, "SCAN_CROP_BYTES", 0)
    decoded = stereo_pass(out / "left.mp4", out / "right.mp4", **kw)
    assert decoded.frames == cropped.frames
    for a, b in zip(decoded.views, cropped.views, strict=True):
        assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)


def test_a_crop_of_the_board_verifies_as_the_whole_frame(recording):
    # the scan keeps only the board's surroundings of each frame for the verification
    # (no second decode); every pixel the verification reads must lie inside
    from rig.detection.verification import board_crop, uncropped
    from rig.targets import DetectorSettings, detect, rough_detection
    from rig.targets.boards import parse_board

    out, _ = recording
    board, settings = parse_board(BOARD), DetectorSettings()
    imgs = _video_frames(out / "left.mp4", set(range(0, 60, 3)))
    n = 0
    for img in imgs.values():
        rough = rough_detection(img, board, settings)
        if not rough.found:
            continue
        crop = board_crop(img, rough, board)
        assert crop[2].size < img.size
        whole = detect(img, board, settings, start=rough.corners)
        part = detect(uncropped(crop, rough.image_size), board, settings,
                      start=rough.corners)
        assert whole.found == part.found and np.array_equal(whole.ids, part.ids)
        assert np.array_equal(whole.corners, part.corners)
        assert whole.sharpness == part.sharpness
        n += 1
    assert n >= 15


def test_worker_processes_detect_as_this_process(recording, tmp_path):
    # the detection pass forks its workers (Linux): the same detections as in-process
    import cv2

    from rig.detection import workers
    from rig.errors import ImageSizeError

    out, _ = recording
    runs = [stereo_pass(out / "left.mp4", out / "right.mp4", BOARD, cache=False,
                                   progress=False, workers=w) for w in (1, 2)]
    assert runs[0].usable == runs[1].usable and len(runs[0].usable) >= 55
    for a, b in zip(runs[0].views, runs[1].views, strict=True):
        assert a.frame == b.frame and np.array_equal(a.left, b.left)
    if workers._FORK is not None:  # an error in a worker reaches the caller as it is
        (tmp_path / "l").mkdir()
        (tmp_path / "r").mkdir()
        img = np.full((480, 640), 128, np.uint8)
        for k in range(3):
            cv2.imwrite(str(tmp_path / "r" / f"{k}.png"), img)
            cv2.imwrite(str(tmp_path / "l" / f"{k}.tif"), img if k else img[:240])
        with pytest.raises(ImageSizeError, match=r"0\.tif \(640×240\)"):
            stereo_pass(tmp_path / "l", tmp_path / "r", BOARD, cache=False,
                                   progress=False, workers=2)


def test_threshold_follows_the_budget():
    from rig.detection.prescreen import AUTO_FACTOR, auto_prescreen, prescreen_threshold

    assert prescreen_threshold() == AUTO_FACTOR * Prescreen().budget == 2560
    assert auto_prescreen(2560) is None  # the tests' and the demo's tens of pairs too
    assert auto_prescreen(2561) == Prescreen()  # a 2-minute 30 fps recording: 3600
    assert auto_prescreen(61, above=60) == Prescreen(budget=15)
    assert auto_prescreen(60, above=60) is None


def test_a_long_recording_is_prescreened_by_default(recording, capsys):
    """More pairs than the threshold (lowered to 48 here: a budget of 12): the default takes
    the pre-screened pass, says so, and lands within its σ of the ground truth; "all" takes
    the exhaustive one."""
    out, gt = recording
    left, right = out / "left.mp4", out / "right.mp4"
    fast = calibrate_rig(left, right, BOARD, progress=False, max_views=10, prescreen_above=48)
    d = fast.detections
    assert d.n_skipped == 60 - 12 and d.n_detected <= 12
    line = ("pre-screened 12 of 60 pairs: the recording holds more than 48 (4× the 12 "
            "sampled pairs the view budget needs); --prescreen all detects every pair")
    assert fast.rig.meta["prescreen"] == line and line in fast.summary().splitlines()
    truth_T = np.asarray(gt["rig"]["T"], float).reshape(3)
    for cam in ("left", "right"):
        assert abs(getattr(fast.stereo, cam).fx - gt["rig"][cam]["fx"]) \
            <= 3 * fast.stereo.std[f"{cam}.fx"]
    assert abs(np.linalg.norm(fast.stereo.T) - np.linalg.norm(truth_T)) \
        <= 3 * baseline_std(fast.stereo)
    full = calibrate_rig(left, right, BOARD, progress=False, max_views=10, prescreen_above=48,
                         prescreen="all")
    assert full.detections.n_detected == 60 and full.detections.n_skipped == 0
    assert "prescreen" not in full.rig.meta
    # below the threshold (the default's 2560), the default is the exhaustive pass
    short = calibrate_rig(left, right, BOARD, progress=False, max_views=10)
    assert short.detections.n_detected == 60 and "prescreen" not in short.rig.meta


def test_cli_prescreen_all_and_auto(recording, tmp_path, capsys):
    from rig.cli import main

    out, _ = recording
    args = ["calibrate", "--left", str(out / "left.mp4"), "--right", str(out / "right.mp4"),
            "--board", BOARD, "--quiet", "--max-views", "10"]
    assert main(args + ["--out", str(tmp_path / "a.json"), "--prescreen", "all"]) == 0
    text = capsys.readouterr().out
    assert "pre-screen" not in text and "60 detected" in text.replace(",", "")
    assert main(args + ["--out", str(tmp_path / "b.json"), "--prescreen", "many"]) == 2
    assert "--prescreen" in capsys.readouterr().err
