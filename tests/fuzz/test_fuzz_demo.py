"""Fuzz: the demo scenario TOML (``rig demo --config``, owned by "pack"): mutations of
``configs/demo.toml`` through :func:`rig.demo.load_config` and :func:`rig.demo.build_scenario`
(the rig, the target sheet, the tool and the placement of the targets; the keys that only
``run_demo`` reads are not reached)."""

import numpy as np
import pytest

from guidance.paths import configs_dir
from rig.demo import build_scenario, load_config
from tests.fuzz.fuzzing import BUDGETS, check_parser, file_contents, is_finite

SEED = (configs_dir() / "demo.toml").read_text()


@pytest.mark.parametrize("profile", BUDGETS)
def test_demo_toml(profile, tmp_path):
    path = tmp_path / "demo.toml"

    def parse(content: bytes):
        path.write_bytes(content)
        return build_scenario(load_config(path), np.random.default_rng(0))

    def valid(scen):
        assert is_finite(scen.T_base_cam, scen.T_flange_tool, scen.marker_offset)
        assert len(scen.T_base_targets) >= 1
        np.testing.assert_allclose(scen.T_base_cam[:3, :3] @ scen.T_base_cam[:3, :3].T,
                                   np.eye(3), atol=1e-9)

    check_parser(profile, file_contents(SEED), parse, valid)
