"""The motor bridge's logic: start-up, one read/write cycle, the watchdog, shutdown.

No Zenoh here: nodes/motor_bridge.py is a thin loop around `MotorBridge`, and the tests
drive it directly against the pty emulator through the real dynamixel_sdk.

Operating modes (set at start-up):
- belts: velocity mode (1). The controller commands belt surface speed; Goal Velocity is
  that speed, ramped by Profile Acceleration.
- fingers: current-based position mode (5). Reasons: (a) it is multi-turn like extended
  position mode (a finger's 30 mm stroke is 7.5 turns of the 4 mm lead screw, more than
  mode 3's single turn); (b) Goal Current bounds the motor torque in this mode (in modes
  1, 3 and 4 Current Limit is not applied), which is how the squeeze force is bounded;
  (c) a position goal fails safe: the controller's finger *velocity* becomes a goal a
  short horizon ahead with Profile Velocity = |v| (safety.finger_goal_mm), so if the
  bridge or the bus dies the finger stops within that horizon instead of running on at
  its last Goal Velocity, and "hold" is simply a goal that is not moved. Position limits
  (48/52) do not apply in this mode, so the stroke is enforced by the bridge on every goal.

Each cycle is one Sync Read of Present Current/Velocity/Position (10 bytes per motor,
addresses 126-135) and one Bulk Write of the goals (fingers: Profile Velocity + Goal
Position, 8 bytes; belts: Goal Velocity, 4 bytes). Hardware Error Status is read only for
a motor whose status packet carries the alert bit, so the common cycle stays two packets.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import protocol as p
from beltgrip.dynamixel import safety, units
from beltgrip.dynamixel.bus import BusError, MotorBus
from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import LR, HandCommand, HandState, Header

FINGER_MODE = ct.MODE_CURRENT_BASED_POSITION
BELT_MODE = ct.MODE_VELOCITY
STATE_SPAN = ct.span("present_current", "present_position")  # (126, 10)
_PROFILE_VEL = ct.item("profile_velocity")
_GOAL_POS = ct.item("goal_position")
_GOAL_VEL = ct.item("goal_velocity")
_SHUTDOWN_MASK = ct.item("shutdown").default


class StartupError(RuntimeError):
    """A motor that is missing, of the wrong model, or refuses its configuration."""


def describe_hw_error(bits: int) -> str:
    names = [n for b, n in ct.HW_ERROR_NAMES.items() if bits & b]
    return ", ".join(names) or f"0x{bits:02x}"


@dataclass
class CycleReport:
    """What one cycle did: the state read (None if a motor could not be read), faults by
    role, the time the read and the write took, and whether the watchdog held."""

    state: HandState | None
    faults: dict[str, str]
    read_s: float
    write_s: float
    holding: bool
    goals: dict[str, tuple[int, int]] = field(default_factory=dict)  # role -> (item addr, value)


class MotorBridge:
    """Four XL330-M288-T on one bus, driven from HandCommand, reporting HandState."""

    def __init__(
        self,
        bus: MotorBus,
        hand: HandConfig,
        check_deadline: bool = True,
        clock: Callable[[], int] = time.time_ns,
    ) -> None:
        self.bus = bus
        self.hand = hand
        self.clock = clock
        self.check_deadline = check_deadline
        self.joints = units.joints(hand)
        self.ids = {role: j.dxl_id for role, j in self.joints.items()}
        self.lim = safety.Limits.from_hand(hand)
        self.timeout_ns = int(hand.motors.command_timeout_ms * 1e6)
        self.horizon_s = hand.motors.command_timeout_ms / 1000.0
        self.counters: collections.Counter[str] = collections.Counter()
        self.cmd: HandCommand | None = None
        self.cmd_received_ns = 0
        self.holding = True
        self.hold_goal_mm: dict[str, float] = {}
        self.last_goal_mm: dict[str, float] = {}  # the last goal written under a command
        self.present: dict[str, tuple[int, int, int]] = {}  # role -> (pos, vel, current) raw
        self.fresh: set[str] = set()  # roles read in the last cycle
        self.hw_error: dict[str, int] = {r: 0 for r in self.joints}
        self.belt_zero: dict[str, int] = {}
        self.torque = False
        self.seq = 0
        self.finger_current_units = units.ma_to_current_units(
            hand, min(units.finger_current_limit_ma(hand), ct.item("current_limit").maximum)
        )

    # -- start-up --------------------------------------------------------------------------
    def _velocity_limit_units(self, role: str) -> int:
        j = self.joints[role]
        vmax = self.lim.finger_vel_mm_s if role.startswith("finger") else self.lim.belt_vel_mm_s
        return min(self.hand.motor.velocity_limit, math.ceil(vmax / j.mm_s_per_unit()))

    def _acc_units(self, role: str) -> int:
        a = (
            self.hand.finger.max_acc_mm_s2
            if role.startswith("finger")
            else self.hand.belt.max_acc_mm_s2
        )
        return self.joints[role].mm_s2_to_acc_units(a)

    def configuration(self, role: str) -> list[tuple[str, int]]:
        """The (item, value) writes that configure one motor, in order (torque last)."""
        finger = role.startswith("finger")
        writes = [
            ("torque_enable", 0),
            ("return_delay_time", 0),
            ("operating_mode", FINGER_MODE if finger else BELT_MODE),
            ("velocity_limit", self._velocity_limit_units(role)),
            # Current Limit caps Goal Current: the finger force bound (units docstring).
            (
                "current_limit",
                self.finger_current_units if finger else ct.item("current_limit").default,
            ),
            # Operating Mode resets the profile, so it is written after the mode.
            ("profile_acceleration", self._acc_units(role)),
        ]
        if finger:
            writes += [
                ("goal_current", self.finger_current_units),
                ("profile_velocity", self._velocity_limit_units(role)),
            ]
        else:
            writes += [("goal_velocity", 0)]
        return writes

    def start(self) -> HandState:
        """Ping and check every motor, configure it, read the state, then torque on."""
        self.last_goal_mm = {}  # a goal of an earlier session must not be held now
        model = self.hand.motor.model_number
        for role, dxl_id in self.ids.items():
            try:
                got = self.bus.ping(dxl_id)
            except BusError as exc:
                raise StartupError(f"{role} motor (ID {dxl_id}) does not answer: {exc}") from None
            if got != model:
                raise StartupError(
                    f"{role} motor (ID {dxl_id}) is model {got}, expected {model} (XL330-M288-T)"
                )
        for role, dxl_id in self.ids.items():
            try:
                hw = self.bus.read(dxl_id, "hardware_error_status")
                if hw:
                    raise StartupError(
                        f"{role} motor (ID {dxl_id}) reports a hardware error "
                        f"({describe_hw_error(hw)}): fix the cause and reboot it"
                    )
                for name, value in self.configuration(role):
                    self.bus.write(dxl_id, name, value)
            except BusError as exc:
                raise StartupError(
                    f"{role} motor (ID {dxl_id}) refused its set-up: {exc}"
                ) from None
        report = self._read(self.clock())
        if report[0] is None:
            raise StartupError(f"first state read failed: {report[1]}")
        for role in ("belt_left", "belt_right"):
            self.belt_zero[role] = self.present[role][0]
        for role in ("finger_left", "finger_right"):  # hold where they are
            j, pos = self.joints[role], self.present[role][0]
            side = role.split("_")[1]
            goal = safety.clamp(j.pulses_to_mm(pos), *self.lim.stroke(side))
            self.hold_goal_mm[role] = goal
            try:
                self.bus.write(self.ids[role], "goal_position", j.mm_to_pulses(goal))
            except BusError as exc:
                raise StartupError(f"{role} motor refused its hold goal: {exc}") from None
        for role, dxl_id in self.ids.items():
            try:
                self.bus.write(dxl_id, "torque_enable", 1)
            except BusError as exc:
                raise StartupError(f"{role} motor (ID {dxl_id}) refused torque on: {exc}") from None
        self.torque = True
        return self._state(self.clock())

    # -- commands --------------------------------------------------------------------------
    def submit(self, cmd: object, now_ns: int | None = None) -> str | None:
        """Take a command; returns why it was rejected (and counts it), or None."""
        now = self.clock() if now_ns is None else now_ns
        problem = safety.command_problem(cmd)
        if not problem and self.check_deadline:  # stamps on this clock: refuse the future
            problem = safety.future_problem(cmd, now, self.timeout_ns)  # type: ignore[arg-type]
        if problem:
            self.counters["commands_rejected"] += 1
            return problem
        assert isinstance(cmd, HandCommand)
        self.cmd = cmd
        self.cmd_received_ns = now
        self.counters["commands_accepted"] += 1
        return None

    def command_in_force(self, now_ns: int) -> bool:
        return self.cmd is not None and safety.command_in_force(
            self.cmd.deadline_ns,
            self.cmd_received_ns,
            now_ns,
            self.timeout_ns,
            self.check_deadline,
        )

    # -- the cycle -------------------------------------------------------------------------
    def _read(self, now_ns: int) -> tuple[HandState | None, dict[str, str]]:
        addr, length = STATE_SPAN
        replies, faults_by_id = self.bus.sync_read(self.ids.values(), addr, length)
        faults: dict[str, str] = {}
        by_id = {i: r for r, i in self.ids.items()}
        for dxl_id, fault in faults_by_id.items():
            faults[by_id[dxl_id]] = fault
        self.fresh = set()
        for role, dxl_id in self.ids.items():
            rep = replies.get(dxl_id)
            if rep is None:
                continue
            self.fresh.add(role)
            self.present[role] = (
                rep.value(addr, ct.item("present_position")),
                rep.value(addr, ct.item("present_velocity")),
                rep.value(addr, ct.item("present_current")),
            )
            hw = 0
            if rep.alert:
                try:
                    hw = self.bus.read(dxl_id, "hardware_error_status")
                except BusError as exc:
                    faults[role] = f"alert bit set, hardware error status unreadable: {exc}"
                    hw = self.hw_error[role] or 0xFF
            if hw:
                faults[role] = f"hardware error: {describe_hw_error(hw)}"
            self.hw_error[role] = hw
        if faults:
            return None, faults
        return self._state(now_ns), faults

    def _state(self, now_ns: int) -> HandState:
        self.seq += 1
        j, pr = self.joints, self.present

        def mm(role: str) -> float:
            pos = pr[role][0] - self.belt_zero.get(role, 0)
            return j[role].pulses_to_mm(pos)

        def mm_s(role: str) -> float:
            return j[role].vel_units_to_mm_s(pr[role][1])

        roles = units.ROLES
        return HandState(
            header=Header(seq=self.seq, stamp_ns=now_ns, frame_id="motors"),
            finger_pos_mm=LR(mm("finger_left"), mm("finger_right")),
            finger_vel_mm_s=LR(mm_s("finger_left"), mm_s("finger_right")),
            belt_pos_mm=LR(mm("belt_left"), mm("belt_right")),
            belt_vel_mm_s=LR(mm_s("belt_left"), mm_s("belt_right")),
            # Sign in the joint's sense (direction applied), as the velocities are.
            current_ma=[j[r].direction * pr[r][2] * self.hand.motor.current_unit_ma for r in roles],
            hw_error=[self.hw_error[r] for r in roles],
            torque_enabled=self.torque
            and not any(self.hw_error[r] & _SHUTDOWN_MASK for r in roles),
        )

    def goals(self, now_ns: int) -> tuple[list[tuple[int, int, bytes]], bool]:
        """The bulk-write entries for this cycle (pure given the present state and the
        command), and whether the watchdog is holding."""
        active = self.command_in_force(now_ns)
        if not active and not self.holding:
            self.counters["watchdog_holds"] += 1
            self.hold_goal_mm = {}
        self.holding = not active
        writes: list[tuple[int, int, bytes]] = []
        if active:
            assert self.cmd is not None
            fv, bv = safety.clamp_velocities(
                (self.cmd.finger_vel_mm_s.left, self.cmd.finger_vel_mm_s.right),
                (self.cmd.belt_vel_mm_s.left, self.cmd.belt_vel_mm_s.right),
                self.lim,
            )
        else:
            fv, bv = (0.0, 0.0), (0.0, 0.0)
        for k, side in enumerate(("left", "right")):
            role = f"finger_{side}"
            j = self.joints[role]
            latched = not active and role in self.hold_goal_mm
            if role not in self.fresh and not latched:
                # Not read this cycle: a goal from a stale position could move it the wrong
                # way; the motor keeps its last goal, at most one horizon ahead.
                continue
            pos_mm = j.pulses_to_mm(self.present[role][0])
            if active:
                goal = safety.finger_goal_mm(side, pos_mm, fv[k], self.horizon_s, self.lim)
                # ceil() of the clamped speed can land one unit above Velocity Limit
                speed = min(j.speed_to_profile_units(fv[k]), self._velocity_limit_units(role))
            else:
                if role not in self.hold_goal_mm:
                    vel = j.vel_units_to_mm_s(self.present[role][1])
                    self.hold_goal_mm[role] = safety.finger_hold_mm(
                        side, pos_mm, vel, self.lim, self.last_goal_mm.get(role)
                    )
                goal = self.hold_goal_mm[role]
                speed = self._velocity_limit_units(role)
            data = p.le(speed, 4) + p.le(j.mm_to_pulses(goal), 4)
            writes.append((j.dxl_id, _PROFILE_VEL.address, data))
        for k, side in enumerate(("left", "right")):
            j = self.joints[f"belt_{side}"]
            vu = j.mm_s_to_vel_units(bv[k])
            lim = self._velocity_limit_units(f"belt_{side}")
            vu = max(-lim, min(lim, vu))
            writes.append((j.dxl_id, _GOAL_VEL.address, p.le(vu, 4)))
        return writes, self.holding

    def cycle(self, now_ns: int | None = None) -> CycleReport:
        """One read of all motors and one write of all goals."""
        now = self.clock() if now_ns is None else now_ns
        t0 = time.perf_counter()
        state, faults = self._read(now)
        t1 = time.perf_counter()
        writes, holding = self.goals(now)
        goals = {self._role_of(i): (a, p.from_le(d[-4:], True)) for i, a, d in writes}
        try:
            self.bus.bulk_write(writes)
            if not holding:  # the hold's goal: the last one written under a command
                for role in ("finger_left", "finger_right"):
                    if role in goals:
                        self.last_goal_mm[role] = self.joints[role].pulses_to_mm(goals[role][1])
        except BusError as exc:
            faults["bus"] = str(exc)
        t2 = time.perf_counter()
        self.counters["cycles"] += 1
        if faults:
            self.counters["cycles_with_faults"] += 1
            for role in faults:
                self.counters[f"fault:{role}"] += 1
        return CycleReport(state, faults, t1 - t0, t2 - t1, holding, goals)

    def _role_of(self, dxl_id: int) -> str:
        return next(r for r, i in self.ids.items() if i == dxl_id)

    # -- shutdown --------------------------------------------------------------------------
    def stop(self) -> dict[str, str]:
        """Belts stop, fingers hold; then the hand file's torque policy. Returns faults."""
        self.cmd = None
        faults: dict[str, str] = {}
        try:
            self._read(self.clock())
            writes, _ = self.goals(self.clock())
            self.bus.bulk_write(writes)
        except BusError as exc:
            faults["bus"] = str(exc)
        if self.hand.motors.shutdown_torque == "release":
            self.last_goal_mm = {}  # released: the fingers may be moved by hand
            for role, dxl_id in self.ids.items():
                try:
                    self.bus.write(dxl_id, "torque_enable", 0)
                except BusError as exc:
                    faults[role] = str(exc)
            self.torque = False
        return faults
