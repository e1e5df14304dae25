"""CAN frames over a websocket to the simulator server: the wire and the client's bus.

The server is ``python -m guidance.sim_server``; this module holds what both ends share —
a minimal RFC 6455 websocket (binary frames, ping/pong, close; no extensions) over one TCP
connection, one CAN frame per websocket message — and the client, :class:`SimRemoteBus`, a
``can.BusABC`` that the commander opens for ``bus_config={"interface": "sim-remote",
"channel": "ws://127.0.0.1:54701/can", "token": TOKEN}``.

Security (why the handshake looks as it does): the server accepts a connection only on the
path :data:`PATH`, with the per-run token in an ``Authorization: Bearer`` header (a web page
cannot set that header on a websocket) and without a foreign ``Origin`` header (browsers
always send one). The token may come from the ``GUIDANCE_SIM_TOKEN`` environment variable, so
that it does not show on a command line.

CAN frame on the wire (22 bytes, big-endian): timestamp (float64, s), arbitration id
(uint32), flags (uint8: 1 extended id, 2 remote frame, 4 error frame), DLC (uint8, 0–8), data
(8 bytes, zero-padded).
"""

from __future__ import annotations

import base64
import hashlib
import os
import select
import socket
import struct
import threading
import time
from urllib.parse import urlsplit

import can

__all__ = [
    "PATH",
    "TOKEN_ENV",
    "FrameReader",
    "ProtocolError",
    "SimRemoteBus",
    "accept_key",
    "message_from_payload",
    "payload_from_message",
    "read_head",
    "websocket_frame",
]

#: The one path the server answers (anything else is 404, no file is ever served).
PATH = "/can"
#: Environment variable the client reads the token from when none is passed.
TOKEN_ENV = "GUIDANCE_SIM_TOKEN"
#: Seconds a closing client waits for the server's close frame (it frees the arm first).
CLOSE_TIMEOUT = 2.0
#: Largest websocket payload accepted (a CAN frame is 22 bytes; close frames are small).
MAX_PAYLOAD = 1024

OP_BINARY, OP_CLOSE, OP_PING, OP_PONG = 0x2, 0x8, 0x9, 0xA
_WS_GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455 §1.3
_CAN = struct.Struct(">dIBB8s")
_EXTENDED, _REMOTE, _ERROR = 1, 2, 4


class ProtocolError(ValueError):
    """A malformed websocket frame or CAN payload (the connection is closed)."""


def accept_key(key: str) -> str:
    """``Sec-WebSocket-Accept`` for a ``Sec-WebSocket-Key`` (RFC 6455 §4.2.2)."""
    return base64.b64encode(hashlib.sha1((key + _WS_GUID).encode()).digest()).decode()


def websocket_frame(opcode: int, payload: bytes, mask: bool) -> bytes:
    """One final websocket frame; clients must mask (``mask=True``), servers must not."""
    n = len(payload)
    head = bytes([0x80 | opcode])
    bit = 0x80 if mask else 0
    if n < 126:
        head += bytes([bit | n])
    elif n < 1 << 16:
        head += bytes([bit | 126]) + struct.pack(">H", n)
    else:
        head += bytes([bit | 127]) + struct.pack(">Q", n)
    if not mask:
        return head + payload
    key = os.urandom(4)
    return head + key + bytes(b ^ key[i % 4] for i, b in enumerate(payload))


class FrameReader:
    """Websocket frames out of a byte stream that arrives in arbitrary pieces.

    Parameters
    ----------
    masked : bool
        Whether the peer must mask its frames (True on the server: clients must).
    """

    def __init__(self, masked: bool):
        self.masked = masked
        self._buf = bytearray()

    def feed(self, data: bytes) -> None:
        self._buf += data

    def next_frame(self) -> tuple[int, bytes] | None:
        """``(opcode, payload)`` of the next complete frame, None until one is complete.

        Raises
        ------
        ProtocolError
            Fragmented frames, wrong masking, reserved bits, payloads above
            :data:`MAX_PAYLOAD`.
        """
        b = self._buf
        if len(b) < 2:
            return None
        if b[0] & 0x70 or not b[0] & 0x80:
            raise ProtocolError("fragmented frames and extensions are not supported")
        if bool(b[1] & 0x80) != self.masked:
            raise ProtocolError("client frames must be masked, server frames must not")
        n, pos = b[1] & 0x7F, 2
        if n == 126:
            if len(b) < 4:
                return None
            n, pos = struct.unpack_from(">H", b, 2)[0], 4
        elif n == 127:
            if len(b) < 10:
                return None
            n, pos = struct.unpack_from(">Q", b, 2)[0], 10
        if n > MAX_PAYLOAD:
            raise ProtocolError(f"payload of {n} bytes (at most {MAX_PAYLOAD})")
        end = pos + (4 if self.masked else 0) + n
        if len(b) < end:
            return None
        if self.masked:
            key, data = b[pos:pos + 4], b[pos + 4:end]
            payload = bytes(c ^ key[i % 4] for i, c in enumerate(data))
        else:
            payload = bytes(b[pos:end])
        opcode = b[0] & 0x0F
        del b[:end]
        return opcode, payload


def payload_from_message(msg: can.Message) -> bytes:
    """The 22-byte wire form of a classic CAN frame."""
    flags = ((_EXTENDED if msg.is_extended_id else 0) | (_REMOTE if msg.is_remote_frame else 0)
             | (_ERROR if msg.is_error_frame else 0))
    return _CAN.pack(float(msg.timestamp), msg.arbitration_id, flags, msg.dlc,
                     bytes(msg.data).ljust(8, b"\0"))


def message_from_payload(payload: bytes) -> can.Message:
    """The CAN frame of a 22-byte payload.

    Raises
    ------
    ProtocolError
        Wrong length, DLC above 8, an identifier out of range for its kind.
    """
    if len(payload) != _CAN.size:
        raise ProtocolError(f"a CAN frame is {_CAN.size} bytes, got {len(payload)}")
    ts, can_id, flags, dlc, data = _CAN.unpack(payload)
    ext = bool(flags & _EXTENDED)
    if dlc > 8 or can_id > (0x1FFFFFFF if ext else 0x7FF) or flags & ~7:
        raise ProtocolError(f"invalid CAN frame (id {can_id:#x}, dlc {dlc}, flags {flags:#x})")
    remote = bool(flags & _REMOTE)
    return can.Message(timestamp=ts, arbitration_id=can_id, is_extended_id=ext,
                       is_remote_frame=remote, is_error_frame=bool(flags & _ERROR), dlc=dlc,
                       data=b"" if remote else data[:dlc])


def read_head(sock: socket.socket, limit: int = 8192,
              seconds: float | None = None) -> tuple[bytes, bytes]:
    """HTTP head (up to the blank line) and whatever followed it in the same reads.

    ``seconds`` bounds the whole read (a peer trickling bytes cannot hold it open longer);
    past it ``TimeoutError`` is raised.
    """
    deadline = None if seconds is None else time.monotonic() + seconds
    buf = b""
    while b"\r\n\r\n" not in buf:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("handshake not complete in time")
            sock.settimeout(left)
        chunk = sock.recv(4096)
        if not chunk:
            raise ConnectionError("connection closed during the handshake")
        buf += chunk
        if len(buf) > limit:
            raise ProtocolError(f"handshake longer than {limit} bytes")
    head, _, rest = buf.partition(b"\r\n\r\n")
    return head, rest


def _refusal_body(sock: socket.socket, rest: bytes, seconds: float, limit: int = 1024) -> str:
    """The text of a refusal's body (bounded in size and time), on one line; the server's
    ``"409 Conflict: "`` prefix dropped."""
    deadline = time.monotonic() + seconds
    while len(rest) < limit and (left := deadline - time.monotonic()) > 0:
        try:
            sock.settimeout(left)
            chunk = sock.recv(limit)
        except OSError:
            break
        if not chunk:
            break
        rest += chunk
    text = " ".join(rest[:limit].decode("utf-8", "replace").split())
    return text.split(": ", 1)[1] if ": " in text else text


class SimRemoteBus(can.BusABC):
    """python-can bus to ``python -m guidance.sim_server`` over its token-guarded websocket.

    Parameters
    ----------
    channel : str
        ``ws://HOST:PORT/can`` as the server printed it.
    token : str, optional
        The token the server printed; default: the ``GUIDANCE_SIM_TOKEN`` environment
        variable.
    connect_timeout : float
        Seconds to connect and finish the handshake.
    wait : bool
        While another client holds the arm, wait for it (no time limit on the handshake)
        rather than be refused.

    Raises
    ------
    can.CanInitializationError
        No token, a malformed URL, the server unreachable or refusing the handshake (the
        message gives the server's answer: 401 wrong token, 403 foreign Origin, 404 path,
        409 the arm held by another client, with who and since when).
    """

    def __init__(self, channel: str, token: str | None = None, connect_timeout: float = 5.0,
                 wait: bool = False, **kwargs):
        url = urlsplit(str(channel))
        if url.scheme != "ws" or not url.hostname or url.port is None:
            raise can.CanInitializationError(
                f"channel {channel!r} must be ws://HOST:PORT{PATH} as the simulator server "
                "printed it")
        token = token or os.environ.get(TOKEN_ENV)
        if not token:
            raise can.CanInitializationError(
                f"{channel}: the simulator server needs the token it printed at start; pass "
                f"it as bus_config['token'] or in the {TOKEN_ENV} environment variable")
        self.channel_info = f"sim-remote {channel}"
        self._send_lock = threading.Lock()
        self._reader = FrameReader(masked=False)
        try:
            self._sock = socket.create_connection((url.hostname, url.port), connect_timeout)
            # one small frame per SYNC cycle: Nagle + delayed ACK would add ~40 ms to each
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._handshake(url, token, connect_timeout, bool(wait))
        except (OSError, ProtocolError) as e:
            self._close_socket()
            raise can.CanInitializationError(f"{channel}: cannot connect to the simulator "
                                             f"server ({e})") from None
        self._sock.settimeout(None)
        super().__init__(channel=channel, **kwargs)

    def _handshake(self, url, token: str, seconds: float, wait: bool) -> None:
        key = base64.b64encode(os.urandom(16)).decode()
        host = f"{url.hostname}:{url.port}"
        path = (url.path or PATH) + ("?wait=1" if wait else "")
        self._sock.sendall((f"GET {path} HTTP/1.1\r\nHost: {host}\r\n"
                            "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                            f"Authorization: Bearer {token}\r\n\r\n").encode())
        if wait:  # waiting for the arm has no time limit: the server answers when it is free
            self._sock.settimeout(None)
        head, rest = read_head(self._sock, seconds=None if wait else seconds)
        lines = head.decode("latin-1").split("\r\n")
        if not lines[0].startswith("HTTP/1.1 101"):
            body = _refusal_body(self._sock, rest, seconds)
            raise ProtocolError(f"the server answered {lines[0]!r}"
                                + (f": {body}" if body else ""))
        headers = {k.strip().lower(): v.strip() for k, _, v in
                   (line.partition(":") for line in lines[1:])}
        if headers.get("sec-websocket-accept") != accept_key(key):
            raise ProtocolError("the server's Sec-WebSocket-Accept does not match")
        self._reader.feed(rest)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        frame = websocket_frame(OP_BINARY, payload_from_message(msg), mask=True)
        try:
            with self._send_lock:
                self._sock.sendall(frame)
        except OSError as e:
            raise can.CanOperationError(f"{self.channel_info}: send failed ({e})") from None

    def _recv_internal(self, timeout: float | None):
        while True:
            try:
                frame = self._reader.next_frame()
            except ProtocolError as e:
                raise can.CanOperationError(f"{self.channel_info}: {e}") from None
            if frame is not None:
                opcode, payload = frame
                if opcode == OP_BINARY:
                    try:
                        return message_from_payload(payload), False
                    except ProtocolError as e:
                        raise can.CanOperationError(f"{self.channel_info}: {e}") from None
                if opcode == OP_PING:
                    with self._send_lock:
                        self._sock.sendall(websocket_frame(OP_PONG, payload, mask=True))
                elif opcode == OP_CLOSE:
                    raise can.CanOperationError(f"{self.channel_info}: the server closed")
                continue
            if not select.select([self._sock], [], [], timeout)[0]:
                return None, False
            data = self._sock.recv(4096)
            if not data:
                raise can.CanOperationError(f"{self.channel_info}: connection closed")
            self._reader.feed(data)

    def _close_socket(self) -> None:
        sock = getattr(self, "_sock", None)
        if sock is not None:
            sock.close()

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        try:
            with self._send_lock:
                self._sock.sendall(websocket_frame(OP_CLOSE, struct.pack(">H", 1000),
                                                   mask=True))
            self._await_close(CLOSE_TIMEOUT)
        except OSError:
            pass  # the server is gone already
        self._close_socket()
        super().shutdown()

    def _await_close(self, seconds: float) -> None:
        """Read (discarding CAN frames) until the server's close frame, the end of the
        stream or ``seconds``: the server frees the arm before it answers the close, so a
        client started right after this one finds the arm free."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self._reader.next_frame()
            except ProtocolError:
                return
            if frame is not None:
                if frame[0] == OP_CLOSE:
                    return
                continue
            if not select.select([self._sock], [], [], left)[0]:
                return
            data = self._sock.recv(4096)
            if not data:
                return
            self._reader.feed(data)
