"""A parallel gripper on CAN: lgdkit's minimal protocol, a python-can driver and a simulated device.

Protocol (CAN 2.0A, 11-bit identifiers, little-endian fields, node id ``N`` = 1..15, CANopen-like ids)
------------------------------------------------------------------------------------------------------
``COMMAND`` host -> gripper, id ``0x200 + N``, 8 bytes:

    byte 0     opcode: 0x01 MOVE, 0x02 STOP (hold where it is), 0x03 RESET (clear faults)
    byte 1     sequence number 0..255, echoed by the status frame that acknowledges it
    bytes 2-3  target width, uint16, 0.01 mm   (MOVE; 0 = closed, 8500 = 85 mm)
    bytes 4-5  speed,        uint16, 0.1 mm/s  (MOVE)
    bytes 6-7  grip force,   uint16, 0.1 N     (MOVE; the force it stops at on an object)

``STATUS`` gripper -> host, id ``0x180 + N``, 8 bytes, every 20 ms and at once after each command:

    byte 0     state: 0 IDLE, 1 MOVING, 2 REACHED (at the target width), 3 HOLDING (stopped on an object
               at the commanded force), 4 FAULT
    byte 1     sequence number of the last command processed
    bytes 2-3  width, uint16, 0.01 mm
    bytes 4-5  measured grip force, uint16, 0.1 N
    byte 6     fault bits: 0x01 overcurrent, 0x02 overtemperature, 0x04 encoder, 0x08 command out of
               range, 0x10 undervoltage, 0x20 not calibrated
    byte 7     reserved, 0

``HEARTBEAT`` gripper -> host, id ``0x700 + N``, 1 byte ``0x05`` (operational), every 100 ms.

Host rules (``CanGripper``), the same in docs/robot.md:

- a command must be acknowledged (a status echoing its sequence number) within ``ack_timeout_s`` or
  ``GripperTimeoutError``;
- a status is used only while it is fresh: one older than ``status_timeout_s`` means the device stopped
  answering, and ``status()``, ``width()`` and a move raise ``GripperTimeoutError`` instead of returning it;
- while connected, a heartbeat older than ``heartbeat_timeout_s`` raises ``HeartbeatLostError`` on the next
  call;
- any fault bit (or the FAULT state) raises ``GripperFaultError`` naming the faults, from ``status()``,
  ``width()``, a move and ``reset()`` alike (``reset()`` sends RESET to clear them);
- once a MOVE is sent, any failure before it completes (lost heartbeat, a fault, a stale status, no
  acknowledgement, the settle timeout, Ctrl-C) sends STOP before the error propagates, so the fingers do
  not keep closing;
- a move completes when the state is REACHED or HOLDING; the driver never sends a width outside the stroke
  or a force above the profile's maximum (``SafetyError`` first, in ``GripperBackend``).

Any python-can interface works (``[can]`` in the robot profile: interface, channel, bitrate, fd, data_bitrate,
and ``[can.bus_options]`` for anything else the interface takes). Tests and the
simulation use the ``virtual`` interface with ``SimulatedCanGripper``, a device that answers on the bus and
drives a plant: the kinematic model of ``gripper_model.py`` or, in the sim, the simulated fingers.
"""

from __future__ import annotations

import logging
import struct
import threading
import time

from lgdkit.backends.base import GripperBackend, GripperStatus
from lgdkit.backends.config import RobotProfile
from lgdkit.backends.gripper_model import KinematicGripperModel, status_from_model
from lgdkit.errors import BackendError, GripperFaultError, GripperTimeoutError, HeartbeatLostError

log = logging.getLogger(__name__)

COMMAND_BASE, STATUS_BASE, HEARTBEAT_BASE = 0x200, 0x180, 0x700
OP_MOVE, OP_STOP, OP_RESET = 0x01, 0x02, 0x03
STATES = {0: "idle", 1: "moving", 2: "reached", 3: "holding", 4: "fault"}
STATE_CODES = {v: k for k, v in STATES.items()}
FAULT_BITS = {0x01: "overcurrent", 0x02: "overtemperature", 0x04: "encoder", 0x08: "command out of range",
              0x10: "undervoltage", 0x20: "not calibrated"}
HEARTBEAT_OPERATIONAL = 0x05
WIDTH_UNIT_M, SPEED_UNIT_M_S, FORCE_UNIT_N = 1e-5, 1e-4, 0.1


def fault_names(bits: int) -> tuple[str, ...]:
    return tuple(name for bit, name in FAULT_BITS.items() if bits & bit)


def _u16(value: float, unit: float) -> int:
    return int(min(max(round(value / unit), 0), 0xFFFF))


def encode_command(opcode: int, seq: int, width_m: float = 0.0, speed_m_s: float = 0.0, force_n: float = 0.0) -> bytes:
    return struct.pack("<BBHHH", opcode, seq & 0xFF, _u16(width_m, WIDTH_UNIT_M), _u16(speed_m_s, SPEED_UNIT_M_S),
                       _u16(force_n, FORCE_UNIT_N))


def decode_command(data: bytes) -> tuple[int, int, float, float, float]:
    op, seq, w, v, f = struct.unpack("<BBHHH", bytes(data[:8]))
    return op, seq, w * WIDTH_UNIT_M, v * SPEED_UNIT_M_S, f * FORCE_UNIT_N


def encode_status(state: str, seq: int, width_m: float, force_n: float, faults: int) -> bytes:
    return struct.pack("<BBHHBB", STATE_CODES[state], seq & 0xFF, _u16(width_m, WIDTH_UNIT_M),
                       _u16(force_n, FORCE_UNIT_N), faults & 0xFF, 0)


def decode_status(data: bytes) -> tuple[str, int, float, float, int]:
    st, seq, w, f, faults, _ = struct.unpack("<BBHHBB", bytes(data[:8]))
    return STATES.get(st, "fault"), seq, w * WIDTH_UNIT_M, f * FORCE_UNIT_N, faults


BUS_KEYS = ("interface", "channel", "bitrate", "fd", "data_bitrate")
"""python-can arguments that have their own key in ``[can]``; ``bus_options`` may not repeat them."""


def _open_bus(interface: str, channel: str, bitrate: int, fd: bool = False, data_bitrate: int | None = None,
              options: dict | None = None):
    """A python-can bus: interface, channel, bitrate (not for ``virtual``), CAN FD settings when set, and any
    further ``options`` (the profile's ``[can.bus_options]``) passed through as they are."""
    import can

    options = dict(options or {})
    repeated = sorted(set(options) & set(BUS_KEYS))
    if repeated:
        raise BackendError(f"[can.bus_options] repeats {', '.join(repeated)}: set it in [can] itself.")
    kwargs = {"interface": interface, "channel": channel}
    if interface != "virtual":
        kwargs["bitrate"] = bitrate
    if fd:
        kwargs["fd"] = True
    if data_bitrate is not None:
        kwargs["data_bitrate"] = int(data_bitrate)
    kwargs.update(options)
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        raise BackendError(f"Cannot open CAN interface '{interface}' channel '{channel}' ({err}).") from None


class CanGripper(GripperBackend):
    """The host-side driver. ``bus``: an open python-can bus to use (not closed here), else one is opened
    from the profile's ``[can]`` table on ``connect()``. ``idle``: called while waiting for the device (the
    simulation steps its physics there); defaults to a 1 ms sleep."""

    def __init__(self, profile: RobotProfile, bus=None, idle=None, channel: str | None = None):
        super().__init__(profile)
        self.can_cfg = profile.can
        self.channel = channel or self.can_cfg.channel
        self.node_id = int(self.can_cfg.node_id)
        if not 1 <= self.node_id <= 15:
            raise BackendError(f"CAN gripper node id {self.node_id} is outside 1..15.")
        self._bus, self._own_bus = bus, bus is None
        self._notifier = None
        self.idle = idle or (lambda: time.sleep(0.001))
        self._lock = threading.Condition()
        self._seq = 0
        self._status_msg: tuple | None = None  # (state, seq, width, force, faults, t)
        self._last_heartbeat_t: float | None = None

    # -- bus plumbing ------------------------------------------------------------------------------------
    def _connect(self) -> None:
        import can

        if self._bus is None:
            c = self.can_cfg
            self._bus = _open_bus(c.interface, self.channel, c.bitrate, c.fd, c.data_bitrate, c.bus_options)
        self._notifier = can.Notifier(self._bus, [self._on_message], timeout=0.05)
        deadline = time.monotonic() + self.can_cfg.heartbeat_timeout_s
        while self._last_heartbeat_t is None:
            if time.monotonic() > deadline:
                self._close_bus()
                raise GripperTimeoutError(f"No heartbeat from CAN gripper node {self.node_id} on "
                                          f"'{self.channel}' within {self.can_cfg.heartbeat_timeout_s:.2f} s.")
            self.idle()
        with self._lock:
            self._seq = self._status_msg[1] if self._status_msg else 0

    def _close_bus(self) -> None:
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None
        if self._own_bus and self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def _disconnect(self) -> None:
        self._close_bus()
        self._last_heartbeat_t = None

    def _on_message(self, msg) -> None:
        if msg.is_extended_id or msg.is_error_frame:
            return
        now = time.monotonic()
        if msg.arbitration_id == HEARTBEAT_BASE + self.node_id and len(msg.data) >= 1:
            if msg.data[0] == HEARTBEAT_OPERATIONAL:
                with self._lock:
                    self._last_heartbeat_t = now
        elif msg.arbitration_id == STATUS_BASE + self.node_id and len(msg.data) >= 8:
            with self._lock:
                self._status_msg = (*decode_status(msg.data), now)
                self._lock.notify_all()

    def _send(self, opcode: int, width_m=0.0, speed_m_s=0.0, force_n=0.0) -> tuple[int, float]:
        """Send a command; returns (sequence number, send time)."""
        import can

        with self._lock:
            self._seq = (self._seq + 1) & 0xFF
            seq = self._seq
        msg = can.Message(arbitration_id=COMMAND_BASE + self.node_id, is_extended_id=False,
                          data=encode_command(opcode, seq, width_m, speed_m_s, force_n))
        t_sent = time.monotonic()
        try:
            self._bus.send(msg, timeout=self.can_cfg.ack_timeout_s)
        except can.CanError as err:
            raise GripperTimeoutError(f"Could not send to the CAN gripper ({err}).") from None
        return seq, t_sent

    # -- checks ------------------------------------------------------------------------------------------
    def _check_alive(self) -> None:
        with self._lock:
            last = self._last_heartbeat_t
        age = time.monotonic() - last if last is not None else float("inf")
        if age > self.can_cfg.heartbeat_timeout_s:
            raise HeartbeatLostError(f"The CAN gripper (node {self.node_id}) stopped sending its heartbeat "
                                     f"({age:.2f} s since the last one).")

    def _fresh(self) -> tuple:
        """The latest status frame, if it is fresh and reports no fault (else the error, one sentence)."""
        with self._lock:
            msg = self._status_msg
        if msg is None:
            raise GripperTimeoutError(f"No status frame from the CAN gripper (node {self.node_id}) yet.")
        age = time.monotonic() - msg[5]
        if age > self.can_cfg.status_timeout_s:
            raise GripperTimeoutError(f"The CAN gripper (node {self.node_id}) sent no status for {age:.2f} s "
                                      f"(status_timeout_s is {self.can_cfg.status_timeout_s:.2f} s).")
        self._raise_faults(msg)
        return msg

    def _raise_faults(self, msg: tuple) -> None:
        state, faults = msg[0], msg[4]
        if faults:
            raise GripperFaultError(f"The CAN gripper reports a fault: {', '.join(fault_names(faults))} "
                                    f"(clear it with reset()).")
        if state == "fault":
            raise GripperFaultError("The CAN gripper is in its FAULT state (no fault bits set).")

    def _wait_ack(self, sent: tuple[int, float], what: str = "a command") -> tuple:
        """The first status frame echoing the command's sequence number, received after it was sent."""
        seq, t_sent = sent
        deadline = t_sent + self.can_cfg.ack_timeout_s
        while True:
            with self._lock:
                msg = self._status_msg
            if msg is not None and msg[1] == seq and msg[5] >= t_sent:
                return msg
            if time.monotonic() > deadline:
                raise GripperTimeoutError(f"The CAN gripper (node {self.node_id}) did not acknowledge {what} "
                                          f"within {self.can_cfg.ack_timeout_s:.2f} s.")
            self._check_alive()
            self.idle()

    # -- GripperBackend ----------------------------------------------------------------------------------
    def _move(self, width_m: float, speed_m_s: float, force_n: float) -> GripperStatus:
        self._check_alive()
        sent = self._send(OP_MOVE, width_m, speed_m_s, force_n)
        try:
            self._wait_ack(sent)
            deadline = time.monotonic() + self.cfg.settle_timeout_s
            while True:
                self._check_alive()
                state, _, width, force, _, _ = self._fresh()
                if state in ("reached", "holding"):
                    return GripperStatus(state, width, force)
                if time.monotonic() > deadline:
                    raise GripperTimeoutError(f"The CAN gripper did not finish its move within "
                                              f"{self.cfg.settle_timeout_s:.1f} s (at {width * 1000:.1f} mm).")
                self.idle()
        except BaseException as err:  # the fingers may still be moving: hold them where they are
            log.warning("CAN gripper move failed, sending STOP: %s", err or type(err).__name__)
            self.stop_motion()
            raise

    def _status(self) -> GripperStatus:
        self._check_alive()
        state, _, width, force, faults, _ = self._fresh()
        return GripperStatus(state, width, force, fault_names(faults))

    def stop_motion(self) -> None:
        """STOP: hold at the current width (best effort, no acknowledgement awaited)."""
        if self._bus is not None:
            try:
                self._send(OP_STOP)
            except GripperTimeoutError:
                pass

    def reset(self) -> GripperStatus:
        """RESET: clear the device's fault bits (it re-reports any fault still present)."""
        self._require()
        self._check_alive()
        msg = self._wait_ack(self._send(OP_RESET), "RESET")
        self._raise_faults(msg)  # a fault still present is re-reported
        return GripperStatus(msg[0], msg[2], msg[3], fault_names(msg[4]))


class SimulatedCanGripper:
    """A gripper device on a CAN bus (its own thread), for tests and the simulation.

    ``plant`` implements ``apply(target_m, speed_m_s, force_n)``, ``advance(dt_s)`` and
    ``read() -> (width_m, force_n, settled)`` (``gripper_model.KinematicGripperModel`` by default; the sim passes its
    fingers). Test hooks: ``faults`` (bits reported in every status), ``heartbeat_enabled``, ``respond``
    (False: commands are ignored and no status is sent, as if the device hung while its heartbeat task runs),
    ``opcodes_received`` (every command's opcode, in order), ``persistent_faults`` (bits RESET cannot clear).
    """

    def __init__(self, channel: str, *, stroke_m: float, node_id: int = 1, interface: str = "virtual", plant=None,
                 max_force_n: float = 235.0, status_period_s: float = 0.02,
                 heartbeat_period_s: float = 0.1, tick_s: float = 0.002, bitrate: int = 500_000):
        self.channel, self.node_id, self.interface, self.bitrate = channel, node_id, interface, bitrate
        self.plant = plant if plant is not None else KinematicGripperModel(stroke_m)
        self.stroke_m, self.max_force_n = stroke_m, max_force_n
        self.status_period_s, self.heartbeat_period_s, self.tick_s = status_period_s, heartbeat_period_s, tick_s
        self.faults = 0
        self.persistent_faults = 0
        self.heartbeat_enabled = True
        self.respond = True
        self.commands_received = 0
        self.opcodes_received: list[int] = []
        self._seq = 0
        self._state = "idle"
        self._target_m = None
        self._bus = None
        self._thread = None
        self._stop = threading.Event()

    def start(self) -> SimulatedCanGripper:
        self._bus = _open_bus(self.interface, self.channel, self.bitrate)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"sim-can-gripper-{self.channel}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        return False

    def _send(self, arb_id: int, data: bytes) -> None:
        import can

        try:
            self._bus.send(can.Message(arbitration_id=arb_id, is_extended_id=False, data=data))
        except can.CanError as err:  # a full queue on a real bus: drop this frame, the next one follows
            log.debug("simulated gripper could not send: %s", err)

    def _current_state(self) -> tuple[str, float, float]:
        width, force, settled = self.plant.read()
        if self.faults:
            return "fault", width, force
        if self._target_m is None:
            return "idle", width, force
        return status_from_model(width, self._target_m, settled), width, force

    def _send_status(self) -> None:
        state, width, force = self._current_state()
        self._send(STATUS_BASE + self.node_id, encode_status(state, self._seq, width, force, self.faults))

    def _handle(self, msg) -> None:
        if msg.is_extended_id or msg.arbitration_id != COMMAND_BASE + self.node_id or len(msg.data) < 8:
            return
        if not self.respond:
            return
        self.commands_received += 1
        op, seq, width, speed, force = decode_command(msg.data)
        self.opcodes_received.append(op)
        self._seq = seq
        if op == OP_MOVE and not self.faults:
            if width > self.stroke_m + 1e-9 or force > self.max_force_n or speed <= 0:
                self.faults |= 0x08
            else:
                self._target_m = width
                self.plant.apply(width, speed, force)
        elif op == OP_STOP:
            w, _, _ = self.plant.read()
            self._target_m = w
            self.plant.apply(w, 0.1, 0.0)
        elif op == OP_RESET:
            self.faults = self.persistent_faults
        self._send_status()

    def _run(self) -> None:
        last = time.monotonic()
        next_status = last
        next_heartbeat = last
        while not self._stop.is_set():
            msg = self._bus.recv(timeout=self.tick_s)
            if msg is not None:
                self._handle(msg)
            now = time.monotonic()
            self.plant.advance(now - last)
            last = now
            if self.respond and now >= next_status:
                self._send_status()
                next_status = now + self.status_period_s
            if self.heartbeat_enabled and now >= next_heartbeat:
                self._send(HEARTBEAT_BASE + self.node_id, bytes([HEARTBEAT_OPERATIONAL]))
                next_heartbeat = now + self.heartbeat_period_s
