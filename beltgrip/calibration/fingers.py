"""Homing the fingers: where each finger's encoder reads at its open stop and closed end.

Why: a finger is an XL330 turning a lead screw, 7.5 turns from open to closed. Its encoder
counts turns only while powered, so where "pulse 0" sits is wherever the screw happened
to be at power-up. The hand frame needs the finger's X (units.py: X = -+max_width/2 at
the open stop), so each finger is driven, slowly and with a low current limit, against
its two ends and the readings there are kept (store.Fingers):

1. close both fingers together until each stalls against a gauge block of known width
   held between them (or against each other: `gauge_mm = 0`);
2. open both until each stalls against its open stop;
3. back off the stop by BACKOFF_MM, hold there, and set the homing mark.

The stall is the motor's own: in current-based position mode (the bridge's finger mode)
a motor pushing against a stop stays put with Present Current at its Goal Current. A
finger is stalled when it has moved less than STALL_PULSES over STALL_S while drawing at
least STALL_CURRENT_FRACTION of that current in the push's direction.

The homing mark (HOMED_MARK): the motor's LED, a RAM item, is lit once the readings are
taken. A power cycle or a reboot clears RAM, and with it the turn count the readings are
counted in, so a dark LED tells the bridge that the calibration's zero no longer holds
(and a user sees it on the motor). Why the LED: it is the one RAM item the bridge does
not otherwise use whose only effect is a light.

The check of the result: the stroke of each finger (closed minus open, through the
lead) and the open stops at -+max_width/2 predict the closed width; it must match the
gauge within WIDTH_TOLERANCE_MM, else the hand file's lead or max_width does not
describe this hand (or the block slipped), and nothing is written.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from beltgrip.calibration.store import FingerCalibration, Fingers, now_iso
from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import units
from beltgrip.dynamixel.bridge import HOMED_MARK
from beltgrip.dynamixel.bus import BusError, MotorBus
from beltgrip.hand import HandConfig

FINGERS = ("finger_left", "finger_right")
POLL_S = 0.02  # how often the fingers are read while they move
STALL_S = 0.3  # CHOICE: still this long while pushing = against the stop (15 polls)
STALL_PULSES = 4  # CHOICE: under 4 pulses (4 um of carriage travel at a 4 mm lead)
STALL_CURRENT_FRACTION = 0.7  # CHOICE: of Goal Current; a free finger draws far less
BACKOFF_MM = 0.5  # CHOICE: off the open stop, so the motor does not press it while held
WIDTH_TOLERANCE_MM = 1.0  # CHOICE: a 0.25-turn error of the lead over the stroke
DEFAULT_SPEED_MM_S = 2.0  # CHOICE: slow enough to stop on a printed part without damage
TRAVEL_MARGIN_MM = 5.0  # a goal this far past either end, so the stop is what halts it
MAX_MISSED_POLLS = 10  # CHOICE: 0.2 s of reads lost in a row is a bus fault, not noise


class HomingError(RuntimeError):
    """Homing that could not find the ends; the message names the finger and why."""


class HomingSettingsError(ValueError):
    """Homing settings that cannot be used (a gauge wider than the hand, a speed over the
    finger's limit); nothing was moved."""


@dataclass(frozen=True)
class Sample:
    t: float
    pos: int
    current: int


def stalled(samples: deque[Sample], push_sign: int, current_units: int) -> bool:
    """Whether the samples of the last STALL_S say the finger is pressing a stop: it has
    not moved (STALL_PULSES) and draws STALL_CURRENT_FRACTION of its current, pushing."""
    if not samples or samples[-1].t - samples[0].t < STALL_S:
        return False
    positions = [s.pos for s in samples]
    if max(positions) - min(positions) > STALL_PULSES:
        return False
    need = STALL_CURRENT_FRACTION * current_units
    return all(s.current * push_sign >= need for s in samples)


def _push_sign(joint: units.Joint, toward_mm: float) -> int:
    """The sign of motor pulses that moves `joint` toward +X (toward_mm > 0) or -X."""
    return joint.direction * (1 if toward_mm > 0 else -1)


@dataclass
class FingerHoming:
    """One homing run against a bus (the real motors or the emulator).

    `clock`/`sleep`: wall time, as the motors move in it."""

    bus: MotorBus
    hand: HandConfig
    gauge_mm: float = 0.0
    speed_mm_s: float = DEFAULT_SPEED_MM_S
    current_ma: float | None = None  # None: the bridge's squeeze current
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    log: Callable[[str], None] = print

    def __post_init__(self) -> None:
        g = self.hand.geometry
        if not g.min_width_mm <= self.gauge_mm < g.max_width_mm:
            raise HomingSettingsError(
                f"gauge_mm {self.gauge_mm} is outside the hand's widths "
                f"[{g.min_width_mm}, {g.max_width_mm})"
            )
        if not 0 < self.speed_mm_s <= self.hand.finger.max_vel_mm_s:
            raise HomingSettingsError(
                f"speed_mm_s {self.speed_mm_s} must be in (0, {self.hand.finger.max_vel_mm_s}]"
                " (the hand file's finger speed limit)"
            )
        self.joints = {r: units.joints(self.hand)[r] for r in FINGERS}
        limit = units.finger_current_limit_ma(self.hand)
        ma = limit if self.current_ma is None else self.current_ma
        if not 0 < ma <= ct.item("current_limit").maximum * self.hand.motor.current_unit_ma:
            raise HomingSettingsError(f"current_ma {ma} is outside the motor's Current Limit range")
        self.current_ma = ma
        self.current_units = units.ma_to_current_units(self.hand, ma)

    def _id(self, role: str) -> int:
        return self.joints[role].dxl_id

    def _prepare(self) -> None:
        """Each finger in current-based position mode, slow and weak, torque on."""
        acc = self.hand.finger.max_acc_mm_s2
        for j in self.joints.values():
            i = j.dxl_id
            self.bus.write(i, "torque_enable", 0)
            self.bus.write(i, HOMED_MARK[0], 0)  # not homed until this run is done
            self.bus.write(i, "operating_mode", ct.MODE_CURRENT_BASED_POSITION)
            self.bus.write(i, "current_limit", self.current_units)
            self.bus.write(i, "profile_acceleration", j.mm_s2_to_acc_units(acc))
            self.bus.write(i, "profile_velocity", j.speed_to_profile_units(self.speed_mm_s))
            self.bus.write(i, "goal_current", self.current_units)
            self.bus.write(i, "torque_enable", 1)

    def _read(self, role: str) -> Sample:
        i = self._id(role)
        return Sample(
            self.clock(),
            self.bus.read(i, "present_position"),
            self.bus.read(i, "present_current"),
        )

    def _push(self, closing: bool) -> dict[str, int]:
        """Drive both fingers toward each other (closing) or apart until each stalls;
        returns where each stalled (pulses) and leaves each holding there."""
        travel = self.hand.geometry.max_width_mm + TRAVEL_MARGIN_MM
        signs: dict[str, int] = {}
        for role, j in self.joints.items():
            inward = 1.0 if role == "finger_left" else -1.0  # closing moves the left to +X
            toward = inward if closing else -inward
            signs[role] = _push_sign(j, toward)
            start = self.bus.read(j.dxl_id, "present_position")
            goal = start + signs[role] * round(travel * j.pulses_per_rev / j.mm_per_rev)
            self.bus.write(j.dxl_id, "goal_position", goal)
        timeout_s = 1.5 * travel / self.speed_mm_s + 2.0
        deadline = self.clock() + timeout_s
        window = max(2, round(STALL_S / POLL_S) + 1)
        history = {r: deque[Sample](maxlen=window * 2) for r in self.joints}
        found: dict[str, int] = {}
        missed = dict.fromkeys(self.joints, 0)
        while len(found) < len(self.joints):
            for role in self.joints:
                if role in found:
                    continue
                try:
                    s = self._read(role)
                except BusError:
                    # a lost status packet costs this poll; MAX_MISSED_POLLS in a row end it
                    missed[role] += 1
                    if missed[role] >= MAX_MISSED_POLLS:
                        raise
                    continue
                missed[role] = 0
                h = history[role]
                h.append(s)
                while len(h) > 1 and h[-1].t - h[1].t >= STALL_S:
                    h.popleft()  # keep just over STALL_S
                if stalled(h, signs[role], self.current_units):
                    found[role] = s.pos
                    self.bus.write(self._id(role), "goal_position", s.pos)  # stop pushing
            if self.clock() > deadline:
                missing = [r for r in self.joints if r not in found]
                where = "; ".join(
                    f"{r} reads {history[r][-1].pos} pulses, current {history[r][-1].current} units"
                    for r in missing
                    if history[r]
                )
                end = "the gauge block / the other finger" if closing else "its open stop"
                raise HomingError(
                    f"{', '.join(missing)} did not stall against {end} within {timeout_s:.0f} s"
                    f" ({where}): is the motor turning the screw, and is the stop there?"
                )
            self.sleep(POLL_S)
        return found

    def run(self) -> Fingers:
        """Home both fingers; returns the calibration (HomingError when the ends found
        disagree with the hand file)."""
        self._prepare()
        self.log(f"closing both fingers at {self.speed_mm_s} mm/s onto {self._gauge_text()}")
        closed = self._push(closing=True)
        self.log("opening both fingers to their open stops")
        opened = self._push(closing=False)
        cal = {}
        for role, j in self.joints.items():
            stroke = abs(closed[role] - opened[role]) * j.mm_per_rev / j.pulses_per_rev
            cal[role] = FingerCalibration(opened[role], closed[role], round(stroke, 4))
            inward = 1.0 if role == "finger_left" else -1.0
            back = _push_sign(j, inward) * round(BACKOFF_MM * j.pulses_per_rev / j.mm_per_rev)
            self.bus.write(j.dxl_id, "goal_position", opened[role] + back)
        g = self.hand.geometry
        predicted = g.max_width_mm - cal["finger_left"].stroke_mm - cal["finger_right"].stroke_mm
        error = predicted - self.gauge_mm
        if abs(error) > WIDTH_TOLERANCE_MM:
            raise HomingError(
                f"the closed width from the open stops and the strokes ({predicted:.2f} mm ="
                f" {g.max_width_mm} - {cal['finger_left'].stroke_mm:.2f} -"
                f" {cal['finger_right'].stroke_mm:.2f}) is {error:+.2f} mm off the"
                f" {self._gauge_text()}: the hand file's finger.lead_mm or"
                " geometry.max_width_mm does not describe this hand, or the block moved"
            )
        for role in self.joints:
            self.bus.write(self._id(role), HOMED_MARK[0], HOMED_MARK[1])
        return Fingers(
            made=now_iso(),
            gauge_mm=self.gauge_mm,
            current_ma=round(self.current_ma or 0.0, 3),
            width_error_mm=round(error, 4),
            finger_left=cal["finger_left"],
            finger_right=cal["finger_right"],
        )

    def _gauge_text(self) -> str:
        return f"a {self.gauge_mm} mm gauge block" if self.gauge_mm else "each other"


def zero_pulses(fingers: Fingers) -> dict[str, int]:
    """The bridge's finger zeros (units.joints) from a calibration."""
    return {r: c.open_pulses for r, c in fingers.by_role().items()}
