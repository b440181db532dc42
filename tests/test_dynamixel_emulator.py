"""The pty emulator, driven by the real dynamixel_sdk as a serial port."""

from __future__ import annotations

import time
from collections.abc import Iterator

import dynamixel_sdk as sdk
import pytest

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import protocol as p
from beltgrip.dynamixel.emulator import Emulator

OK = sdk.COMM_SUCCESS


@pytest.fixture(autouse=True)
def patient_sdk(monkeypatch) -> None:
    """The SDK waits 2 x its 16 ms USB latency timer for a reply. The emulator is a thread
    of this process: on a loaded CI machine it may not run within 34 ms, and a late reply
    is not what these tests are about (the fault tests inject missing replies on purpose)."""
    monkeypatch.setattr(sdk.port_handler, "LATENCY_TIMER", 100)


@pytest.fixture
def bus() -> Iterator[tuple[Emulator, sdk.PortHandler, sdk.PacketHandler]]:
    emu = Emulator([1, 2, 3], baud=4_000_000).start()
    port = sdk.PortHandler(emu.port)
    assert port.openPort() and port.setBaudRate(4_000_000)
    yield emu, port, sdk.PacketHandler(2.0)
    port.closePort()
    emu.close()


def test_ping_reports_the_xl330_model(bus) -> None:
    emu, port, ph = bus
    assert ph.ping(port, 2) == (ct.MODEL_NUMBER_XL330_M288_T, OK, 0)
    assert ph.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT  # no such motor


def test_eeprom_refused_while_torque_on_and_ranges_checked(bus) -> None:
    emu, port, ph = bus
    assert ph.write1ByteTxRx(port, 1, 11, ct.MODE_VELOCITY) == (OK, 0)
    assert ph.write1ByteTxRx(port, 1, 11, 2) == (OK, p.ERR_DATA_RANGE)  # no mode 2
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (OK, 0)
    assert ph.write1ByteTxRx(port, 1, 11, ct.MODE_POSITION) == (OK, p.ERR_ACCESS)
    assert ph.read1ByteTxRx(port, 1, 11) == (ct.MODE_VELOCITY, OK, 0)
    assert ph.write4ByteTxRx(port, 1, 104, 446) == (OK, p.ERR_DATA_LIMIT)  # > Velocity Limit
    assert ph.write2ByteTxRx(port, 1, 132, 5) == (OK, p.ERR_ACCESS)  # read-only
    assert ph.write2ByteTxRx(port, 1, 116, 5) == (OK, p.ERR_DATA_LENGTH)  # half an item


def test_mode_change_resets_the_profile(bus) -> None:
    emu, port, ph = bus
    assert ph.write4ByteTxRx(port, 1, 108, 50) == (OK, 0)
    assert ph.write1ByteTxRx(port, 1, 11, ct.MODE_EXTENDED_POSITION) == (OK, 0)
    assert ph.read4ByteTxRx(port, 1, 108)[0] == 0


class ManualClock:
    """The emulator's clock, advanced by the test: motion checks without sleeping."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def timed_bus() -> Iterator[tuple[Emulator, sdk.PortHandler, sdk.PacketHandler, ManualClock]]:
    clock = ManualClock()
    emu = Emulator([1, 2], clock=clock).start()  # factory motors: 57,600 bps
    port = sdk.PortHandler(emu.port)
    assert port.openPort() and port.setBaudRate(57_600)
    yield emu, port, sdk.PacketHandler(2.0), clock
    port.closePort()
    emu.close()


def test_velocity_mode_moves_at_the_profile_acceleration(timed_bus) -> None:
    emu, port, ph, clock = timed_bus
    for addr, size, val in ((11, 1, ct.MODE_VELOCITY), (108, 4, 10), (64, 1, 1), (104, 4, 200)):
        assert getattr(ph, f"write{size}ByteTxRx")(port, 1, addr, val) == (OK, 0)
    clock.t += 0.5
    # 10 units of 214.577 rev/min^2 = 35.8 rpm/s: after 0.5 s, 17.9 rpm = 78 units of 0.229
    assert ph.read4ByteTxRx(port, 1, 128)[0] == pytest.approx(78, abs=1)
    clock.t += 2.0
    assert ph.read4ByteTxRx(port, 1, 128)[0] == 200
    assert ph.write4ByteTxRx(port, 1, 104, (-50) & 0xFFFFFFFF) == (OK, 0)
    assert ph.write4ByteTxRx(port, 1, 108, 0) == (OK, 0)  # 0 = unlimited acceleration
    clock.t += 0.001
    assert ph.read4ByteTxRx(port, 1, 128)[0] == (-50) & 0xFFFFFFFF  # unsigned from the SDK


def test_position_profile_reaches_the_goal(timed_bus) -> None:
    emu, port, ph, clock = timed_bus
    assert ph.write1ByteTxRx(port, 2, 11, ct.MODE_EXTENDED_POSITION) == (OK, 0)
    assert ph.write4ByteTxRx(port, 2, 112, 100) == (OK, 0)  # 100 x 0.229 rpm = 1563 pulse/s
    assert ph.write1ByteTxRx(port, 2, 64, 1) == (OK, 0)
    goal = -3000  # negative: extended mode, two's complement on the wire
    assert ph.write4ByteTxRx(port, 2, 116, goal & 0xFFFFFFFF) == (OK, 0)
    clock.t += 1.0
    pos = ph.read4ByteTxRx(port, 2, 132)[0] - (1 << 32)
    assert pos == pytest.approx(-1563, abs=2)  # Profile Velocity bounds the speed
    assert ph.read1ByteTxRx(port, 2, 122)[0] == 1  # moving
    clock.t += 1.0
    assert ph.read4ByteTxRx(port, 2, 132)[0] == goal & 0xFFFFFFFF
    assert ph.read1ByteTxRx(port, 2, 122)[0] == 0


def test_sync_and_bulk_read_write(bus) -> None:
    emu, port, ph = bus
    sw = sdk.GroupSyncWrite(port, ph, 65, 1)  # LED
    for i in (1, 2, 3):
        sw.addParam(i, [1 if i != 2 else 0])
    assert sw.txPacket() == OK
    sr = sdk.GroupSyncRead(port, ph, 64, 2)  # torque + LED
    for i in (1, 2, 3):
        sr.addParam(i)
    assert sr.txRxPacket() == OK
    assert [sr.getData(i, 65, 1) for i in (1, 2, 3)] == [1, 0, 1]
    bw = sdk.GroupBulkWrite(port, ph)
    bw.addParam(1, 9, 1, [7])
    bw.addParam(3, 65, 1, [0])
    assert bw.txPacket() == OK
    br = sdk.GroupBulkRead(port, ph)
    br.addParam(1, 9, 1)
    br.addParam(3, 0, 2)
    assert br.txRxPacket() == OK
    assert br.getData(1, 9, 1) == 7 and br.getData(3, 0, 2) == ct.MODEL_NUMBER_XL330_M288_T
    assert emu.motors[3].get("led") == 0


def test_reg_write_applies_on_action(bus) -> None:
    emu, port, ph = bus
    assert ph.regWriteTxRx(port, 1, 65, 1, [1]) == (OK, 0)
    assert emu.motors[1].get("led") == 0 and emu.motors[1].get("registered_instruction") == 1
    assert ph.action(port, 1) == OK
    # action to a unicast ID is answered, but the SDK does not wait for the answer: wait
    # for its effect, with a bound
    deadline = time.monotonic() + 5.0
    while emu.motors[1].get("led") != 1 and time.monotonic() < deadline:
        time.sleep(0.005)
    assert emu.motors[1].get("led") == 1
    assert emu.motors[1].get("registered_instruction") == 0


def test_hardware_error_sets_the_alert_bit_and_reboot_clears_it(bus) -> None:
    emu, port, ph = bus
    assert ph.write1ByteTxRx(port, 3, 64, 1) == (OK, 0)
    emu.set_hardware_error(3, ct.HW_OVERLOAD)
    _, res, err = ph.read1ByteTxRx(port, 3, 70)
    assert res == OK and err == p.ERR_ALERT
    assert ph.read1ByteTxRx(port, 3, 70)[0] == ct.HW_OVERLOAD
    assert ph.read1ByteTxRx(port, 3, 64)[0] == 0  # overload is in Shutdown: torque off
    assert ph.write1ByteTxRx(port, 3, 64, 1) == (OK, p.ERR_ALERT | p.ERR_RESULT_FAIL)
    assert ph.reboot(port, 3) == (OK, p.ERR_ALERT)  # answered before it reboots
    assert ph.read1ByteTxRx(port, 3, 70) == (0, OK, 0)


def test_injected_faults(bus) -> None:
    emu, port, ph = bus
    emu.faults[1].drop_next = 1
    assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.ping(port, 1)[1] == OK
    emu.faults[1].corrupt_next = 1
    assert ph.ping(port, 1)[1] == sdk.COMM_RX_CORRUPT
    emu.faults[2].absent = True
    assert ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT
    emu.faults[3].delay_s = 0.4  # longer than the SDK's wait (2 x LATENCY_TIMER + 2 ms)
    assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT


def test_crc_error_in_an_instruction_is_answered(bus) -> None:
    emu, port, ph = bus
    bad = bytearray(p.build(1, p.INST_PING))
    bad[-1] ^= 0x01
    port.writePort(bytes(bad))
    deadline = time.monotonic() + 1.0
    got = b""
    while time.monotonic() < deadline and len(got) < 11:
        got += port.readPort(64)
    (pkt,) = p.Parser().feed(got)
    assert pkt.instruction == p.INST_STATUS and pkt.params[0] == p.ERR_CRC


def test_bus_watchdog_stops_the_motor_and_locks_its_goals(timed_bus) -> None:
    """Armed with torque on, silence longer than value x 20 ms stops the motor and reads
    -1; goals refuse writes until 0 is written (e-manual, Bus Watchdog 98)."""
    emu, port, ph, clock = timed_bus
    for addr, size, val in ((11, 1, ct.MODE_VELOCITY), (64, 1, 1), (104, 4, 200), (98, 1, 5)):
        assert getattr(ph, f"write{size}ByteTxRx")(port, 1, addr, val) == (OK, 0)
    clock.t += 0.09  # 90 ms of silence: inside 5 x 20 ms
    assert ph.read4ByteTxRx(port, 1, 128)[0] == 200
    assert ph.read1ByteTxRx(port, 1, 98)[0] == 5
    clock.t += 0.11  # 110 ms since that read: expired
    assert ph.read1ByteTxRx(port, 1, 98)[0] == 0xFF  # -1, unsigned from the SDK
    assert ph.read4ByteTxRx(port, 1, 104)[0] == 0  # Goal Velocity set to 0
    assert ph.read4ByteTxRx(port, 1, 128)[0] == 0  # and reached (no profile: at once)
    assert ph.write4ByteTxRx(port, 1, 104, 100) == (OK, p.ERR_ACCESS)  # goals locked
    assert ph.write1ByteTxRx(port, 1, 98, 0) == (OK, 0)  # 0 clears the error
    assert ph.write4ByteTxRx(port, 1, 104, 100) == (OK, 0)
    # torque off: the watchdog does not run
    assert ph.write1ByteTxRx(port, 1, 64, 0) == (OK, 0)
    assert ph.write1ByteTxRx(port, 1, 98, 5) == (OK, 0)
    clock.t += 1.0
    assert ph.read1ByteTxRx(port, 1, 98)[0] == 5


def test_bus_watchdog_holds_a_position_mode_motor_where_it_is(timed_bus) -> None:
    emu, port, ph, clock = timed_bus
    for addr, size, val in ((11, 1, ct.MODE_EXTENDED_POSITION), (112, 4, 100), (64, 1, 1)):
        assert getattr(ph, f"write{size}ByteTxRx")(port, 2, addr, val) == (OK, 0)
    assert ph.write4ByteTxRx(port, 2, 116, 40_000) == (OK, 0)
    assert ph.write1ByteTxRx(port, 2, 98, 1) == (OK, 0)  # 20 ms
    clock.t += 0.5
    pos = ph.read4ByteTxRx(port, 2, 132)[0]
    assert 0 < pos < 40_000  # stopped on the way, not at the goal
    assert ph.read4ByteTxRx(port, 2, 116)[0] == pos
    clock.t += 0.5
    assert ph.read4ByteTxRx(port, 2, 132)[0] == pos


def test_idle_ticks_trip_the_watchdog_without_a_packet() -> None:
    """An outside tool that only watches must see the stop: serve() advances the motors
    on its idle ticks."""
    emu = Emulator([1]).start()
    try:
        m = emu.motors[1]
        with emu.lock:
            m.set("operating_mode", ct.MODE_VELOCITY)
            m.set("torque_enable", 1)
            m.set("bus_watchdog", 1)
            m.heard(emu.clock())
        deadline = time.monotonic() + 2.0
        while m.get("bus_watchdog") != -1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert m.get("bus_watchdog") == -1
    finally:
        emu.close()


def test_run_time_fault_commands(bus) -> None:
    emu, port, ph = bus
    emu.command("delay 3 400")
    assert ph.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT
    # the late reply goes out (and is flushed by the next ping): wait for its bytes
    deadline = time.monotonic() + 5.0
    while port.getBytesAvailable() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert port.getBytesAvailable() > 0
    emu.command("clear 3")
    assert ph.ping(port, 3)[1] == OK
    emu.command("absent 2 1")
    assert ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT
    emu.command("absent 2 0")
    assert ph.ping(port, 2)[1] == OK
    for bad, why in (("fly 1 2", "unknown command"), ("delay 1", "takes 2"), ("drop 9 1", "ID 9")):
        with pytest.raises(ValueError, match=why):
            emu.command(bad)
