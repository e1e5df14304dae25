"""Opening the CAN bus of a ``bus_config``: the interfaces there are, named errors.

A ``bus_config`` is a dict of ``can.Bus`` keyword arguments with an ``"interface"`` key, or
``{"interface": "sim-remote", "channel": "ws://HOST:PORT/can", "token": …}`` for the
simulator server of :mod:`guidance.sim_server` (opened as :class:`guidance.remote.SimRemoteBus`).
A name that is no interface, or one whose optional package is missing, is refused before
anything else is opened, in one line that says what is valid or what to install.
"""

from __future__ import annotations

import can
import can.interfaces

from guidance.errors import BusError

__all__ = ["SIM_REMOTE", "bus_interfaces", "check_bus_config", "open_bus"]

#: Interface name of the simulator server's websocket (``python -m guidance.sim_server``).
SIM_REMOTE = "sim-remote"
#: Optional python-can interfaces this package names an install for.
_EXTRAS = {"remote": ("python-can-remote", 'pip install "stereo-rig-guidance[remote]"')}


def bus_interfaces() -> list[str]:
    """Interface names that can be opened here (python-can's installed ones and ours)."""
    return sorted(set(can.interfaces.VALID_INTERFACES) | {SIM_REMOTE})


def check_bus_config(bus_config) -> dict:
    """``bus_config`` as a dict if its interface exists here.

    Raises
    ------
    ValueError
        Not a dict with an ``"interface"`` key.
    BusError
        An unknown interface (the message lists the valid ones) or one whose optional
        package is not installed (the message says how to install it).
    """
    if not isinstance(bus_config, dict) or "interface" not in bus_config:
        raise ValueError("bus_config must be a dict of can.Bus arguments with an "
                         "'interface' key, e.g. {'interface': 'virtual', 'channel': 'x'}")
    name = bus_config["interface"]
    valid = bus_interfaces()
    if name in valid:
        return dict(bus_config)
    if name in _EXTRAS:
        package, install = _EXTRAS[name]
        raise BusError(f"CAN interface {name!r} needs {package}, which is not installed: "
                       f"{install} (or use --interface {SIM_REMOTE} for "
                       "python -m guidance.sim_server)")
    raise BusError(f"unknown CAN interface {name!r}; valid: {', '.join(valid)}")


def open_bus(bus_config) -> can.BusABC:
    """Open the bus of ``bus_config`` (see :func:`check_bus_config`).

    Raises
    ------
    BusError
        The interface is refused, or the bus cannot be opened (driver missing, no such
        channel, server unreachable or refusing the token); one line naming interface
        and channel.
    """
    cfg = check_bus_config(bus_config)
    name, channel = cfg["interface"], cfg.get("channel")
    try:
        if name == SIM_REMOTE:
            from guidance.remote import SimRemoteBus

            return SimRemoteBus(**{k: v for k, v in cfg.items() if k != "interface"})
        return can.Bus(**cfg)
    except (can.CanError, OSError, ImportError, TypeError, ValueError) as e:
        detail = " ".join(str(e).split()) or type(e).__name__
        raise BusError(f"cannot open CAN interface {name!r} channel {channel!r}: "
                       f"{detail}") from e
