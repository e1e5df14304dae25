"""Every option of every ``rig`` command says what it is (issue 22: its unit and default)."""

from __future__ import annotations

import argparse
import re

from rig.cli.entry import build_parser


def _commands() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _parsers(parser=None, prefix="rig"):
    """Every parser of the ``rig`` tree, subcommands of subcommands included, by its
    command line (``"rig calibrate"``)."""
    parser = build_parser() if parser is None else parser
    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _parsers(child, f"{prefix} {name}")


def _options():
    """(command line, action) of every option and positional, help actions left out."""
    for prefix, parser in _parsers():
        for action in parser._actions:
            if not isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                yield prefix, action


def test_every_command_is_walked():
    assert set(_commands()) == {"calibrate-points", "experiment", "synth", "calibrate",
                                "triangulate", "demo", "guide", "accuracy", "uncertainty",
                                "compare", "undistort"}


def _name(prefix, action) -> str:
    return f"{prefix} {action.option_strings[0] if action.option_strings else action.dest}"


def test_the_walk_reaches_every_option():
    """The walk is not vacuous: it finds the options the README's commands use."""
    names = {_name(p, a) for p, a in _options()}
    assert {"rig calibrate --max-views", "rig demo --quiet", "rig guide --bitrate",
            "rig triangulate --board", "rig synth --exposure", "rig compare b"} <= names
    assert len(names) > 100


def test_every_option_has_help():
    missing = [_name(prefix, action) for prefix, action in _options()
               if not (action.help or "").strip() or action.help == argparse.SUPPRESS]
    assert not missing, missing


#: A physical unit as the help texts write it (whole words: "m" is metres, not the m of "mm").
_UNIT = re.compile(r"(?<![\w/])(px|pixels?|m|mm|metres|s|ms|µs|Hz|rad|degrees|°|grey levels|"
                   r"bit/s)(?![\w/])")
#: What a count or an index counts (an integer option's "unit"), or a seed's word.
_COUNT = re.compile(r"\b(frames?|views?|pairs?|images?|calibrations|trials?|seed|PAIRS)\b")


def _kind(action) -> str | None:
    """The option's kind of number from its type function: ``"float"``, ``"integer"``, or
    None (not a number)."""
    name = getattr(action.type, "__name__", "")
    qual = getattr(action.type, "__qualname__", "")
    if name in ("number", "distance_or_infinity", "image_size"):
        return "float" if name != "image_size" else "integer"
    if name == "integer" or qual.startswith("integer_or"):
        return "integer"
    if isinstance(action.default, (int, float)) and not isinstance(action.default, bool):
        return "float"  # a numeric default parsed by something else: still needs a unit
    return None


def _unit_and_default_missing(help_: str, kind: str, required: bool) -> list[str]:
    missing = [] if required or "default" in help_ else ["default"]
    if not _UNIT.search(help_) and not (kind == "integer" and _COUNT.search(help_)):
        missing.append("unit")
    return missing


def test_every_numeric_option_states_its_unit_and_default():
    """A number's help names its unit (px, m, s, Hz, …; for a count, what it counts) and,
    unless the option is required, its default."""
    unstated = []
    for prefix, action in _options():
        kind = _kind(action)
        if kind is None or not action.option_strings:
            continue
        missing = _unit_and_default_missing(action.help or "", kind, action.required)
        if missing:
            unstated.append(f"{_name(prefix, action)}: no {' or '.join(missing)} in "
                            f"{action.help!r}")
    assert not unstated, unstated


def test_the_unit_check_can_fail():
    assert _unit_and_default_missing("exposure time (default 0: none)", "float", False) \
        == ["unit"]
    assert _unit_and_default_missing("grid spacing (m)", "float", False) == ["default"]
    assert _unit_and_default_missing("size (mm; default 3)", "float", False) == []
    assert _unit_and_default_missing("gap (mm; default 3)", "integer", False) == []
    assert _unit_and_default_missing("how many (default 3)", "integer", False) == ["unit"]
    assert _unit_and_default_missing("stereo frames (default 3)", "integer", False) == []
    assert _unit_and_default_missing("goal in metres", "float", True) == []


def _text(value) -> str:
    """A default as help text writes it: ``1.0`` as 1, ``2e-05`` as 2e-5, a list spaced."""
    if isinstance(value, list):
        return " ".join(_text(v) for v in value)
    if isinstance(value, float):
        return re.sub(r"e([+-])0*(\d)", r"e\1\2", f"{value:g}")
    return str(value)


def test_an_option_with_a_default_states_it():
    """A default that is not None or a flag's off is given after the word "default"."""
    unstated = []
    for prefix, action in _options():
        if action.default is None or isinstance(action.default, bool) \
                or action.default == argparse.SUPPRESS:
            continue
        help_ = action.help or ""
        after = help_[help_.index("default"):] if "default" in help_ else ""
        if _text(action.default) not in after:
            unstated.append(f"{_name(prefix, action)}: "
                            f"{_text(action.default)!r} not in {help_!r}")
    assert not unstated, unstated


def test_the_demos_help_names_its_folder():
    """``rig demo --help`` says "everything goes into DIR": ``--out`` is that DIR."""
    demo = _commands()["demo"]
    out = next(a for a in demo._actions if "--out" in a.option_strings)
    assert out.metavar == "DIR" and "DIR" in demo.description
