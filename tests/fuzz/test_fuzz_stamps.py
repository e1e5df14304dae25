"""Fuzz: stamp files and stamps in file names (:mod:`rig.io.streams`): an EuRoC
``data.csv`` as bytes (mutated text, other encodings, stamps of 1 to 400 digits, digits of
other scripts, underscores), and lists of file names with stamps of every length."""

import numpy as np
import pytest
from hypothesis import strategies as st

from rig.io.streams import name_stamps, read_euroc_csv
from tests.fuzz.fuzzing import BUDGETS, check_parser, file_contents

SEED = ("#timestamp [ns],filename\n1403636579763555584,1403636579763555584.png\n"
        "1403636579813555456,1403636579813555456.png\n")
_digits = st.text(st.sampled_from("0123456789"), min_size=1, max_size=400)
_stamp = st.one_of(_digits, st.sampled_from(["1_000", "-5", "+7", "١٢٣", "１２", "0x10", "1e9",
                                             " 12 ", "9223372036854775808", ""]))


@st.composite
def csv_rows(draw):
    rows = [f"{draw(_stamp)},{draw(st.text(max_size=8))}" for _ in range(draw(st.integers(0, 4)))]
    text = "\n".join(rows)
    return text.encode(draw(st.sampled_from(["utf-8", "utf-16", "latin-1", "cp1252"])),
                       "replace")


@pytest.mark.parametrize("profile", BUDGETS)
def test_euroc_csv(profile, tmp_path):
    path = tmp_path / "data.csv"

    def parse(content: bytes):
        path.write_bytes(content)
        return read_euroc_csv(path)

    def valid(rows):
        stamps = [s for s, _ in rows]
        assert all(isinstance(s, int) and -(2**63) < s < 2**63 for s in stamps)
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
        assert all(isinstance(name, str) for _, name in rows)
        np.asarray(stamps, dtype=np.int64)  # the caller's conversion

    check_parser(profile, st.one_of(file_contents(SEED), csv_rows()), parse, valid)


_name = st.one_of(
    _digits.map(lambda d: d[:30]),
    st.tuples(st.integers(0, 10**12), st.integers(0, 10**9)).map(lambda t: f"{t[0]}.{t[1]}"),
    st.tuples(st.sampled_from(["left_", "img-", "a", ""]), _digits.map(lambda d: d[:25])).map(
        "".join),
    st.text(max_size=12))


@pytest.mark.parametrize("profile", BUDGETS)
def test_name_stamps(profile):
    def parse(stems):
        return stems, name_stamps(stems, "the folder")

    def valid(result):
        stems, found = result
        if found is None:
            return
        stamps, unit = found
        assert stamps.dtype == np.int64 and len(stamps) == len(stems)
        assert len(np.unique(stamps)) == len(stamps) and isinstance(unit, str)

    check_parser(profile, st.lists(_name, max_size=6), parse, valid)
