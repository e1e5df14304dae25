"""The detector's reused work arrays (rig.targets.scratch): one per name, shape and thread,
and nothing a detection returns lives in one (a second frame must not change the first's)."""

from __future__ import annotations

import threading

import numpy as np

from rig.synth.hard_views import HARD_BOARD, hard_chessboard_views
from rig.targets import detect
from rig.targets.scratch import scratch


def test_scratch_is_reused_per_name_shape_and_thread():
    a = scratch("test.a", (4, 5))
    assert scratch("test.a", (4, 5)) is a
    assert scratch("test.b", (4, 5)) is not a  # two live arrays need two names
    b = scratch("test.a", (4, 6))
    assert b.shape == (4, 6) and b is not a
    assert scratch("test.a", (4, 6), np.uint8).dtype == np.uint8
    other = []
    t = threading.Thread(target=lambda: other.append(scratch("test.a", (4, 5))))
    t.start()
    t.join()
    assert other[0] is not scratch("test.a", (4, 5))


def test_detections_do_not_share_work_arrays():
    """Detections of two frames of the same size, then the first again: its corners, ids and
    sharpness are those it had before the second frame overwrote the work arrays."""
    views = hard_chessboard_views(2, seed=3)
    board = HARD_BOARD
    first = detect(views[0].image, board)
    kept = (first.corners.copy(), first.ids.copy(), first.sharpness)
    second = detect(views[1].image, board)
    assert first.found and second.found
    assert not np.allclose(first.corners[:5], second.corners[:5])
    np.testing.assert_array_equal(first.corners, kept[0])
    np.testing.assert_array_equal(first.ids, kept[1])
    assert first.sharpness == kept[2]
    again = detect(views[0].image, board)
    np.testing.assert_array_equal(again.corners, kept[0])
    assert again.sharpness == kept[2]
