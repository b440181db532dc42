"""The bridge's safety rules, as pure functions of the command, the state and the hand file.

Enforced whatever the commands say:
- a command is rejected (and counted) if any value is non-finite or its deadline is not a
  positive integer; a rejected command never reaches the motors;
- a command is in force only until its `deadline_ns` and for at most `command_timeout_ms`
  (hand file) after it arrived; outside that window the bridge *holds*: belts stop,
  fingers stop where they are without opening (the object is not dropped). These two
  rules are beltgrip.validity's, shared with the real-time simulator;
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

# The command rules (which command is in force, which are refused) are every consumer's of
# control.command, the simulator's too: they live in beltgrip.validity, re-exported here
# for the bridge.
from beltgrip.validity import command_in_force as command_in_force
from beltgrip.validity import command_problem as command_problem
from beltgrip.validity import future_problem as future_problem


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
