"""Where the shipped data files are: the one lookup of ``configs/`` for every package.

The top-level ``configs/`` folder of the source tree is a package of its own (``configs``,
an ``__init__.py`` and its files declared as package data in ``pyproject.toml``), so the
same :mod:`importlib.resources` lookup finds the files in a source checkout (the checkout on
``sys.path``), an editable install and a wheel installed into ``site-packages``.
:mod:`rig` uses this module too; :mod:`guidance` never imports :mod:`rig`.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["CONFIGS_PACKAGE", "SHIPPED_CONFIGS", "config_path", "configs_dir"]

#: The package that holds the data files.
CONFIGS_PACKAGE = "configs"

#: Every data file the package ships (a wheel missing one is broken).
SHIPPED_CONFIGS = ("board_charuco_8x6.toml", "board_chessboard_9x6.toml", "demo.toml",
                   "puma560.urdf", "puma560_drive.eds")


def configs_dir() -> Path:
    """The folder of the shipped data files (``configs/`` of a checkout, or installed).

    Returns
    -------
    Path
        A folder on the file system: setuptools installs packages unzipped, and Pinocchio and
        canopen need real paths.
    """
    root = files(CONFIGS_PACKAGE)
    if not isinstance(root, Path):  # e.g. a zipped install: no file paths to hand out
        raise FileNotFoundError(f"the '{CONFIGS_PACKAGE}' package is not a folder on disk "
                                f"({root}); install the package unzipped (pip install)")
    return root


def config_path(name: str) -> Path:
    """Path of the shipped data file ``name`` (e.g. ``"puma560.urdf"``); not checked to exist.

    Callers check existence where they read, so that importing a module never fails on a
    missing file and the error names the file and what to do.
    """
    return configs_dir() / name
