"""Hardware in the loop: the simulator's four motors as emulated Dynamixels on a pty.

The simulator (beltgrip.sim.simulator) takes finger and belt *velocities* once per control
period; the real motors take *register writes* over Protocol 2.0. `HilSim` joins the two
so the unmodified motor bridge (beltgrip.dynamixel.bridge, real dynamixel_sdk) drives the
simulated hand across the real serial protocol:

    bridge --Sync Read / Bulk Write--> pty --> Emulator (physics off)
                                                 | goal registers        ^ present registers
                                                 v                       |
                                       command_from_goals  ->  Simulator.step  ->  present_registers

Per control period (`HilSim.step`), or per part of one (`HilSim.step_part`, a few ms:
what the real-time node does): read every motor's goal registers (under the emulator's
lock, so a half-applied Bulk Write is never seen), turn them into the velocities the
motor's own controller would produce (`joint_velocity`), step the simulator that long,
and write its new state into the present registers. The present registers therefore
hold the state at the end of the last step (a zero-order hold: 23 ms a period at
43.6 Hz, 5 ms a part), where the real motors' registers follow the shaft within a
millisecond. The bridge's finger goals lead the present position by the 100 ms command
horizon, so even a period's lag shortens the lead by at most a quarter; it does not
change what the fingers do.

What the coupling applies from the control table, and what it does not:
- Torque Enable 0: the joint does not move (as Motor's own motion model).
- Velocity mode (belts): Goal Velocity, capped by Velocity Limit.
- Position modes (fingers: current-based position): the motor's trapezoidal profile
  toward Goal Position (Profile Velocity, 0 = Velocity Limit; Profile Acceleration),
  kept as a reference state of its own (`Profile`) that starts at the present position
  when torque comes on; the simulator's finger is commanded the profile's velocity, and
  lags the profile only when it is blocked (pressing on the object at the force limit).
- Accelerations: the simulator slews every joint at the hand file's acceleration limits,
  which are the values the bridge writes as Profile Acceleration (one rounded unit apart);
  the register shapes the finger profile and is not applied a second time to the belts.
- Goal Current / Current Limit: the simulator bounds the finger force at the hand file's
  force_limit_n, the force the bridge's current limit is derived from
  (units.finger_current_limit_ma), so the bound is the same; a different register value
  is not applied. Present Current is the simulator's finger force through the same
  lead-screw relation; the belts report 0 (they are kinematic in the simulator).
- Current and PWM modes: no motion (the simulator has no torque input), as Motor's model.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import units
from beltgrip.dynamixel.emulator import Emulator
from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import LR, HandCommand, HandState, Header
from beltgrip.sim.simulator import Simulator

POSITION_MODES = (ct.MODE_POSITION, ct.MODE_EXTENDED_POSITION, ct.MODE_CURRENT_BASED_POSITION)


@dataclass(frozen=True)
class Present:
    """One motor's present registers as the emulator's Motor.set_present takes them."""

    pos_pulses: float  # before Homing Offset (Motor.pos)
    vel_pulses_s: float
    current_units: float


def _pulses_f(j: units.Joint, mm: float) -> float:
    """Joint position (mm) as motor pulses, unrounded (Joint.mm_to_pulses rounds)."""
    return j.direction * (mm - j.zero_mm) * j.pulses_per_rev / j.mm_per_rev


def _pulses_s(j: units.Joint, mm_s: float) -> float:
    return j.direction * mm_s * j.pulses_per_rev / j.mm_per_rev


@dataclass(frozen=True)
class Profile:
    """A position-mode motor's profile reference (the XL330's Position / Velocity
    Trajectory, addresses 140 / 136): where the profile generator is, not where the shaft
    is. It starts at the present position when torque comes on and runs toward Goal
    Position whatever the shaft does; a shaft that is blocked (a finger pressing on the
    object) lags it at the current limit, as in current-based position mode."""

    pos_mm: float
    vel_mm_s: float = 0.0


def profile_step(
    prof: Profile, goal_mm: float, vmax: float, acc: float, dt: float, tol_mm: float
) -> Profile:
    """Advance a trapezoidal position profile by `dt` (1 ms sub-steps, as Motor's model).

    Velocity-based profile: accelerate at `acc` toward the goal up to `vmax`, brake at
    `acc` so that it stops on the goal: the target speed is min(vmax, sqrt(2 acc |e|)).
    Within `tol_mm` of the goal and slow enough to stop in one sub-step, it is at the goal
    with speed 0, and stays there. Why a profile state and not the braking law on the
    present position: applied once per 23 ms control period through the simulator's own
    velocity slew, that law overshoots whenever |e| < 2 acc T^2 (0.04 mm) and the finger
    hunts around its goal (+-0.05 mm, +-1.5 mm/s measured); the motor's profile runs at
    1 kHz and settles.
    """
    steps = max(1, math.ceil(dt / 0.001))
    h = dt / steps
    pos, vel = prof.pos_mm, prof.vel_mm_s
    for _ in range(steps):
        err = goal_mm - pos
        if abs(err) <= max(abs(vel) * h, tol_mm) and abs(vel) <= acc * h + 1e-9:
            return Profile(goal_mm, 0.0)
        target = math.copysign(min(vmax, math.sqrt(2.0 * acc * abs(err))), err)
        dv = target - vel
        vel = target if abs(dv) <= acc * h else vel + math.copysign(acc * h, dv)
        pos += vel * h
    return Profile(pos, vel)


def joint_velocity(
    goals: dict[str, int],
    j: units.Joint,
    present_mm: float,
    hand: HandConfig,
    profile: Profile | None = None,
    dt: float = 0.0,
) -> tuple[float, Profile | None]:
    """The joint velocity (mm/s, hand-frame sign) the motor's controller produces over the
    next `dt` for its goal registers `goals` (Motor.goals() plus `velocity_limit`), and
    the position profile's new state (None outside the position modes).

    Velocity mode: Goal Velocity, capped at Velocity Limit. Position modes: the velocity
    of the profile (`profile_step`) at the end of the period: toward Goal Position at
    Profile Velocity (0 means Velocity Limit, as on the motor), braking at Profile
    Acceleration (0 means the hand file's limit) to stop on the goal. `profile` None
    (torque just came on) starts it at `present_mm`, at rest. Torque off, or the current /
    PWM modes: 0.
    """
    if goals["torque_enable"] != 1:
        return 0.0, None
    unit = j.mm_s_per_unit()
    vlim = goals["velocity_limit"] * unit
    mode = goals["operating_mode"]
    if mode == ct.MODE_VELOCITY:
        v = j.vel_units_to_mm_s(goals["goal_velocity"])
        return max(-vlim, min(vlim, v)), None
    if mode not in POSITION_MODES:
        return 0.0, None
    pv = goals["profile_velocity"] * unit
    vmax = min(pv, vlim) if pv > 0 else vlim
    acc_units = goals["profile_acceleration"]
    finger = j.role.startswith("finger")
    acc_max = hand.finger.max_acc_mm_s2 if finger else hand.belt.max_acc_mm_s2
    acc = j.acc_units_to_mm_s2(acc_units) if acc_units else acc_max
    tol = 0.5 * j.mm_per_rev / j.pulses_per_rev  # half a pulse: a position is whole pulses
    start = profile if profile is not None else Profile(present_mm)
    new = profile_step(start, j.pulses_to_mm(goals["goal_position"]), vmax, acc, dt, tol)
    return new.vel_mm_s, new


def command_from_goals(
    goals: dict[str, dict[str, int]],
    present_mm: dict[str, float],
    joints: dict[str, units.Joint],
    hand: HandConfig,
    header: Header,
    period_ns: int,
    profiles: dict[str, Profile | None],
) -> tuple[HandCommand, dict[str, Profile | None]]:
    """The simulator command for the next `period_ns` (a control period, or the part of
    one that HilSim.step_part advances) from every motor's goal registers, by role
    (finger_left, finger_right, belt_left, belt_right), and the position profiles' new
    states. The deadline is `period_ns` after the header's stamp: the command is built
    for exactly this step."""
    v, new = {}, {}
    for r in units.ROLES:
        v[r], new[r] = joint_velocity(
            goals[r], joints[r], present_mm[r], hand, profiles.get(r), period_ns * 1e-9
        )
    cmd = HandCommand(
        header=header,
        finger_vel_mm_s=LR(v["finger_left"], v["finger_right"]),
        belt_vel_mm_s=LR(v["belt_left"], v["belt_right"]),
        deadline_ns=header.stamp_ns + period_ns,
        phase="hil",
    )
    return cmd, new


def present_registers(
    state: HandState,
    finger_force_n: tuple[float, float],
    joints: dict[str, units.Joint],
    hand: HandConfig,
    homing_offset: dict[str, int],
) -> dict[str, Present]:
    """Every motor's present registers from the simulator's hand state, by role.

    Positions and velocities go through the same joint conversions the bridge uses to read
    them back (units.joints), so the bridge reads the simulator's state to within one
    pulse (0.001 mm finger, 0.009 mm belt) and one velocity unit. Present Position is
    Motor.pos + Homing Offset, so the offset is taken off here. Finger current: the force
    on the carriage (N, +X) through the lead screw, I = F x finger_current_limit_ma /
    force_limit_n (the relation units.finger_current_limit_ma defines), in the motor's
    sense (direction) and control-table units; belts: 0.
    """
    ma_per_n = units.finger_current_limit_ma(hand) / hand.finger.force_limit_n
    pos = {
        "finger_left": state.finger_pos_mm.left,
        "finger_right": state.finger_pos_mm.right,
        "belt_left": state.belt_pos_mm.left,
        "belt_right": state.belt_pos_mm.right,
    }
    vel = {
        "finger_left": state.finger_vel_mm_s.left,
        "finger_right": state.finger_vel_mm_s.right,
        "belt_left": state.belt_vel_mm_s.left,
        "belt_right": state.belt_vel_mm_s.right,
    }
    force = {"finger_left": finger_force_n[0], "finger_right": finger_force_n[1]}
    out = {}
    for role, j in joints.items():
        cur_ma = force.get(role, 0.0) * ma_per_n
        out[role] = Present(
            pos_pulses=_pulses_f(j, pos[role]) - homing_offset.get(role, 0),
            vel_pulses_s=_pulses_s(j, vel[role]),
            current_units=j.direction * cur_ma / hand.motor.current_unit_ma,
        )
    return out


class HilSim:
    """A Simulator whose four motors are emulated Dynamixels on a pty (module docstring).

    `start()` begins answering packets; `step()` advances one control period; `port` is
    the pty's path (and `link`, if given, a symlink to it that a pipeline can name).
    """

    def __init__(
        self,
        hand: HandConfig,
        sim: Simulator,
        link: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.hand = hand
        self.sim = sim
        self.joints = units.joints(hand)
        self.ids = {role: j.dxl_id for role, j in self.joints.items()}
        first = present_registers(sim.hand_state(), sim.grasp_force_n(), self.joints, hand, {})
        # The motors exist at the simulator's pose before the bus answers its first packet,
        # so the bridge's start-up reads (and holds) the grasp, never pulse 0.
        self.emulator = Emulator(
            self.ids.values(),
            positions={self.ids[r]: p.pos_pulses for r, p in first.items()},
            clock=clock,
            link=link,
            baud=hand.motors.baud,
        )
        for m in self.emulator.motors.values():
            m.physics = False
        self.period_ns = int(round(sim.params.control_period_s * 1e9))
        self.last_command: HandCommand | None = None
        self.profiles: dict[str, Profile | None] = {r: None for r in self.ids}
        self._sync_present()

    @property
    def port(self) -> str:
        return self.emulator.port

    def start(self) -> HilSim:
        self.emulator.start()
        return self

    def close(self) -> None:
        self.emulator.close()

    def __enter__(self) -> HilSim:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def motor(self, role: str):  # -> emulator.Motor
        return self.emulator.motors[self.ids[role]]

    def torque_on(self) -> bool:
        """Whether every motor has torque on (the bridge has finished its start-up)."""
        with self.emulator.lock:
            return all(m.get("torque_enable") == 1 for m in self.emulator.motors.values())

    def goals(self) -> dict[str, dict[str, int]]:
        """Every motor's goal registers, by role, read in one go under the bus lock."""
        with self.emulator.lock:
            out = {}
            for role in self.ids:
                m = self.motor(role)
                out[role] = {**m.goals(), "velocity_limit": m.get("velocity_limit")}
            return out

    def _present_mm(self) -> dict[str, float]:
        s = self.sim.hand_state()
        return {
            "finger_left": s.finger_pos_mm.left,
            "finger_right": s.finger_pos_mm.right,
            "belt_left": s.belt_pos_mm.left,
            "belt_right": s.belt_pos_mm.right,
        }

    def step(self) -> HandCommand:
        """One control period: goal registers -> simulator step -> present registers.
        The simulator steps outside the bus lock, so the bridge's packets are answered
        while it runs. Returns the command that was applied."""
        cmd = self._command(self.period_ns)
        self.sim.step(cmd)
        self._sync_present()
        return cmd

    def part_steps(self, part_ms: float) -> int:
        """The whole physics steps nearest `part_ms` (at least one): a part's length."""
        return max(1, round(part_ms * 1e-3 / self.sim.model.opt.timestep))

    def step_part(self, n_steps: int) -> bool:
        """`n_steps` physics steps of the current period (Simulator.advance), from the goal
        registers as they are now, and the present registers after them; True when the
        period is complete (its frame is due). In parts of a few milliseconds the
        registers follow the motors as closely as the real ones' do, and a command the
        bridge writes mid-period acts from the next part."""
        n, part_s = self.sim.part(n_steps)
        done = self.sim.advance(self._command(round(part_s * 1e9)), n)
        self._sync_present()
        return done

    def _command(self, dt_ns: int) -> HandCommand:
        cmd, self.profiles = command_from_goals(
            self.goals(),
            self._present_mm(),
            self.joints,
            self.hand,
            self.sim.header("hil"),
            dt_ns,
            self.profiles,
        )
        self.last_command = cmd
        return cmd

    def _sync_present(self) -> None:
        with self.emulator.lock:
            homing = {r: self.motor(r).get("homing_offset") for r in self.ids}
            regs = present_registers(
                self.sim.hand_state(), self.sim.grasp_force_n(), self.joints, self.hand, homing
            )
            for role, p in regs.items():
                self.motor(role).set_present(p.pos_pulses, p.vel_pulses_s, p.current_units)
