"""Serve the simulated Puma560 to another process over a token-guarded websocket.

``python -m guidance.sim_server [--host 127.0.0.1] [--port 54701]`` starts the six simulated
drives on a private virtual CAN channel and bridges it to websocket clients, printing::

    simulated Puma560 on ws://127.0.0.1:54701/can token <TOKEN>

Connect the commander with ``bus_config={"interface": "sim-remote", "channel":
"ws://127.0.0.1:54701/can", "token": TOKEN}``, or from the command line with
``GUIDANCE_SIM_TOKEN=TOKEN rig guide --interface sim-remote --channel ws://127.0.0.1:54701/can``.

Whoever can talk to this server moves the (simulated) arm, so it

- serves no files: only ``GET /can`` with a websocket upgrade is answered, all else is a
  bodiless refusal (404 / 405 / 400);
- refuses any request with an ``Origin`` header not in ``allowed_origins`` (none by default:
  browsers send one on every websocket, the commander sends none), so a web page open in
  the user's browser cannot reach it (403);
- requires the per-run random token in ``Authorization: Bearer TOKEN`` (401), which a web page
  cannot set on a websocket and cannot guess;
- binds 127.0.0.1 unless ``--allow-remote`` is given for a non-loopback ``--host``.

One arm, one operator: a client that passed the handshake holds the arm (the *session*)
until it disconnects. The next one is refused (409) with who holds it (address, port, since
when), or, asking ``GET /can?wait=1`` (``rig guide --wait``), waits for it. When the holder
goes away, mid-move or not, the drives are quick-stopped to rest
(:meth:`~guidance.sim.SimulatedPuma560.halt`) before the next client gets the arm.

The wire (websocket framing and the 22-byte CAN frame) is :mod:`guidance.remote`; it needs
nothing beyond the standard library and python-can.
"""

from __future__ import annotations

import hmac
import ipaddress
import os
import secrets
import select
import socket
import socketserver
import struct
import sys
import threading
import time

import can
import numpy as np

from guidance.remote import (
    OP_BINARY,
    OP_CLOSE,
    OP_PING,
    OP_PONG,
    PATH,
    TOKEN_ENV,
    FrameReader,
    ProtocolError,
    accept_key,
    message_from_payload,
    payload_from_message,
    read_head,
    websocket_frame,
)
from guidance.sim import SimulatedPuma560

__all__ = ["ArmSession", "SimulatorServer", "handshake_verdict", "serve_simulator"]

#: Seconds a client has to send its handshake.
HANDSHAKE_TIMEOUT = 5.0
_REASONS = {400: "Bad Request", 401: "Unauthorized", 403: "Forbidden", 404: "Not Found",
            405: "Method Not Allowed", 409: "Conflict"}
#: Seconds between the checks of a waiting client (is it still there, is the arm free).
WAIT_POLL = 0.1


def handshake_verdict(head: bytes, token: str, allowed_origins=()) -> tuple[int, str]:
    """HTTP status for a request head and, for 101, the ``Sec-WebSocket-Accept`` value.

    Parameters
    ----------
    head : bytes
        The request line and headers (without the blank line).
    token : str
        The run's token, expected as ``Authorization: Bearer TOKEN``.
    allowed_origins : iterable of str
        ``Origin`` values accepted (none by default: any Origin is foreign, this server
        serves no page of its own).

    Returns
    -------
    status : int
        101 (upgrade), 400 (not a websocket upgrade), 401 (token missing or wrong),
        403 (foreign Origin), 404 (any path but :data:`~guidance.remote.PATH`), 405 (not GET).
    accept_or_reason : str
        ``Sec-WebSocket-Accept`` for 101, else a short reason (never any file content).
    """
    lines = head.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/1."):
        return 400, "not an HTTP/1.1 request"
    if parts[0] != "GET":
        return 405, "only GET (a websocket upgrade) is served"
    headers: dict[str, list[str]] = {}
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if not sep:
            return 400, "malformed header line"
        headers.setdefault(name.strip().lower(), []).append(value.strip())
    origins = headers.get("origin", [])
    if origins and (len(origins) > 1 or origins[0] not in set(allowed_origins)):
        return 403, "foreign Origin refused"
    if parts[1].split("?", 1)[0] != PATH:
        return 404, "no such endpoint (this server serves no files)"
    one = {k: v[-1] for k, v in headers.items()}
    if (one.get("upgrade", "").lower() != "websocket" or "sec-websocket-key" not in one
            or one.get("sec-websocket-version") != "13"):
        return 400, "websocket upgrade (version 13) required"
    auth = one.get("authorization", "")
    if not hmac.compare_digest(auth.encode(), f"Bearer {token}".encode()):
        return 401, "missing or wrong token (Authorization: Bearer TOKEN, printed at start)"
    return 101, accept_key(one["sec-websocket-key"])


def _refusal(status: int, reason: str) -> bytes:
    body = f"{status} {_REASONS[status]}: {reason}\n".encode()
    return (f"HTTP/1.1 {status} {_REASONS[status]}\r\nContent-Type: text/plain\r\n"
            f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n").encode() + body


def _lingering_close(sock: socket.socket, limit: int = 1 << 16, seconds: float = 1.0) -> None:
    """Stop sending, then discard what the client still sends (bounded), so that the
    refusal is read rather than lost to a TCP reset; nothing read is ever acted on."""
    sock.shutdown(socket.SHUT_WR)
    deadline, total = time.monotonic() + seconds, 0
    while total < limit and (left := deadline - time.monotonic()) > 0:
        sock.settimeout(left)
        chunk = sock.recv(4096)
        if not chunk:
            break
        total += len(chunk)


class ArmSession:
    """Who holds the arm: one client at a time, the others refused or waiting in turn."""

    def __init__(self):
        self._cond = threading.Condition()
        self.holder: tuple[str, int, float] | None = None  # host, port, since (epoch s)

    def describe(self) -> str:
        """``"127.0.0.1:40312 since 05:12:09 UTC (3.2 s)"``, or ``"nobody"``."""
        h = self.holder
        if h is None:
            return "nobody"
        since = time.strftime("%H:%M:%S", time.gmtime(h[2]))
        return f"{h[0]}:{h[1]} since {since} UTC ({time.time() - h[2]:.1f} s)"

    def acquire(self, who: tuple[str, int], wait: bool, gone, stopping: threading.Event
                ) -> str:
        """Take the arm for ``who``; ``""`` when taken, else why not (who holds it).

        With ``wait`` the call waits until the arm is free, the client is ``gone()`` (it
        hung up while waiting) or the server is ``stopping``.
        """
        with self._cond:
            while self.holder is not None:
                if not wait:
                    return f"the arm is held by {self.describe()}"
                if stopping.is_set() or gone():
                    return "gave up waiting"
                self._cond.wait(WAIT_POLL)
            self.holder = (str(who[0]), int(who[1]), time.time())
            return ""

    def release(self) -> None:
        with self._cond:
            self.holder = None
            self._cond.notify_all()


def _hung_up(sock: socket.socket) -> bool:
    """Whether the peer closed ``sock`` (it is readable and reads as end of stream)."""
    try:
        if not select.select([sock], [], [], 0)[0]:
            return False
        return sock.recv(1, socket.MSG_PEEK) == b""
    except OSError:
        return True


class _BridgeHandler(socketserver.BaseRequestHandler):
    """One client: the handshake, the session, then CAN frames both ways until either side
    closes; then the arm is stopped and the session freed."""

    def handle(self) -> None:
        srv: SimulatorServer = self.server
        sock: socket.socket = self.request
        try:
            head, rest = read_head(sock, seconds=HANDSHAKE_TIMEOUT)
            status, detail = handshake_verdict(head, srv.token, srv.allowed_origins)
            if status == 101:
                why = srv.session.acquire(self.client_address, _wants_wait(head),
                                          lambda: _hung_up(sock), srv.stopping)
                if why:
                    status, detail = 409, (f"{why}; one client at a time: retry when it "
                                           "is done, or wait for it (rig guide --wait)")
            if status != 101:
                sock.sendall(_refusal(status, detail))
                _lingering_close(sock)
                return
        except (OSError, ProtocolError):
            return
        code = None
        try:
            sock.sendall(("HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\n"
                          f"Connection: Upgrade\r\nSec-WebSocket-Accept: {detail}\r\n\r\n"
                          ).encode())
            sock.settimeout(None)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # as the client does
            code = _bridge(sock, rest, srv.bus_config, srv.stopping)
        except OSError:
            pass
        finally:
            # The holder is gone (done, disconnected or killed mid-move): the arm stops
            # before the next client gets it.
            try:
                if srv.on_release is not None:
                    srv.on_release()
            finally:
                srv.session.release()
        if code is not None:  # answered once the arm is free (the client waits for it)
            try:
                sock.sendall(websocket_frame(OP_CLOSE, struct.pack(">H", code), mask=False))
            except OSError:
                pass


def _wants_wait(head: bytes) -> bool:
    """Whether the request line asks to wait for the arm (``GET /can?wait=1``)."""
    target = head.split(b"\r\n", 1)[0].split(b" ")[1]
    query = target.partition(b"?")[2].decode("latin-1")
    return any(p in ("wait=1", "wait=true") for p in query.split("&"))


def _bridge(sock: socket.socket, rest: bytes, bus_config: dict,
            stopping: threading.Event) -> int | None:
    """Forward frames between the websocket ``sock`` and the simulator's virtual bus until
    either side closes; the status code of the close frame to send (None: the connection
    is gone)."""
    bus = can.Bus(**bus_config)
    reader = FrameReader(masked=True)
    reader.feed(rest)
    lock, done = threading.Lock(), threading.Event()

    def to_client() -> None:
        while not (done.is_set() or stopping.is_set()):
            msg = bus.recv(0.05)
            if msg is not None:
                try:
                    with lock:
                        sock.sendall(websocket_frame(OP_BINARY, payload_from_message(msg),
                                                     mask=False))
                except OSError:
                    break
        done.set()

    sender = threading.Thread(target=to_client, name="sim-server-to-client", daemon=True)
    sender.start()
    try:
        while not (done.is_set() or stopping.is_set()):
            frame = reader.next_frame()
            if frame is None:
                if select.select([sock], [], [], 0.1)[0]:
                    data = sock.recv(4096)
                    if not data:
                        break
                    reader.feed(data)
                continue
            opcode, payload = frame
            if opcode == OP_BINARY:
                bus.send(message_from_payload(payload))
            elif opcode == OP_PING:
                with lock:
                    sock.sendall(websocket_frame(OP_PONG, payload, mask=False))
            elif opcode == OP_CLOSE:
                break
            elif opcode != OP_PONG:
                raise ProtocolError(f"unexpected websocket opcode {opcode:#x}")
        code = 1000
    except ProtocolError:
        code = 1002  # protocol error: the client is dropped, the simulator runs on
    except OSError:
        code = None
    finally:
        done.set()
        sender.join(1.0)
        bus.shutdown()
    return code


class SimulatorServer(socketserver.ThreadingTCPServer):
    """TCP server of the bridge (one thread per client).

    Parameters
    ----------
    address : (str, int)
        Where to listen.
    token : str
        The token clients must present.
    bus_config : dict
        ``can.Bus`` arguments of the simulator's virtual channel.
    allowed_origins : iterable of str
        ``Origin`` values accepted (none by default).
    on_release : callable, optional
        Called when the client holding the arm is gone, before the next one gets it
        (:meth:`guidance.sim.SimulatedPuma560.halt`).
    """

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address, token: str, bus_config: dict, allowed_origins=(),
                 on_release=None):
        self.token = token
        self.bus_config = dict(bus_config)
        self.allowed_origins = tuple(allowed_origins)
        self.on_release = on_release
        self.session = ArmSession()
        self.stopping = threading.Event()
        super().__init__(address, _BridgeHandler)


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` resolves to is a loopback address."""
    try:
        infos = socket.getaddrinfo(host, None)
    except (socket.gaierror, UnicodeError):
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


def serve_simulator(host: str = "127.0.0.1", port: int = 54701, q0=None,
                    cycle_time: float = 0.01, sync_timeout: float = 1.0,
                    ready: threading.Event | None = None, *, token: str | None = None,
                    allow_remote: bool = False, allowed_origins=()) -> None:
    """Run the simulator and its websocket bridge until interrupted.

    Parameters
    ----------
    host : str
        Address to bind; a non-loopback one only with ``allow_remote=True``.
    port : int
        TCP port (0: any free one; the printed URL tells which).
    q0 : array_like, shape (6,), optional
        Initial joints (rad).
    cycle_time, sync_timeout : float
        See :class:`~guidance.sim.SimulatedPuma560`.
    ready : threading.Event, optional
        Set once the server listens.
    token : str, optional
        The clients' token; default a fresh random one (printed).
    allow_remote : bool
        Permit a non-loopback ``host``: anyone on the network who has the token can then
        move the arm.
    allowed_origins : iterable of str
        ``Origin`` header values to accept (none by default).

    Raises
    ------
    ValueError
        A non-loopback ``host`` without ``allow_remote``.
    """
    if not allow_remote and not is_loopback(host):
        raise ValueError(f"--host {host} is not a loopback address; pass --allow-remote to "
                         "let other machines move the simulated arm (with the token)")
    if not (np.isfinite(sync_timeout) and sync_timeout > 0):
        raise ValueError(f"--sync-timeout must be a positive number of seconds, got "
                         f"{sync_timeout}")
    token = token or secrets.token_urlsafe(24)
    cfg = {"interface": "virtual", "channel": f"puma560-sim-server-{os.getpid()}-{port}"}
    with SimulatedPuma560(bus_config=cfg, q0=q0, cycle_time=cycle_time,
                          sync_timeout=sync_timeout) as sim:
        server = SimulatorServer((host, port), token, cfg, allowed_origins, on_release=sim.halt)
        url = f"ws://{host}:{server.server_address[1]}{PATH}"
        print(f"simulated Puma560 on {url} token {token}", flush=True)
        print(f"connect: {TOKEN_ENV}={token} rig guide --interface sim-remote --channel {url} "
              "--target X Y Z", flush=True)
        if ready is not None:
            ready.set()
        try:
            server.serve_forever(poll_interval=0.1)
        except KeyboardInterrupt:
            pass
        finally:
            server.stopping.set()
            server.server_close()


def main(argv=None) -> int:
    import argparse  # the program's own options; the library never sees them

    p = argparse.ArgumentParser(prog="python -m guidance.sim_server",
                                description=__doc__.splitlines()[0])
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=54701)
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a non-loopback --host (other machines, with the token)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="accept websockets from this browser Origin (default: none)")
    p.add_argument("--q0", type=float, nargs=6, default=None, help="initial joints (rad)")
    p.add_argument("--cycle-time", type=float, default=0.01)
    p.add_argument("--sync-timeout", type=float, default=1.0,
                   help="seconds without SYNC after which enabled drives fault (default 1)")
    a = p.parse_args(argv)
    try:
        serve_simulator(a.host, a.port, None if a.q0 is None else np.array(a.q0), a.cycle_time,
                        a.sync_timeout, allow_remote=a.allow_remote,
                        allowed_origins=a.allow_origin)
    except (ValueError, OSError) as exc:
        print(f"sim_server: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
