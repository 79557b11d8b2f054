"""The CAN gripper driver against the simulated device on python-can's virtual bus (one channel per test)."""

import dataclasses
import time
import uuid

import pytest

from lgdkit.backends.can_gripper import (
    COMMAND_BASE,
    OP_STOP,
    CanGripper,
    SimulatedCanGripper,
    decode_command,
    decode_status,
    encode_command,
    encode_status,
    fault_names,
)
from lgdkit.backends.config import load_profile
from lgdkit.errors import GripperFaultError, GripperTimeoutError, HeartbeatLostError, SafetyError


@pytest.fixture
def profile():
    prof = load_profile("iiwa_2f85_sim")
    prof.can = dataclasses.replace(prof.can, channel=f"test-{uuid.uuid4().hex[:8]}", ack_timeout_s=0.15,
                                   status_timeout_s=0.15, heartbeat_timeout_s=0.3)
    prof.gripper = dataclasses.replace(prof.gripper, speed_m_s=1.0, settle_timeout_s=1.0)
    return prof


@pytest.fixture
def device(profile):
    with SimulatedCanGripper(profile.can.channel, stroke_m=profile.gripper.stroke_m, node_id=profile.can.node_id,
                             heartbeat_period_s=0.05) as dev:
        yield dev


def test_frames_round_trip():
    op, seq, w, v, f = decode_command(encode_command(1, 300, 0.04237, 0.1, 40.0))
    assert (op, seq) == (1, 300 & 0xFF)
    assert w == pytest.approx(0.04237, abs=1e-5) and v == pytest.approx(0.1, abs=1e-4)
    assert f == pytest.approx(40.0, abs=0.1)
    assert len(encode_command(1, 0)) == 8 and len(encode_status("holding", 0, 0.0, 0.0, 0)) == 8
    state, seq, w, f, faults = decode_status(encode_status("holding", 7, 0.0312, 12.3, 0x05))
    assert (state, seq, faults) == ("holding", 7, 0x05)
    assert w == pytest.approx(0.0312, abs=1e-5) and f == pytest.approx(12.3, abs=0.1)
    assert fault_names(0x05) == ("overcurrent", "encoder")
    # Out-of-range values saturate instead of wrapping around.
    assert decode_command(encode_command(1, 0, width_m=10.0))[2] == pytest.approx(0.65535)


def test_round_trip_open_close_and_hold(profile, device):
    with CanGripper(profile) as grip:
        st = grip.open()
        assert st.state == "reached" and st.width_m == pytest.approx(0.085, abs=1e-4)
        device.plant.object_width_m = 0.04
        st = grip.close(force_n=30.0)
        assert st.state == "holding" and st.holding
        assert st.width_m == pytest.approx(0.04, abs=2e-4) and st.force_n == pytest.approx(30.0, abs=0.1)
        assert grip.width() == pytest.approx(0.04, abs=2e-4)
        device.plant.object_width_m = None
        grip.open()
        st = grip.close()
        assert st.state == "reached" and st.width_m < 1e-4
        assert grip.status().faults == ()
        assert device.commands_received == 4


def test_no_device_times_out_on_connect(profile):
    grip = CanGripper(profile)
    t0 = time.monotonic()
    with pytest.raises(GripperTimeoutError, match="No heartbeat"):
        grip.connect()
    assert time.monotonic() - t0 < 1.0
    assert not grip.is_connected


def test_unanswered_command_times_out(profile, device):
    with CanGripper(profile) as grip:
        device.respond = False
        with pytest.raises(GripperTimeoutError, match="did not acknowledge"):
            grip.open(0.05)


def test_fault_bits_raise_and_reset_clears(profile, device):
    with CanGripper(profile) as grip:
        device.faults = 0x01 | 0x02
        with pytest.raises(GripperFaultError, match="overcurrent, overtemperature"):
            grip.close()
        st = grip.reset()
        assert st.faults == ()
        assert grip.open(0.06).state == "reached"


def test_lost_heartbeat_raises(profile, device):
    with CanGripper(profile) as grip:
        grip.open()
        device.heartbeat_enabled = False
        time.sleep(profile.can.heartbeat_timeout_s + 0.1)
        with pytest.raises(HeartbeatLostError, match="stopped sending its heartbeat"):
            grip.status()
        with pytest.raises(HeartbeatLostError):
            grip.close()


def test_safety_refusals_send_nothing(profile, device):
    with CanGripper(profile) as grip:
        n = device.commands_received
        with pytest.raises(SafetyError, match="grip force 150.0 N"):
            grip.close(force_n=150.0)
        with pytest.raises(SafetyError, match="outside its stroke"):
            grip.move(0.2)
        assert device.commands_received == n


def test_profile_bus_options_reach_python_can(tmp_path, monkeypatch):
    """fd, data_bitrate and [can.bus_options] pass through to can.Bus as they are; repeating a key of [can]
    there is refused."""
    import can

    from lgdkit.backends.config import robots_dir
    from lgdkit.errors import BackendError

    text = (robots_dir() / "iiwa_2f85_sim.toml").read_text().replace(
        'interface = "virtual"', 'interface = "pcan"\nfd = true\ndata_bitrate = 2000000')
    text = text.replace("heartbeat_timeout_s = 0.5", "heartbeat_timeout_s = 0.5\n\n[can.bus_options]\n"
                        "f_clock_mhz = 80\nnom_brp = 1\nauto_reset = true")
    path = tmp_path / "pcan_fd.toml"
    path.write_text(text.replace("urdf = \"iiwa_2f85.urdf\"", f"urdf = \"{robots_dir() / 'iiwa_2f85.urdf'}\""))
    prof = load_profile(path)
    assert prof.can.fd is True and prof.can.data_bitrate == 2_000_000
    assert prof.can.bus_options == {"f_clock_mhz": 80, "nom_brp": 1, "auto_reset": True}
    seen = {}

    class Stop(can.CanError):
        pass

    def bus(**kwargs):
        seen.update(kwargs)
        raise Stop("no such adapter here")

    monkeypatch.setattr(can, "Bus", bus)
    with pytest.raises(BackendError, match="Cannot open CAN interface 'pcan'"):
        CanGripper(prof).connect()
    assert seen == {"interface": "pcan", "channel": "lgdkit-gripper", "bitrate": 500_000, "fd": True,
                    "data_bitrate": 2_000_000, "f_clock_mhz": 80, "nom_brp": 1, "auto_reset": True}
    prof.can = dataclasses.replace(prof.can, bus_options={"bitrate": 250_000})
    with pytest.raises(BackendError, match=r"\[can.bus_options\] repeats bitrate"):
        CanGripper(prof).connect()
# -- what docs/robot.md promises when the device stops answering or faults ------------------------------
def test_stale_status_is_a_timeout(profile, device):
    """The device hangs (no status, no acknowledgement) while its heartbeat task runs: the last status it sent
    is not returned as if it were current."""
    with CanGripper(profile) as grip:
        assert grip.open().state == "reached"
        device.respond = False
        time.sleep(profile.can.status_timeout_s + 0.1)
        with pytest.raises(GripperTimeoutError, match="sent no status for"):
            grip.status()
        with pytest.raises(GripperTimeoutError, match="sent no status for"):
            grip.width()
        device.respond = True
        time.sleep(0.1)
        assert grip.status().state == "reached"


def test_fault_bits_raise_from_status_and_width(profile, device):
    with CanGripper(profile) as grip:
        grip.open(0.06)
        device.faults = 0x04 | 0x10
        time.sleep(0.08)  # a few status periods
        with pytest.raises(GripperFaultError, match="encoder, undervoltage"):
            grip.status()
        with pytest.raises(GripperFaultError, match="encoder, undervoltage"):
            grip.width()
        assert grip.reset().faults == ()
        assert grip.width() == pytest.approx(0.06, abs=2e-4)


def test_reset_reports_a_fault_that_persists(profile, device):
    with CanGripper(profile) as grip:
        device.faults = device.persistent_faults = 0x02  # overheated: RESET is acknowledged, the fault stays
        with pytest.raises(GripperFaultError, match="overtemperature"):
            grip.reset()
        device.persistent_faults = 0
        assert grip.reset().faults == ()


class _BusTap:
    """A second node on the virtual bus that records the host's COMMAND frames (an independent observer)."""

    def __init__(self, profile):
        import can

        self.bus = can.Bus(interface="virtual", channel=profile.can.channel)
        self.command_id = COMMAND_BASE + profile.can.node_id

    def opcodes(self) -> list[int]:
        ops = []
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            if msg.arbitration_id == self.command_id:
                ops.append(msg.data[0])
        return ops

    def close(self):
        self.bus.shutdown()


def _slow_close_until(profile, device, width_m: float, then):
    """Close at 20 mm/s; once the fingers pass ``width_m``, ``then()`` breaks something. Returns the error
    raised by the move and the finger width when it was raised."""
    profile.gripper = dataclasses.replace(profile.gripper, settle_timeout_s=6.0)
    fired = []

    def idle():
        if not fired and device.plant.width_m < width_m:
            fired.append(True)
            then()
        time.sleep(0.001)

    with CanGripper(profile, idle=idle) as grip:
        grip.open()
        tap = _BusTap(profile)
        try:
            with pytest.raises(Exception) as info:
                grip.close(speed_m_s=0.02)
            at = device.plant.width_m
            time.sleep(0.3)  # 6 mm more if the fingers kept closing
            return info.value, at, device.plant.width_m, tap.opcodes()
        finally:
            tap.close()


def test_heartbeat_lost_mid_move_sends_stop(profile, device):
    """The reported case: the heartbeat stopped during a close and the fingers kept closing (73.9 -> 63.9 mm)."""
    err, at, later, ops = _slow_close_until(profile, device, 0.074, lambda: setattr(device, "heartbeat_enabled",
                                                                                     False))
    assert isinstance(err, HeartbeatLostError)
    assert OP_STOP in ops and device.opcodes_received[-1] == OP_STOP
    assert at > 0.055 and abs(later - at) < 5e-4  # stopped where the error was raised, not at 0 mm


def test_fault_mid_move_sends_stop(profile, device):
    err, at, later, ops = _slow_close_until(profile, device, 0.074, lambda: setattr(device, "faults", 0x01))
    assert isinstance(err, GripperFaultError) and "overcurrent" in str(err)
    assert OP_STOP in ops and device.opcodes_received[-1] == OP_STOP
    assert at > 0.06 and abs(later - at) < 5e-4


def test_stale_status_mid_move_sends_stop(profile, device):
    """A device that stops answering mid-move: a timeout, and STOP goes out on the bus anyway."""
    err, _, _, ops = _slow_close_until(profile, device, 0.074, lambda: setattr(device, "respond", False))
    assert isinstance(err, GripperTimeoutError) and "sent no status" in str(err)
    assert ops[-1] == OP_STOP
