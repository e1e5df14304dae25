"""The demo's scenario as typed, frozen sections, parsed once from ``configs/demo.toml``.

:func:`load_config` reads the TOML and checks every key the run uses before anything is
rendered or written; a bad or missing value is a one-line :class:`~rig.errors.DemoConfigError`
naming the file and the key.  The stages then read attributes, never the TOML.  Units as the
TOML states them: metres, radians unless a key says ``_deg``, pixels, grey levels.  Vectors
are read-only float arrays.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from guidance.paths import config_path
from rig.errors import DemoConfigError, quote
from rig.io import tomltext


@dataclass(frozen=True)
class CameraSpec:
    """One camera of ``[rig]``: pinhole (px), ``dist`` (4,) = k1, k2, p1, p2, image size."""

    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray
    width: int
    height: int


@dataclass(frozen=True)
class RigSpec:
    """``[rig]``: the true cameras, the right camera's centre (3,) and rotation vector (3,)
    in the left camera frame (``X_right = R X_left + T``), and the left camera's
    ``position`` and the point it looks at (base frame, m)."""

    left: CameraSpec
    right: CameraSpec
    right_centre: np.ndarray
    right_rvec: np.ndarray
    position: np.ndarray
    look_at: np.ndarray


@dataclass(frozen=True)
class CalibrationSpec:
    """``[calibration]``: the rendered sequence (board spec, frames, noise in grey levels,
    blur in px, board depth range (2,) in m, tilt) and the calibration (model, views)."""

    board: str
    frames: int
    max_views: int
    model: str
    image_noise: float
    blur: float
    distance: tuple[float, float]
    max_tilt_deg: float
    format: str


@dataclass(frozen=True)
class RegistrationSpec:
    """``[registration]``: the flange marker's visits (count, box of the base frame they
    are drawn in, tilt), its id and true offset on the flange (3,) (m)."""

    visits: int
    marker_id: int
    marker_offset: np.ndarray
    max_tilt_deg: float
    region_min: np.ndarray
    region_max: np.ndarray


@dataclass(frozen=True)
class TargetsSpec:
    """``[targets]``: how many target sheets, the first id, the box (base frame, m) they
    are placed in, their tilt and the noise (grey levels) of every image the rig takes of
    the workspace."""

    count: int
    first_id: int
    region_min: np.ndarray
    region_max: np.ndarray
    max_tilt_deg: float
    image_noise: float


@dataclass(frozen=True)
class SheetSpec:
    """``[target_sheet]``: the ArUco dictionary, checker square and marker side (m)."""

    dictionary: str
    square: float
    marker: float


@dataclass(frozen=True)
class RobotSpec:
    """``[robot]``: the tool tip on the flange (3,) (m), the table (m), the drives' SYNC
    period (s), the bus (a python-can config), the arrival tolerance (m) and the joints'
    repeatability (rad, 1σ)."""

    tool: np.ndarray
    table_height: float
    cycle_time: float
    bus: MappingProxyType
    arrival_tolerance: float
    repeatability: float


@dataclass(frozen=True)
class ClosedLoopSpec:
    """``[closed_loop]`` when enabled: the tool marker (id, centre (3,) in the tool frame,
    tilt of its face), the gap ``tolerance`` and ``max_step`` (m), how many corrections,
    and the sub-pixel sampling of the window framing target and marker."""

    tool_marker_id: int
    tool_marker_offset: np.ndarray
    tool_marker_tilt_deg: float
    tolerance: float
    max_corrections: int
    max_step: float
    supersample: int


@dataclass(frozen=True)
class DemoSpec:
    """The whole scenario, read from ``path``; ``closed_loop`` is None when disabled."""

    path: Path
    seed: int
    rig: RigSpec
    calibration: CalibrationSpec
    registration: RegistrationSpec
    targets: TargetsSpec
    target_sheet: SheetSpec
    robot: RobotSpec
    closed_loop: ClosedLoopSpec | None


_MISSING = object()


class _Reader:
    """One TOML document and the checked reading of its keys (the parser's only reader)."""

    def __init__(self, doc: dict, path: Path):
        self.doc, self.path = doc, path

    def node(self, key: str, default=_MISSING):
        """The raw value at ``key`` (dotted); ``default`` when missing, if one is given."""
        node = self.doc
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is not _MISSING:
                    return default
                raise DemoConfigError(f"{self.path}: missing key '{key}'")
            node = node[part]
        return node

    def get(self, key: str, kind, *, default=_MISSING, min_value=None, length=None):
        """The value at ``key`` (dotted) as ``kind`` (``list``: a read-only float array of
        ``length``), at least ``min_value``; ``default`` (unchecked) when the key is
        missing."""
        node = self.node(key, default)
        if node is default:
            return default
        try:
            # a number written as text ("7") is a typo TOML can tell: numbers only
            if kind is list:
                if isinstance(node, str) or any(isinstance(v, str | bool) for v in node):
                    raise ValueError("needs numbers, not text")
                vals = [float(v) for v in node]
                if length is not None and len(vals) != length:
                    raise ValueError(f"needs {length} numbers")
                if not np.all(np.isfinite(vals)):
                    raise ValueError("needs finite numbers")
                arr = np.array(vals)
                arr.flags.writeable = False
                return arr
            if kind in (int, float) and isinstance(node, str | bool):
                raise ValueError("needs a number, not text" if isinstance(node, str) else
                                 "needs a number, not true/false")
            if kind is int and float(node) != int(node):
                raise ValueError("needs an integer")
            val = kind(node)
            if kind is float and not np.isfinite(val):
                raise ValueError("needs a finite number")
        except (TypeError, ValueError, OverflowError) as exc:
            raise DemoConfigError(
                f"{self.path}: '{key}' = {quote(node)} is invalid ({exc}); expected "
                f"{'a list of numbers' if kind is list else kind.__name__}") from None
        if min_value is not None and val < min_value:
            raise DemoConfigError(f"{self.path}: '{key}' = {val} must be ≥ {min_value}")
        return val


def _read_toml(path: Path) -> dict:
    if not path.is_file():
        raise DemoConfigError(f"{path}: demo configuration not found")
    try:
        return tomltext.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise DemoConfigError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise DemoConfigError(f"{path}: not a text file (TOML is UTF-8); pass the scenario "
                              "TOML, e.g. a copy of configs/demo.toml") from None
    except OSError as exc:
        raise DemoConfigError(f"{path}: cannot read the demo configuration ({exc.strerror})"
                              ) from None


def _camera(r: _Reader, side: str) -> CameraSpec:
    k = f"rig.{side}"
    return CameraSpec(r.get(f"{k}.fx", float, min_value=1.0), r.get(f"{k}.fy", float,
                      min_value=1.0), r.get(f"{k}.cx", float), r.get(f"{k}.cy", float),
                      r.get(f"{k}.dist", list, length=4), r.get(f"{k}.width", int,
                      min_value=16), r.get(f"{k}.height", int, min_value=16))


def _vec3(r: _Reader, key: str) -> np.ndarray:
    return r.get(key, list, length=3)


def _robot(r: _Reader) -> RobotSpec:
    bus = r.node("robot.bus", {"interface": "virtual"})
    if not isinstance(bus, dict) or not isinstance(bus.get("interface"), str):
        raise DemoConfigError(f"{r.path}: 'robot.bus' must be a table with an "
                              f"'interface' (e.g. {{ interface = \"virtual\" }}), got {bus!r}")
    return RobotSpec(_vec3(r, "robot.tool"), r.get("robot.table_height", float),
                     r.get("robot.cycle_time", float, min_value=1e-4),
                     MappingProxyType(dict(bus)),
                     r.get("robot.arrival_tolerance", float, min_value=1e-7),
                     r.get("robot.repeatability", float, default=0.0, min_value=0.0))


def _closed_loop(r: _Reader, targets: TargetsSpec, marker_id: int) -> ClosedLoopSpec | None:
    """``[closed_loop]``; its other keys are not read when it is disabled."""
    if not r.get("closed_loop.enabled", bool, default=True):
        return None
    mid = r.get("closed_loop.tool_marker_id", int, min_value=0)
    if targets.first_id <= mid < targets.first_id + targets.count or mid == marker_id:
        raise DemoConfigError(f"{r.path}: 'closed_loop.tool_marker_id' = {mid} is already a "
                              "target's or the registration marker's id; choose another")
    return ClosedLoopSpec(mid, _vec3(r, "closed_loop.tool_marker_offset"),
                          r.get("closed_loop.tool_marker_tilt_deg", float, default=0.0),
                          r.get("closed_loop.tolerance", float, min_value=1e-6),
                          r.get("closed_loop.max_corrections", int, min_value=0),
                          r.get("closed_loop.max_step", float, default=0.01, min_value=1e-4),
                          r.get("closed_loop.supersample", int, min_value=1))


def load_config(path=None, *, frames: int | None = None, seed: int | None = None) -> DemoSpec:
    """Parse the scenario TOML at ``path`` (default: the shipped ``configs/demo.toml``).

    ``frames`` and ``seed`` (the command line's ``--frames``, ``--seed``) replace
    ``calibration.frames`` and ``seed``, which are then not read.

    Raises
    ------
    DemoConfigError
        The file is missing or not TOML, or a key is missing or out of range (named).
    """
    path = Path(path) if path else config_path("demo.toml")
    r = _Reader(_read_toml(path), path)
    rig = RigSpec(_camera(r, "left"), _camera(r, "right"), _vec3(r, "rig.right_centre"),
                  _vec3(r, "rig.right_rvec"), _vec3(r, "rig.position"),
                  _vec3(r, "rig.look_at"))
    cal = CalibrationSpec(
        r.get("calibration.board", str),
        int(frames) if frames is not None else r.get("calibration.frames", int, min_value=3),
        r.get("calibration.max_views", int, min_value=3), r.get("calibration.model", str),
        r.get("calibration.image_noise", float, min_value=0.0),
        r.get("calibration.blur", float, min_value=0.0),
        tuple(r.get("calibration.distance", list, length=2)),
        r.get("calibration.max_tilt_deg", float, min_value=0.0),
        r.get("calibration.format", str, default="png"))
    reg = RegistrationSpec(r.get("registration.visits", int, min_value=6),
                           r.get("registration.marker_id", int, min_value=0),
                           _vec3(r, "registration.marker_offset"),
                           r.get("registration.max_tilt_deg", float, min_value=0.0),
                           _vec3(r, "registration.region_min"),
                           _vec3(r, "registration.region_max"))
    targets = TargetsSpec(r.get("targets.count", int, min_value=1),
                          r.get("targets.first_id", int, min_value=1),
                          _vec3(r, "targets.region_min"), _vec3(r, "targets.region_max"),
                          r.get("targets.max_tilt_deg", float, min_value=0.0),
                          r.get("targets.image_noise", float, min_value=0.0))
    sheet = SheetSpec(r.get("target_sheet.dictionary", str),
                      r.get("target_sheet.square", float, min_value=0.005),
                      r.get("target_sheet.marker", float, min_value=0.005))
    seed = int(seed) if seed is not None else r.get("seed", int, min_value=0)
    return DemoSpec(path, seed, rig, cal, reg,
                    targets, sheet, _robot(r), _closed_loop(r, targets, reg.marker_id))
