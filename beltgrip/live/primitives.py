"""The small parts of Foxglove's JSON messages: times, colours, points, poses.

Colours come from the overlay's own constants (beltgrip/perception/overlay.py, OpenCV
BGR 0..255), so the live annotations and the scene use the colours of the video.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

Json = dict[str, Any]


def time_of(ns: int) -> Json:
    """A Foxglove time from nanoseconds (a negative stamp is clamped to 0: the schema's
    `sec` is unsigned)."""
    ns = max(0, int(ns))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


ZERO_DURATION: Json = {"sec": 0, "nsec": 0}  # a scene entity's lifetime 0: until replaced


def rgba(bgr: Sequence[int], a: float = 1.0) -> Json:
    """A Foxglove colour (RGBA, 0..1) of an OpenCV BGR colour."""
    return {"r": bgr[2] / 255.0, "g": bgr[1] / 255.0, "b": bgr[0] / 255.0, "a": float(a)}


CLEAR: Json = {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}

# Foxglove's image coordinates put the origin at the top-left *corner* of the top-left
# pixel; OpenCV's (and so the observation's pixel fields) at that pixel's centre.
PIXEL_CENTRE = 0.5


def px(p: Sequence[float]) -> Json:
    """A Foxglove image point of an observation's pixel (u, v) (see PIXEL_CENTRE)."""
    return {"x": float(p[0]) + PIXEL_CENTRE, "y": float(p[1]) + PIXEL_CENTRE}


def point3(x: float, y: float, z: float = 0.0) -> Json:
    return {"x": float(x), "y": float(y), "z": float(z)}


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw_rad: float = 0.0) -> Json:
    """A pose at (x, y, z), turned by `yaw_rad` about +Z (a quaternion)."""
    return {
        "position": point3(x, y, z),
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2), "w": math.cos(yaw_rad / 2)},
    }


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
