"""The simulator server (python -m guidance.sim_server) in a separate process on 127.0.0.1:
no files served, foreign Origins and wrong or missing tokens refused, the right token works
end to end. Every socket and the server's start are bounded in time."""

from __future__ import annotations

import base64
import os
import re
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from dh_truth import Q_GOAL, fk_dh, target_of

from guidance import BusError, guide_to_target
from guidance.bus import SIM_REMOTE, check_bus_config
from guidance.remote import (
    OP_BINARY,
    FrameReader,
    ProtocolError,
    message_from_payload,
    payload_from_message,
    read_head,
    websocket_frame,
)
from guidance.sim_server import handshake_verdict
from guidance.sim_server import main as server_main

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT = 10.0  # s, for the server's start and every socket operation


@pytest.fixture(scope="module")
def server():
    """``(url, token, port)`` of a server started for this module, stopped after it."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "guidance.sim_server", "--host",
                             "127.0.0.1", "--port", str(port)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60.0)  # imports pinocchio first
        assert ready, "the server printed nothing within 60 s"
        line = proc.stdout.readline()
        m = re.match(r"simulated Puma560 on (ws://127\.0\.0\.1:(\d+)/can) token (\S+)$",
                     line.strip())
        assert m and int(m.group(2)) == port, line
        yield m.group(1), m.group(3), port
    finally:
        proc.terminate()
        proc.wait(10)


def _request(port: int, text: str) -> bytes:
    """Send one raw request; everything the server answers until it closes (bounded)."""
    with socket.create_connection(("127.0.0.1", port), TIMEOUT) as s:
        s.settimeout(TIMEOUT)
        s.sendall(text.encode())
        out = b""
        deadline = time.monotonic() + TIMEOUT
        while time.monotonic() < deadline:
            chunk = s.recv(65536)
            if not chunk:
                break
            out += chunk
            if out.startswith(b"HTTP/1.1 101"):
                break
        return out


def _upgrade(path="/can", token=None, origin=None) -> str:
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [f"GET {path} HTTP/1.1", "Host: 127.0.0.1", "Upgrade: websocket",
             "Connection: Upgrade", f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13"]
    if token is not None:
        lines.append(f"Authorization: Bearer {token}")
    if origin is not None:
        lines.append(f"Origin: {origin}")
    return "\r\n".join(lines) + "\r\n\r\n"


def test_no_file_is_served(server):
    _, token, port = server
    for path in ("/../../../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/etc/passwd", "/",
                 "/can/../../../../etc/passwd", "/index.html"):
        for req in (f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
                    _upgrade(path, token=token)):
            out = _request(port, req)
            assert out.startswith(b"HTTP/1.1 404"), (path, out[:80])
            assert b"root:" not in out and len(out) < 400, out
    out = _request(port, "POST /can HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 0\r\n\r\n")
    assert out.startswith(b"HTTP/1.1 405")


def test_missing_or_wrong_token_and_foreign_origin_are_refused(server):
    _, token, port = server
    for req, status in ((_upgrade(), b"401"), (_upgrade(token=""), b"401"),
                        (_upgrade(token=token[:-1]), b"401"),
                        (_upgrade(token=token + "x"), b"401"),
                        (_upgrade(token=token, origin="http://evil.example"), b"403"),
                        (_upgrade(token=token, origin="null"), b"403"),
                        (_upgrade(token=token, origin="http://127.0.0.1"), b"403"),
                        ("GET /can HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + token
                         + "\r\n\r\n", b"400")):
        out = _request(port, req)
        assert out.startswith(b"HTTP/1.1 " + status), (req, out[:80])
    # the right token passes the same handshake: the refusals are the token's and Origin's
    assert _request(port, _upgrade(token=token)).startswith(b"HTTP/1.1 101")


def test_a_refused_client_cannot_send_frames(server):
    """Frames sent after a refused handshake reach nothing: the server has hung up."""
    _, _, port = server
    with socket.create_connection(("127.0.0.1", port), TIMEOUT) as s:
        s.settimeout(TIMEOUT)
        s.sendall(_upgrade(token="guess").encode())
        msg = can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False)
        try:
            for _ in range(50):
                s.sendall(websocket_frame(OP_BINARY, payload_from_message(msg), mask=True))
        except OSError:
            pass  # reset by the server: refused
        out = b""
        while chunk := s.recv(4096):
            out += chunk
        assert out.startswith(b"HTTP/1.1 401") and b"101" not in out


def test_wrong_token_fails_the_commander_with_a_named_error(server, robot):
    url, token, _ = server
    with pytest.raises(BusError, match="401"):
        guide_to_target(target_of(Q_GOAL), robot=robot, realtime=False,
                        bus_config={"interface": SIM_REMOTE, "channel": url,
                                    "token": token[::-1]})


def test_the_right_token_works_end_to_end(server, robot):
    url, token, _ = server
    cfg = {"interface": SIM_REMOTE, "channel": url, "token": token}
    rep = guide_to_target(target_of(Q_GOAL), robot=robot, bus_config=cfg, realtime=False)
    assert rep.success
    assert np.linalg.norm(fk_dh(rep.q_reported[-1])[:3, 3] - target_of(Q_GOAL)) < 1e-5
    # the refused clients before this one moved nothing: the arm started where it was put
    np.testing.assert_allclose(rep.q_start, robot.qn, atol=1e-5)


def test_a_non_loopback_host_needs_allow_remote(capsys):
    assert server_main(["--host", "0.0.0.0", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "0.0.0.0 is not a loopback address" in err and "--allow-remote" in err


def test_handshake_verdicts():
    ok = _upgrade(token="t").encode().split(b"\r\n\r\n")[0]
    assert handshake_verdict(ok, "t")[0] == 101
    assert handshake_verdict(ok, "u")[0] == 401
    with_origin = _upgrade(token="t", origin="http://localhost:8000").encode()[:-4]
    assert handshake_verdict(with_origin, "t")[0] == 403
    assert handshake_verdict(with_origin, "t", ["http://localhost:8000"])[0] == 101
    assert handshake_verdict(b"GARBAGE", "t")[0] == 400


def test_wire_round_trip_in_pieces():
    msgs = [can.Message(arbitration_id=0x181, data=bytes(range(8)), is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDE, data=b"\x01", is_extended_id=True),
            can.Message(arbitration_id=0x80, is_remote_frame=True, dlc=0,
                        is_extended_id=False)]
    stream = b"".join(websocket_frame(OP_BINARY, payload_from_message(m), mask=True)
                      for m in msgs)
    reader, got = FrameReader(masked=True), []
    for i in range(0, len(stream), 5):  # arrives 5 bytes at a time
        reader.feed(stream[i:i + 5])
        while (f := reader.next_frame()) is not None:
            got.append(message_from_payload(f[1]))
    assert [(m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame)
            for m in got] == [(m.arbitration_id, bytes(m.data), m.is_extended_id,
                               m.is_remote_frame) for m in msgs]
    with pytest.raises(ProtocolError, match="masked"):
        r = FrameReader(masked=False)
        r.feed(stream)
        r.next_frame()
    with pytest.raises(ProtocolError, match="22 bytes"):
        message_from_payload(b"\0" * 21)


def test_a_trickled_handshake_is_cut_off_in_time():
    a, b = socket.socketpair()
    with a, b:
        a.sendall(b"GET /can HTTP/1.1\r\nHost: x\r\n")  # never the blank line
        t0 = time.monotonic()
        with pytest.raises(TimeoutError):
            read_head(b, seconds=0.2)
        assert time.monotonic() - t0 < 2.0


def test_bogus_and_missing_interfaces_are_named():
    with pytest.raises(BusError, match=r"unknown CAN interface 'bogus'; valid: .*sim-remote"):
        check_bus_config({"interface": "bogus"})
    if "remote" not in can.interfaces.VALID_INTERFACES:
        with pytest.raises(BusError, match=r'pip install "stereo-rig-guidance\[remote\]"'):
            check_bus_config({"interface": "remote", "channel": "ws://127.0.0.1:1/"})
