"""Fuzz: every numeric option of every ``rig`` command (:mod:`rig.cli.numbers`).

Each option's value is either accepted as a finite number equal to what was written (and an
integer where the option counts), or refused by the parser in one line naming the option,
exit 2, before the command runs (so that nothing is written and no folder is made):
±inf, nan, 1e±300, 400-digit and negative numbers, underscores, words."""

from __future__ import annotations

import argparse
import contextlib
import io
import math

import pytest
from hypothesis import strategies as st

from rig.cli import main
from rig.cli import numbers as options
from rig.cli.entry import build_parser
from rig.errors import format_number
from tests.fuzz.fuzzing import BUDGETS, check_parser

NASTY_NUMBERS = ["inf", "-inf", "+inf", "nan", "NaN", "1e300", "-1e300", "1e-300", "1e400",
                 "-1", "-0", "0", "1_000", "1_0.5", "0x10", "1e", "", " ", "١٢", "9" * 400,
                 "-" + "9" * 400, "4294967296", "18446744073709551616", "2.5", "-2.5",
                 "1e3", "30", "0.5"]


def _numeric_options():
    """``(command, option string, action)`` of every option whose value is converted."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = []
    for command, p in sub.choices.items():
        for action in p._actions:
            if action.type is not None and action.option_strings:
                out.append((command, action.option_strings[-1], action))
    return out


OPTIONS = _numeric_options()
PARSER = build_parser()  # parse_args keeps no state between calls: one parser for all
SUB = next(a for a in PARSER._actions if isinstance(a, argparse._SubParsersAction))


def test_every_numeric_option_has_a_checked_type():
    """No option is read by bare float() or int() (which take inf, nan and 1_000)."""
    assert len(OPTIONS) >= 40
    bare = [f"{c} {o}" for c, o, a in OPTIONS if a.type in (float, int)
            or getattr(a.type, "__module__", "") != "rig.cli.numbers"]
    assert not bare, bare


def _required(parser_of, command):
    """Placeholder values of a command's required options (numbers where numeric)."""
    args = []
    for action in parser_of[command]._actions:
        if action.required and action.option_strings:
            n = action.nargs if isinstance(action.nargs, int) else 1
            args += [action.option_strings[-1], *(["0.1"] * n if action.type else ["x"] * n)]
    return args


def _parse(command, option, action, value):
    """Parse ``rig COMMAND OPTION VALUE…``: the value, or (2, stderr) when refused."""
    parser, sub = PARSER, SUB
    n = action.nargs if isinstance(action.nargs, int) else 1
    argv = [command, *_required(sub.choices, command), f"{option}={value}" if n == 1 else option,
            *([] if n == 1 else [value] * n)]
    if command in ("experiment",):
        argv.insert(1, "paper-sim")
    if command in ("calibrate-points", "uncertainty", "undistort"):
        argv.insert(1, "file.json")
    if command == "compare":
        argv[1:1] = ["a.json", "b.json"]
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            ns = parser.parse_args(argv)
    except SystemExit as exc:
        return Refused(exc.code, err.getvalue())
    return getattr(ns, action.dest)


class Refused:
    def __init__(self, code, err):
        self.code, self.err = code, err


def _check(command, option, action, value):
    got = _parse(command, option, action, value)
    if isinstance(got, Refused):
        code, err = got.code, got.err
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1, (command, option, value, err)
        assert lines[0].startswith((f"rig {command}: error: {option} ",
                                    f"rig {command}: error: {option}: ")), lines
        assert len(lines[0]) < 300, lines  # a 400-digit value is not echoed whole
        return
    assert "_" not in value
    if option == "--image-size":
        w, h = value.lower().split("x")
        assert got == (int(w), int(h)) and all(0 < s <= 10**6 for s in got), (value, got)
        return
    if action.type is options.distance_or_infinity and got == math.inf:
        assert value.strip().lower() in ("inf", "infinity"), (option, value)  # asked for
        return
    for v in got if isinstance(got, list) else [got]:
        assert isinstance(v, int | float) and math.isfinite(v), (option, value, v)
        assert v == float(value.strip()), (option, value, v)
        if isinstance(v, int):
            assert "." not in value and "e" not in value.lower()


@pytest.mark.parametrize("command,option,action", OPTIONS,
                         ids=[f"{c}{o}" for c, o, _ in OPTIONS])
def test_nasty_values_of_each_option(command, option, action):
    for value in NASTY_NUMBERS:
        if option == "--image-size":
            value = f"{value}x480"
        _check(command, option, action, value)


@pytest.mark.parametrize("profile", BUDGETS)
def test_random_values_of_random_options(profile):
    numbers = st.one_of(st.sampled_from(NASTY_NUMBERS),
                        st.floats(allow_nan=True, allow_infinity=True).map(repr),
                        st.integers(-10**20, 10**20).map(str),
                        st.text(max_size=8))

    def parse(args):
        (command, option, action), value = args
        if option == "--image-size":
            value = f"{value}x{value}"
        if value.startswith("-") and not value[1:2].isdigit():
            value = " " + value  # argparse reads "-x" as an option; " -x" as a value
        _check(command, option, action, value)

    check_parser(profile, st.tuples(st.sampled_from(OPTIONS), numbers), parse)


def test_refused_runs_make_no_folder(tmp_path, capsys):
    """rig demo --seed -1 made its output folder, then failed in numpy; rig synth too."""
    board = ["--board", "chessboard:9x6:0.03"]
    for option, argv in (
            ("--seed", ["demo", "--seed", "-1", "--out", str(tmp_path / "d")]),
            ("--seed", ["synth", "--seed", "-1", "--out", str(tmp_path / "s")]),
            ("--frames", ["synth", "--frames", "1_000", "--out", str(tmp_path / "s")]),
            ("--fps", ["calibrate", "--left", "l", "--right", "r", *board, "--sync", "auto",
                       "--fps", "inf", "--out", str(tmp_path / "r" / "rig.yaml")]),
            ("--fps", ["calibrate", "--left", "l", "--right", "r", *board, "--sync", "stamps",
                       "--fps", "inf"]),
            ("--sigma", ["triangulate", "--rig", "rig.yaml", "--sigma", "1e200"]),
            ("--pixel-sigma", ["accuracy", "--rig", "r", "--registration", "g",
                               "--pixel-sigma", "1e200"]),
            ("--f-scale", ["calibrate", "--left", "l", "--right", "r", *board,
                           "--f-scale", "1e300"])):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"rig {argv[0]}: error: {option} must"), err
    assert list(tmp_path.iterdir()) == []


def test_the_type_functions_alone():
    assert options.seed_int("0") == 0 and options.seed_int(str(options.SEED_MAX)) == 2**32 - 1
    for bad in ("-1", "4294967296", "1_0", "1.0", "nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            options.seed_int(bad)
    assert options.sigma("0.3") == 0.3 and options.sigma("1e3") == 1000.0
    assert format_number(10**300) == "1.00e+300"
    assert format_number(1e-300) == "1e-300" and format_number(0.25) == "0.25"


@pytest.mark.parametrize("profile", BUDGETS)
def test_sync_option(profile):
    """--sync frames:N / seconds:S: the number in the text, as every numeric option."""
    from rig.pipeline import parse_sync

    texts = st.one_of(
        st.tuples(st.sampled_from(["frames:", "seconds:", "Seconds: ", "frames"]),
                  st.one_of(st.sampled_from(NASTY_NUMBERS),
                            st.floats(allow_nan=True, allow_infinity=True).map(repr))).map(
            "".join),
        st.sampled_from(["auto", "none", "stamps", " AUTO "]), st.text(max_size=12))

    def parse(text):
        return text, parse_sync(text)

    def valid(result):
        text, (mode, value) = result
        assert mode in ("auto", "none", "stamps", "frames", "seconds")
        assert math.isfinite(value) and abs(value) <= 1e6 and "_" not in text
        assert text.isascii()

    check_parser(profile, texts, parse, valid)
