"""Serve the simulated Puma560 from a separate process over python-can-remote.

``python -m guidance.sim_server --host 127.0.0.1 --port 54701`` starts the six simulated
drives on a private virtual channel and a python-can-remote websocket server bridging to
it, bound to 127.0.0.1 (python-can-remote binds 0.0.0.0 unless told). Connect the commander
with ``bus_config={"interface": "remote", "channel": "ws://127.0.0.1:54701/"}``.
python-can-remote is optional (``pip install python-can-remote``).
"""

from __future__ import annotations

import argparse
import threading

import numpy as np

from guidance.sim import SimulatedPuma560

__all__ = ["serve_simulator"]


def serve_simulator(host: str = "127.0.0.1", port: int = 54701, q0=None,
                    cycle_time: float = 0.01, sync_timeout: float = 1.0,
                    ready: threading.Event | None = None) -> None:
    """Run the simulator and a python-can-remote server until interrupted.

    Parameters
    ----------
    host : str
        Address to bind (keep 127.0.0.1 unless the bus must be reachable from elsewhere).
    port : int
        TCP port.
    q0 : array_like, shape (6,), optional
        Initial joints (rad).
    cycle_time, sync_timeout : float
        See :class:`~guidance.sim.SimulatedPuma560`.
    ready : threading.Event, optional
        Set once the server listens.
    """
    try:
        from can_remote.server import RemoteServer
    except ImportError as e:  # pragma: no cover - optional dependency
        raise ImportError("serving the simulator needs python-can-remote: "
                          "pip install python-can-remote") from e
    channel = f"puma560-remote-{port}"
    cfg = {"interface": "virtual", "channel": channel}
    with SimulatedPuma560(bus_config=cfg, q0=q0, cycle_time=cycle_time,
                          sync_timeout=sync_timeout):
        server = RemoteServer(host=host, port=port, **cfg)
        print(f"simulated Puma560 on ws://{host}:{server.server_port}/", flush=True)
        if ready is not None:
            ready.set()
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            pass
        finally:
            server.server_close()


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=54701)
    p.add_argument("--q0", type=float, nargs=6, default=None, help="initial joints (rad)")
    p.add_argument("--cycle-time", type=float, default=0.01)
    a = p.parse_args(argv)
    serve_simulator(a.host, a.port, None if a.q0 is None else np.array(a.q0), a.cycle_time)


if __name__ == "__main__":
    main()
