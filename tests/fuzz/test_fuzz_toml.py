"""Fuzz: every TOML reader (board files, the demo's scenario) nested 2 to 100,000 deep, and
bad seeds in the scenario: one line naming the file, exit 2, no output folder."""

from __future__ import annotations

import pytest

from rig.cli import main
from rig.errors import BoardSpecError, DemoConfigError


def _nested(depth: int, value: str = "1") -> str:
    return "[" * depth + value + "]" * depth


@pytest.mark.parametrize("depth", [2, 50, 900, 5_000, 100_000])
def test_a_board_file_nested_deep_is_one_error(tmp_path, depth):
    from rig.targets.boards import parse_board

    path = tmp_path / "board.toml"
    path.write_text(f"[board]\nkind = \"chessboard\"\nrows = {_nested(depth)}\n")
    with pytest.raises(BoardSpecError) as info:
        parse_board(str(path))
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("depth", [900, 100_000])
def test_a_demo_scenario_nested_deep_is_refused_before_any_folder(tmp_path, capsys, depth):
    path = tmp_path / "demo.toml"
    path.write_text(f"seed = {_nested(depth)}\n")
    out = tmp_path / "out"
    assert main(["demo", "--config", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0]
    assert not out.exists()


@pytest.mark.parametrize("seed", ["-1", "1.5", "true", "\"7\""])
def test_a_bad_seed_in_the_scenario_is_refused(tmp_path, seed):
    from guidance.paths import config_path
    from rig.demo import load_config

    text = config_path("demo.toml").read_text()
    lines = [f"seed = {seed}" if line.startswith("seed =") else line
             for line in text.splitlines()]
    path = tmp_path / "demo.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DemoConfigError, match=r"'seed'"):
        load_config(path)
