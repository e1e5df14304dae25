"""``rig guide``: a bad registration or CAN interface is one named line, exit 2, no motion."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import guidance
from rig.cli import main

#: The registration of the issue: camera 0.5 m along base x and z, axes aligned.
T_GOOD = np.array([[1.0, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]])
TARGET_CAM = ["0.1", "0.1", "0.1"]  # → (0.6, 0.1, 0.6) in the base frame


def _registration(tmp_path, T) -> str:
    path = tmp_path / "R.json"
    path.write_text(json.dumps({"T_base_cam": np.asarray(T).tolist()}))
    return str(path)


@pytest.fixture()
def guide_calls(monkeypatch):
    """Every call of guidance.guide_to_target that the CLI makes (the real one runs)."""
    calls = []
    real = guidance.guide_to_target

    def spy(target, **kwargs):
        calls.append(np.array(target))
        return real(target, **kwargs)

    monkeypatch.setattr(guidance, "guide_to_target", spy)
    return calls


def _reached(out: str) -> list[float]:
    return [float(v) for v in out.split("reached tool tip [")[1].split("]")[0].split(",")]


def test_guide_in_the_camera_frame_reaches_the_registered_target(tmp_path, capsys,
                                                                 guide_calls):
    reg = _registration(tmp_path, T_GOOD)
    assert main(["guide", "--frame", "camera", "--registration", reg,
                 "--target", *TARGET_CAM]) == 0
    np.testing.assert_allclose(_reached(capsys.readouterr().out), [0.6, 0.1, 0.6], atol=1e-4)
    assert len(guide_calls) == 1


BAD = {
    "scale 2": (np.diag([2.0, 2.0, 2.0]), "scaled by 2"),
    "zero rotation": (np.zeros((3, 3)), "zero rotation"),
    "reflection": (np.diag([1.0, 1.0, -1.0]), "reflection"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_non_rigid_registration_moves_nothing(tmp_path, capsys, guide_calls, case):
    R, words = BAD[case]
    T = T_GOOD.copy()
    T[:3, :3] = R
    reg = _registration(tmp_path, T)
    log = tmp_path / "bus.asc"
    assert main(["guide", "--frame", "camera", "--registration", reg, "--target", *TARGET_CAM,
                 "--log", str(log)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"rig guide: error: {reg}: T_base_cam") and words in err, err
    assert "\n" not in err
    assert guide_calls == [] and not log.exists()  # no bus opened, no trajectory streamed


def test_a_non_rigid_T_base_cam_in_the_rig_meta_moves_nothing(tmp_path, capsys, guide_calls):
    T = T_GOOD.copy()
    T[:3, :3] *= 2
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps({"meta": {"T_base_cam": T.tolist()}}))
    assert main(["guide", "--frame", "camera", "--rig", str(rig), "--target", *TARGET_CAM]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{rig}: meta.T_base_cam" in err and "scaled by 2" in err
    assert guide_calls == []


@pytest.mark.parametrize("interface, words", [
    ("bogus", r"unknown CAN interface 'bogus'; valid: .*sim-remote.*socketcan.*virtual"),
    ("remote", r"CAN interface 'remote' needs python-can-remote, which is not installed: "
               r"pip install \"stereo-rig-guidance\[remote\]\""),
])
def test_an_unknown_or_missing_interface_is_one_named_line(tmp_path, capsys, interface, words,
                                                           monkeypatch):
    import can.interfaces

    if interface == "remote":  # as on a machine without the optional extra
        monkeypatch.setattr(can.interfaces, "VALID_INTERFACES",
                            frozenset(can.interfaces.VALID_INTERFACES) - {"remote"})
    log = tmp_path / "bus.asc"
    assert main(["guide", "--target", "0.6", "0.1", "0.6", "--interface", interface,
                 "--log", str(log)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert re.fullmatch(r"rig guide: error: BusError: " + words + r".*", err), err
    assert "\n" not in err and "Traceback" not in err
    assert "reached" not in captured.out and not log.exists()  # no bus, no frame, no motion


def test_wait_without_the_simulator_server_is_one_named_line(tmp_path, capsys, guide_calls):
    log = tmp_path / "bus.asc"
    assert main(["guide", "--target", "0.6", "0.1", "0.6", "--wait", "--log", str(log)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("rig guide: error: BusError: wait: only the simulator server") and (
        "drop --wait" in err and "\n" not in err), err
    assert "reached" not in captured.out and not log.exists()  # no bus, no motion
