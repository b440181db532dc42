"""Present contacts p_cl, p_cr, rotation centre c_rot and next contacts p_nl, p_nr
(paper V-B, Fig. 8(c)), in the hand frame.

Everything here takes the convex hull in hand millimetres, counter-clockwise with Y up
(`hull.ccw_in_hand`), because the belts run along hand Y: "leftmost" means least hand X,
which is the image's leftmost only for a camera square to the hand.

Rotation geometry. Under a counter-clockwise rotation (theta growing) the left contact
slides down the left belt (velocity omega z x (-R x) = -omega R y) and the hull vertex
*above* it is the one that swings onto the belt next; on the right the contact slides up
and the vertex *below* comes next. In the hull's CCW order that is, on both sides, the
previous vertex (index - 1); clockwise rotation mirrors everything (index + 1). We call
the side the next contact comes from "ahead" and the other "behind".

Interpretation where the paper is silent (ties): when two hull vertices are within
`tie_mm` of the extreme X, an edge lies (almost) flat on the belt and the belt touches
both. The paper's "leftmost vertex" is then decided by image noise. We take the vertex
*behind* (the one the rotation is leaving): then the next contact is the tied vertex and
beta is ~0 up to the switch, i.e. the controller slows through the switch, which is the
purpose of beta (paper V-B); once the new vertex is clearly extreme, it becomes the
present contact and beta jumps to the next edge's angle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np

Side = Literal["left", "right"]
Direction = Literal["ccw", "cw"]


def _ahead_sign(side: Side, direction: Direction) -> float:
    """+1 when the next contact comes from +Y of the present one, -1 from -Y."""
    s = 1.0 if side == "left" else -1.0
    return s if direction == "ccw" else -s


def present_contact_index(
    hull_mm: np.ndarray,
    side: Side,
    direction: Direction = "ccw",
    tie_mm: float = 0.0,
    edge_gap: Callable[[int, int], float | None] | None = None,
    slack_mm: float = 0.0,
) -> int:
    """Index in the hull of p_cl (side="left": least X) or p_cr ("right": greatest X).

    Vertices within `tie_mm` of the extreme X are tied; of those, the one furthest behind
    in the rotation is chosen (module docstring).

    The vertices' own X is quantised to the pixel grid (1 px ~ 0.16 mm, against a 0.1 mm
    tie): an edge 2 deg off the belt can read as flat, and the wrong corner, a whole edge
    away from the true contact, be taken. With `edge_gap(i, j)` (how much further out
    vertex i lies than vertex j, measured more finely, e.g. perception.subpixel; None if
    it cannot tell), the tie between the extreme vertex and each hull neighbour within
    `tie_mm + slack_mm` of it is decided on that measure instead."""
    x = hull_mm[:, 0] if side == "right" else -hull_mm[:, 0]
    if edge_gap is None:
        tied = np.flatnonzero(x >= x.max() - tie_mm)
    else:
        n = len(hull_mm)
        i = int(np.argmax(x))
        members = {i}
        for j in {(i - 1) % n, (i + 1) % n} - {i}:
            if x[i] - x[j] > tie_mm + slack_mm:
                continue
            gap = edge_gap(i, j)
            gap = float(x[i] - x[j]) if gap is None else gap
            if gap < -tie_mm:
                return j  # the neighbour is the extreme one; its corner pixel misled
            if gap <= tie_mm:
                members.add(j)
        tied = np.array(sorted(members))
    if tied.size == 1:
        return int(tied[0])
    behind = -_ahead_sign(side, direction) * hull_mm[tied, 1]
    return int(tied[np.argmax(behind)])


def next_contact_index(n_hull: int, i_contact: int, direction: Direction = "ccw") -> int:
    """Index of p_n: the hull neighbour of the present contact in the direction of
    rotation (index - 1 for counter-clockwise on both sides, + 1 for clockwise)."""
    if n_hull < 2:
        raise ValueError("a hull needs at least 2 vertices to have a next contact")
    step = -1 if direction == "ccw" else 1
    return (i_contact + step) % n_hull


def rotation_center(p_cl: np.ndarray, p_cr: np.ndarray) -> np.ndarray:
    """c_rot(t): the midpoint of the two present contacts (paper V-B)."""
    return 0.5 * (np.asarray(p_cl, dtype=np.float64) + np.asarray(p_cr, dtype=np.float64))


# Hull vertices turning by less than this are on a curve, not a corner (perception's
# `corner_turn_deg`, and the controller's contact tie hysteresis, control/geometry.py).
# Measured over full turns of the 32 samples: Douglas-Peucker vertices of the curves turn
# by up to 42.5 deg (small pear, automatic mode; 40 misread it as a corner and put its
# contact 0.75 mm off), the samples' corners by >= 53 deg (asymmetric trapezoid), except
# the L shapes' hull corners (18-45 deg), whose touching set is within a few tenths of a
# mm of the corner either way. Midway: 48.
CORNER_TURN_DEG = 48.0


def turning_angle(hull: np.ndarray, i: int) -> float:
    """Exterior (turning) angle of the polygon `hull` at vertex i, rad in [0, pi]."""
    n = len(hull)
    (ax, ay), (bx, by), (cx, cy) = hull[i - 1], hull[i], hull[(i + 1) % n]
    ux, uy, vx, vy = bx - ax, by - ay, cx - bx, cy - by
    nu, nv = math.hypot(ux, uy), math.hypot(vx, vy)
    if nu == 0 or nv == 0:
        return 0.0
    return math.acos(max(-1.0, min(1.0, (ux * vx + uy * vy) / (nu * nv))))


def refine_contact(
    hull_mm: np.ndarray,
    i_contact: int,
    contour_mm: np.ndarray,
    side: Side,
    tie_mm: float,
    corner_turn_rad: float,
) -> np.ndarray:
    """Where the outline really touches the belt, given the hull's contact vertex.

    The Douglas-Peucker vertex is a corner of the approximation. On a polygonal object it
    is the touching corner itself (the paper's answer, kept). On a curved outline (circle,
    ellipse, pear) the point that touches lies between two vertices, up to half a chord
    away along the belt. The two cases differ in the hull's turning angle at the vertex:
    a real corner of the samples turns by >= 53 deg (asymmetric trapezoid; the L shapes'
    obtuse hull corners aside), a Douglas-Peucker vertex of a curve of radius r by about
    2 sqrt(2 epsilon / r) (~20-25 deg for the samples, up to 42.5 on pixels). Below
    `corner_turn_rad` the contact is the mean of the touching set (contour points within
    `tie_mm` of the extreme X), which is symmetric about the tangent point. Our
    refinement, not the paper's: it makes R(t) and the predicted contacts of a round
    object follow its real contact.
    """
    vertex = hull_mm[i_contact].astype(np.float64)
    if turning_angle(hull_mm, i_contact) >= corner_turn_rad:
        return vertex
    x = contour_mm[:, 0] if side == "right" else -contour_mm[:, 0]
    touching = contour_mm[x >= x.max() - tie_mm]
    return touching.mean(axis=0).astype(np.float64)
