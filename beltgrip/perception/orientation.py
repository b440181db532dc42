"""Orientation theta(t): the angle from +X to the line from the centroid to the blue marker
(paper VI-A-3), unwrapped frame to frame into a cumulative angle."""

from __future__ import annotations

import math


def marker_angle(centroid_mm: tuple[float, float], marker_mm: tuple[float, float]) -> float:
    """theta in (-pi, pi]: angle between +X and c_pos -> marker, counter-clockwise positive
    (hand frame, Y up, seen from the camera). Raises ValueError when they coincide."""
    dx = marker_mm[0] - centroid_mm[0]
    dy = marker_mm[1] - centroid_mm[1]
    if dx == 0.0 and dy == 0.0:
        raise ValueError("marker at the centroid: orientation undefined")
    return math.atan2(dy, dx)


def wrap_pi(a: float) -> float:
    """a wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def unwrap_angle(previous: float | None, raw: float) -> float:
    """Cumulative angle: the value congruent to `raw` (mod 2 pi) nearest to `previous`.

    So crossing +-180 deg continues smoothly (179 deg -> -179 deg reads 181 deg) and one
    full revolution reads 2 pi. Correct as long as the object turns less than 180 deg
    between two frames (the paper's rates are a few degrees per frame). None = no history:
    the raw angle is the start.
    """
    if previous is None:
        return raw
    return previous + wrap_pi(raw - previous)
