"""Motor faults against the motor bridge as its own process, the motors as `beltgrip
emulator` in another, as on the robot: the bridge killed mid-motion, a motor that stops
answering, an overload that needs a reboot, a bus slowed by a late motor.

The emulator takes fault changes on its stdin while it runs (`delay ID MS`, `absent ID 1`,
`hw-error ID BITS`, `clear ID`); the test reads what the hand did from the bridge's
HandStates on the bus, and, once the bridge is dead, from the motors themselves through
the real dynamixel_sdk on the pty, as an outside tool would.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import dynamixel_sdk as sdk
import pytest
from helpers import RX_TIMEOUT_MS, endpoint, wait_until

from beltgrip.bench.motor_faults import BELT_MM_S, RATE_HZ, MotorRig
from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import units
from beltgrip.dynamixel.bridge import RECOVER_AFTER_CYCLES, watchdog_units
from beltgrip.dynamixel.emulator import TICK_S
from beltgrip.hand import load_hand
from beltgrip.schemas.messages import LR

HAND = load_hand()
J = units.joints(HAND)
IDS = {r: j.dxl_id for r, j in J.items()}


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[MotorRig]:
    """The bench's rig (beltgrip.bench.motor_faults): the same set-up as its figures."""
    with MotorRig(tmp_path, rx_timeout_ms=RX_TIMEOUT_MS) as r:
        yield r


def test_a_killed_bridge_leaves_the_motors_stopped_by_their_watchdog(rig: MotorRig) -> None:
    """SIGKILL the bridge mid-motion: no clean-up runs, yet each belt motor stops on its
    own once its bus watchdog (armed by the bridge) sees no packet for its time.

    Read once, by an outside tool, after the watchdog time, the belts' ramp to 0 at their
    acceleration limit and one emulator tick. Not earlier, and not polled: every packet
    the tool sent would itself feed the watchdog."""
    assert rig.health("belt_left").state == "ok"
    watchdog_s = watchdog_units(HAND.motors.command_timeout_ms, RATE_HZ) * ct.WATCHDOG_UNIT_S
    ramp_s = BELT_MM_S / HAND.belt.max_acc_mm_s2
    rig.bridge.kill()
    killed = time.monotonic()
    time.sleep(max(0.0, killed + watchdog_s + ramp_s + TICK_S + 0.02 - time.monotonic()))
    port = sdk.PortHandler(rig.link)
    assert port.openPort() and port.setBaudRate(HAND.motors.baud)
    ph = sdk.PacketHandler(2.0)
    try:
        for role in ("belt_left", "belt_right"):
            vel, res, _ = ph.read4ByteTxRx(port, IDS[role], ct.item("present_velocity").address)
            assert res == sdk.COMM_SUCCESS and vel == 0, (role, vel)
            wd, res, _ = ph.read1ByteTxRx(port, IDS[role], ct.item("bus_watchdog").address)
            assert res == sdk.COMM_SUCCESS and wd == 0xFF, (role, wd)  # -1: it expired
        for role in ("finger_left", "finger_right"):  # held where they were, torque on
            torque, res, _ = ph.read1ByteTxRx(port, IDS[role], ct.item("torque_enable").address)
            assert res == sdk.COMM_SUCCESS and torque == 1
    finally:
        port.closePort()


def test_a_silent_motor_holds_the_hand_keeps_the_state_coming_and_recovers(rig: MotorRig) -> None:
    """One belt motor stops answering for 2 s: both belts stop (never one running alone),
    HandStates keep coming with that motor stale then in fault, and after it answers again
    the hand moves only once it has read clean for the recovery cycles."""
    t_before = time.monotonic()
    time.sleep(1.0)
    before = len(rig.since(t_before))
    rig.fault(f"absent {IDS['belt_right']} 1")
    t_fault = time.monotonic()
    assert wait_until(lambda: rig.health("belt_right").state == "fault", 10), rig.last()
    assert "no good read" in rig.health("belt_right").reason
    assert wait_until(lambda: abs(rig.last().belt_vel_mm_s.left) == 0.0, 10), rig.last()
    time.sleep(max(0.0, t_fault + 2.0 - time.monotonic()))
    during = rig.since(t_fault + 1.0)  # the second second of the outage
    assert all(s.belt_vel_mm_s.left == 0.0 for s in during)
    assert all(not s.healthy() for s in during)
    # the state kept its rate: against a second of normal running, in the same run
    # (before the fix: 0-3 states in 2-3 s)
    assert len(during) >= 0.25 * before, (len(during), before)
    rig.fault(f"absent {IDS['belt_right']} 0")
    t_back = time.monotonic()
    assert wait_until(rig.belts_running, 30), (rig.last(), rig.bridge.lines)
    back = rig.since(t_back)
    first_ok = next(k for k, s in enumerate(back) if s.healthy())
    assert first_ok >= RECOVER_AFTER_CYCLES - 1  # recovery is earned, not declared
    assert any("belt_right: recovered" in line for line in rig.bridge.lines)


def test_an_overload_holds_until_an_operator_reboot(rig: MotorRig) -> None:
    """A shutdown error: the hand holds, the torque shown is the one read (off), clearing
    the bits does not bring it back, and `beltgrip reboot` does."""
    rig.fault(f"hw-error {IDS['belt_left']} {ct.HW_OVERLOAD}")
    assert wait_until(lambda: rig.health("belt_left").needs_reboot, 10), rig.last()
    s = rig.last()
    assert not s.torque_enabled and not rig.health("belt_left", s).torque_on
    assert wait_until(lambda: rig.last().belt_vel_mm_s.right == 0.0, 10), rig.last()
    rig.fault(f"clear {IDS['belt_left']}")
    time.sleep(1.0)
    s = rig.last()
    assert rig.health("belt_left", s).state == "fault" and not s.torque_enabled
    out = subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "reboot", "--connect", endpoint(rig.port)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, (out.stdout, out.stderr, rig.bridge.lines)
    assert "every motor ok" in out.stdout
    assert rig.last().torque_enabled
    assert wait_until(rig.belts_running, 30), rig.last()


def test_a_late_motor_is_a_degraded_bus_not_a_stutter(rig: MotorRig) -> None:
    """Every reply of one motor 40 ms late: the cycle rate falls below half the bridge's
    rate, which is reported as a fault of the bus and held, then recovered."""
    rig.fault(f"delay {IDS['finger_left']} 40")
    assert wait_until(lambda: "bus degraded" in rig.health("belt_left").reason, 10), rig.last()
    assert wait_until(lambda: rig.last().belt_vel_mm_s == LR(0.0, 0.0), 10), rig.last()
    rig.fault(f"clear {IDS['finger_left']}")
    assert wait_until(rig.belts_running, 30), (rig.last(), rig.bridge.lines)
