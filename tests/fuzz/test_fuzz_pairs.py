"""Fuzz: the pixel-pairs CSV of ``rig triangulate --points`` (:mod:`rig.io.pairs`)."""

import numpy as np
import pytest

from rig.io.pairs import read_pixel_pairs
from tests.fuzz.fuzzing import BUDGETS, check_parser, file_contents

SIZES = ((640, 480), (800, 600))
CSV = ("u_left,v_left,u_right,v_right\n# a comment\n100.5,200.25,80.0,201.0\n"
       "320;240;300;240\n\n639.9\t479.9\t620\t470\n")


@pytest.mark.parametrize("profile", BUDGETS)
def test_pixel_pairs_csv(profile, tmp_path):
    path = tmp_path / "pairs.csv"

    def parse(content: bytes):
        path.write_bytes(content)
        return read_pixel_pairs(path, image_sizes=SIZES)

    def valid(pairs):
        n = len(pairs.uv_left)
        assert n >= 1 and pairs.uv_left.shape == pairs.uv_right.shape == (n, 2)
        assert pairs.lines.shape == (n,) and np.all(np.diff(pairs.lines) > 0)
        for uv, (w, h) in zip((pairs.uv_left, pairs.uv_right), SIZES, strict=True):
            assert np.all(np.isfinite(uv))
            assert np.all((uv >= [-w, -h]) & (uv <= [2 * w, 2 * h]))

    check_parser(profile, file_contents(CSV), parse, valid)
