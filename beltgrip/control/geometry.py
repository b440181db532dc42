"""Contact points, next contact points and beta from the convex hull (paper V-B, Fig. 8).

Perception reports contacts and betas too, but the controller derives them again from
`hull_mm` because two choices belong to the controller: the rotation direction (the next
contact is the hull neighbour on the side the rotation brings in) and how a tie (an edge
lying flat on a belt) is resolved. With the paper's eq. (2) taken literally, beta -> 0 as
an edge approaches a belt, the rotation shrinks by (1 - K_theta) each frame and never
completes the switch. Here vertices within `tol_mm` of the extreme X count as touching
(the perception cannot tell them apart; the default tolerance is one pixel at the object
plane), and among them the one the rotation will make extreme is the contact, so beta is
measured to the edge after the flat one.

A tie is entered at `tol_mm` and left only past a wider `keep_tol_mm` (hysteresis): the
caller passes the contacts it chose last frame (`keep`, carried along with the object's
observed motion) and, if it lands on a hull vertex (within the wider band, and nearer to
it than half the way to any other vertex) that is still the one the rotation makes
extreme within the wider band, it stays the contact. Without that, an edge lying within
~one pixel of flat sat on the tie boundary and perception noise (a hull vertex jitters
by 1-2 px from frame to frame) flipped the contact between the edge's two ends every few
frames. Each flip moves R, c_rot and phi (eq. (4)), so delta_deflect (eq. (5)) jumped by
over a millimetre and eq. (7) reversed the fingers; a finger needs 80 ms to turn round
(hand.toml), so eq. (1) found no budget in either state, allowed no rotation, and the
object stayed on the boundary: a limit cycle, seen as the proposed method's stalls of L
shapes at 177-181 deg. Keeping never picks another vertex than the one last frame's
contact lands on, so it cannot make a switch early, and it keeps only a corner
(CORNER_MIN_TURN_RAD): on a curved outline the narrow rule decides as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beltgrip.perception.contacts import CORNER_TURN_DEG, turning_angle

Point = tuple[float, float]

# The tie hysteresis keeps only a corner: a hull vertex where the outline turns by at least
# CORNER_TURN_DEG (perception's measured bound between the samples' corners and the
# vertices of a curve). A corner is a point of the object and comes back in the next
# frame's hull where the object's motion puts it; the hull vertices of a curved outline are
# resampled every frame, sliding along it, so keeping one kept a point that was no longer
# the contact (with a 1-pixel match only, a pear stalled at 139 deg with Method A in a
# quick evaluation).
CORNER_MIN_TURN_RAD = math.radians(CORNER_TURN_DEG)


class GeometryError(ValueError):
    """A hull the contact analysis cannot use (too few distinct points, non-finite)."""


@dataclass(frozen=True)
class Contacts:
    """Present and next contacts (hand mm) and the betas (rad, >= 0) of section V-B."""

    left: Point
    right: Point
    next_left: Point
    next_right: Point
    beta_left_rad: float
    beta_right_rad: float

    @property
    def rot_center(self) -> Point:
        """c_rot(t): the midpoint of the two contact points."""
        return (0.5 * (self.left[0] + self.right[0]), 0.5 * (self.left[1] + self.right[1]))


def _ccw_hull_vertices(hull_mm: np.ndarray, tol_mm: float) -> np.ndarray:
    """The hull's vertices counter-clockwise, without repeats closer than `tol_mm`."""
    pts = np.asarray(hull_mm, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(pts)):
        raise GeometryError("hull_mm has non-finite coordinates")
    x, y = pts[:, 0], pts[:, 1]
    area2 = float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    if area2 < 0:
        pts = pts[::-1]
    keep = [0]
    for i in range(1, len(pts)):
        if math.dist(pts[i], pts[keep[-1]]) > tol_mm:
            keep.append(i)
    if len(keep) > 1 and math.dist(pts[keep[-1]], pts[keep[0]]) <= tol_mm:
        keep.pop()
    out = pts[keep]
    if len(out) < 3:
        raise GeometryError(f"hull_mm has {len(out)} distinct vertices, needs at least 3")
    return out


def _angle_to(vec: np.ndarray, target_rad: float, s: int) -> float:
    """The rotation in direction s (rad, in [0, 2 pi)) that turns `vec` onto `target_rad`."""
    a = math.atan2(float(vec[1]), float(vec[0]))
    return (s * (target_rad - a)) % (2.0 * math.pi)


def _pick(pts: np.ndarray, left: bool, s: int, tol_mm: float) -> tuple[int, int, float]:
    """(contact index, next-contact index, beta) for one side.

    Under a CCW rotation points on the left move down and points above the left contact
    move left, so among tied leftmost vertices the highest one is the contact, its next
    contact is the neighbour above it (the previous vertex in CCW order) and beta is the
    CCW rotation that makes the edge contact->next point straight up (+Y), i.e. lie flat
    on the left belt. The right side is the same turned by pi (lowest tied vertex, edge
    pointing -Y); CW mirrors both.
    """
    xs = pts[:, 0]
    extreme = xs.min() if left else xs.max()
    tied = np.flatnonzero(np.abs(xs - extreme) <= tol_mm)
    # Which tied vertex the rotation makes extreme next: CCW-left and CW-right pick the
    # highest, CCW-right and CW-left the lowest.
    pick_high = (s > 0) == left
    ys = pts[tied, 1]
    i = int(tied[np.argmax(ys)] if pick_high else tied[np.argmin(ys)])
    n = len(pts)
    step = -1 if s > 0 else 1  # next contact: previous vertex (CCW) or next vertex (CW)
    j = (i + step) % n
    # Skip vertices still within the tie (an edge lying flat on the belt).
    for _ in range(n - 1):
        if abs(xs[j] - extreme) > tol_mm:
            break
        j = (j + step) % n
    # The direction the edge must point to lie on the belt: +Y on the left for CCW.
    target = math.pi / 2 if left == (s > 0) else -math.pi / 2
    beta = _angle_to(pts[j] - pts[i], target, s)
    return i, j, beta


def _side(
    pts: np.ndarray, left: bool, s: int, tol_mm: float, keep: Point | None, keep_tol_mm: float
) -> tuple[int, int, float]:
    """`_pick` with the tie hysteresis of the module docstring: last frame's contact
    `keep` (None: none) stays while it is the pick within `keep_tol_mm`."""
    picked = _pick(pts, left, s, tol_mm)
    if keep is None or keep_tol_mm <= tol_mm:
        return picked
    d = np.hypot(pts[:, 0] - keep[0], pts[:, 1] - keep[1])
    order = np.argsort(d)
    k = int(order[0])
    # Last frame's vertex must be found where the object's motion put it, within the
    # band (a corner's vertex jitters by 1-2 px; a stale theta, the marker lost, moves the
    # point by more and then nothing is kept), and unambiguously nearer to one vertex.
    if d[k] > keep_tol_mm or d[k] >= 0.5 * np.hypot(*(pts[order[1]] - pts[k])):
        return picked
    if turning_angle(pts, k) < CORNER_MIN_TURN_RAD:  # not a corner (see CORNER_MIN_TURN_RAD)
        return picked
    wide = _pick(pts, left, s, keep_tol_mm)
    return wide if wide[0] == k else picked


def contacts_and_betas(
    hull_mm: np.ndarray | list[Point],
    s: int,
    tol_mm: float,
    keep: tuple[Point | None, Point | None] = (None, None),
    keep_tol_mm: float = 0.0,
) -> Contacts:
    """Present contacts p_cl, p_cr, next contacts p_nl, p_nr and beta_l, beta_r (V-B).

    `s` is +1 for a CCW rotation, -1 for CW; `tol_mm` the tie tolerance, `keep` last
    frame's (left, right) contacts where the object has since moved them and
    `keep_tol_mm` the band a tie is held in (see the module docstring; the defaults keep
    nothing). beta is the angle between the edge present->next contact and the belt:
    the rotation left before the contact switches to the next vertex.
    """
    if s not in (1, -1):
        raise ValueError(f"direction sign must be +1 or -1, got {s}")
    pts = _ccw_hull_vertices(np.asarray(hull_mm, dtype=float), tol_mm)
    il, jl, bl = _side(pts, True, s, tol_mm, keep[0], keep_tol_mm)
    ir, jr, br = _side(pts, False, s, tol_mm, keep[1], keep_tol_mm)

    def p(k: int) -> Point:
        return (float(pts[k, 0]), float(pts[k, 1]))

    return Contacts(p(il), p(ir), p(jl), p(jr), bl, br)
