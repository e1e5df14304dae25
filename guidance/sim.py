"""A simulated Puma560: six CiA 402 drives (CANopen nodes 1–6) on a python-can bus.

Clock
-----
The simulation is stepped by SYNC: every valid SYNC frame advances the simulated clock by
one cycle (``cycle_time``, also object 0x1006), after which every drive applies the
setpoint it received in RPDO1 since the previous SYNC and publishes TPDO1 and TPDO2. Nothing
sleeps: the commander decides the pace (real time on hardware, as fast as the bus turns
around in tests — a 2 s move of 200 cycles takes a fraction of a second of wall time).
Heartbeats (0x1017) are produced on the simulated clock too. A wall-clock watchdog faults
the enabled drives (EMCY 0x8700, quick stop and hold) when SYNC stops for
``sync_timeout`` seconds.

Faults
------
A setpoint beyond the software position limit (0x607D) or the mechanical limit, or needing
more than the maximum velocity (0x607F) or acceleration (0x60C5), faults the drive: EMCY,
fault reaction = quick-stop ramp (0x6085) clamped to the limits, then FAULT (brake held).
The setpoint watchdog faults a drive that sees ``0x2001`` SYNCs without a new setpoint.
Malformed frames (wrong length) and unknown COB-IDs are counted and never acted on.
"""

from __future__ import annotations

import struct
import threading
import time
import uuid
from collections import deque

import can
import canopen
import numpy as np

from guidance.bus import open_bus
from guidance.cia402 import (
    DEFAULT_EDS,
    EMCY,
    RPDO1_FORMAT,
    TPDO1_FORMAT,
    TPDO2_FORMAT,
    DriveState,
)

__all__ = ["HISTORY_LIMIT", "SimulatedDrive", "SimulatedPuma560", "SimHistory"]

_ACTIVE = (DriveState.OPERATION_ENABLED,)
_NMT_OPERATIONAL = 5


class SimulatedDrive:
    """One CiA 402 servo drive in cyclic synchronous position mode.

    Parameters
    ----------
    node_id : int
        CANopen node id (1–127).
    q0 : float
        Initial joint position (rad).
    hard_min, hard_max : float
        Mechanical limits of the joint (rad): the joint never passes them.
    v_max, a_max : float
        Factory velocity (rad/s) and acceleration (rad/s²) limits (0x607F, 0x60C5).
    eds : str or Path
        Object dictionary.
    counts_per_rad : int
        Encoder resolution (0x2000).
    tolerance : float
        Relative slack on the velocity and acceleration checks.

    Attributes
    ----------
    state : DriveState
    position, velocity : float
        Joint position (rad) and velocity (rad/s).
    error_code : int
        Last EMCY code (0 when none).
    malformed_frames : int
        Frames addressed to this drive with a wrong length (ignored).
    mute, mute_heartbeat : bool
        Test switches: stop publishing TPDOs / heartbeats.
    """

    def __init__(self, node_id, q0, hard_min, hard_max, v_max, a_max, eds=DEFAULT_EDS,
                 counts_per_rad=1_000_000, tolerance=0.05):
        self.id = int(node_id)
        od = canopen.import_od(str(eds), self.id)
        self.node = canopen.LocalNode(self.id, od)
        # Heartbeats run on the simulated clock, not on canopen's wall-clock timer.
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self.node.add_write_callback(self._on_write)
        self.hard_min, self.hard_max = float(hard_min), float(hard_max)
        self.cpr = int(counts_per_rad)
        self.soft_min, self.soft_max = self.hard_min, self.hard_max
        self.v_max, self.a_max = float(v_max), float(a_max)
        self.qs_decel = 5.0 * float(a_max)
        self.watchdog_cycles = 3
        self.heartbeat_ms = 100
        self.tolerance = float(tolerance)
        self.position = float(q0)
        self.velocity = 0.0
        self.state = DriveState.SWITCH_ON_DISABLED
        self.error_code = 0
        self.malformed_frames = 0
        self.mute = False
        self.mute_heartbeat = False
        self.faults: list[tuple[float, int]] = []
        self._pending: tuple[int, int] | None = None
        self._last_cw = 0
        self._missed = 0
        self._last_hb = -np.inf
        self._lock = threading.Lock()
        self.network = None
        # Factory settings written into the dictionary (readable by SDO).
        self._store(0x607D, 1, struct.pack("<i", int(np.floor(self.hard_min * self.cpr))))
        self._store(0x607D, 2, struct.pack("<i", int(np.ceil(self.hard_max * self.cpr))))
        self._store(0x607F, 0, struct.pack("<I", int(self.v_max * self.cpr)))
        self._store(0x60C5, 0, struct.pack("<I", int(self.a_max * self.cpr)))
        self._store(0x6085, 0, struct.pack("<I", int(self.qs_decel * self.cpr)))
        self._publish_od()

    # ---------------------------------------------------------------- dictionary
    def _store(self, index, sub, data):
        self.node.data_store.setdefault(index, {})[sub] = bytes(data)

    def _on_write(self, index, subindex, od, data, **kwargs):
        """SDO writes from the master: keep the drive's parameters in step."""
        with self._lock:
            if index == 0x2000:
                (cpr,) = struct.unpack("<I", data)
                if cpr == 0:
                    raise canopen.SdoAbortedError(0x06090030)  # value range exceeded
                self.cpr = cpr
            elif index == 0x607D:
                (v,) = struct.unpack("<i", data)
                if subindex == 1:
                    self.soft_min = v / self.cpr
                elif subindex == 2:
                    self.soft_max = v / self.cpr
            elif index == 0x607F:
                self.v_max = struct.unpack("<I", data)[0] / self.cpr
            elif index == 0x60C5:
                self.a_max = struct.unpack("<I", data)[0] / self.cpr
            elif index == 0x6085:
                self.qs_decel = struct.unpack("<I", data)[0] / self.cpr
            elif index == 0x2001:
                self.watchdog_cycles = struct.unpack("<H", data)[0]
            elif index == 0x1017:
                self.heartbeat_ms = struct.unpack("<H", data)[0]
            elif index == 0x6060 and struct.unpack("<b", data)[0] != 8:
                raise canopen.SdoAbortedError(0x06090030)  # only CSP (8) is supported

    def _publish_od(self):
        self._store(0x6041, 0, struct.pack("<H", self.statusword))
        self._store(0x6064, 0, struct.pack("<i", self.position_counts))
        self._store(0x606C, 0, struct.pack("<i", int(round(self.velocity * self.cpr))))
        self._store(0x603F, 0, struct.pack("<H", self.error_code))
        self._store(0x1001, 0, struct.pack("<B", 1 if self.error_code else 0))
        self._store(0x2002, 0, struct.pack("<I", self.malformed_frames))

    @property
    def position_counts(self) -> int:
        return int(round(self.position * self.cpr))

    @property
    def statusword(self) -> int:
        sw = int(self.state.value) | 0x0200  # bit 9: remote
        if self.state == DriveState.OPERATION_ENABLED:
            sw |= 0x1000  # bit 12: drive follows the command value
        if self.state in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE):
            sw |= 0x0010  # voltage enabled
        if self.velocity == 0.0:
            sw |= 0x0400  # bit 10: target reached / at rest
        return sw

    # ---------------------------------------------------------------- bus
    def attach(self, network: canopen.Network) -> None:
        """Add the node to ``network`` and subscribe its RPDO, SDO and NMT services."""
        self.network = network
        network.add_node(self.node)
        self.node.tpdo.read(from_od=True)
        self.node.rpdo.read(from_od=True)
        self.rpdo_cob = self.node.rpdo[1].cob_id
        self.tpdo1_cob = self.node.tpdo[1].cob_id
        self.tpdo2_cob = self.node.tpdo[2].cob_id
        self.rpdo_length = sum(v.length for v in self.node.rpdo[1].map) // 8
        # Replace canopen's RPDO and SDO subscriptions by length-checked ones.
        network.unsubscribe(self.rpdo_cob)
        network.subscribe(self.rpdo_cob, self._on_rpdo)
        network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        network.subscribe(self.node.sdo.rx_cobid, self._on_sdo)
        network.unsubscribe(0, self.node.nmt.on_command)
        network.subscribe(0, self._on_nmt)
        self.node.nmt._state = 127  # pre-operational (no wall-clock heartbeat timer)

    def boot(self) -> None:
        """Send the boot-up message."""
        self.network.send_message(0x700 + self.id, bytes([0]))

    def _on_nmt(self, can_id, data, timestamp):
        if len(data) != 2:
            self.malformed_frames += 1
            return
        self.node.nmt.on_command(can_id, data, timestamp)

    def _on_sdo(self, can_id, data, timestamp):
        if len(data) != 8:
            self.malformed_frames += 1
            return
        self.node.sdo.on_request(can_id, data, timestamp)

    def _on_rpdo(self, can_id, data, timestamp):
        if len(data) != self.rpdo_length:
            self.malformed_frames += 1
            return
        if self.node.nmt._state != _NMT_OPERATIONAL:
            return  # PDOs are only processed in NMT operational
        with self._lock:
            self._pending = RPDO1_FORMAT.unpack(bytes(data))

    # ---------------------------------------------------------------- dynamics
    def fault(self, code: int, t: float) -> None:
        """Enter fault reaction (quick-stop ramp, then FAULT) and send an EMCY."""
        if self.state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            return
        self.state = DriveState.FAULT_REACTION_ACTIVE
        self.error_code = int(code)
        self.faults.append((t, int(code)))
        if self.network is not None:
            self.node.emcy.send(int(code), 0x01)

    def _controlword(self, cw: int) -> None:
        s, prev = self.state, self._last_cw
        self._last_cw = cw
        if s == DriveState.FAULT:
            if cw & 0x80 and not prev & 0x80:  # rising edge: fault reset
                self.state = DriveState.SWITCH_ON_DISABLED
                self.error_code = 0
                if self.network is not None:
                    self.node.emcy.reset()
            return
        if s == DriveState.FAULT_REACTION_ACTIVE:
            return
        if not cw & 0x02:  # disable voltage
            self.state = DriveState.SWITCH_ON_DISABLED
        elif not cw & 0x04:  # quick stop
            if s == DriveState.OPERATION_ENABLED:
                self.state = DriveState.QUICK_STOP_ACTIVE
            elif s in (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON):
                self.state = DriveState.SWITCH_ON_DISABLED
        elif s == DriveState.QUICK_STOP_ACTIVE:
            return  # leave quick stop only by disable voltage
        elif cw & 0x0F == 0x06:  # shutdown
            if s in (DriveState.SWITCH_ON_DISABLED, DriveState.SWITCHED_ON,
                     DriveState.OPERATION_ENABLED):
                self.state = DriveState.READY_TO_SWITCH_ON
        elif cw & 0x0F == 0x07:  # switch on / disable operation
            if s in (DriveState.READY_TO_SWITCH_ON, DriveState.OPERATION_ENABLED):
                self.state = DriveState.SWITCHED_ON
        elif cw & 0x0F == 0x0F:  # enable operation
            if s == DriveState.SWITCHED_ON:
                self.state = DriveState.OPERATION_ENABLED
                self._missed = 0

    def _ramp(self, dt: float) -> None:
        """One cycle of the quick-stop ramp, clamped to the mechanical limits."""
        dv = self.qs_decel * dt
        if abs(self.velocity) <= dv:
            self.velocity = 0.0
        else:
            self.velocity -= np.sign(self.velocity) * dv
            self.position += self.velocity * dt
        lo, hi = max(self.hard_min, self.soft_min), min(self.hard_max, self.soft_max)
        if self.position <= lo or self.position >= hi:
            self.position = min(max(self.position, lo), hi)
            self.velocity = 0.0
        if self.velocity == 0.0 and self.state == DriveState.FAULT_REACTION_ACTIVE:
            self.state = DriveState.FAULT

    def step(self, dt: float, t: float) -> None:
        """Advance one cycle: state machine, setpoint checks, motion."""
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            self._controlword(pending[0])
        if self.state == DriveState.OPERATION_ENABLED:
            if pending is None:
                self._missed += 1
                if self._missed >= max(self.watchdog_cycles, 1):
                    self.fault(EMCY.RPDO_TIMEOUT, t)
            else:
                self._missed = 0
                target = pending[1] / self.cpr
                lo, hi = max(self.hard_min, self.soft_min), min(self.hard_max, self.soft_max)
                v = (target - self.position) / dt
                a = (v - self.velocity) / dt
                slack = 1.0 + self.tolerance
                if not lo - 1.0 / self.cpr <= target <= hi + 1.0 / self.cpr:
                    self.fault(EMCY.POSITION_LIMIT, t)
                elif abs(v) > self.v_max * slack + 2.0 / (self.cpr * dt):
                    self.fault(EMCY.VELOCITY_LIMIT, t)
                elif abs(a) > self.a_max * slack + 4.0 / (self.cpr * dt * dt):
                    self.fault(EMCY.ACCELERATION_LIMIT, t)
                else:
                    self.position = min(max(target, self.hard_min), self.hard_max)
                    self.velocity = v
        if self.state in (DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE):
            self._ramp(dt)
        elif self.state != DriveState.OPERATION_ENABLED:
            self.velocity = 0.0  # brake

    def publish(self, t: float) -> None:
        """Transmit TPDO1 and TPDO2 (explicitly, as LocalNode does not) and the heartbeat."""
        self._publish_od()
        if self.node.nmt._state == _NMT_OPERATIONAL and not self.mute:
            net = self.network
            net.send_message(self.tpdo1_cob, TPDO1_FORMAT.pack(self.statusword,
                                                               self.position_counts))
            vel = int(np.clip(round(self.velocity * self.cpr), -(2**31), 2**31 - 1))
            net.send_message(self.tpdo2_cob, TPDO2_FORMAT.pack(vel, self.error_code))
        if (self.heartbeat_ms > 0 and not self.mute_heartbeat
                and t - self._last_hb >= self.heartbeat_ms / 1000.0 - 1e-9):
            self._last_hb = t
            self.network.send_message(0x700 + self.id, bytes([self.node.nmt._state]))


#: Rows of :class:`SimHistory` a simulator keeps by default (100 s at 10 ms a cycle): a
#: server runs job after job, and its history must not grow with them.
HISTORY_LIMIT = 10_000


class SimHistory:
    """What the simulated arm did, one row per SYNC cycle: the last ``limit`` rows.

    Attributes
    ----------
    t, q, qd, states : collections.deque
        Simulated time (s), joints (rad), velocities (rad/s), CiA 402 states, oldest first.
    """

    def __init__(self, limit: int = HISTORY_LIMIT):
        if limit < 1:
            raise ValueError(f"history limit must be at least 1 row, got {limit}")
        self.t: deque = deque(maxlen=limit)
        self.q: deque = deque(maxlen=limit)
        self.qd: deque = deque(maxlen=limit)
        self.states: deque = deque(maxlen=limit)

    def arrays(self):
        """(t (K,), q (K, 6), qd (K, 6), states (K, 6) int) as arrays."""
        return (np.asarray(self.t), np.asarray(self.q).reshape(-1, 6),
                np.asarray(self.qd).reshape(-1, 6), np.asarray(self.states, int).reshape(-1, 6))


class _FrameAudit(can.Listener):
    """Counts frames the simulated drives do not know or that are malformed."""

    def __init__(self, sim: SimulatedPuma560):
        self.sim = sim

    def on_message_received(self, msg: can.Message) -> None:
        cid, n = msg.arbitration_id, len(msg.data)
        s = self.sim
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            s.unknown_frames += 1
        elif cid == 0x080:
            if n > 1:
                s.malformed_frames += 1
        elif cid == 0x000 or cid in s._rpdo_ids or cid in s._sdo_ids:
            pass  # length-checked by the drives
        else:
            s.unknown_frames += 1

    def stop(self) -> None:  # pragma: no cover - nothing to release
        pass


def _ramping(d: SimulatedDrive) -> bool:
    return d.state == DriveState.FAULT_REACTION_ACTIVE or (
        d.state == DriveState.QUICK_STOP_ACTIVE and d.velocity != 0.0)


class SimulatedPuma560:
    """Six simulated CiA 402 drives, one per Puma560 joint, on one python-can bus.

    Parameters
    ----------
    robot : Puma560, optional
        Gives the joint limits (mechanical limits of the sim) and velocity/acceleration
        limits (factory settings of the drives).
    bus_config : dict, optional
        ``can.Bus`` keyword arguments; default a fresh in-process virtual channel (see
        :attr:`bus_config` to connect the commander to it).
    q0 : array_like, shape (6,), optional
        Initial joints (default ``robot.qn``).
    cycle_time : float
        Seconds of simulated time per SYNC.
    sync_timeout : float
        Wall-clock seconds without SYNC after which enabled drives fault (EMCY 0x8700).
    node_ids : sequence of int
        Node id of each joint.
    history_limit : int
        Rows of :attr:`history` kept (the latest; :meth:`max_limit_excursion` covers all).

    Notes
    -----
    Use as a context manager, or call :meth:`start` and :meth:`close`.
    """

    def __init__(self, robot=None, bus_config=None, q0=None, cycle_time=0.01,
                 sync_timeout=1.0, node_ids=(1, 2, 3, 4, 5, 6), eds=DEFAULT_EDS,
                 counts_per_rad=1_000_000, history_limit: int = HISTORY_LIMIT):
        if robot is None:
            from guidance.robot import Puma560

            robot = Puma560()
        self.robot = robot
        self.bus_config = dict(bus_config) if bus_config is not None else {
            "interface": "virtual", "channel": f"puma560-{uuid.uuid4().hex[:8]}"}
        q0 = robot.qn if q0 is None else np.asarray(q0, dtype=float)
        if q0.shape != (6,) or not np.all(np.isfinite(q0)):
            raise ValueError("q0 must be 6 finite joint angles (rad)")
        if not robot.within_limits(q0):
            raise ValueError("q0 is outside the joint limits; start the sim inside them")
        if cycle_time <= 0:
            raise ValueError("cycle_time must be positive (s)")
        self.cycle_time = float(cycle_time)
        self.sync_timeout = float(sync_timeout)
        self.drives = [
            SimulatedDrive(nid, q0[i], robot.q_min[i], robot.q_max[i],
                           robot.velocity_limits[i], robot.acceleration_limits[i], eds,
                           counts_per_rad)
            for i, nid in enumerate(node_ids)
        ]
        self._rpdo_ids = {0x200 + d.id for d in self.drives}
        self._sdo_ids = {0x600 + d.id for d in self.drives}
        self.time = 0.0
        self.cycles = 0
        self.malformed_frames = 0
        self.unknown_frames = 0
        self.history = SimHistory(history_limit)
        self._lo = np.array([d.hard_min for d in self.drives])
        self._hi = np.array([d.hard_max for d in self.drives])
        self._excursion = 0.0  # largest beyond a mechanical limit, whole run (rad)
        self.network: canopen.Network | None = None
        self._last_sync_wall = time.monotonic()
        self._stop = threading.Event()
        self._watchdog: threading.Thread | None = None
        self._lock = threading.Lock()
        self._record()

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> SimulatedPuma560:
        """Connect to the bus, boot the drives and start the SYNC watchdog."""
        net = canopen.Network()
        net.NOTIFIER_CYCLE = 0.05  # quick shutdown of the receive thread
        net.listeners.append(_FrameAudit(self))
        for d in self.drives:
            d.attach(net)
        net.subscribe(0x080, self._on_sync)
        net.bus = open_bus(self.bus_config)  # a bad bus_config: one named BusError
        net.connect()
        self.network = net
        for d in self.drives:
            d.boot()
        self._last_sync_wall = time.monotonic()
        self._watchdog = threading.Thread(target=self._watch, name="puma560-sim-watchdog",
                                          daemon=True)
        self._watchdog.start()
        return self

    def close(self) -> None:
        """Stop the watchdog and disconnect."""
        self._stop.set()
        if self._watchdog is not None:
            self._watchdog.join(1.0)
        if self.network is not None:
            self.network.disconnect()
            self.network = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    # ---------------------------------------------------------------- stepping
    def _on_sync(self, can_id, data, timestamp):
        if len(data) > 1:
            return  # malformed SYNC: counted by the audit, never acted on
        self._last_sync_wall = time.monotonic()
        self.step()

    def step(self) -> None:
        """Advance the arm by one cycle and publish the actual values."""
        with self._lock:
            self.time += self.cycle_time
            self.cycles += 1
            for d in self.drives:
                d.step(self.cycle_time, self.time)
            self._record()
            for d in self.drives:
                d.publish(self.time)

    def _record(self):
        h = self.history
        q = [d.position for d in self.drives]
        self._excursion = max(self._excursion, float(np.max(self._lo - q)),
                              float(np.max(q - self._hi)))
        h.t.append(self.time)
        h.q.append(q)
        h.qd.append([d.velocity for d in self.drives])
        h.states.append([int(d.state) for d in self.drives])

    def _watch(self):
        while not self._stop.wait(min(0.05, self.sync_timeout / 4)):
            if time.monotonic() - self._last_sync_wall < self.sync_timeout:
                continue
            with self._lock:
                enabled = [d for d in self.drives if d.state in _ACTIVE]
                for d in enabled:
                    d.fault(EMCY.SYNC_LOST, self.time)
                self._ramp_to_rest(bool(enabled))

    def _ramp_to_rest(self, changed: bool) -> None:
        """Run the stop ramps to rest now (no SYNC means no clock), publish if anything
        changed. Called with ``_lock`` held."""
        for _ in range(100_000):
            moving = [d for d in self.drives if _ramping(d)]
            if not moving:
                break
            changed = True
            self.time += self.cycle_time
            for d in moving:
                d._ramp(self.cycle_time)
            self._record()
        if changed and self.network is not None:
            for d in self.drives:
                d.publish(self.time)

    def halt(self) -> bool:
        """The drives' reaction to the loss of their master (CiA 402 abort connection
        option code 3, quick stop), e.g. a client of the simulator server gone mid-move:
        every enabled drive enters quick stop and ramps to rest now, without a fault.

        Returns
        -------
        bool
            Whether any drive was enabled.
        """
        with self._lock:
            enabled = [d for d in self.drives if d.state in _ACTIVE]
            for d in enabled:
                d.state = DriveState.QUICK_STOP_ACTIVE
            self._ramp_to_rest(bool(enabled))
        return bool(enabled)

    # ---------------------------------------------------------------- test hooks
    @property
    def q(self) -> np.ndarray:
        """Actual joint positions (6,) (rad)."""
        return np.array([d.position for d in self.drives])

    def _require_started(self, what: str) -> None:
        if self.network is None:
            raise RuntimeError(f"{what} needs the simulator on the bus: call start() (or use "
                               "it as a context manager) first")

    def estop(self) -> None:
        """Open the emergency-stop chain: every drive faults (EMCY 0xFF10) and stops."""
        self._require_started("estop()")
        with self._lock:
            for d in self.drives:
                d.fault(EMCY.EMERGENCY_STOP, self.time)
            for d in self.drives:
                d.publish(self.time)

    def inject_fault(self, joint: int, code: int = EMCY.INJECTED) -> None:
        """Fault drive ``joint`` (0-based) with EMCY ``code``."""
        self._require_started("inject_fault()")
        if not 0 <= joint < len(self.drives):
            raise ValueError(f"joint must be 0..{len(self.drives) - 1} (0-based), got {joint}")
        with self._lock:
            self.drives[joint].fault(code, self.time)
            self.drives[joint].publish(self.time)

    def max_limit_excursion(self) -> float:
        """Largest distance (rad) any joint went beyond its mechanical limit (0 if never),
        over the whole run (not only the rows :attr:`history` keeps)."""
        return max(self._excursion, 0.0)
