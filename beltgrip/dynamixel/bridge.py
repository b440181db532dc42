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

Each cycle is one Sync Read of addresses 64-135 (72 bytes per motor: Torque Enable,
Hardware Error Status, Bus Watchdog, the goals, Present Current/Velocity/Position) and one
Bulk Write of the goals (fingers: Profile Velocity + Goal Position, 8 bytes; belts: Goal
Velocity, 4 bytes). Reading the torque, error and watchdog registers every cycle is what
lets HandState report only what was read (never a torque state assumed from the bridge's
own writes); the cost is 4 x 83 bytes on the wire, 0.8 ms a cycle at 4 Mbps.

Faults (beltgrip.dynamixel.health): any motor not ok puts the whole hand in the safe hold,
the same hold as a lapsed command (belts 0, fingers holding without opening), and every
cycle still publishes a HandState carrying each motor's health, so the controller sees
the fault instead of a silence.

The Bus Watchdog (98) of each belt motor is armed at start-up (`watchdog_units`): if this
process dies or hangs, each belt stops on its own within that time. The fingers' is not
armed: a finger's goal is a position at most one horizon ahead, so it stops by itself
anyway, and an expiry would set its goal to where it stands and give the squeeze back (a
pressing finger sits behind its goal), which a stalled-but-alive bridge must not cost.
A start clears a watchdog error left by an earlier bridge first; an expiry while the
bridge runs (it stalled) is a transient fault, cleared and re-armed by the bridge. A clean
stop disarms it once the hold is written.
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
from beltgrip.dynamixel.health import HealthMonitor, MotorRead, describe_hw_error
from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import LR, HandCommand, HandState, Header, MotorHealth
from beltgrip.validity import CommandLatch, first_applied

# The homing mark of beltgrip/calibration/fingers.py: (item, value) a homed finger's motor
# holds in RAM, cleared by a power cycle. Defined here, below calibration, which imports it.
HOMED_MARK = ("led", 1)
FINGER_MODE = ct.MODE_CURRENT_BASED_POSITION
BELT_MODE = ct.MODE_VELOCITY
STATE_SPAN = ct.span("torque_enable", "present_position")  # (64, 72)
_PROFILE_VEL = ct.item("profile_velocity")
_GOAL_POS = ct.item("goal_position")
_GOAL_VEL = ct.item("goal_velocity")
# CHOICE: a motor that faulted must read clean for this many cycles (0.5 s at 100 Hz)
# before the hand moves again: long enough that a flapping cable does not make the belts
# start and stop, short enough that an operator does not wonder whether it recovered.
RECOVER_AFTER_CYCLES = 50
# A motor in fault that does not answer is asked once every PROBE_EVERY cycles, with one
# try: each ask costs a full reply timeout (~34 ms with the SDK's), which on every cycle
# would cut the rate of the HandStates that report the fault to a few per second.
PROBE_EVERY = 20


# The Shutdown bits (63) the bridge relies on: the motor's own protection turns its torque
# off on overheating, an electrical shock or an overload (the factory's setting). Input
# voltage is left out, as the factory does: a dip of the 5 V supply when the four motors
# accelerate together must not drop the grasp.
SHUTDOWN_BITS = ct.HW_OVERHEATING | ct.HW_ELECTRICAL_SHOCK | ct.HW_OVERLOAD


def velocity_limit_units(hand: HandConfig, role: str) -> int:
    """Velocity Limit (44) for a joint: its speed limit in the hand file, in 0.229 rpm."""
    j = units.joints(hand)[role]
    lim = safety.Limits.from_hand(hand)
    vmax = lim.finger_vel_mm_s if role.startswith("finger") else lim.belt_vel_mm_s
    return min(hand.motor.velocity_limit, math.ceil(vmax / j.mm_s_per_unit()))


def finger_current_units(hand: HandConfig) -> int:
    """Current Limit (38) of a finger: the squeeze force cap (units.finger_current_limit_ma)."""
    ma = min(units.finger_current_limit_ma(hand), ct.item("current_limit").maximum)
    return units.ma_to_current_units(hand, ma)


def configuration(hand: HandConfig, role: str) -> list[tuple[str, int]]:
    """The (item, value) writes that configure one motor, in order (torque off first).

    One list for the bridge, which writes it at every start, and for `beltgrip
    setup-motors` and `beltgrip doctor`, which write and check its EEPROM part
    (eeprom_configuration)."""
    finger = role.startswith("finger")
    j = units.joints(hand)[role]
    acc = hand.finger.max_acc_mm_s2 if finger else hand.belt.max_acc_mm_s2
    writes = [
        ("torque_enable", 0),
        ("return_delay_time", 0),
        # Direction is the bridge's (hand file `direction`), so the motor turns as built.
        ("drive_mode", 0),
        ("operating_mode", FINGER_MODE if finger else BELT_MODE),
        ("velocity_limit", velocity_limit_units(hand, role)),
        # Current Limit caps Goal Current: the finger force bound (units docstring).
        (
            "current_limit",
            finger_current_units(hand) if finger else ct.item("current_limit").default,
        ),
        ("shutdown", SHUTDOWN_BITS),
        # Operating Mode resets the profile, so it is written after the mode.
        ("profile_acceleration", j.mm_s2_to_acc_units(acc)),
    ]
    if finger:
        writes += [
            ("goal_current", finger_current_units(hand)),
            ("profile_velocity", velocity_limit_units(hand, role)),
        ]
    else:
        writes += [("goal_velocity", 0)]
    return writes


def eeprom_configuration(hand: HandConfig, role: str) -> list[tuple[str, int]]:
    """The EEPROM part of `configuration`: what a motor keeps through a power cycle."""
    return [(n, v) for n, v in configuration(hand, role) if ct.item(n).area == "EEPROM"]


class StartupError(RuntimeError):
    """A motor that is missing, of the wrong model, or refuses its configuration."""


def watchdog_units(command_timeout_ms: float, rate_hz: float) -> int:
    """The Bus Watchdog value (units of 20 ms): the command validity, rounded up.

    Why the command validity: it is already the hand's answer to "how long may the motors
    run on without a fresh decision" (hand.toml, command_timeout_ms), so a dead bridge
    stops the belts no later than a dead controller does. It must leave room for the
    bridge's own cycle: the bridge sends a packet every 1/rate_hz, and a retried read
    (3 tries) adds a few more packet times, so at least 3 cycles must fit, else a ValueError
    names both settings."""
    units_ = math.ceil(command_timeout_ms / 1000.0 / ct.WATCHDOG_UNIT_S - 1e-9)
    if not 1 <= units_ <= ct.item("bus_watchdog").maximum:
        raise ValueError(
            f"command_timeout_ms {command_timeout_ms} gives a bus watchdog of {units_} x 20 ms,"
            f" outside 1-127"
        )
    if units_ * ct.WATCHDOG_UNIT_S < 3.0 / rate_hz:
        raise ValueError(
            f"the bus watchdog ({units_ * 20} ms, from command_timeout_ms) must span 3 bridge"
            f" cycles; rate_hz {rate_hz} is too slow for it"
        )
    return units_


@dataclass
class CycleReport:
    """What one cycle did: the state read (None if a motor could not be read), faults by
    role, the time the read and the write took, and whether the watchdog held."""

    state: HandState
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
        rate_hz: float = 100.0,
        finger_zero_pulses: dict[str, int] | None = None,
    ) -> None:
        """`finger_zero_pulses`: each finger's encoder reading at its open stop, from the
        hand's calibration (None: pulse 0, as an uncalibrated hand). With one, start()
        refuses fingers that lost their homing since (a power cycle: HOMED_MARK)."""
        self.bus = bus
        self.hand = hand
        self.clock = clock
        self.calibrated = finger_zero_pulses is not None
        self.joints = units.joints(hand, finger_zero_pulses)
        self.ids = {role: j.dxl_id for role, j in self.joints.items()}
        self.lim = safety.Limits.from_hand(hand)
        self.timeout_ns = int(hand.motors.command_timeout_ms * 1e6)
        self.horizon_s = hand.motors.command_timeout_ms / 1000.0
        self.counters: collections.Counter[str] = collections.Counter()
        # the command in force: the one rule of beltgrip.validity (the simulator's too)
        self.latch = CommandLatch(self.timeout_ns, check_deadline)
        self.applied = (0, 0)  # (stamp, first written) of the newest command written
        self.holding = True
        self.hold_goal_mm: dict[str, float] = {}
        self.last_goal_mm: dict[str, float] = {}  # the last goal written under a command
        self.present: dict[str, tuple[int, int, int]] = {}  # role -> (pos, vel, current) raw
        self.fresh: set[str] = set()  # roles read in the last cycle
        self.hw_error: dict[str, int] = {r: 0 for r in self.joints}
        self.belt_zero: dict[str, int] = {}
        self.torque = False
        self.seq = 0
        self.finger_current_units = finger_current_units(hand)
        self._vlim = {r: velocity_limit_units(hand, r) for r in self.joints}
        self.watchdog_units = watchdog_units(hand.motors.command_timeout_ms, rate_hz)
        self.watchdog_roles = ("belt_left", "belt_right")  # see the module docstring
        self.health = HealthMonitor(
            list(self.joints),
            watchdog_units={
                r: self.watchdog_units if r in self.watchdog_roles else 0 for r in self.joints
            },
            fault_after_ns=self.timeout_ns,  # a motor unread for a command's validity
            recover_after=RECOVER_AFTER_CYCLES,
            min_rate_hz=rate_hz / 2,  # CHOICE: half the set rate is a degraded bus
        )

    # -- start-up --------------------------------------------------------------------------
    def _velocity_limit_units(self, role: str) -> int:
        return self._vlim[role]

    def configuration(self, role: str) -> list[tuple[str, int]]:
        return configuration(self.hand, role)

    def start(self) -> HandState:
        """Ping and check every motor, configure it, read the state, torque on, then arm
        the bus watchdog."""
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
        if self.calibrated:
            self._check_homed()
        for role, dxl_id in self.ids.items():
            try:
                # A watchdog error left by a bridge that died locks the goals: clear it.
                self.bus.write(dxl_id, "bus_watchdog", 0)
                hw = self.bus.read(dxl_id, "hardware_error_status")
                if hw:
                    raise StartupError(
                        f"{role} motor (ID {dxl_id}) reports a hardware error "
                        f"({describe_hw_error(hw)}): fix the cause and reboot it"
                    )
                self._configure(role)
            except BusError as exc:
                raise StartupError(
                    f"{role} motor (ID {dxl_id}) refused its set-up: {exc}"
                ) from None
        now = self.clock()
        reads, failures = self._read(now)
        if failures:
            raise StartupError(f"first state read failed: {failures}")
        for role in ("belt_left", "belt_right"):
            self.belt_zero[role] = self.present[role][0]
        for role in self.ids:
            try:
                self._torque_on(role)
            except BusError as exc:
                raise StartupError(f"{role} motor refused torque on: {exc}") from None
        self.torque = True
        self.health.start(now)
        return self._state(now)

    def _check_homed(self) -> None:
        """A calibrated finger's zero holds only while the motor kept its turn count: the
        homing mark (beltgrip/calibration/fingers.py, HOMED_MARK) says it did."""
        name, lit = HOMED_MARK
        for role in ("finger_left", "finger_right"):
            try:
                mark = self.bus.read(self.ids[role], name)
            except BusError as exc:
                raise StartupError(f"{role} motor: reading its homing mark failed: {exc}") from None
            if mark != lit:
                raise StartupError(
                    f"{role} motor has not been homed since it was powered up or rebooted"
                    " (its LED, the homing mark, is off), so the calibration's finger zero no"
                    " longer holds: run `beltgrip calibrate fingers` (the hand empty)"
                )

    def _configure(self, role: str) -> None:
        for name, value in self.configuration(role):
            self.bus.write(self.ids[role], name, value)

    def _torque_on(self, role: str) -> None:
        """Torque on where the motor is (a finger holds its present position, clamped to
        the stroke), then arm the watchdog (it runs only with torque on)."""
        dxl_id = self.ids[role]
        if role.startswith("finger"):
            j, pos = self.joints[role], self.present[role][0]
            side = role.split("_")[1]
            goal = safety.clamp(j.pulses_to_mm(pos), *self.lim.stroke(side))
            self.hold_goal_mm[role] = goal
            self.bus.write(dxl_id, "goal_position", j.mm_to_pulses(goal))
        self.bus.write(dxl_id, "torque_enable", 1)
        if role in self.watchdog_roles:
            self.bus.write(dxl_id, "bus_watchdog", self.watchdog_units)

    def reboot(self, roles: list[str] | None = None) -> dict[str, str]:
        """Reboot the motors that need it (or `roles`), re-configure them and torque them
        on where they are; returns {role: why it failed}. The hand is held meanwhile (the
        motors are not ok), and each rebooted motor must then earn ok (health.rebooted).

        Only belt motors are rebooted here. The XL330 forgets its turn count at a reboot
        (Present Position restarts within one turn), which a belt does not mind (its
        position is relative: belt_zero keeps it continuous), but a finger's 7.5-turn stroke
        would then be off by whole turns, and a goal clamped to the stroke in the wrong
        frame could drive the finger into its stop. A finger needs homing after a reboot
        (`beltgrip calibrate fingers`): until then it is refused, by name."""
        todo = self.health.needing_reboot() if roles is None else list(roles)
        errors: dict[str, str] = {}
        for role in todo:
            if role not in self.ids:
                errors[role] = f"no such motor; motors: {', '.join(self.ids)}"
                continue
            if role.startswith("finger"):
                errors[role] = (
                    "not rebooted: a reboot loses the finger's turn count; power-cycle the"
                    " hand and restart the bridge with the fingers homed"
                )
                continue
            dxl_id = self.ids[role]
            before = self.present[role][0]
            try:
                self.bus.reboot(dxl_id)
                self._wait_for(dxl_id)
                self._configure(role)
                reads, failures = self._read(self.clock(), [role])
                if failures:
                    raise BusError("read after reboot", {dxl_id: failures[role]})
                self._keep_continuous(role, before)
                self._torque_on(role)
            except BusError as exc:
                errors[role] = str(exc)
                continue
            self.health.rebooted(role, self.clock())
            self.counters["reboots"] += 1
        return errors

    def _wait_for(self, dxl_id: int, timeout_s: float = 2.0) -> None:
        """A rebooting motor answers again after its boot time (about 0.5 s, ESTIMATE)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.bus.ping(dxl_id)
                return
            except BusError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def _keep_continuous(self, role: str, before_pulses: int) -> None:
        """A rebooted belt's Present Position restarts within one turn: move belt_zero so
        that its travel in mm continues from where it was."""
        if role in self.belt_zero:
            self.belt_zero[role] += self.present[role][0] - before_pulses

    # -- commands --------------------------------------------------------------------------
    def submit(self, cmd: object, now_ns: int | None = None) -> str | None:
        """Take a command; returns why it was rejected (and counts it), or None."""
        problem = self.latch.submit(cmd, self.clock() if now_ns is None else now_ns)
        self.counters["commands_rejected" if problem else "commands_accepted"] += 1
        return problem

    @property
    def cmd(self) -> HandCommand | None:
        """The newest accepted command (in force or lapsed)."""
        return self.latch.cmd

    # -- the cycle -------------------------------------------------------------------------
    def _read(
        self, now_ns: int, roles: list[str] | None = None, tries: int | None = None
    ) -> tuple[dict[str, MotorRead], dict[str, str]]:
        """One Sync Read of STATE_SPAN from `roles` (default all): keeps the present
        values of those that answered; returns their health registers and the faults of
        those that did not."""
        addr, length = STATE_SPAN
        ids = {r: self.ids[r] for r in (roles or self.ids)}
        replies, faults_by_id = self.bus.sync_read(ids.values(), addr, length, tries=tries)
        by_id = {i: r for r, i in ids.items()}
        failures = {by_id[i]: f for i, f in faults_by_id.items()}
        reads: dict[str, MotorRead] = {}
        self.fresh = set()
        for role, dxl_id in ids.items():
            rep = replies.get(dxl_id)
            if rep is None:
                continue
            self.fresh.add(role)
            self.present[role] = (
                rep.value(addr, ct.item("present_position")),
                rep.value(addr, ct.item("present_velocity")),
                rep.value(addr, ct.item("present_current")),
            )
            self.hw_error[role] = rep.value(addr, ct.item("hardware_error_status"))
            reads[role] = MotorRead(
                torque_on=rep.value(addr, ct.item("torque_enable")) == 1,
                hw_error=self.hw_error[role],
                bus_watchdog=rep.value(addr, ct.item("bus_watchdog")),
            )
        return reads, failures

    def _state(self, now_ns: int, health: dict[str, MotorHealth] | None = None) -> HandState:
        """The HandState of the last read; `health` as the cycle's update returned it
        (computed here when not given, as at start-up)."""
        self.seq += 1
        j, pr = self.joints, self.present
        if health is None:
            health = self.health.health(now_ns)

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
            torque_enabled=all(health[r].torque_on for r in roles),
            motor_ok=[r in self.fresh for r in roles],
            health=[health[r] for r in roles],
            command_stamp_ns=self.applied[0],
            command_applied_ns=self.applied[1],
        )

    def goals(self, now_ns: int) -> tuple[list[tuple[int, int, bytes]], bool]:
        """The bulk-write entries for this cycle (pure given the present state, the health
        and the command), and whether the hand is holding: a lapsed command or any motor
        not ok (the whole hand holds, so the belts never run asymmetric on one motor)."""
        cmd = self.latch.in_force(now_ns)
        active = cmd is not None and not self.health.any_fault()
        if not active and not self.holding:
            self.counters["watchdog_holds"] += 1
            self.hold_goal_mm = {}
        self.holding = not active
        writes: list[tuple[int, int, bytes]] = []
        if cmd is not None and active:
            fv, bv = safety.clamp_velocities(
                (cmd.finger_vel_mm_s.left, cmd.finger_vel_mm_s.right),
                (cmd.belt_vel_mm_s.left, cmd.belt_vel_mm_s.right),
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
        """One read of all motors and one write of all goals; always a HandState (with
        last-read values and the health of motors that did not answer)."""
        now = self.clock() if now_ns is None else now_ns
        t0 = time.perf_counter()
        silent = set(self.health.silent_faults())
        probe = self.counters["cycles"] % PROBE_EVERY == 0
        asked = [r for r in self.ids if r not in silent]
        reads, faults = self._read(now, asked) if asked else ({}, {})
        if silent and probe:
            more, more_faults = self._read(now, sorted(silent), tries=1)
            reads.update(more)
            faults.update(more_faults)
            self.fresh |= set(more)
        health = self.health.update(now, reads, faults)
        faults = {r: h.reason for r, h in health.items() if h.state != "ok"}
        expired = self.health.watchdog_expired(reads)
        t1 = time.perf_counter()
        writes, holding = self.goals(now)
        goals = {self._role_of(i): (a, p.from_le(d[-4:], True)) for i, a, d in writes}
        try:
            for role in expired:  # this process stalled: unlock the goals for the hold
                self.bus.write(self.ids[role], "bus_watchdog", 0)
                self.counters["watchdog_expiries"] += 1
            self.bus.bulk_write(writes)
            written = now + round((time.perf_counter() - t0) * 1e9)  # after the read
            for role in expired:
                self.bus.write(self.ids[role], "bus_watchdog", self.watchdog_units)
            if not holding:  # the hold's goal: the last one written under a command
                if self.latch.cmd is not None:
                    self.applied = first_applied(self.applied, self.latch.cmd, written)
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
        return CycleReport(self._state(now, health), faults, t1 - t0, t2 - t1, holding, goals)

    def _role_of(self, dxl_id: int) -> str:
        return next(r for r, i in self.ids.items() if i == dxl_id)

    # -- shutdown --------------------------------------------------------------------------
    def stop(self) -> dict[str, str]:
        """Belts stop, fingers hold; then the hand file's torque policy. Returns faults."""
        self.latch.cmd = None
        faults: dict[str, str] = {}
        try:
            self._read(self.clock())
            writes, _ = self.goals(self.clock())
            self.bus.bulk_write(writes)
        except BusError as exc:
            faults["bus"] = str(exc)
        # Disarmed once the hold is written: a clean stop keeps the fingers' squeeze (an
        # expiry would set each finger's goal to where it is and relax it).
        for role, dxl_id in self.ids.items():
            try:
                self.bus.write(dxl_id, "bus_watchdog", 0)
            except BusError as exc:
                faults[role] = str(exc)
        if self.hand.motors.shutdown_torque == "release":
            self.last_goal_mm = {}  # released: the fingers may be moved by hand
            for role, dxl_id in self.ids.items():
                try:
                    self.bus.write(dxl_id, "torque_enable", 0)
                except BusError as exc:
                    faults[role] = str(exc)
            self.torque = False
        return faults
