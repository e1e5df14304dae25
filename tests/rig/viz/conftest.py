"""Shared by the tests of rig.viz: rerun in strict mode, analytics off, the rerun CLI."""

from __future__ import annotations

import pytest
import rerun as rr

from rig.viz.viewer import disable_analytics, rerun_executable


@pytest.fixture(autouse=True)
def _rerun_env(tmp_path_factory, monkeypatch):
    """Strict mode on; analytics off through the documented switch, in a private config."""
    home = tmp_path_factory.mktemp("rerun_home")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(home / "config"))
    monkeypatch.setenv("XDG_DATA_HOME", str(home / "data"))
    monkeypatch.delenv("FORCE_RERUN_ANALYTICS", raising=False)
    monkeypatch.delenv("_RERUN_TEST_FORCE_SAVE", raising=False)
    if rerun_executable() is not None:
        disable_analytics()
        cfg = (home / "config" / "rerun" / "analytics.json").read_text()
        assert '"analytics_enabled":false' in cfg.replace(" ", "")
    previous = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(previous)


@pytest.fixture
def rerun_cli() -> str:
    """Path of the ``rerun`` executable; the test is skipped without it."""
    exe = rerun_executable()
    if exe is None:
        pytest.skip("the rerun CLI (rerun_cli/rerun of the rerun-sdk wheel) is not installed")
    return exe
