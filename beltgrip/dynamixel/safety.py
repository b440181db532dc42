"""The bridge's safety rules, as pure functions of the command, the state and the hand file.

Enforced whatever the commands say:
- a command is rejected (and counted) if any value is non-finite or its deadline is not a
  positive integer; a rejected command never reaches the motors;
- a command is in force only until its `deadline_ns` and for at most `command_timeout_ms`
  (hand file) after it arrived; outside that window the bridge *holds*: belts stop,
  fingers stop where they are without opening (the object is not dropped);
- velocities are clamped to the hand file's finger and belt maxima;
- each finger's goal is kept inside its stroke: the left finger's X in
  [-max_width/2, -min_width/2], the right finger's in [min_width/2, max_width/2], so the
  width right - left stays in [min_width, max_width] (0-60 mm) whatever the command;
- the finger force is bounded by the motor current (units.finger_current_limit_ma), set at
  start-up as Current Limit and Goal Current of the current-based position mode.

Interpretation: the hand file gives the width range, not each finger's stroke. Splitting
it symmetrically about X = 0 (the hand frame's origin is midway between the finger bases)
is the reading that keeps both fingers on their own side of the centre line; the lead is
asked to put the per-finger stroke in hand.toml if the mechanism allows more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import HandCommand


def command_problem(cmd: object) -> str | None:
    """Why a command must be rejected, or None if it is well-formed.

    HandCommand already refuses non-finite velocities when built or decoded; this check
    is repeated here because in-process callers (tests, the offline evaluation) can hand
    the bridge any object, and a mutated Struct is not re-validated.
    """
    if not isinstance(cmd, HandCommand):
        return f"not a HandCommand: {type(cmd).__name__}"
    for name, pair in (
        ("finger_vel_mm_s", cmd.finger_vel_mm_s),
        ("belt_vel_mm_s", cmd.belt_vel_mm_s),
    ):
        for side in ("left", "right"):
            v = getattr(pair, side)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                return f"{name}.{side} is not a finite number: {v!r}"
    if not isinstance(cmd.deadline_ns, int) or cmd.deadline_ns <= 0:
        return f"deadline_ns must be a positive integer, got {cmd.deadline_ns!r}"
    return None


def command_in_force(
    deadline_ns: int, received_ns: int, now_ns: int, timeout_ns: int, check_deadline: bool = True
) -> bool:
    """Whether a command received at `received_ns` still applies at `now_ns`.

    It applies until the earlier of its own deadline and `timeout_ns` after it arrived
    (the issue's "past its deadline or absent for more than 100 ms"). `check_deadline`
    False ignores the deadline, for set-ups whose stamps are not on the bridge's clock
    (a simulator's clock); the arrival timeout always applies.
    """
    if now_ns - received_ns > timeout_ns:
        return False
    return not (check_deadline and now_ns > deadline_ns)


def clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


@dataclass(frozen=True)
class Limits:
    """The bounds the bridge enforces, from the hand file."""

    finger_vel_mm_s: float
    belt_vel_mm_s: float
    finger_acc_mm_s2: float
    left_stroke_mm: tuple[float, float]
    right_stroke_mm: tuple[float, float]

    @staticmethod
    def from_hand(hand: HandConfig) -> Limits:
        g = hand.geometry
        half_max, half_min = g.max_width_mm / 2.0, g.min_width_mm / 2.0
        return Limits(
            finger_vel_mm_s=hand.finger.max_vel_mm_s,
            belt_vel_mm_s=hand.belt.max_vel_mm_s,
            finger_acc_mm_s2=hand.finger.max_acc_mm_s2,
            left_stroke_mm=(-half_max, -half_min),
            right_stroke_mm=(half_min, half_max),
        )

    def stroke(self, side: str) -> tuple[float, float]:
        return self.left_stroke_mm if side == "left" else self.right_stroke_mm


def clamp_velocities(
    finger: tuple[float, float], belt: tuple[float, float], lim: Limits
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Finger and belt velocities (left, right) clamped to the hand file's maxima."""
    fv, bv = lim.finger_vel_mm_s, lim.belt_vel_mm_s
    return (
        (clamp(finger[0], -fv, fv), clamp(finger[1], -fv, fv)),
        (clamp(belt[0], -bv, bv), clamp(belt[1], -bv, bv)),
    )


def finger_goal_mm(
    side: str, present_mm: float, vel_mm_s: float, horizon_s: float, lim: Limits
) -> float:
    """Goal position that makes a position-controlled finger move at `vel_mm_s`.

    The goal is placed v * horizon_s + v^2 / (2 a) ahead of the present position (the
    bridge uses the command timeout as horizon, a the finger's Profile Acceleration) and
    the motor's Profile Velocity is set to |v|. The braking term matters: with the goal
    only v * horizon ahead, the motor's profile starts braking as soon as it is within
    v^2 / (2a) of it (0.58 mm at 6.8 mm/s and 40 mm/s^2, nearly the 0.68 mm a 100 ms
    horizon gives), so one late cycle slows the finger. With it, the finger runs at |v|
    while goals keep coming, and if they stop (bridge crashed, bus cut) it runs on for at
    most `horizon_s` and then brakes to a stop, as a stop command after the timeout would.
    Clamped to the stroke.
    """
    lo, hi = lim.stroke(side)
    ahead = vel_mm_s * horizon_s + math.copysign(
        vel_mm_s**2 / (2.0 * lim.finger_acc_mm_s2), vel_mm_s
    )
    return clamp(present_mm + ahead, lo, hi)


def finger_hold_mm(
    side: str,
    present_mm: float,
    present_vel_mm_s: float,
    lim: Limits,
    last_goal_mm: float | None = None,
) -> float:
    """Where to hold a finger when commands lapse: its stopping point or its last goal,
    whichever is more closed, never more open than where it is.

    A finger moving at v with deceleration a stops v^2 / (2a) further on; a goal behind
    that point would make the motor overshoot and come back. A finger pressing on the
    object sits behind its goal: in current-based position mode the squeeze is the
    position error (up to Goal Current), so a hold at the present position would release
    the grasp force, the opposite of holding. The last goal written while commands were
    in force (at most one horizon ahead of the finger, safety.finger_goal_mm) keeps that
    force; a last goal on the opening side is not taken (the finger must not open further
    to stop). Closing is +X for the left finger and -X for the right one.
    """
    a = lim.finger_acc_mm_s2
    stop = present_mm + math.copysign(present_vel_mm_s**2 / (2.0 * a), present_vel_mm_s)
    candidates = [present_mm, stop] + ([last_goal_mm] if last_goal_mm is not None else [])
    goal = max(candidates) if side == "left" else min(candidates)
    lo, hi = lim.stroke(side)
    return clamp(goal, lo, hi)


# A command *from the future* claims to answer a frame captured after now, so its deadline
# is far ahead too and the bridge would obey it. No honest controller produces one (a
# command copies the header of the frame it answers, captured before the command was
# computed); it comes from a clock that jumped, a replayed or forged message, or a bug.
def future_problem(cmd: HandCommand, now_ns: int, tolerance_ns: int) -> str | None:
    """Why `cmd` must be refused because it is stamped in the future, or None.

    `now_ns` is the bridge's clock, on the time base of the stamps (the camera's frames are
    stamped on the robot's wall clock, which the bridge reads); `tolerance_ns` is how far
    ahead a stamp may be and still be believed. The bridge uses its command timeout
    (100 ms): far above clock-mapping noise on one machine, and a command that far ahead
    would otherwise stay in force for a whole timeout. Only meaningful where stamps and
    `now_ns` share a clock (MotorBridge.check_deadline)."""
    ahead = cmd.header.stamp_ns - now_ns
    if ahead > tolerance_ns:
        return (
            f"stamped {ahead / 1e6:.1f} ms in the future (more than {tolerance_ns / 1e6:.0f} ms "
            "ahead of this machine's clock): refused"
        )
    return None
