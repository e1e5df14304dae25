"""A plain (non-editable) install carries its configs: the wheel's files, the lookup of
:mod:`guidance.paths` from an installed layout, and ``rig demo`` from a clean venv (slow)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.conftest import REPO

#: What a wheel is built from (copied, so that a stale ``build/`` of the checkout cannot leak
#: into the wheel).
SOURCES = ("pyproject.toml", "README.md", "rig", "calibration", "guidance", "configs")
#: The data files of the checkout's ``configs/``, found without the code under test.
DATA_SUFFIXES = (".toml", ".urdf", ".eds")


def checkout_configs() -> list[str]:
    return sorted(p.name for p in (REPO / "configs").iterdir() if p.suffix in DATA_SUFFIXES)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from a copy of the checkout, as ``pip wheel .`` builds it for a user."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    for name in SOURCES:
        item = REPO / name
        if item.is_dir():
            shutil.copytree(item, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(item, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                    str(tmp / "dist"), str(src)], check=True, capture_output=True, timeout=300)
    (whl,) = (tmp / "dist").glob("stereo_rig_guidance-*.whl")
    return whl


def clean_env() -> dict:
    """The environment without anything that would put the checkout on ``sys.path``."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV",
                                                            "PYTHONHOME")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def test_wheel_holds_every_config(wheel):
    from guidance.paths import SHIPPED_CONFIGS

    names = zipfile.ZipFile(wheel).namelist()
    shipped = sorted(n.removeprefix("configs/") for n in names
                     if n.startswith("configs/") and Path(n).suffix in DATA_SUFFIXES)
    assert shipped == checkout_configs()
    assert set(SHIPPED_CONFIGS) == set(checkout_configs())  # the list names every file
    assert "configs/__init__.py" in names and "guidance/paths.py" in names
    assert not any(n.endswith(".data/") or "/share/" in n for n in names)  # no data-files


def test_lookup_finds_configs_in_an_installed_layout(wheel, tmp_path):
    """The wheel unpacked as pip installs it (``--target``), imported from elsewhere: every
    config resolves into that tree, and the robot, the drives' EDS and the demo scenario
    load from there."""
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(site), str(wheel)], check=True, capture_output=True, timeout=300)
    probe = (
        "import json, guidance, guidance.cia402 as c, guidance.robot as r, rig.demo as d\n"
        "from guidance.paths import SHIPPED_CONFIGS, config_path, configs_dir\n"
        "r.Puma560()\n"
        "print(json.dumps({'guidance': guidance.__file__, 'dir': str(configs_dir()),\n"
        "  'files': {n: str(config_path(n)) for n in SHIPPED_CONFIGS\n"
        "            if config_path(n).is_file()},\n"
        "  'eds': str(c.DEFAULT_EDS), 'urdf': str(r.DEFAULT_URDF),\n"
        "  'demo': str(d.load_config().path)}))\n")
    env = clean_env()
    env["PYTHONPATH"] = str(site)  # before the editable install's finder of the checkout
    run = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert Path(got["guidance"]).is_relative_to(site)
    assert Path(got["dir"]) == site / "configs"
    assert sorted(got["files"]) == checkout_configs()
    for path in (*got["files"].values(), got["eds"], got["urdf"], got["demo"]):
        assert Path(path).is_relative_to(site / "configs"), path
    assert (site / "configs" / "puma560.urdf").read_bytes() == (
        REPO / "configs" / "puma560.urdf").read_bytes()


def test_the_rig_command_resolves_in_an_installed_layout(wheel, tmp_path):
    """The ``rig`` script's entry point (``rig.cli:main``, the package ``rig/cli/``) and
    ``python -m rig.cli`` run from the unpacked wheel: every command module is in it."""
    names = zipfile.ZipFile(wheel).namelist()
    modules = sorted(p.name for p in (REPO / "rig" / "cli").glob("*.py"))
    assert modules == sorted(n.removeprefix("rig/cli/") for n in names
                             if n.startswith("rig/cli/") and n.endswith(".py"))
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    assert "rig = rig.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(site), str(wheel)], check=True, capture_output=True, timeout=300)
    env = clean_env()
    env["PYTHONPATH"] = str(site)
    probe = ("import importlib.metadata as m, rig.cli\n"
             "(ep,) = [e for e in m.entry_points(group='console_scripts') if e.name == 'rig']\n"
             "assert ep.load() is rig.cli.main, ep\n"
             "print(rig.cli.__file__)\n")
    run = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert Path(run.stdout.strip()).is_relative_to(site)
    run = subprocess.run([sys.executable, "-m", "rig.cli", "--help"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert all(c in run.stdout for c in ("calibrate-points", "triangulate", "accuracy"))


def test_urdf_generator_script_still_writes_the_shipped_urdf(tmp_path):
    """``python configs/make_puma560_urdf.py`` (configs/ now a package) regenerates the URDF
    the lookup finds, byte for byte."""
    from guidance.paths import config_path

    out = tmp_path / "puma560.urdf"
    subprocess.run([sys.executable, str(REPO / "configs" / "make_puma560_urdf.py"), "-o",
                    str(out)], check=True, capture_output=True, cwd=tmp_path, timeout=300)
    assert out.read_bytes() == config_path("puma560.urdf").read_bytes()
    assert config_path("puma560.urdf") == REPO / "configs" / "puma560.urdf"


@pytest.mark.slow
def test_rig_demo_runs_from_a_clean_venv(wheel, tmp_path):
    """``pip install`` of the wheel into a venv without system site-packages (dependencies
    from the package index or pip's cache), then ``rig demo --frames 14`` from another
    folder. 97 s on the team's 2 shared cores, 194 s when busier (install ~35 s and the
    demo ~35 s of that when measured alone): hence slow."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py, rig = venv / "bin" / "python", venv / "bin" / "rig"
    env = clean_env()
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(wheel)], check=True,
                   capture_output=True, env=env, timeout=1800)
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run([str(py), "-c", "import rig, sys; print(rig.__file__)"], cwd=work,
                           env=env, capture_output=True, text=True, check=True).stdout.strip()
    assert Path(where).is_relative_to(venv) and not Path(where).is_relative_to(REPO)
    run = subprocess.run([str(rig), "demo", "--frames", "14", "--out", "out", "--quiet"],
                         cwd=work, env=env, capture_output=True, text=True, timeout=1200)
    assert run.returncode == 0, run.stderr[-2000:]
    out = work / "out"
    for name in ("rig.yaml", "rig.json", "registration.json", "report.json", "can.asc",
                 "demo.rrd", "camera_info/left.yaml", "targets/left.png"):
        assert (out / name).is_file(), name
    assert len(list((out / "sequences" / "left").glob("*.png"))) == 14
    report = json.loads((out / "report.json").read_text())
    assert Path(report["config"]).is_relative_to(venv)  # the shipped demo.toml
    assert abs(report["stereo"]["baseline_error_pct"]) < 0.2
    assert report["registration"]["T_base_cam_translation_error_mm"] < 10.0
    g = report["guidance"]
    assert g["targets_reached"] == g["targets_total"] > 0
    assert g["max_tool_tip_error_mm"] < 5.0
