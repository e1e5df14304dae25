"""Fuzz: the detection cache (``detections_cache.json``, :mod:`rig.io.corner_cache`): mutated,
retyped and deeply nested copies of a cache the code wrote.  A bad cache costs a detection
pass, never the run: the lookup returns the well-formed entries (or none) and warns."""

import json

import numpy as np
import pytest

from rig.io.corner_cache import cached_frames, store_frames
from rig.targets import Detection, DetectorSettings
from rig.targets.boards import parse_board
from tests.fuzz.fuzzing import BUDGETS, check_parser, is_finite, json_contents

BOARD = parse_board("chessboard:4x3:0.03")
SETTINGS = DetectorSettings()
KEYS = ["0123456789abcdef", "fedcba9876543210"]


@pytest.fixture(scope="module")
def seed(tmp_path_factory):
    path = tmp_path_factory.mktemp("cache") / "detections_cache.json"
    _, entry_keys = cached_frames(path, KEYS, BOARD, SETTINGS)
    grid = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0)), -1).reshape(-1, 2)
    found = Detection(grid * 20 + 100, np.arange(12), True, "", 250.0, (640, 480))
    missed = Detection(reason="board not found", sharpness=12.0, image_size=(640, 480))
    store_frames(path, entry_keys, {0: found, 1: missed})
    doc = json.loads(path.read_text())
    assert len(cached_frames(path, KEYS, BOARD, SETTINGS)[0]) == 2  # the seed is read back
    return doc


@pytest.mark.parametrize("profile", BUDGETS)
def test_detection_cache(profile, seed, tmp_path, capsys):
    path = tmp_path / "detections_cache.json"

    def parse(content: bytes):
        path.write_bytes(content)
        try:
            return cached_frames(path, KEYS, BOARD, SETTINGS)
        finally:
            capsys.readouterr()  # the warnings

    def valid(result):
        results, entry_keys = result
        assert len(entry_keys) == len(KEYS) and set(results) <= {0, 1}
        for d in results.values():
            assert isinstance(d, Detection) and d.corners.ndim == 2 and d.corners.shape[1] == 2
            assert len(d.ids) == len(d.corners) and d.ids.dtype == np.int64
            assert is_finite(d.corners) and len(d.image_size) == 2

    check_parser(profile, json_contents(seed), parse, valid)
