"""The Puma560 drives over CANopen (CiA 402, cyclic synchronous position): the master.

The :class:`DriveBus` is the CANopen master: it configures the drives by SDO, starts
them (NMT), walks the CiA 402 state machine to *operation enabled*, and then runs cycles of
"RPDO setpoints to every drive → SYNC → wait for TPDO1 and TPDO2 of every drive". Every
cycle it checks EMCY, statuswords and heartbeats; any problem stops the arm (quick stop)
and raises a :class:`~guidance.errors.GuidanceError`.

Pacing: with ``realtime=True`` each SYNC is sent at its wall-clock time (real drives;
after an idle gap or a stall of more than a cycle the schedule restarts from the next SYNC);
with ``realtime=False`` (default for the in-process virtual bus) the next cycle starts as
soon as the feedback of the previous one is in, which drives the SYNC-stepped simulation
(:mod:`guidance.sim`) faster than real time. Heartbeat ages are measured in bus time
(cycles × ``cycle_time``), which follows wall time while cycles are paced in real time
(bus time does not advance across idle gaps).

All frames, sent and received, can be logged with ``can.Logger`` (``.asc`` or ``.blf``)
and decoded again with :func:`guidance.canlog.read_log`.

The moves (plans, path checks, streaming) are :class:`guidance.commander.DriveCommander`'s.
"""

from __future__ import annotations

import threading
import time
import warnings

import can
import canopen
import numpy as np

from guidance.bus import check_bus_config, open_bus
from guidance.canlog import LockedListener, LoggingNetwork
from guidance.cia402 import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    DEFAULT_EDS,
    EMCY,
    RPDO1_FORMAT,
    TPDO1_FORMAT,
    TPDO2_FORMAT,
    DriveState,
    state_from_statusword,
)
from guidance.errors import (
    DriveFault,
    EmergencyStop,
    FeedbackTimeout,
    HeartbeatLost,
)
from guidance.reports import MoveRecord

__all__ = ["LINK_FAULTS", "DriveBus"]


#: EMCY codes of the faults whose cause is the link to the master (SYNC, setpoints or the
#: master's heartbeat stopped, e.g. a client that went away): the cause is gone once this
#: commander cycles, so :meth:`DriveCommander.clear_link_faults` may reset them. Every other
#: fault (an e-stop, a limit, a drive error) needs its cause cleared by the operator.
LINK_FAULTS = frozenset({EMCY.SYNC_LOST, EMCY.RPDO_TIMEOUT, EMCY.HEARTBEAT})

class DriveBus:
    """CANopen master of the six Puma560 joint drives: connection, cycles, states and faults.

    Parameters
    ----------
    robot : Puma560
        Joint, velocity and acceleration limits; FK for the arrival check.
    bus_config : dict
        ``can.Bus`` keyword arguments, e.g. ``{"interface": "virtual", "channel": "x"}``,
        ``{"interface": "socketcan", "channel": "can0"}``,
        ``{"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 1000000}``, or
        ``{"interface": "sim-remote", "channel": "ws://127.0.0.1:54701/can", "token": T}``
        for ``python -m guidance.sim_server`` (see :mod:`guidance.bus`). An interface that
        does not exist here raises :class:`~guidance.errors.BusError` at once.
    node_ids : sequence of int
        Node id of each joint.
    cycle_time : float
        SYNC period (s).
    feedback_timeout : float
        Wall-clock seconds to wait for the TPDOs of a cycle.
    heartbeat_period : float
        Heartbeat producer time written to the drives (s); a drive is lost after
        ``heartbeat_timeout`` (default 3.5 periods) of bus time without heartbeat.
    log_path : str or Path, optional
        ``.asc`` or ``.blf`` file for every frame (``can.Logger``).
    realtime : bool, optional
        Pace SYNC in wall-clock time; default True except for the virtual interface.
    counts_per_rad : int
        Encoder counts per radian written to the drives (0x2000).
    on_cycle : callable, optional
        ``on_cycle(commander, cycle)`` called after each cycle (test hooks, progress).

    It runs the bus and the drives' state machines; :class:`guidance.commander.DriveCommander`
    adds the planned, checked moves.
    """

    def __init__(self, robot, bus_config, node_ids=(1, 2, 3, 4, 5, 6), cycle_time=0.01,
                 feedback_timeout=1.0, heartbeat_period=0.1, heartbeat_timeout=None,
                 log_path=None, realtime=None, counts_per_rad=1_000_000, eds=DEFAULT_EDS,
                 sdo_timeout=0.5, on_cycle=None):
        bus_config = check_bus_config(bus_config)  # a bad interface: BusError, nothing opened
        if len(node_ids) != 6:
            raise ValueError("node_ids must give one node id per joint (6)")
        if cycle_time <= 0 or feedback_timeout <= 0 or heartbeat_period <= 0:
            raise ValueError("cycle_time, feedback_timeout and heartbeat_period must be > 0")
        self.robot = robot
        self.bus_config = dict(bus_config)
        self.node_ids = tuple(int(n) for n in node_ids)
        self.cycle_time = float(cycle_time)
        self.feedback_timeout = float(feedback_timeout)
        self.heartbeat_period = float(heartbeat_period)
        self.heartbeat_timeout = (3.5 * self.heartbeat_period if heartbeat_timeout is None
                                  else float(heartbeat_timeout))
        self.log_path = log_path
        self.realtime = (bus_config["interface"] != "virtual") if realtime is None else realtime
        self.cpr = int(counts_per_rad)
        self.eds = eds
        self.sdo_timeout = float(sdo_timeout)
        self.on_cycle = on_cycle
        self.record = MoveRecord()
        self.malformed_frames = 0
        self.unknown_frames = 0
        self.emcy_log: list[tuple[float, int, int]] = []  # (bus time, node id, code)
        self.network: LoggingNetwork | None = None
        self._logger = None
        self._log_error: Exception | None = None
        self._cond = threading.Condition()
        n = 6
        # TPDO1 / TPDO2 of each drive received since the last SYNC was sent.
        self._got1 = np.zeros(n, bool)
        self._got2 = np.zeros(n, bool)
        self._sw = np.zeros(n, int)
        self._pos = np.zeros(n, int)
        self._vel = np.zeros(n, int)
        self._err = np.zeros(n, int)
        self._hb_last = np.full(n, -np.inf)
        self._pending_emcy: list[tuple[int, int]] = []
        self._syncs = 0
        self._t = 0.0
        self._t0_wall = None
        self._q_cmd = None
        self._cw = np.full(n, CW_DISABLE_VOLTAGE, int)

    # ---------------------------------------------------------------- connection
    def connect(self) -> DriveBus:
        """Open the bus, check every drive answers SDO, subscribe PDO/EMCY/heartbeat."""
        self._log_error = None
        if self.log_path is not None:
            self._logger = LockedListener(can.Logger(str(self.log_path)))
        try:
            self._connect()
        except BaseException:
            # Nothing stays open when the bus cannot be opened (bad bus_config, eds, ...).
            if self._logger is not None:
                self._logger.stop()
                self._logger = None
            raise
        return self

    def _connect(self) -> None:
        net = LoggingNetwork(self._logger)
        net.NOTIFIER_CYCLE = 0.05  # quick shutdown of the receive thread
        net.listeners.append(_Audit(self))
        self.nodes = []
        for i, nid in enumerate(self.node_ids):
            node = canopen.RemoteNode(nid, canopen.import_od(str(self.eds), nid))
            node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout
            node.sdo.MAX_RETRIES = 1
            net.add_node(node)
            node.tpdo.read(from_od=True)
            node.rpdo.read(from_od=True)
            self.nodes.append(node)
            for cob in (node.tpdo[1].cob_id, node.tpdo[2].cob_id, 0x80 + nid, 0x700 + nid):
                if cob in net.subscribers:
                    net.unsubscribe(cob)
            net.subscribe(node.tpdo[1].cob_id, self._make_cb(self._on_tpdo1, i))
            net.subscribe(node.tpdo[2].cob_id, self._make_cb(self._on_tpdo2, i))
            net.subscribe(0x80 + nid, self._make_cb(self._on_emcy, i))
            net.subscribe(0x700 + nid, self._make_cb(self._on_heartbeat, i))
        self._rpdo_cob = [node.rpdo[1].cob_id for node in self.nodes]
        self._known = {0x80 + n for n in self.node_ids} | {0x700 + n for n in self.node_ids}
        self._known |= {0x580 + n for n in self.node_ids}
        self._known |= {nd.tpdo[k].cob_id for nd in self.nodes for k in (1, 2)}
        net.bus = open_bus(self.bus_config)
        net.connect()
        self.network = net

    @property
    def log_error(self) -> Exception | None:
        """The error that stopped the CAN log (disk full, I/O error), None if it is complete."""
        return self._logger.error if self._logger is not None else self._log_error

    def close(self) -> None:
        """Disconnect and close the log (warns if the log stopped early on an error)."""
        net, self.network = self.network, None
        if net is not None:
            try:
                net.disconnect()  # canopen re-raises here an error of the receive thread
            except Exception as e:
                warnings.warn(f"CAN receive thread had stopped on {type(e).__name__}: {e}",
                              RuntimeWarning, stacklevel=2)
        if self._logger is not None:
            self._logger.stop()
            self._log_error = self._logger.error
            self._logger = None
            if self._log_error is not None:
                warnings.warn(f"CAN log {self.log_path} is incomplete: logging stopped on "
                              f"{type(self._log_error).__name__}: {self._log_error}",
                              RuntimeWarning, stacklevel=2)

    def __enter__(self):
        return self.connect()

    def __exit__(self, *exc):
        self.close()

    @staticmethod
    def _make_cb(fn, i):
        return lambda can_id, data, ts: fn(i, data)

    # ---------------------------------------------------------------- callbacks
    def _on_tpdo1(self, i, data):
        if len(data) != TPDO1_FORMAT.size:
            self.malformed_frames += 1
            return
        sw, pos = TPDO1_FORMAT.unpack(bytes(data))
        with self._cond:
            self._sw[i], self._pos[i] = sw, pos
            self._got1[i] = True
            self._cond.notify_all()

    def _on_tpdo2(self, i, data):
        if len(data) != TPDO2_FORMAT.size:
            self.malformed_frames += 1
            return
        vel, err = TPDO2_FORMAT.unpack(bytes(data))
        with self._cond:
            self._vel[i], self._err[i] = vel, err
            self._got2[i] = True
            self._cond.notify_all()

    def _on_emcy(self, i, data):
        if len(data) != 8:
            self.malformed_frames += 1
            return
        code = int.from_bytes(bytes(data[:2]), "little")
        with self._cond:
            self.emcy_log.append((self._t, self.node_ids[i], code))
            if code != EMCY.NO_ERROR:
                self._pending_emcy.append((i, code))
            self._cond.notify_all()

    def _on_heartbeat(self, i, data):
        if len(data) != 1:
            self.malformed_frames += 1
            return
        self._hb_last[i] = self._t

    # ---------------------------------------------------------------- configuration
    def _sdo_write(self, node, index, sub, value):
        try:
            obj = node.sdo[index] if sub is None else node.sdo[index][sub]
            obj.raw = value
        except canopen.SdoCommunicationError as e:
            raise FeedbackTimeout(
                f"drive node {node.id} does not answer SDO (0x{index:04X}): check that it is "
                "powered and on this bus, and the bus_config") from e
        except canopen.SdoAbortedError as e:
            raise DriveFault(f"drive node {node.id} refused 0x{index:04X}: {e}",
                             node_id=node.id) from e

    def read_positions(self) -> np.ndarray:
        """Actual joint positions (6,) (rad) read by SDO (works before the drives start)."""
        q = np.zeros(6)
        for i, node in enumerate(self.nodes):
            try:
                q[i] = node.sdo[0x6064].raw / self.cpr
            except canopen.SdoCommunicationError as e:
                raise FeedbackTimeout(
                    f"drive node {node.id} does not answer SDO (0x6064): check that it is "
                    "powered and on this bus, and the bus_config") from e
            except canopen.SdoAbortedError as e:
                raise DriveFault(f"drive node {node.id} (joint {i + 1}) refused to read "
                                 f"0x6064 (position actual value): {e}",
                                 node_id=node.id) from e
        return q

    def configure(self) -> None:
        """Write mode, encoder, limits, cycle and heartbeat to every drive (SDO), NMT start."""
        r = self.robot
        for i, node in enumerate(self.nodes):
            self._sdo_write(node, 0x2000, None, self.cpr)
            self._sdo_write(node, 0x6060, None, 8)  # cyclic synchronous position
            self._sdo_write(node, 0x607D, 1, int(np.floor(r.q_min[i] * self.cpr)))
            self._sdo_write(node, 0x607D, 2, int(np.ceil(r.q_max[i] * self.cpr)))
            self._sdo_write(node, 0x607F, None, int(r.velocity_limits[i] * self.cpr))
            self._sdo_write(node, 0x60C5, None, int(r.acceleration_limits[i] * self.cpr))
            self._sdo_write(node, 0x6085, None, int(5 * r.acceleration_limits[i] * self.cpr))
            self._sdo_write(node, 0x1006, None, int(round(self.cycle_time * 1e6)))
            self._sdo_write(node, 0x1017, None, int(round(self.heartbeat_period * 1000)))
        self.network.nmt.send_command(0x01)  # NMT start, all nodes

    # ---------------------------------------------------------------- cycles
    @property
    def q_reported(self) -> np.ndarray:
        """Last reported joint positions (6,) (rad)."""
        return self._pos / self.cpr

    @property
    def states(self) -> list[DriveState]:
        """Last reported CiA 402 state of each drive."""
        return [state_from_statusword(int(s)) for s in self._sw]

    def cycle(self, q_cmd=None, controlword=None, *, wait=None, check=True,
              hook=True) -> np.ndarray:
        """One cycle: RPDO to every drive, SYNC, wait for TPDO1+TPDO2 of every drive.

        Parameters
        ----------
        q_cmd : array_like, shape (6,), optional
            Setpoints (rad); default the last setpoint (or the reported positions).
        controlword : int or array_like of int, optional
            Controlword(s); default the last ones.
        wait : float, optional
            Feedback timeout of this cycle (default ``feedback_timeout``).
        check : bool
            Raise on EMCY, faults and lost heartbeats.
        hook : bool
            Call ``on_cycle`` after the cycle (:meth:`stop` does not, so a failing hook
            cannot keep the arm from stopping).

        Returns
        -------
        ndarray, shape (6,)
            Reported positions (rad).
        """
        if self.network is None:
            raise RuntimeError("connect() the commander first")
        if q_cmd is not None:
            self._q_cmd = np.asarray(q_cmd, float)
        if self._q_cmd is None:
            self._q_cmd = self.q_reported.copy()
        if controlword is not None:
            self._cw = np.broadcast_to(np.asarray(controlword, int), (6,)).copy()
        counts = np.round(self._q_cmd * self.cpr).astype(np.int64)
        if self.realtime:
            now = time.monotonic()
            due = None if self._t0_wall is None else self._t0_wall + self._syncs * self.cycle_time
            if due is None or now - due > self.cycle_time:
                # First cycle, or the schedule fell behind by more than a cycle (an idle gap
                # between moves, a stall): restart it now rather than send the missed
                # cycles back to back.
                self._t0_wall = now - self._syncs * self.cycle_time
                due = now
            if due > now:
                time.sleep(due - now)
        for i in range(6):
            self.network.send_message(self._rpdo_cob[i],
                                      RPDO1_FORMAT.pack(int(self._cw[i]), int(counts[i])))
        with self._cond:
            self._syncs += 1
            self._t = self._syncs * self.cycle_time
            # Only TPDOs received after this SYNC answer it: one out of cycle (an EMCY
            # reaction, a drive's watchdog) must not pass for this cycle's feedback.
            self._got1[:] = False
            self._got2[:] = False
            self.network.send_message(0x080, b"")
            deadline = time.monotonic() + (self.feedback_timeout if wait is None else wait)
            while not (self._got1.all() and self._got2.all()):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    missing = [self.node_ids[i] for i in range(6)
                               if not (self._got1[i] and self._got2[i])]
                    self._record()
                    raise FeedbackTimeout(
                        f"no feedback (TPDO) from drive node(s) {missing} within "
                        f"{self.feedback_timeout if wait is None else wait:.2f} s of SYNC")
                self._cond.wait(remaining)
            emcy, self._pending_emcy = self._pending_emcy, []
        self._record()
        if check:
            self._check(emcy)
        if hook and self.on_cycle is not None:
            self.on_cycle(self, self._syncs)
        return self.q_reported

    def _record(self):
        r = self.record
        r.t.append(self._t)
        r.q_commanded.append(self._q_cmd.copy())
        r.q_reported.append(self._pos / self.cpr)
        r.qd_reported.append(self._vel / self.cpr)
        r.statusword.append(self._sw.copy())
        r.error_code.append(self._err.copy())

    def _check(self, emcy, require_enabled=False):
        for i, code in emcy:
            cls = EmergencyStop if code == EMCY.EMERGENCY_STOP else DriveFault
            name = EMCY(code).name if code in EMCY._value2member_map_ else "unknown"
            raise cls(f"EMCY 0x{code:04X} ({name}) from drive node {self.node_ids[i]} "
                      f"(joint {i + 1}) at t = {self._t:.3f} s",
                      node_id=self.node_ids[i], code=code)
        for i, s in enumerate(self.states):
            if s in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
                raise DriveFault(f"drive node {self.node_ids[i]} (joint {i + 1}) is in {s.name} "
                                 f"(error code 0x{int(self._err[i]):04X})",
                                 node_id=self.node_ids[i], code=int(self._err[i]))
            if require_enabled and s != DriveState.OPERATION_ENABLED:
                raise DriveFault(f"drive node {self.node_ids[i]} (joint {i + 1}) left operation "
                                 f"enabled ({s.name})", node_id=self.node_ids[i])
        age = self._t - self._hb_last
        lost = np.flatnonzero(age > self.heartbeat_timeout)
        if lost.size:
            i = int(lost[0])
            raise HeartbeatLost(f"heartbeat of drive node {self.node_ids[i]} (joint {i + 1}) "
                                f"lost: none for {age[i]:.3f} s (> {self.heartbeat_timeout} s)")

    # ---------------------------------------------------------------- state machine
    def enable(self, max_cycles: int = 20) -> None:
        """Bring every drive to operation enabled, setpoints held at the actual positions."""
        self._hb_last[:] = self._t
        q = self.cycle(self.read_positions(), CW_DISABLE_VOLTAGE, check=False)
        faulted = self._faulted()
        if faulted:
            raise DriveFault(f"drive(s) in FAULT: {self._faults_text(faulted)}; clear the "
                             "cause and call reset_faults()", node_id=self.node_ids[faulted[0]],
                             code=int(self._err[faulted[0]]))
        steps = [(CW_SHUTDOWN, DriveState.READY_TO_SWITCH_ON),
                 (CW_SWITCH_ON, DriveState.SWITCHED_ON),
                 (CW_ENABLE_OPERATION, DriveState.OPERATION_ENABLED)]
        for cw, want in steps:
            for _ in range(max_cycles):
                q = self.cycle(q, cw)
                if all(s == want for s in self.states):
                    break
            else:
                bad = [self.node_ids[i] for i, s in enumerate(self.states) if s != want]
                raise DriveFault(f"drive node(s) {bad} did not reach {want.name}",
                                 node_id=bad[0])
        self._q_cmd = self.q_reported.copy()

    def _faulted(self) -> list[int]:
        """Indices of the drives whose last statusword says FAULT or FAULT_REACTION_ACTIVE."""
        return [i for i, s in enumerate(self.states)
                if s in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)]

    def _faults_text(self, faulted) -> str:
        def name(code: int) -> str:
            return EMCY(code).name if code in EMCY._value2member_map_ else "unknown"

        return ", ".join(f"node {self.node_ids[i]} (joint {i + 1}, error code "
                         f"0x{int(self._err[i]):04X} {name(int(self._err[i]))})"
                         for i in faulted)

    def reset_faults(self) -> None:
        """Send a fault-reset edge to every drive."""
        self.cycle(None, CW_DISABLE_VOLTAGE, check=False)
        self.cycle(None, CW_FAULT_RESET, check=False)
        self.cycle(None, CW_DISABLE_VOLTAGE, check=False)

    def clear_link_faults(self, max_cycles: int = 20) -> list[tuple[int, int]]:
        """Report the drives found in FAULT at the start of a job; clear those whose cause is
        gone.

        A fault of :data:`LINK_FAULTS` (SYNC, setpoints or heartbeat of the master stopped:
        a previous client went away) has lost its cause once this commander cycles: the
        drives are cycled (disable voltage, setpoints at their positions) until none is in
        its fault reaction any more, then the CiA 402 fault-reset sequence is sent
        (:meth:`reset_faults`: disable voltage, the rising edge of bit 7, disable voltage)
        and every drive must report *switch on disabled*. Any other fault is the operator's
        to clear: nothing is reset and nothing moves.

        Returns
        -------
        list of (int, int)
            ``(node id, EMCY code)`` of each fault found and cleared (empty: none).

        Raises
        ------
        DriveFault
            A fault not in :data:`LINK_FAULTS` (the message names every faulted drive and
            its code), or a drive still in FAULT after the reset (its cause is not gone).
        """
        q = self.cycle(self.read_positions(), CW_DISABLE_VOLTAGE, check=False)
        for _ in range(max_cycles):
            if DriveState.FAULT_REACTION_ACTIVE not in self.states:
                break
            self.cycle(q, CW_DISABLE_VOLTAGE, check=False)
        faulted = self._faulted()
        if not faulted:
            return []
        found = [(self.node_ids[i], int(self._err[i])) for i in faulted]
        other = [i for i in faulted if int(self._err[i]) not in LINK_FAULTS]
        if other or DriveState.FAULT_REACTION_ACTIVE in self.states:
            raise DriveFault(f"drive(s) in FAULT at the start of the job: "
                             f"{self._faults_text(faulted)}; only a lost link (EMCY 0x8700, "
                             "0x8250, 0x8130) is cleared here: remove the cause (e-stop, "
                             "limit, drive error) and reset the drives; nothing was moved",
                             node_id=self.node_ids[(other or faulted)[0]],
                             code=int(self._err[(other or faulted)[0]]))
        self.reset_faults()
        still = self._faulted()
        if still or any(s != DriveState.SWITCH_ON_DISABLED for s in self.states):
            bad = still or [i for i, s in enumerate(self.states)
                            if s != DriveState.SWITCH_ON_DISABLED]
            raise DriveFault(f"drive(s) not switch-on-disabled after the fault reset: "
                             f"{self._faults_text(bad)} (state {self.states[bad[0]].name}); "
                             "the cause is not gone; nothing was moved",
                             node_id=self.node_ids[bad[0]], code=int(self._err[bad[0]]))
        return found

    def park(self) -> None:
        """End of a job: bring the arm to rest and leave every drive *switch on disabled*,
        its brake holding the joint (CiA 402: quick stop, then disable voltage at rest).

        Drives left enabled would fault on their SYNC watchdog once the master goes away;
        disabled ones are not watched, so the next job finds the arm as this one left it.
        Never raises an ``Exception`` (see :meth:`stop`). Unless a fresh cycle reports every
        drive at rest, they are left in their quick stop rather than disabled at speed.
        """
        self.stop()
        if self.network is None:
            return
        try:
            # Disabled only on fresh feedback of rest (a FeedbackTimeout ends it here).
            self.cycle(self.q_reported, CW_QUICK_STOP, wait=0.05, check=False, hook=False)
            if np.any(self._vel != 0) or DriveState.OPERATION_ENABLED in self.states:
                return
            for _ in range(3):
                self.cycle(self.q_reported, CW_DISABLE_VOLTAGE, wait=0.05, check=False,
                           hook=False)
                if all(s in (DriveState.SWITCH_ON_DISABLED, DriveState.FAULT)
                       for s in self.states):
                    break
        except Exception:  # never raises: parking must not mask the original error
            pass

    def stop(self, max_cycles: int = 100) -> None:
        """Quick stop every drive and keep cycling until the arm is at rest.

        Never raises an ``Exception`` (bus, log or feedback errors end the attempt), so it
        is safe in an error handler.

        Gives up after two cycles without feedback (the drives ramp down on their own
        clock, the simulated ones on their SYNC watchdog).
        """
        if self.network is None:
            return
        misses = 0
        for _ in range(max_cycles):
            try:
                self.cycle(self.q_reported, CW_QUICK_STOP, wait=0.05, check=False,
                           hook=False)
            except FeedbackTimeout:
                misses += 1
                if misses >= 2:
                    break
                continue
            except Exception:  # never raises: a stop must not mask the original error
                break
            if np.all(self._vel == 0) and all(
                    s != DriveState.OPERATION_ENABLED for s in self.states):
                break

class _Audit(can.Listener):
    """Counts frames the commander does not know (never acted on)."""

    def __init__(self, commander: DriveBus):
        self.c = commander

    def on_message_received(self, msg):
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id \
                or msg.arbitration_id not in self.c._known:
            self.c.unknown_frames += 1

    def stop(self):
        pass
