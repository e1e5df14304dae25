"""rig.detection.workers.FrameSlots: a task's images reach a forked worker through shared
memory with the same pixels, a slot is reused only once released, and images that find no
slot travel as pixels."""

from __future__ import annotations

import numpy as np

from rig.detection.workers import FrameSlots, SlotImage, _image, run_pass


def _checksum(task):
    i, left, right = task
    a, b = _image(left), _image(right)
    return i, int(a.astype(np.int64).sum()), int(b.astype(np.int64).sum()), a.shape


def test_images_reach_the_workers_through_their_slots():
    rng = np.random.default_rng(0)
    pairs = {i: (rng.integers(0, 256, (48, 64), dtype=np.uint8),
                 rng.integers(0, 256, (48, 64), dtype=np.uint8)) for i in range(40)}
    slots = FrameSlots(10, 2 * 48 * 64)
    sent = []

    def tasks():
        for i, (a, b) in pairs.items():
            shared = slots.put(i, (a, b))
            sent.append(shared is not None)
            yield (i, *(shared or (a, b)))

    seen = {}
    for i, sa, sb, shape in run_pass(_checksum, tasks(), 2):
        slots.release(i)
        seen[i] = (sa, sb, shape)
    assert all(sent)  # 10 slots: enough for run_pass's 4 per worker in flight
    for i, (a, b) in pairs.items():
        assert seen[i] == (int(a.sum()), int(b.sum()), (48, 64))


def test_a_held_slot_is_not_given_again_and_large_images_travel_as_pixels():
    slots = FrameSlots(2, 100)
    img = np.arange(50, dtype=np.uint8).reshape(5, 10)
    a, b = slots.put("a", (img,)), slots.put("b", (img,))
    assert isinstance(a[0], SlotImage) and a[0].offset != b[0].offset
    assert slots.put("c", (img,)) is None  # both held
    slots.release("a")
    c = slots.put("c", (img + 1,))
    assert c[0].offset == a[0].offset and np.array_equal(c[0].array(), img + 1)
    assert np.array_equal(b[0].array(), img)  # untouched
    slots.release("b")
    assert slots.put("d", (np.zeros((11, 10), np.uint8),)) is None  # 110 bytes > 100


def test_closed_slots_take_no_more_images():
    slots = FrameSlots(2, 100)
    assert slots.put("a", (np.zeros((5, 10), np.uint8),)) is not None
    slots.close()
    assert slots.put("b", (np.zeros((5, 10), np.uint8),)) is None
