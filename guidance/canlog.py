"""The CAN logs of the commander: written (:class:`LoggingNetwork`, ``can.Logger``), read and
replayed."""

from __future__ import annotations

import copy
import threading
import time

import can
import canopen
import numpy as np

from guidance.cia402 import RPDO1_FORMAT, TPDO1_FORMAT
from guidance.errors import BusError

__all__ = ["LockedListener", "LoggingNetwork", "read_log", "replay_log"]


class LockedListener(can.Listener):
    """Serializes a log writer between the sending and the receiving thread.

    A writer that fails (disk full, closed file) never raises into the caller: the error
    is kept in :attr:`error`, logging stops, and the bus traffic goes on. (Raised in the
    receive thread, it would stop the reception of every frame; raised in ``send``, it
    would abort a quick stop.)
    """

    def __init__(self, listener: can.Listener):
        self.listener = listener
        self.lock = threading.Lock()
        self.stopped = False
        self.error: Exception | None = None

    def on_message_received(self, msg):
        if msg.channel is not None:  # one bus per log; BLF wants a small channel number
            msg = copy.copy(msg)
            msg.channel = None
        with self.lock:
            if not self.stopped:
                try:
                    self.listener.on_message_received(msg)
                except Exception as e:
                    self._fail(e)

    def _fail(self, e: Exception) -> None:
        self.error = e
        self.stopped = True
        try:
            self.listener.stop()
        except Exception:
            pass

    def stop(self):
        with self.lock:
            if not self.stopped:
                self.stopped = True
                try:
                    self.listener.stop()
                except Exception as e:
                    self.error = self.error or e


class LoggingNetwork(canopen.Network):
    """A canopen Network that also hands every frame it sends (and receives) to ``logger``.

    A failing logger stops logging (its error is in :attr:`log_error`) but never the bus
    traffic. After every send the receive thread is checked, as ``canopen.Network`` does:
    if it stopped on an error, :class:`~guidance.errors.BusError` is raised.
    """

    def __init__(self, logger: can.Listener | None = None):
        super().__init__()
        if logger is not None and not isinstance(logger, LockedListener):
            logger = LockedListener(logger)
        self.logger = logger
        if logger is not None:
            self.listeners.append(logger)

    @property
    def log_error(self) -> Exception | None:
        """The error that stopped the logger, if any."""
        return None if self.logger is None else self.logger.error

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if not self.bus:
            raise RuntimeError("Not connected to CAN bus")
        msg = can.Message(is_extended_id=can_id > 0x7FF, arbitration_id=can_id,
                          data=bytes(data), is_remote_frame=remote, timestamp=time.time(),
                          is_rx=False)
        with self.send_lock:
            self.bus.send(msg)
        if self.logger is not None:
            self.logger.on_message_received(msg)  # never raises (see LockedListener)
        try:
            self.check()
        except Exception as e:
            raise BusError(f"the CAN receive thread stopped on {type(e).__name__}: {e}; "
                           "no feedback can be received, reconnect") from e


def read_log(path, node_ids=(1, 2, 3, 4, 5, 6), counts_per_rad: int = 1_000_000) -> dict:
    """Decode a commander log (``.asc`` / ``.blf``) into per-cycle joint arrays.

    Parameters
    ----------
    path : str or Path
    node_ids : sequence of int
        Node id of each joint.
    counts_per_rad : int
        Encoder resolution used on the bus.

    Returns
    -------
    dict
        ``q_commanded`` (K, 6): setpoints in force at each SYNC (rad); ``q_reported``
        (K, 6): positions reported after each SYNC (rad); ``statusword`` (K, 6);
        ``controlword`` (K, 6); ``n_frames``; ``emcy``: list of (node id, code).
    """
    idx = {nid: i for i, nid in enumerate(node_ids)}
    n = len(node_ids)
    cmd, cw = np.full(n, np.nan), np.zeros(n, int)
    rep, sw = np.full(n, np.nan), np.zeros(n, int)
    got = np.zeros(n, bool)
    out = {"q_commanded": [], "controlword": [], "q_reported": [], "statusword": [],
           "emcy": []}
    n_frames = 0
    pending_sync = False
    for msg in can.LogReader(str(path)):
        n_frames += 1
        cid, data = msg.arbitration_id, bytes(msg.data)
        if cid == 0x080 and len(data) <= 1:
            if pending_sync:  # the previous cycle never got complete feedback
                out["q_reported"].append(rep.copy())
                out["statusword"].append(sw.copy())
            out["q_commanded"].append(cmd.copy())
            out["controlword"].append(cw.copy())
            got[:] = False
            pending_sync = True
        elif 0x201 <= cid <= 0x27F and cid - 0x200 in idx and len(data) == RPDO1_FORMAT.size:
            i = idx[cid - 0x200]
            cw[i], c = RPDO1_FORMAT.unpack(data)
            cmd[i] = c / counts_per_rad
        elif 0x181 <= cid <= 0x1FF and cid - 0x180 in idx and len(data) == TPDO1_FORMAT.size:
            i = idx[cid - 0x180]
            sw[i], p = TPDO1_FORMAT.unpack(data)
            rep[i] = p / counts_per_rad
            got[i] = True
            if pending_sync and got.all():
                out["q_reported"].append(rep.copy())
                out["statusword"].append(sw.copy())
                pending_sync = False
        elif 0x081 <= cid <= 0x0FF and cid - 0x80 in idx and len(data) == 8:
            out["emcy"].append((cid - 0x80, int.from_bytes(data[:2], "little")))
    if pending_sync:
        out["q_reported"].append(rep.copy())
        out["statusword"].append(sw.copy())
    res = {k: np.asarray(v).reshape(-1, n) if k != "emcy" else v for k, v in out.items()}
    res["n_frames"] = n_frames
    return res


def replay_log(path, bus: can.BusABC, *, only_sent: bool = True, realtime: bool = False,
               gap: float = 0.0) -> int:
    """Send the frames of a log onto ``bus`` (e.g. into a fresh simulator).

    Parameters
    ----------
    path : str or Path
    bus : can.BusABC
    only_sent : bool
        Replay only the frames the logging node transmitted (``is_rx`` False): replayed
        into a simulator started like the original one, they reproduce the move.
    realtime : bool
        Keep the original timing (``can.MessageSync``).
    gap : float
        Extra pause (s) after each frame.

    Returns
    -------
    int
        Number of frames sent.
    """
    reader = can.LogReader(str(path))
    msgs = can.MessageSync(reader) if realtime else reader
    n = 0
    for msg in msgs:
        if only_sent and msg.is_rx:
            continue
        bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                             is_extended_id=msg.is_extended_id,
                             is_remote_frame=msg.is_remote_frame))
        n += 1
        if gap:
            time.sleep(gap)
    return n
