"""The hardware-in-the-loop coupling: goal registers -> simulator velocities, simulator
state -> present registers, and the real motor bridge driving the simulator through the
real dynamixel_sdk on the pty (no Zenoh)."""

from __future__ import annotations

import math

import pytest

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import units
from beltgrip.dynamixel.bridge import MotorBridge
from beltgrip.dynamixel.bus import SdkBus
from beltgrip.dynamixel.hil import HilSim, joint_velocity, present_registers
from beltgrip.hand import load_hand
from beltgrip.schemas.messages import LR, HandCommand, HandState, Header
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator

HAND = load_hand()
J = units.joints(HAND)
PULSE_MM = {r: j.mm_per_rev / j.pulses_per_rev for r, j in J.items()}


def goals(**kw: int) -> dict[str, int]:
    base = {
        "operating_mode": ct.MODE_VELOCITY,
        "torque_enable": 1,
        "goal_position": 0,
        "goal_velocity": 0,
        "goal_current": 0,
        "profile_velocity": 0,
        "profile_acceleration": 0,
        "homing_offset": 0,
        "velocity_limit": HAND.motor.velocity_limit,
    }
    return {**base, **kw}


def test_velocity_mode_applies_direction_and_velocity_limit() -> None:
    jr, jl = J["belt_right"], J["belt_left"]
    unit = jr.mm_s_per_unit()
    # belt_right turns the other way (direction -1): +69 units is -69 units of surface speed
    assert joint_velocity(goals(goal_velocity=69), jr, 0.0, HAND)[0] == pytest.approx(-69 * unit)
    assert joint_velocity(goals(goal_velocity=69), jl, 0.0, HAND)[0] == pytest.approx(69 * unit)
    capped = joint_velocity(goals(goal_velocity=400, velocity_limit=100), jl, 0.0, HAND)[0]
    assert capped == pytest.approx(100 * unit)
    assert joint_velocity(goals(goal_velocity=69, torque_enable=0), jl, 0.0, HAND)[0] == 0.0


def test_position_profile_ramps_cruises_and_settles_on_the_goal() -> None:
    j = J["finger_right"]  # direction -1: closing (-X) is positive pulses
    unit = j.mm_s_per_unit()
    T = 1 / 43.6
    here, goal = 20.0, 19.0
    g = goals(operating_mode=ct.MODE_CURRENT_BASED_POSITION, goal_position=j.mm_to_pulses(goal),
              profile_velocity=200, profile_acceleration=168)  # fmt: skip
    a = j.acc_units_to_mm_s2(168)
    v, prof = joint_velocity(g, j, here, HAND, None, T)  # torque just on: from rest, here
    assert v == pytest.approx(-a * T, rel=0.05)  # ramping at Profile Acceleration, toward -X
    speeds = []
    for _ in range(200):
        v, prof = joint_velocity(g, j, here, HAND, prof, T)  # the shaft is blocked at `here`
        speeds.append(v)
    assert min(speeds) == pytest.approx(-200 * unit)  # cruises at Profile Velocity
    # the profile runs to the goal whatever the shaft does, and stays there at rest: no
    # hunting around the goal
    assert prof.pos_mm == pytest.approx(j.pulses_to_mm(g["goal_position"]))
    assert speeds[-50:] == [0.0] * 50
    # Profile Velocity 0 means Velocity Limit, as on the motor
    far = {**g, "profile_velocity": 0, "goal_position": j.mm_to_pulses(5.0)}
    p = None
    for _ in range(20):  # 0.46 s: past the 0.17 s ramp to the top speed
        v, p = joint_velocity(far, j, here, HAND, p, T)
    assert v == pytest.approx(-HAND.motor.velocity_limit * unit)
    # torque off or a mode without a load model: no motion, no profile
    assert joint_velocity({**g, "torque_enable": 0}, j, here, HAND, prof, T) == (0.0, None)
    assert joint_velocity({**g, "operating_mode": ct.MODE_CURRENT}, j, here, HAND, prof, T) == (
        0.0, None
    )  # fmt: skip


def test_present_registers_read_back_through_the_bridge_conversions() -> None:
    state = HandState(
        header=Header(3, 0),
        finger_pos_mm=LR(-13.9413, 13.9413),
        finger_vel_mm_s=LR(0.52, -0.52),
        belt_pos_mm=LR(-13.16, 13.16),
        belt_vel_mm_s=LR(-9.93, 9.93),
        current_ma=[0.0] * 4,
        hw_error=[0] * 4,
        torque_enabled=True,
    )
    homing = {"finger_left": 100, "belt_right": -50}
    regs = present_registers(state, (4.0, -4.0), J, HAND, homing)
    pos = {"finger_left": -13.9413, "finger_right": 13.9413, "belt_left": -13.16,
           "belt_right": 13.16}  # fmt: skip
    vel = {"finger_left": 0.52, "finger_right": -0.52, "belt_left": -9.93, "belt_right": 9.93}
    for role, j in J.items():
        present = round(regs[role].pos_pulses) + homing.get(role, 0)  # Present Position
        assert abs(j.pulses_to_mm(present) - pos[role]) <= PULSE_MM[role]
        vel_units = round(regs[role].vel_pulses_s / (0.229 * 4096 / 60))
        assert abs(j.vel_units_to_mm_s(vel_units) - vel[role]) <= j.mm_s_per_unit()
    # 4 N on each carriage, closing: the same current, in each motor's own sense
    ma = units.finger_current_limit_ma(HAND) * 4.0 / HAND.finger.force_limit_n
    assert regs["finger_left"].current_units == pytest.approx(ma)
    assert regs["finger_right"].current_units == pytest.approx(ma)  # -4 N x direction -1
    assert regs["belt_left"].current_units == 0.0


def test_a_period_in_parts_keeps_the_registers_current_and_takes_a_goal_from_its_part() -> None:
    """HilSim.step_part (the real-time node's stepping): the present registers follow the
    belt within the period, the frame is due only after its last part, and a Goal
    Velocity written between two parts is the command of the next part."""
    sim = Simulator(HAND, sample("square"), SimParams(), seed=0)
    hil = HilSim(HAND, sim)
    belt = hil.motor("belt_left")
    with hil.emulator.lock:
        belt.set("operating_mode", ct.MODE_VELOCITY)  # as the bridge's start-up leaves it
        belt.set("torque_enable", 1)
    pos0 = belt.get("present_position")
    assert not hil.step_part(10)
    assert hil.last_command.belt_vel_mm_s.left == 0.0
    assert belt.get("present_position") == pos0 and sim.seq == 0
    with hil.emulator.lock:
        belt.set("goal_velocity", 100)  # as a Bulk Write between two parts
    assert not hil.step_part(10)
    want = J["belt_left"].vel_units_to_mm_s(100)
    assert hil.last_command.belt_vel_mm_s.left == pytest.approx(want)
    assert belt.get("present_position") != pos0 and sim.seq == 0  # within the period
    while not hil.step_part(10):
        pass
    assert sim.seq == 1 and sim.sub_step == 0


def _cmd(seq: int, belt: float, finger: float, now: int) -> HandCommand:
    return HandCommand(Header(seq, now), LR(finger, -finger), LR(-belt, belt), now + 10**9)


def _w(s: HandState) -> float:
    return s.finger_pos_mm.right - s.finger_pos_mm.left


def _extent_mm(sim: Simulator) -> float:
    """The object's true extent along X (mm): what the fingers must span."""
    th = sim.object_pose_mm()[2]
    xs = [x * math.cos(th) - y * math.sin(th) for x, y in sim.obj.outline_mm]
    return max(xs) - min(xs)


def test_bridge_drives_the_simulator_over_the_real_protocol() -> None:
    sim = Simulator(HAND, sample("square", "large"), SimParams())
    start = sim.hand_state()
    theta0 = sim.truth().theta_rad
    force0 = abs(sim.grasp_force_n()[0])

    # Lock-step: one bridge cycle per simulator step, on the simulator's clock (the
    # emulator's watchdog, the bridge's command timeout and bus rate alike), so a machine
    # slower than real time is not a stalled bridge.
    def sim_ns() -> int:
        return round(sim.sim_time_s * 1e9)

    with HilSim(HAND, sim, clock=lambda: sim.sim_time_s) as hil:
        bus = SdkBus(hil.port, HAND.motors.baud, rx_timeout_ms=20)
        rate_hz = 1.0 / sim.params.control_period_s
        bridge = MotorBridge(bus, HAND, clock=sim_ns, rate_hz=rate_hz)
        first = bridge.start()
        assert hil.torque_on()
        # the bridge starts from the simulator's grasp, not from pulse 0
        for a, b in ((first.finger_pos_mm.left, start.finger_pos_mm.left),
                     (first.finger_pos_mm.right, start.finger_pos_mm.right)):  # fmt: skip
            assert abs(a - b) <= PULSE_MM["finger_left"]
        # stream: belts turn the object CCW, fingers close slowly
        for k in range(25):
            bridge.submit(_cmd(k, 10.0, 3.0, now=sim_ns()))
            bridge.cycle()
            applied = hil.step()
        state = bridge.cycle().state
        assert state is not None
        quantized = J["belt_left"].mm_s_per_unit() * round(10.0 / J["belt_left"].mm_s_per_unit())
        assert applied.belt_vel_mm_s.left == pytest.approx(-quantized)
        assert applied.belt_vel_mm_s.right == pytest.approx(quantized)
        # the fingers closed onto the object: narrower, squeezing harder (a profile that has
        # reached its goal ahead of a blocked finger commands 0, so the last command's
        # finger speed is not the test)
        now = sim.hand_state()
        assert _w(now) < _w(start) - 0.05, (_w(now), _w(start))
        assert abs(sim.grasp_force_n()[0]) > force0 + 0.5, (sim.grasp_force_n(), force0)
        truth = sim.hand_state()
        # what the bridge reads over the protocol is the simulator's state
        assert abs(state.finger_pos_mm.left - truth.finger_pos_mm.left) <= PULSE_MM["finger_left"]
        assert abs(state.belt_pos_mm.right - truth.belt_pos_mm.right) <= PULSE_MM["belt_right"]
        assert state.belt_vel_mm_s.right == pytest.approx(quantized)
        assert sim.truth().theta_rad > theta0 + math.radians(3)  # the belts turned it CCW
        # commands stop: past the 100 ms arrival timeout the bridge holds
        # (the bridge keeps cycling: a bridge silent for that long trips the bus watchdog)
        quiet_until = sim_ns() + (HAND.motors.command_timeout_ms + 50) * 1_000_000
        while sim_ns() < quiet_until:
            bridge.cycle()
            hil.step()
        width = truth.finger_pos_mm.right - truth.finger_pos_mm.left
        extent = _extent_mm(sim)
        squeeze = sum(abs(f) for f in sim.grasp_force_n())
        for _ in range(20):
            report = bridge.cycle()
            applied = hil.step()
        assert report.holding
        assert applied.belt_vel_mm_s == LR(0.0, 0.0)
        after = sim.hand_state()
        assert after.belt_vel_mm_s == LR(0.0, 0.0)
        assert applied.finger_vel_mm_s == LR(0.0, 0.0)  # the profile settled: no hunting
        # not opened, and the squeeze kept: the hold is the last goal, which the pressing
        # finger sits behind (a hold at the measured position gave that position error
        # back and the grip fell).
        for role in ("finger_left", "finger_right"):
            assert bridge.hold_goal_mm[role] == pytest.approx(bridge.last_goal_mm[role])
        # The belts ramp down at their acceleration limit and turn the square on a little
        # as they do (held by static friction, it follows them), so its extent across the
        # grasp grows: the width may grow by as much, not more.
        grown = max(0.0, _extent_mm(sim) - extent)
        assert after.finger_pos_mm.right - after.finger_pos_mm.left <= width + grown + 0.1
        assert sum(abs(f) for f in sim.grasp_force_n()) >= 0.8 * squeeze, (
            sim.grasp_force_n(),
            squeeze,
        )
        tr = sim.truth()
        assert tr.status == "running" and tr.contact_left and tr.contact_right
        # the bus vanishing (emulator gone, as an unplugged adapter) is a fault, not a crash
        hil.close()
        lost = bridge.cycle()
        assert lost.faults and not lost.state.healthy() and lost.holding
        bus.close()
