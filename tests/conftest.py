"""Shared fixtures: the paper's data set from ../shared (skipped when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# rerun: a bad Pinhole (or any logging error) raises instead of warning
os.environ.setdefault("RERUN_STRICT", "1")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
ZHANG_DIR = SHARED / "data" / "zhang2000"


@pytest.fixture(scope="session")
def zhang_data():
    """Zhang's 2000 data: (object points (256, 3), [image points (256, 2)] × 5)."""
    if not (ZHANG_DIR / "Model.txt").exists():
        pytest.skip(f"Zhang's data set is not at {ZHANG_DIR} (it lives in ../shared beside the "
                    "repository)")
    from rig.io.correspondences import parse_zhang_points

    M = parse_zhang_points((ZHANG_DIR / "Model.txt").read_text())
    X = np.column_stack([M, np.zeros(len(M))])
    U = [parse_zhang_points((ZHANG_DIR / f"data{i}.txt").read_text()) for i in range(1, 6)]
    return X, U


def small_demo_config(tmp_path: Path, **changes) -> Path:
    """A copy of configs/demo.toml with some ``key = value`` lines replaced (by key name)."""
    import re

    text = (REPO / "configs" / "demo.toml").read_text()
    for key, value in changes.items():
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        assert n == 1, f"{key} is not a unique key of configs/demo.toml"
    path = tmp_path / "demo.toml"
    path.write_text(text)
    return path


def pytest_configure(config):
    """Usage analytics of rerun off for the test run (rerun's documented switch,
    ``rerun analytics disable``; only its viewer would send any)."""
    try:
        from rig.viz.viewer import disable_analytics

        disable_analytics()
    except Exception:  # noqa: BLE001 - no rerun CLI: nothing that could send analytics
        pass
