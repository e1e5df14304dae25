"""Fuzz: board spec strings and board TOML files (:func:`rig.targets.boards.parse_board`)."""

from dataclasses import replace

import pytest
from hypothesis import strategies as st

from rig.targets.boards import MAX_GRID, Board, parse_board
from tests.fuzz.fuzzing import BUDGETS, NASTY, check_parser, file_contents

SPECS = ["chessboard:9x6:0.025", "charuco:8x6:0.03:0.022:DICT_5X5_100", "zhang:8x8:0.5:0.388889",
         "charuco:5x5:0.04:0.03:4X4_50"]
TOML = ('[board]\ntype = "charuco"\ncols = 8\nrows = 6\nsquare = 0.03\nmarker = 0.022\n'
        'dictionary = "DICT_5X5_100"\nmargin = 0.01\n')
TOML_SPEC = '[board]\nspec = "chessboard:9x6:0.025"\n'

_field = st.one_of(st.sampled_from(NASTY), st.text(max_size=10),
                   st.from_regex(r"\A\d{1,7}[x×X*]\d{1,7}\Z"),
                   st.floats(allow_nan=True).map(repr), st.integers(-5, 10**6).map(str))
_kind = st.sampled_from(["chessboard", "charuco", "zhang", "CHESSBOARD", "hexagon", ""])
specs = st.one_of(
    st.builds(lambda k, fs: ":".join([k, *fs]), _kind, st.lists(_field, max_size=5)),
    st.sampled_from(SPECS).flatmap(
        lambda s: st.lists(st.tuples(st.integers(0, 4), _field), max_size=2).map(
            lambda edits: ":".join(_edit(s.split(":"), edits)))),
    st.text(max_size=30))


def _edit(parts, edits):
    for k, v in edits:
        if k < len(parts):
            parts[k] = v
    return parts


def _valid(board):
    assert isinstance(board, Board)
    assert 2 <= board.cols <= MAX_GRID and 2 <= board.rows <= MAX_GRID
    X = board.object_points()
    assert X.shape == (board.n_points, 3) and (X[:, 2] == 0).all()
    # the canonical spec reads back (the margin is no part of it)
    assert replace(parse_board(board.spec), margin=board.margin) == board


@pytest.mark.parametrize("profile", BUDGETS)
def test_board_specs(profile):
    check_parser(profile, specs, parse_board, _valid)


@pytest.mark.parametrize("profile", BUDGETS)
def test_board_tomls(profile, tmp_path):
    path = tmp_path / "board.toml"

    def parse(content: bytes):
        path.write_bytes(content)
        return parse_board(str(path) if len(content) % 2 else path)  # a str or a Path

    check_parser(profile, st.one_of(file_contents(TOML), file_contents(TOML_SPEC)), parse,
                 _valid)
