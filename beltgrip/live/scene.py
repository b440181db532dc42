"""The hand as a 2D scene (`foxglove.SceneUpdate`), in hand millimetres.

Frame `hand` (pipelines/hand.toml: X right, Y up, seen from the camera), one unit a
millimetre, everything in the plane Z = 0 so that a top-down 3D panel shows the drawing
of the paper's Fig. 6: two entities, replaced on each update,

- `hand`: each belt's straight run over the belt length at the finger's measured
  position (hand.state: the undeflected belt surface's X), bent in to the observed
  contact where the object presses it back (the rubber gives, up to
  `belt_rubber.max_deflection_mm`, and the controller's eq. (7) relies on it); the
  finger's frame behind that room; and an arrow in the room for each belt's measured
  velocity (1 mm of arrow per mm/s; up is +Y);
- `object`: the outline perception measured (contour and hull, mm), the contacts and
  next contacts, the centroid, and the controller's predicted contour (eq. (3)).

The finger body's width is not in the hand file (the belts are what touch the object):
FINGER_BODY_MM is a drawing choice, not a dimension.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from beltgrip.hand import HandConfig
from beltgrip.live import foxglove_schemas as fs
from beltgrip.live.primitives import ZERO_DURATION, Json, finite, point3, pose, rgba, time_of
from beltgrip.perception import overlay as ov
from beltgrip.schemas.messages import ControllerState, HandState, ObjectObservation

FRAME = "hand"
FINGER_BODY_MM = 8.0  # drawing only (see the module docstring)
ARROW_MM_PER_MM_S = 1.0
LINE_MM = 0.6
FINGER_GREY = (150, 150, 150)
BELT_GREY = (60, 60, 60)
PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def _entity(ts: Json, eid: str, **prims: list[Json]) -> Json:
    out: Json = {
        "timestamp": ts,
        "frame_id": FRAME,
        "id": eid,
        "lifetime": ZERO_DURATION,
        "frame_locked": False,
        "metadata": [],
    }
    for kind in PRIMITIVES:
        out[kind] = prims.get(kind, [])
    return out


def _line(points: Sequence[Sequence[float]], bgr: Sequence[int], kind: int, z: float) -> Json:
    return {
        "type": kind,
        "pose": pose(),
        "thickness": LINE_MM,
        "scale_invariant": False,
        "points": [point3(p[0], p[1], z) for p in points],
        "color": rgba(bgr),
        "colors": [],
        "indices": [],
    }


def _cube(x: float, y: float, w: float, h: float, bgr: Sequence[int]) -> Json:
    return {"pose": pose(x, y, 0.0), "size": point3(w, h, 0.5), "color": rgba(bgr, 0.8)}


def _dot(p: Sequence[float], bgr: Sequence[int], d: float = 2.5, a: float = 1.0) -> Json:
    return {"pose": pose(p[0], p[1], 1.0), "size": point3(d, d, d), "color": rgba(bgr, a)}


def _arrow(x: float, y: float, v_mm_s: float, bgr: Sequence[int]) -> Json | None:
    length = abs(v_mm_s) * ARROW_MM_PER_MM_S
    if not finite(v_mm_s) or length < 0.5:
        return None
    yaw = math.pi / 2 if v_mm_s > 0 else -math.pi / 2  # an arrow points along its pose's +X
    head = min(3.0, length / 2)
    return {
        "pose": pose(x, y - math.copysign(length / 2, v_mm_s), 1.0, yaw),
        "shaft_length": length - head,
        "shaft_diameter": 0.8,
        "head_length": head,
        "head_diameter": 2.4,
        "color": rgba(bgr),
    }


def _belt_run(
    x: float, out: float, y0: float, y1: float, contact: Sequence[float] | None, room: float
) -> list[tuple[float, float]]:
    """The belt surface from the top to the bottom of its run: straight at `x`, or bent
    in to `contact` where the object presses it back into the room behind it."""
    if contact is not None and finite(*contact) and y0 < contact[1] < y1:
        depth = (x - contact[0]) * -out  # how far the contact lies behind the surface
        if 0 < depth <= room:
            return [(x, y1), (float(contact[0]), float(contact[1])), (x, y0)]
    return [(x, y1), (x, y0)]


def hand_entity(hand: HandConfig, state: HandState, obs: ObjectObservation | None = None) -> Json:
    """The fingers and belts at the positions and belt velocities `state` reports, each
    belt bent in at the contact of `obs` (the newest observation) where it presses it."""
    g = hand.geometry
    room = hand.belt_rubber.max_deflection_mm
    ts = time_of(state.header.stamp_ns)
    y0, y1 = g.belt_top_y_mm - g.belt_length_mm, g.belt_top_y_mm
    ym = (y0 + y1) / 2
    found = obs is not None and obs.found
    cubes, lines, arrows = [], [], []
    sides = (
        (state.finger_pos_mm.left, -1.0, state.belt_vel_mm_s.left, ov.BLUE,
         obs.contact_left_mm if found else None),
        (state.finger_pos_mm.right, 1.0, state.belt_vel_mm_s.right, ov.PINK,
         obs.contact_right_mm if found else None),
    )  # fmt: skip
    for x, out, v, colour, contact in sides:
        if not finite(x):
            continue
        frame_x = x + out * (g.belt_thickness_mm + room + FINGER_BODY_MM / 2)
        cubes.append(_cube(frame_x, ym, FINGER_BODY_MM, g.belt_length_mm + 6.0, FINGER_GREY))
        run = _belt_run(x, out, y0, y1, contact, room)
        belt = _line(
            [(px + out * g.belt_thickness_mm / 2, py) for px, py in run],
            BELT_GREY,
            fs.LINE_PRIM_STRIP,
            0.5,
        )
        belt["thickness"] = g.belt_thickness_mm
        lines.append(belt)
        arrow = _arrow(x + out * (g.belt_thickness_mm + room / 2), ym, v, colour)
        if arrow is not None:
            arrows.append(arrow)
    return _entity(ts, "hand", cubes=cubes, lines=lines, arrows=arrows)


def object_entity(obs: ObjectObservation, ctrl: ControllerState | None) -> Json:
    """The object's measured outline and contacts (nothing when it was not found) and the
    controller's predicted contour."""
    ts = time_of(obs.header.stamp_ns)
    lines: list[Json] = []
    spheres: list[Json] = []
    if obs.found:
        if len(obs.contour_mm) >= 2:
            lines.append(_line(obs.contour_mm, ov.PALE_BLUE, fs.LINE_PRIM_LOOP, 0.6))
        if len(obs.hull_mm) >= 2:
            lines.append(_line(obs.hull_mm, ov.GREEN, fs.LINE_PRIM_LOOP, 0.7))
        spheres += [
            _dot(obs.contact_left_mm, ov.BLUE),
            _dot(obs.contact_right_mm, ov.PINK),
            _dot(obs.next_left_mm, ov.BLUE, 2.0, 0.4),
            _dot(obs.next_right_mm, ov.PINK, 2.0, 0.4),
            _dot(obs.centroid_mm, ov.YELLOW),
            _dot(obs.rot_center_mm, ov.BLACK, 1.5),
        ]
    if ctrl is not None and len(ctrl.predicted_contour_mm) >= 2:
        lines.append(_line(ctrl.predicted_contour_mm, ov.MAGENTA, fs.LINE_PRIM_LOOP, 0.8))
    return _entity(ts, "object", lines=lines, spheres=spheres)


def scene_update(entities: Sequence[Json]) -> Json:
    return {"deletions": [], "entities": list(entities)}
