"""Fuzz: correspondence files of ``rig calibrate-points`` (:mod:`rig.io.correspondences`):
the project's JSON and Zhang's Model.txt + dataN.txt layout."""

import numpy as np
import pytest
from hypothesis import strategies as st

from rig.io.correspondences import Correspondences, read_correspondences
from tests.fuzz.fuzzing import BUDGETS, check_parser, file_contents, json_contents

DOC = {"format": "rig-correspondences", "format_version": 1, "image_size": [640, 480],
       "views": [{"name": "view0", "object_points": [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]],
                  "image_points": [[100.0, 100.0], [200.0, 101.0], [99.0, 200.0]]},
                 {"object_points": [[0, 0], [0.1, 0]], "image_points": [[1, 2], [3, 4]]}]}
MODEL = "0 0 1 0 1 1 0 1\n2 0 3 0 3 1 2 1\n"
DATA = "10 10 20 10 20 20 10 20\n30 10 40 10 40 20 30 20\n"


def _valid(c):
    assert isinstance(c, Correspondences)
    assert len(c.object_points) == len(c.image_points) == len(c.names)
    w, h = c.image_size
    assert isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0
    for X, U, name in zip(c.object_points, c.image_points, c.names, strict=True):
        assert X.ndim == 2 and X.shape[1] == 3 and U.ndim == 2 and U.shape[1] == 2
        assert X.dtype == U.dtype == np.float64 and isinstance(name, str)


@pytest.mark.parametrize("profile", BUDGETS)
def test_correspondence_json(profile, tmp_path):
    path = tmp_path / "c.json"

    def parse(content: bytes):
        path.write_bytes(content)
        return read_correspondences(path)

    check_parser(profile, json_contents(DOC), parse, _valid)


@pytest.mark.parametrize("profile", BUDGETS)
def test_zhang_layout(profile, tmp_path):
    def parse(contents):
        model, data = contents
        (tmp_path / "Model.txt").write_bytes(model)
        (tmp_path / "data1.txt").write_bytes(data)
        return read_correspondences(tmp_path, image_size=(640, 480))

    check_parser(profile, st.tuples(file_contents(MODEL), file_contents(DATA)), parse, _valid)
