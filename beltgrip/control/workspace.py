"""Which goals the hand can pursue: a Goal (or a pipeline's goal parameters) checked
against the workspace the hand file gives, before the controller plans with it.

Why: a goal is a valid message whatever finite numbers it holds, but not a valid
intention. x = 1e300 mm was accepted: the controller planned toward a point far
outside the hand, the belts ran at -64 mm/s (their maximum), pushed the object 23 mm down
and lost it (issue 18, 4b). Each bound below is where the hand
stops being able to act on the object, so a goal beyond it can only be a mistake or a
forgery; it is refused with the bound named, and the controller keeps its goal.

One pure function, `goal_problem`, used wherever a goal enters: Controller (its
parameters and `set_goal`, which the controller node and the lock-step loop call), the
pipeline loader (a pipeline file's goal is an exit-2 error before anything runs) and
`--goal-deg` (beltgrip demo, eval).
"""

from __future__ import annotations

import math

from beltgrip.hand import HandConfig

THETA_GOAL_MAX_REV = 10.0
"""The largest |theta goal|, in revolutions. The belts are endless, so no mechanism bounds
the rotation; the bound is the task's. The paper's goals are at most one revolution
(Table 6: 360 deg), and a longer rotation is what `continuous` is for (it rotates until
told otherwise, paper VII-A). Ten revolutions leave a tenfold margin over any trial and
still catch the commonest unit mistake: degrees sent as radians (90 "rad" is 14.3
revolutions, 360 "rad" 57.3)."""

THETA_GOAL_MAX_RAD = THETA_GOAL_MAX_REV * 2.0 * math.pi


def goal_x_range_mm(hand: HandConfig) -> tuple[float, float]:
    """The object's centroid lies between the two fingers' contact surfaces, each within
    its stroke (the left finger's X in [-max_width/2, -min_width/2], the right one's in
    [min_width/2, max_width/2]; beltgrip.dynamixel.safety.Limits): outside +-max_width/2
    it would be outside the hand."""
    half = hand.geometry.max_width_mm / 2.0
    return (-half, half)


def goal_y_range_mm(hand: HandConfig) -> tuple[float, float]:
    """The belts hold and move the object only where their straight run touches it:
    Y in [belt_top_y - belt_length, belt_top_y] (hand.toml's hand frame). A centroid goal
    past either end would drive the contacts off the belt."""
    g = hand.geometry
    return (g.belt_top_y_mm - g.belt_length_mm, g.belt_top_y_mm)


def goal_problem(hand: HandConfig, x_mm: float, y_mm: float, theta_rad: float) -> str | None:
    """Why the goal (centroid X, Y in mm, theta in rad, hand frame) cannot be pursued, or
    None: a value that is not finite, or one outside the workspace (module doc)."""
    for name, v in (("x_mm", x_mm), ("y_mm", y_mm), ("theta_rad", theta_rad)):
        if not math.isfinite(v):
            return f"goal {name} must be finite, got {v}"
    for name, v, (lo, hi), why in (
        ("x_mm", x_mm, goal_x_range_mm(hand), "between the fingers at their widest"),
        ("y_mm", y_mm, goal_y_range_mm(hand), "along the belts' straight run"),
    ):
        if not lo <= v <= hi:
            return f"goal {name} = {v:g} is outside [{lo:g}, {hi:g}] mm ({why})"
    if abs(theta_rad) > THETA_GOAL_MAX_RAD:
        return (
            f"goal theta_rad = {theta_rad:g} is beyond +-{THETA_GOAL_MAX_RAD:.4g} rad "
            f"({THETA_GOAL_MAX_REV:g} revolutions; for longer, a continuous goal)"
        )
    return None
