"""Every option of every ``rig`` command says what it is (issue 22: its unit and default)."""

from __future__ import annotations

import argparse
import re

from rig.cli.entry import build_parser


def _commands() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_command_is_walked():
    assert set(_commands()) == {"calibrate-points", "experiment", "synth", "calibrate",
                                "triangulate", "demo", "guide", "accuracy", "uncertainty",
                                "compare", "undistort"}


def test_every_option_has_help():
    missing = [f"rig {name} {action.option_strings[0] if action.option_strings else action.dest}"
               for name, parser in _commands().items() for action in parser._actions
               if not (action.help or "").strip() or action.help == argparse.SUPPRESS]
    assert not missing, missing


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
    for name, parser in _commands().items():
        for action in parser._actions:
            if action.default is None or isinstance(action.default, bool) \
                    or action.default == argparse.SUPPRESS:
                continue
            help_ = action.help or ""
            after = help_[help_.index("default"):] if "default" in help_ else ""
            if _text(action.default) not in after:
                unstated.append(f"rig {name} {action.option_strings[0]}: "
                                f"{_text(action.default)!r} not in {help_!r}")
    assert not unstated, unstated


def test_the_demos_help_names_its_folder():
    """``rig demo --help`` says "everything goes into DIR": ``--out`` is that DIR."""
    demo = _commands()["demo"]
    out = next(a for a in demo._actions if "--out" in a.option_strings)
    assert out.metavar == "DIR" and "DIR" in demo.description
