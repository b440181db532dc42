"""The motor bridge through the real dynamixel_sdk against the pty emulator, and its pure
safety rules. The bridge's clock is passed explicitly (now_ns), so watchdog timing is
exact and no test depends on how fast the machine is."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator

import msgspec
import pytest
from helpers import RX_TIMEOUT_MS, emulated_hand
from hypothesis import given
from hypothesis import strategies as st

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import safety, units
from beltgrip.dynamixel.bridge import (
    FINGER_MODE,
    RECOVER_AFTER_CYCLES,
    MotorBridge,
    StartupError,
)
from beltgrip.dynamixel.bus import BusError, SdkBus, with_retries
from beltgrip.dynamixel.emulator import Emulator
from beltgrip.hand import load_hand
from beltgrip.schemas.messages import LR, HandCommand, Header

HAND = load_hand()
J = units.joints(HAND)
IDS = {r: j.dxl_id for r, j in J.items()}
MS = 1_000_000
T0 = 1_000_000_000_000


def start_positions(left_mm: float = -20.0, right_mm: float = 20.0) -> dict[int, float]:
    return {
        IDS["finger_left"]: J["finger_left"].mm_to_pulses(left_mm),
        IDS["finger_right"]: J["finger_right"].mm_to_pulses(right_mm),
    }


@pytest.fixture
def emu() -> Iterator[Emulator]:
    e = Emulator(IDS.values(), positions=start_positions(), baud=HAND.motors.baud).start()
    yield e
    e.close()


@pytest.fixture
def bridge(emu: Emulator) -> Iterator[MotorBridge]:
    bus = SdkBus(emu.port, HAND.motors.baud, tries=3, rx_timeout_ms=RX_TIMEOUT_MS)
    b = MotorBridge(bus, HAND, clock=lambda: T0)
    b.start()
    _SYNC.append(bus)
    yield b
    _SYNC.clear()
    bus.close()


def cmd(fl=0.0, fr=0.0, bl=0.0, br=0.0, stamp=T0, deadline=T0 + 100 * MS) -> HandCommand:
    return HandCommand(
        header=Header(seq=1, stamp_ns=stamp),
        finger_vel_mm_s=LR(fl, fr),
        belt_vel_mm_s=LR(bl, br),
        deadline_ns=deadline,
    )


_SYNC: list[SdkBus] = []


def reg(emu: Emulator, role: str, name: str) -> int:
    """A register of an emulated motor, after the emulator has handled every packet sent
    so far (sync and bulk writes get no reply: a ping round trip orders them)."""
    if _SYNC:
        _SYNC[-1].ping(IDS["finger_left"])
    return emu.motors[IDS[role]].get(name)


# -- conversions and pure safety -----------------------------------------------------------
def test_unit_conversions_follow_the_hand_file() -> None:
    fl, br = J["finger_left"], J["belt_right"]
    assert fl.pulses_to_mm(4096) == pytest.approx(-30.0 + HAND.finger.lead_mm)
    assert J["finger_right"].pulses_to_mm(4096) == pytest.approx(30.0 - HAND.finger.lead_mm)
    assert fl.mm_to_pulses(fl.pulses_to_mm(12345)) == 12345
    # 445 units x 0.229 rpm x 4 mm / 60 = the hand file's 6.8 mm/s finger maximum
    assert fl.vel_units_to_mm_s(445) == pytest.approx(HAND.finger.max_vel_mm_s, rel=0.01)
    assert br.vel_units_to_mm_s(445) == pytest.approx(-HAND.belt.max_vel_mm_s, rel=0.01)
    assert br.mm_s_to_vel_units(-10.0) == round(10.0 / br.mm_s_per_unit())
    # mm/s^2 -> rev/s^2 (lead) -> rev/min^2 (x 3600) -> units of 214.577 rev/min^2
    want = round(HAND.finger.max_acc_mm_s2 / HAND.finger.lead_mm * 3600 / 214.577)
    assert fl.mm_s2_to_acc_units(HAND.finger.max_acc_mm_s2) == want
    belt_rev_mm = 2 * math.pi * HAND.belt.drive_radius_mm
    want_b = round(HAND.belt.max_acc_mm_s2 / belt_rev_mm * 3600 / 214.577)
    assert J["belt_left"].mm_s2_to_acc_units(HAND.belt.max_acc_mm_s2) == want_b
    assert units.to_signed(0xFFFFFFFF, 4) == -1 and units.to_unsigned(-1, 2) == 0xFFFF


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_non_finite_commands_are_rejected(v: float) -> None:
    c = cmd()
    # a Struct changed after construction is not re-validated: the bridge checks again
    msgspec.structs.force_setattr(c, "belt_vel_mm_s", LR(v, 0.0))
    problem = safety.command_problem(c)
    assert (problem is None) == math.isfinite(v)


def test_command_window_is_deadline_and_arrival_timeout() -> None:
    assert safety.command_in_force(T0 + 50 * MS, T0, T0 + 50 * MS, 100 * MS)
    assert not safety.command_in_force(T0 + 50 * MS, T0, T0 + 51 * MS, 100 * MS)
    assert not safety.command_in_force(T0 + 500 * MS, T0, T0 + 101 * MS, 100 * MS)
    assert safety.command_in_force(T0, T0, T0 + 90 * MS, 100 * MS, check_deadline=False)


@given(st.floats(-40, 40), st.floats(-100, 100))
def test_finger_goals_stay_in_the_stroke_and_hold_never_opens(pos: float, vel: float) -> None:
    lim = safety.Limits.from_hand(HAND)
    for side, closing in (("left", 1.0), ("right", -1.0)):
        lo, hi = lim.stroke(side)
        goal = safety.finger_goal_mm(side, pos, vel, 0.1, lim)
        assert lo <= goal <= hi
        hold = safety.finger_hold_mm(side, pos, vel, lim)
        assert lo <= hold <= hi
        if lo <= pos <= hi:
            assert (hold - pos) * closing >= 0  # never toward open
        for last in (goal, pos - closing * 0.5, pos + closing * 0.5):
            held = safety.finger_hold_mm(side, pos, vel, lim, last_goal_mm=last)
            assert lo <= held <= hi
            if lo <= pos <= hi:
                assert (held - pos) * closing >= 0  # never toward open, whatever the goal
                assert (held - hold) * closing >= 0  # and never less squeeze than without it


def test_a_pressing_finger_keeps_its_squeeze_when_commands_lapse() -> None:
    """A finger stalled on the object 0.3 mm behind its goal (the squeeze in current-based
    position mode) is held at that goal, not at where it stands (which would release the
    grasp force); a finger that was opening is held where it is."""
    lim = safety.Limits.from_hand(HAND)
    assert safety.finger_hold_mm("left", -10.0, 0.0, lim, last_goal_mm=-9.7) == -9.7
    assert safety.finger_hold_mm("right", 10.0, 0.0, lim, last_goal_mm=9.7) == 9.7
    assert safety.finger_hold_mm("left", -10.0, 0.0, lim, last_goal_mm=-10.4) == -10.0
    assert safety.finger_hold_mm("right", 10.0, 0.0, lim, last_goal_mm=10.4) == 10.0


def test_retry_helper_retries_only_what_failed_and_not_permanent_faults() -> None:
    calls = []

    def attempt(pending: set[int]) -> dict[int, str]:
        calls.append(sorted(pending))
        return {i: ("!range" if i == 3 else "timeout") for i in pending if i in (2, 3)}

    assert with_retries([1, 2, 3], attempt, tries=3) == {2: "timeout", 3: "range"}
    assert calls == [[1, 2, 3], [2], [2]]


def test_a_late_status_of_an_earlier_instruction_is_not_read_as_the_value(emu: Emulator) -> None:
    """A write whose reply is late is retried; the first reply then answers the retry and
    the retry's own reply arrives later still, in the middle of the next read. The SDK's
    readNByteTxRx takes any status of the ID, so that packet (no data) gave its CRC byte
    as the value. The bus's read skips a reply whose length is not a read's."""
    bus = SdkBus(emu.port, HAND.motors.baud, tries=2)  # the SDK's own ~34 ms timeout
    dxl_id = IDS["finger_left"]
    try:
        for _ in range(5):
            emu.faults[dxl_id].delay_s = 0.05  # past the SDK's wait: the write is retried
            with contextlib.suppress(BusError):
                bus.write(dxl_id, "led", 1)
            emu.faults[dxl_id].delay_s = 0.0
            try:
                value = bus.read(dxl_id, "hardware_error_status")
            except BusError:
                continue  # the stale reply was skipped and the real one timed out: honest
            assert value == 0  # never a CRC byte taken for the value
            time.sleep(0.2)  # let the stragglers go before the next round
            bus.port.clearPort()
    finally:
        bus.close()


# -- start-up ------------------------------------------------------------------------------
def test_startup_configures_every_motor(emu: Emulator, bridge: MotorBridge) -> None:
    for role in IDS:
        assert reg(emu, role, "return_delay_time") == 0
        assert reg(emu, role, "torque_enable") == 1
        assert reg(emu, role, "profile_acceleration") == J[role].mm_s2_to_acc_units(
            HAND.finger.max_acc_mm_s2 if role.startswith("finger") else HAND.belt.max_acc_mm_s2
        )
    for role in ("finger_left", "finger_right"):
        assert reg(emu, role, "operating_mode") == FINGER_MODE
        current = math.floor(units.finger_current_limit_ma(HAND))  # never above the force cap
        assert reg(emu, role, "current_limit") == reg(emu, role, "goal_current") == current
    for role in ("belt_left", "belt_right"):
        assert reg(emu, role, "operating_mode") == ct.MODE_VELOCITY
        assert reg(emu, role, "goal_velocity") == 0


def test_missing_or_wrong_motor_is_named(emu: Emulator) -> None:
    bus = SdkBus(emu.port, HAND.motors.baud, tries=2, rx_timeout_ms=RX_TIMEOUT_MS)
    emu.faults[IDS["belt_left"]].absent = True
    with pytest.raises(StartupError, match=rf"belt_left motor \(ID {IDS['belt_left']}\)"):
        MotorBridge(bus, HAND).start()
    emu.faults[IDS["belt_left"]].absent = False
    emu.motors[IDS["finger_right"]].set("model_number", 1190)  # an XL330-M077
    with pytest.raises(StartupError, match=r"finger_right .* model 1190, expected 1200"):
        MotorBridge(bus, HAND).start()
    bus.close()


# -- cycles --------------------------------------------------------------------------------
def test_one_cycle_reads_state_and_writes_goals(emu: Emulator, bridge: MotorBridge) -> None:
    rep = bridge.cycle(T0)
    assert rep.faults == {} and rep.holding
    s = rep.state
    assert s.finger_pos_mm == LR(-20.0, 20.0) and s.belt_pos_mm == LR(0.0, 0.0)
    assert s.torque_enabled and s.hw_error == [0, 0, 0, 0]
    assert bridge.submit(cmd(fl=2.0, fr=-2.0, bl=-10.0, br=10.0), T0) is None
    rep = bridge.cycle(T0 + 10 * MS)
    assert not rep.holding
    # belts: +Y surface speed; direction -1 on the right motor flips the sign on the wire
    assert reg(emu, "belt_left", "goal_velocity") == J["belt_left"].mm_s_to_vel_units(-10.0) < 0
    assert reg(emu, "belt_right", "goal_velocity") == J["belt_right"].mm_s_to_vel_units(10.0) < 0
    # fingers: goal one command-timeout plus the braking distance ahead, Profile Velocity = |v|
    left_goal = J["finger_left"].pulses_to_mm(reg(emu, "finger_left", "goal_position"))
    ahead = 2.0 * 0.1 + 2.0**2 / (2 * HAND.finger.max_acc_mm_s2)  # horizon + braking
    assert left_goal == pytest.approx(-20.0 + ahead, abs=0.01)
    assert reg(emu, "finger_left", "profile_velocity") == J["finger_left"].speed_to_profile_units(
        2.0
    )
    right_goal = J["finger_right"].pulses_to_mm(reg(emu, "finger_right", "goal_position"))
    assert right_goal == pytest.approx(20.0 - ahead, abs=0.01)


def test_the_state_reports_when_the_motors_were_first_given_each_command(
    emu: Emulator, bridge: MotorBridge
) -> None:
    """HandState.command_stamp_ns / command_applied_ns: the newest command written and when
    the cycle that first wrote it had written it (after its read), so the controller can
    measure the loop's delay (exposure to goals written). A command that lapses is not
    written and does not count."""
    s = bridge.cycle(T0).state
    assert (s.command_stamp_ns, s.command_applied_ns) == (0, 0)

    def written_within(rep, now: int) -> bool:  # after the cycle began, by its write's end
        return now <= rep.state.command_applied_ns <= now + (rep.read_s + rep.write_s) * 1e9 + 1

    bridge.submit(cmd(bl=5.0, stamp=T0 - 17 * MS), T0)
    first = bridge.cycle(T0 + 3 * MS)
    assert first.state.command_stamp_ns == T0 - 17 * MS and written_within(first, T0 + 3 * MS)
    s = bridge.cycle(T0 + 13 * MS).state  # the same command again: first written as before
    assert (s.command_stamp_ns, s.command_applied_ns) == (
        T0 - 17 * MS,
        first.state.command_applied_ns,
    )
    bridge.submit(cmd(bl=5.0, stamp=T0 + 6 * MS), T0 + 20 * MS)
    rep = bridge.cycle(T0 + 23 * MS)
    assert rep.state.command_stamp_ns == T0 + 6 * MS and written_within(rep, T0 + 23 * MS)
    bridge.submit(cmd(bl=5.0, stamp=T0 + 30 * MS, deadline=T0 + 31 * MS), T0 + 30 * MS)
    s = bridge.cycle(T0 + 33 * MS).state  # past its deadline: held, not written
    assert s.command_stamp_ns == T0 + 6 * MS


def test_out_of_range_commands_never_reach_the_motors(emu: Emulator, bridge: MotorBridge) -> None:
    bridge.submit(cmd(fl=-1e6, fr=1e6, bl=1e6, br=-1e6, deadline=T0 + 10**12), T0)
    bridge.cycle(T0)
    vlim = reg(emu, "belt_left", "velocity_limit")
    assert abs(reg(emu, "belt_left", "goal_velocity")) <= vlim
    assert abs(reg(emu, "belt_right", "goal_velocity")) <= vlim
    assert reg(emu, "finger_left", "profile_velocity") <= reg(emu, "finger_left", "velocity_limit")
    # opening past the stroke: the goal is clamped to the open stop, width <= 60 mm
    lg = J["finger_left"].pulses_to_mm(reg(emu, "finger_left", "goal_position"))
    rg = J["finger_right"].pulses_to_mm(reg(emu, "finger_right", "goal_position"))
    assert lg >= -HAND.geometry.max_width_mm / 2 - 1e-9
    assert rg - lg <= HAND.geometry.max_width_mm + 1e-9
    bad = cmd(bl=5.0)
    msgspec.structs.force_setattr(bad, "belt_vel_mm_s", LR(5.0, math.nan))
    before = emu.stats.by_instruction.get(0x93, 0)
    assert "finite" in bridge.submit(bad, T0)
    assert bridge.counters["commands_rejected"] == 1
    assert bridge.cmd.belt_vel_mm_s.right != bad.belt_vel_mm_s.right  # old command kept
    bridge.cycle(T0 + 1 * MS)
    reg(emu, "belt_left", "goal_velocity")
    assert emu.stats.by_instruction.get(0x93, 0) == before + 1  # one bulk write, finite goals
    assert "not a HandCommand" in bridge.submit({"belt_vel_mm_s": [1, 2]}, T0)
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({**msgspec.to_builtins(cmd()), "deadline_ns": "x"}, HandCommand)


def test_watchdog_stops_belts_and_holds_fingers(emu: Emulator, bridge: MotorBridge) -> None:
    bridge.submit(cmd(fl=3.0, fr=-3.0, bl=20.0, br=20.0, deadline=T0 + 10**12), T0)
    assert not bridge.cycle(T0 + 99 * MS).holding  # within 100 ms of the last command
    assert reg(emu, "belt_left", "goal_velocity") != 0
    rep = bridge.cycle(T0 + 101 * MS)  # absent for more than 100 ms
    assert rep.holding and bridge.counters["watchdog_holds"] == 1
    assert reg(emu, "belt_left", "goal_velocity") == reg(emu, "belt_right", "goal_velocity") == 0
    left = J["finger_left"].pulses_to_mm(reg(emu, "finger_left", "goal_position"))
    right = J["finger_right"].pulses_to_mm(reg(emu, "finger_right", "goal_position"))
    assert left >= -20.0 and right <= 20.0  # held where they are or closing: never open
    # a command past its own deadline is not obeyed either
    bridge.submit(cmd(bl=20.0, deadline=T0 + 130 * MS), T0 + 120 * MS)
    assert not bridge.cycle(T0 + 125 * MS).holding
    assert bridge.cycle(T0 + 131 * MS).holding
    assert reg(emu, "belt_left", "goal_velocity") == 0


# -- faults --------------------------------------------------------------------------------
def test_a_lost_reply_is_retried_and_the_cycle_succeeds(emu: Emulator, bridge: MotorBridge) -> None:
    emu.faults[IDS["finger_right"]].drop_next = 1
    emu.faults[IDS["belt_left"]].corrupt_next = 1
    rep = bridge.cycle(T0)
    assert rep.faults == {} and rep.state.healthy()
    assert emu.stats.dropped == 1


def health(rep, role: str):
    return rep.state.health[units.ROLES.index(role)]


def test_an_absent_motor_holds_the_whole_hand_and_recovers_by_policy(
    emu: Emulator, bridge: MotorBridge
) -> None:
    """A motor that stops answering: the state keeps coming with that motor stale, then
    in fault after a command's validity; the hand holds (both belts, not only that one),
    and moves again only after RECOVER_AFTER_CYCLES clean cycles."""
    go = cmd(bl=20.0, br=20.0, deadline=T0 + 10**12)
    bridge.submit(go, T0)
    assert not bridge.cycle(T0).holding
    emu.faults[IDS["belt_right"]].absent = True
    rep = bridge.cycle(T0 + MS)
    assert rep.state is not None and rep.state.motor_ok == [True, True, True, False]
    h = health(rep, "belt_right")
    assert h.state == "stale" and "no status packet" in h.reason and h.age_ms == 1.0
    assert rep.holding  # stale is not ok: no motion on a motor we cannot see
    assert reg(emu, "belt_left", "goal_velocity") == 0  # the other belt stopped too
    assert bridge.counters["fault:belt_right"] == 1
    bridge.submit(go, T0 + 101 * MS)
    rep = bridge.cycle(T0 + 101 * MS)
    h = health(rep, "belt_right")
    assert h.state == "fault" and h.age_ms == 101.0 and "no good read within 100 ms" in h.reason
    assert not rep.state.healthy()
    emu.faults[IDS["belt_right"]].absent = False
    t = T0 + 102 * MS
    cycles = 0
    while cycles < 3 * RECOVER_AFTER_CYCLES:
        bridge.submit(go, t)
        rep = bridge.cycle(t)
        t += 10 * MS
        cycles += 1
        if not rep.holding:
            break
    # the slow cycles around the outage also count against it (a degraded bus)
    assert cycles >= RECOVER_AFTER_CYCLES
    assert rep.state.healthy() and rep.faults == {}
    assert reg(emu, "belt_left", "goal_velocity") != 0


def test_persistent_corruption_and_late_replies_are_faults(
    emu: Emulator, bridge: MotorBridge
) -> None:
    emu.faults[IDS["finger_left"]].corrupt_next = 10
    rep = bridge.cycle(T0)
    assert rep.faults["finger_left"] == "corrupt status packet (CRC)"
    emu.faults[IDS["finger_left"]].corrupt_next = 0
    # later than every try's timeout together (the bridge fixture's bus makes 3 tries)
    emu.faults[IDS["belt_left"]].delay_s = 5 * RX_TIMEOUT_MS / 1000
    rep = bridge.cycle(T0 + MS)
    assert "no status packet" in rep.faults["belt_left"]
    emu.faults[IDS["belt_left"]].delay_s = 0.0
    bridge.bus.port.clearPort()
    # The late replies held the bus for longer than the watchdog: the other motors may
    # have stopped on their own meanwhile; either way the bridge recovers them.
    t = T0 + 2 * MS
    for _ in range(3 * RECOVER_AFTER_CYCLES):
        rep = bridge.cycle(t)
        t += 10 * MS
        if rep.state.healthy():
            break
    assert [h.state for h in rep.state.health] == ["ok"] * 4, rep.state.health


def test_overload_needs_a_reboot_and_torque_is_reported_as_read(
    emu: Emulator, bridge: MotorBridge
) -> None:
    """A shutdown error turns the motor's torque off until a reboot: the bridge holds the
    hand, reports the torque it read, does not call the motor recovered when the bits
    clear, and a reboot (belts only) brings it back through the recovery cycles."""
    bridge.submit(cmd(bl=20.0, br=20.0, deadline=T0 + 10**12), T0)
    bridge.cycle(T0)
    emu.set_hardware_error(IDS["belt_left"], ct.HW_OVERLOAD)
    rep = bridge.cycle(T0 + MS)
    h = health(rep, "belt_left")
    assert h.state == "fault" and h.needs_reboot and "overload" in h.reason
    assert not h.torque_on and not rep.state.torque_enabled
    assert rep.holding and reg(emu, "belt_right", "goal_velocity") == 0
    emu.command(f"clear {IDS['belt_left']}")  # the cause went away, the torque did not return
    rep = bridge.cycle(T0 + 2 * MS)
    h = health(rep, "belt_left")
    assert h.state == "fault" and h.needs_reboot and not rep.state.torque_enabled
    assert "torque found off" in h.reason
    assert "turn count" in bridge.reboot(["finger_left"])["finger_left"]
    assert bridge.reboot() == {}  # what needs it: belt_left
    assert reg(emu, "belt_left", "torque_enable") == 1
    assert reg(emu, "belt_left", "bus_watchdog") == bridge.watchdog_units
    t = T0 + 3 * MS
    for _ in range(RECOVER_AFTER_CYCLES):
        rep = bridge.cycle(t)
        t += 10 * MS
    assert rep.state.healthy() and rep.state.torque_enabled


def test_a_motor_that_lost_power_is_a_fault_that_needs_a_reboot(
    emu: Emulator, bridge: MotorBridge
) -> None:
    """A brown-out restarts a motor: its RAM is back to defaults (torque off, watchdog 0,
    profiles gone) though it answers as before. Read every cycle, that is a fault."""
    bridge.submit(cmd(bl=20.0, br=20.0, deadline=T0 + 10**12), T0)
    bridge.cycle(T0)
    with emu.lock:
        emu.motors[IDS["belt_right"]].reboot(emu.clock())
    rep = bridge.cycle(T0 + MS)
    h = health(rep, "belt_right")
    assert h.state == "fault" and h.needs_reboot and not h.torque_on
    assert rep.holding and not rep.state.torque_enabled
    assert reg(emu, "belt_left", "goal_velocity") == 0


def test_the_bus_watchdog_is_armed_cleared_at_start_and_disarmed_at_stop(emu: Emulator) -> None:
    bus = SdkBus(emu.port, HAND.motors.baud, tries=3, rx_timeout_ms=RX_TIMEOUT_MS)
    try:
        m = emu.motors[IDS["belt_left"]]
        with emu.lock:  # left by a bridge that died with torque on
            m.set("bus_watchdog", -1)
        b = MotorBridge(bus, HAND, clock=lambda: T0)
        b.start()
        assert b.watchdog_units == math.ceil(HAND.motors.command_timeout_ms / 20)
        for role, i in IDS.items():  # the belts' armed; the fingers' not (bridge docstring)
            armed = b.watchdog_units if role.startswith("belt") else 0
            assert emu.motors[i].get("bus_watchdog") == armed, role
        b.stop()
        assert all(emu.motors[i].get("bus_watchdog") == 0 for i in IDS.values())
    finally:
        bus.close()


def test_a_watchdog_expiry_while_running_is_cleared_and_recovered(
    emu: Emulator, bridge: MotorBridge
) -> None:
    """The bridge stalled longer than the watchdog: the motors stopped on their own and
    locked their goals. The bridge sees -1, holds, unlocks and re-arms."""
    with emu.lock:
        emu.motors[IDS["belt_right"]]._trip_watchdog()
    rep = bridge.cycle(T0)
    h = health(rep, "belt_right")
    assert h.state == "fault" and "watchdog expired" in h.reason and not h.needs_reboot
    assert reg(emu, "belt_right", "bus_watchdog") == bridge.watchdog_units
    assert bridge.counters["watchdog_expiries"] == 1


def test_a_slow_bus_is_a_reported_fault() -> None:
    """Cycles at 25 Hz on a 100 Hz bridge (a motor replying 40 ms late): every motor in
    fault, the hand holding, instead of belts stuttering on a lapsing watchdog."""
    with emulated_hand((-20.0, 20.0)) as emu:
        bus = SdkBus(emu.port, HAND.motors.baud, rx_timeout_ms=RX_TIMEOUT_MS)
        b = MotorBridge(bus, HAND, clock=lambda: T0, rate_hz=100.0)
        b.start()
        t = T0
        for _ in range(12):
            b.submit(cmd(bl=20.0, br=20.0, stamp=t, deadline=t + 10**12), t)
            rep = b.cycle(t)
            t += 40 * MS
        assert rep.holding
        assert all("bus degraded: 25 cycles/s < 50" in h.reason for h in rep.state.health)
        bus.close()


def test_shutdown_stops_belts_holds_fingers_and_keeps_torque(
    emu: Emulator, bridge: MotorBridge
) -> None:
    bridge.submit(cmd(bl=20.0, br=-20.0, deadline=T0 + 10**12), T0)
    bridge.cycle(T0)
    assert bridge.stop() == {}
    assert reg(emu, "belt_left", "goal_velocity") == reg(emu, "belt_right", "goal_velocity") == 0
    assert HAND.motors.shutdown_torque == "hold"
    assert all(reg(emu, r, "torque_enable") == 1 for r in IDS)


def test_the_last_goal_is_only_what_was_written_and_start_forgets_it() -> None:
    """The hold keeps the last goal *written* under a command: a goal whose bulk write
    failed is not it, and a new start() holds where the fingers are, not at a goal of an
    earlier session."""
    with emulated_hand((-20.0, 20.0)) as emu:
        bus = SdkBus(emu.port, HAND.motors.baud, rx_timeout_ms=RX_TIMEOUT_MS)
        bridge = MotorBridge(bus, HAND)
        bridge.start()
        now = time.time_ns()
        cmd = HandCommand(Header(1, now), LR(3.0, -3.0), LR(0.0, 0.0), now + 10**9)
        bridge.submit(cmd, now)
        bridge.cycle(now)
        written = dict(bridge.last_goal_mm)
        assert set(written) == {"finger_left", "finger_right"}
        assert written["finger_left"] > -20.0 and written["finger_right"] < 20.0  # closing
        real_write = bus.bulk_write

        def failing(writes):  # the adapter drops out for one cycle
            raise BusError("bulk write", {1: "no status (test)"})

        bus.bulk_write = failing
        later = HandCommand(Header(2, now), LR(6.0, -6.0), LR(0.0, 0.0), now + 10**9)
        bridge.submit(later, now + 10**7)
        bridge.cycle(now + 10**7)
        assert bridge.last_goal_mm == written  # the failed goal did not replace it
        bus.bulk_write = real_write
        bridge.start()
        assert bridge.last_goal_mm == {}
        bus.close()
