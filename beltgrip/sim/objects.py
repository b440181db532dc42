"""The grasped objects: the 32 samples of objects.md and custom outlines from JSON.

An `ObjectSpec` is a planar outline (mm, counter-clockwise, centroid at the origin) with
a mass, a friction coefficient against the belts, the blue marker's position and a face
colour. The simulator extrudes it `geometry.object_thickness_mm` along Z. MuJoCo collides
meshes through their convex hull, so `convex_pieces()` splits a concave outline into
convex polygons (ear-clipping triangulation, then Hertel-Mehlhorn merging).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

Pt = tuple[float, float]

SAMPLE_NAMES: tuple[str, ...] = (
    "triangle",
    "right_triangle",
    "square",
    "rectangle",
    "long_rectangle",
    "trapezoid",
    "asymmetric_trapezoid",
    "l_angle",
    "medium_l_angle",
    "low_l_angle",
    "star",
    "hexagon",
    "circle",
    "ellipse",
    "long_ellipse",
    "pear",
)
SIZES: dict[str, float] = {"large": 1.0, "small": 0.75}  # objects.md: d = 30 / 22.5 mm

# PLA: density 1.24 g/cm^3 (datasheets 1.21-1.25). A printed part is not solid: 2-3
# perimeters and top/bottom skins with ~20 % infill fill roughly half the volume for
# parts this small (slicer estimates of 20x30x30 mm parts give 45-60 %). ESTIMATE: 0.5.
PLA_DENSITY_G_MM3 = 1.24e-3
PRINT_FILL_FRACTION = 0.5
# objects.md gives no colour: one orange PLA for all samples (hue far from the black
# belts, grey fingers, light background and the blue marker).
DEFAULT_COLOR_BGR: tuple[int, int, int] = (0, 110, 245)
MARKER_RADIUS_MM = 2.5  # a printed/stuck dot; CHOICE, small enough for the small samples
CURVE_TOLERANCE_MM = 0.05  # objects.md: polygon error of curved outlines under 0.05 mm
MAX_WIDTH_MM = 60.0
"""The finger opening an object must turn in (paper Table 1), the default of every
constructor here. It is the paper hand's `geometry.max_width_mm` (pipelines/hand.toml),
written here once rather than read from the hand file because the catalogue is built
by name, cached, without a hand; a caller that has a hand passes its own width."""


class ObjectError(ValueError):
    """An object that cannot be simulated; the message names the object and the problem."""


@dataclass(frozen=True)
class ObjectSpec:
    """A planar object. Built through `make_object`, which validates and normalises it.

    outline_mm: vertices (mm), counter-clockwise, centroid at the origin.
    marker_mm: the blue marker's centre in the same object frame; the object's
    orientation (paper VI-A3) is the angle of centroid -> marker against +X.
    """

    name: str
    outline_mm: tuple[Pt, ...]
    mass_g: float
    # against the belts; None: the hand file's belt_rubber.friction_on_pla (every sample;
    # a custom object may give its own)
    friction: float | None
    marker_mm: Pt
    color_bgr: tuple[int, int, int] = DEFAULT_COLOR_BGR
    size: str = "custom"
    pieces_mm: tuple[tuple[Pt, ...], ...] = field(default=(), repr=False)

    @property
    def area_mm2(self) -> float:
        return polygon_area(self.outline_mm)

    @property
    def marker_angle_rad(self) -> float:
        return math.atan2(self.marker_mm[1], self.marker_mm[0])

    def polar_moment_mm4(self) -> tuple[float, float, float]:
        """Second moments (Ixx=int y^2, Iyy=int x^2, Ixy=int xy) of the area, mm^4."""
        return polygon_second_moments(self.outline_mm)


# ---------------------------------------------------------------- polygon geometry


def polygon_area(pts: tuple[Pt, ...] | list[Pt]) -> float:
    """Signed area (shoelace): > 0 for counter-clockwise vertices."""
    a = 0.0
    n = len(pts)
    for i in range(n):
        x0, y0 = pts[i]
        x1, y1 = pts[(i + 1) % n]
        a += x0 * y1 - x1 * y0
    return a / 2


def polygon_centroid(pts: list[Pt]) -> Pt:
    """Area centroid of a simple polygon."""
    a = polygon_area(pts)
    cx = cy = 0.0
    n = len(pts)
    for i in range(n):
        x0, y0 = pts[i]
        x1, y1 = pts[(i + 1) % n]
        c = x0 * y1 - x1 * y0
        cx += (x0 + x1) * c
        cy += (y0 + y1) * c
    return cx / (6 * a), cy / (6 * a)


def polygon_second_moments(pts: tuple[Pt, ...] | list[Pt]) -> tuple[float, float, float]:
    """Area moments about the origin of a CCW polygon: (int y^2, int x^2, int xy) dA."""
    ixx = iyy = ixy = 0.0
    n = len(pts)
    for i in range(n):
        x0, y0 = pts[i]
        x1, y1 = pts[(i + 1) % n]
        c = x0 * y1 - x1 * y0
        ixx += (y0 * y0 + y0 * y1 + y1 * y1) * c
        iyy += (x0 * x0 + x0 * x1 + x1 * x1) * c
        ixy += (x0 * y1 + 2 * x0 * y0 + 2 * x1 * y1 + x1 * y0) * c
    return ixx / 12, iyy / 12, ixy / 24


def _cross(o: Pt, a: Pt, b: Pt) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _segments_cross(p1: Pt, p2: Pt, q1: Pt, q2: Pt) -> bool:
    """True when closed segments p1p2 and q1q2 intersect (touching counts)."""
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 < 0 and d3 * d4 < 0:
        return True

    def on(a: Pt, b: Pt, c: Pt, d: float) -> bool:
        return (
            abs(d) < 1e-12
            and min(a[0], b[0]) - 1e-12 <= c[0] <= max(a[0], b[0]) + 1e-12
            and (min(a[1], b[1]) - 1e-12 <= c[1] <= max(a[1], b[1]) + 1e-12)
        )

    return on(q1, q2, p1, d1) or on(q1, q2, p2, d2) or on(p1, p2, q1, d3) or on(p1, p2, q2, d4)


def self_intersection(pts: list[Pt]) -> tuple[int, int] | None:
    """The first pair of non-adjacent edges that touch or cross, else None (O(n^2))."""
    n = len(pts)
    for i in range(n):
        a, b = pts[i], pts[(i + 1) % n]
        for j in range(i + 1, n):
            if j == i or (j + 1) % n == i or (i + 1) % n == j:
                continue
            if _segments_cross(a, b, pts[j], pts[(j + 1) % n]):
                return i, j
    return None


def point_in_polygon(p: Pt, pts: tuple[Pt, ...] | list[Pt]) -> bool:
    """Even-odd ray test."""
    x, y = p
    inside = False
    n = len(pts)
    for i in range(n):
        x0, y0 = pts[i]
        x1, y1 = pts[(i + 1) % n]
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def distance_to_boundary(p: Pt, pts: tuple[Pt, ...] | list[Pt]) -> float:
    """Euclidean distance from p to the nearest edge."""
    best = math.inf
    n = len(pts)
    for i in range(n):
        ax, ay = pts[i]
        bx, by = pts[(i + 1) % n]
        dx, dy = bx - ax, by - ay
        t = ((p[0] - ax) * dx + (p[1] - ay) * dy) / (dx * dx + dy * dy)
        t = min(1.0, max(0.0, t))
        best = min(best, math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy))
    return best


def diameter_mm(pts: tuple[Pt, ...] | list[Pt]) -> float:
    """Largest distance between two vertices: the widest the object gets between the belts
    over a full revolution (the caliper width at its worst orientation). Coordinates near
    the float range overflow to inf or nan here, quietly: the caller refuses those."""
    a = np.asarray(pts)
    with np.errstate(over="ignore", invalid="ignore"):
        d = a[:, None, :] - a[None, :, :]
        return float(np.sqrt((d**2).sum(-1)).max())


def _is_convex_ccw(poly: list[Pt]) -> bool:
    n = len(poly)
    return all(_cross(poly[i], poly[(i + 1) % n], poly[(i + 2) % n]) >= -1e-9 for i in range(n))


def triangulate(pts: list[Pt]) -> list[tuple[int, int, int]]:
    """Ear clipping of a simple CCW polygon into triangles (vertex indices)."""
    idx = list(range(len(pts)))
    tris: list[tuple[int, int, int]] = []
    guard = 0
    while len(idx) > 3:
        guard += 1
        if guard > 10 * len(pts) ** 2:
            raise ValueError("ear clipping did not converge (polygon not simple?)")
        n = len(idx)
        for k in range(n):
            i0, i1, i2 = idx[(k - 1) % n], idx[k], idx[(k + 1) % n]
            a, b, c = pts[i0], pts[i1], pts[i2]
            if _cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate corner: not an ear
            if any(
                j not in (i0, i1, i2)
                and _cross(a, b, pts[j]) >= 0
                and _cross(b, c, pts[j]) >= 0
                and _cross(c, a, pts[j]) >= 0
                for j in idx
            ):
                continue
            tris.append((i0, i1, i2))
            idx.pop(k)
            break
        else:
            # only collinear corners left: drop one and go on
            idx.pop(0)
    if len(idx) == 3 and _cross(pts[idx[0]], pts[idx[1]], pts[idx[2]]) > 1e-12:
        tris.append((idx[0], idx[1], idx[2]))
    return tris


def convex_pieces(pts: list[Pt]) -> list[list[Pt]]:
    """Split a simple CCW polygon into convex polygons (Hertel-Mehlhorn).

    Triangulate, then repeatedly remove a diagonal shared by two pieces when their union
    stays convex. The result has at most 4x the minimum number of pieces, which is plenty
    for the outlines here (an L becomes 2-3 pieces, a star 5-6), and keeps MuJoCo's
    convex-hull collision exact for concave outlines.
    """
    if _is_convex_ccw(pts):
        return [list(pts)]
    polys: list[list[int]] = [list(t) for t in triangulate(pts)]
    merged = True
    while merged:
        merged = False
        for a in range(len(polys)):
            for b in range(a + 1, len(polys)):
                pa, pb = polys[a], polys[b]
                for i in range(len(pa)):
                    u, v = pa[i], pa[(i + 1) % len(pa)]
                    if v in pb and pb[(pb.index(v) + 1) % len(pb)] == u:
                        # shared edge u->v in pa, v->u in pb: splice pb into pa
                        j = pb.index(v)
                        rest = [pb[(j + k) % len(pb)] for k in range(2, len(pb))]
                        cand = pa[: i + 1] + rest + pa[i + 1 :]
                        if _is_convex_ccw([pts[q] for q in cand]):
                            polys[a] = cand
                            polys.pop(b)
                            merged = True
                            break
                if merged:
                    break
            if merged:
                break
    return [[pts[q] for q in p] for p in polys]


# ---------------------------------------------------------------- construction


def _default_marker(outline: list[Pt]) -> Pt:
    """A marker spot well inside the face and far from the centroid (so the orientation
    angle is well conditioned): on a 0.5 mm grid centred on the centroid, the point with
    clearance >= marker radius + 0.75 mm farthest from the centroid (to 0.25 mm), ties
    broken toward the +X direction. Falls back to the point of largest clearance."""
    arr = np.asarray(outline)
    r = float(np.abs(arr).max())
    grid = np.arange(-math.ceil(r / 0.5), math.ceil(r / 0.5) + 1) * 0.5
    need = MARKER_RADIUS_MM + 0.75
    best: tuple[tuple[float, float], Pt] | None = None
    best_clear: tuple[float, Pt] = (-1.0, (0.0, 0.0))
    for x in grid:
        for y in grid:
            p = (float(x), float(y))
            if not point_in_polygon(p, outline):
                continue
            clear = distance_to_boundary(p, outline)
            if clear > best_clear[0]:
                best_clear = (clear, p)
            if clear < need:
                continue
            score = (round(math.hypot(*p) * 4) / 4, -abs(math.atan2(p[1], p[0])))
            if best is None or score > best[0]:
                best = (score, p)
    return best[1] if best is not None else best_clear[1]


def _number(name: str, field: str, value: object) -> float:
    """A user-given number, or an ObjectError naming the object and the field."""
    if isinstance(value, bool):
        raise ObjectError(f"object {name!r}: {field} must be a number, got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ObjectError(f"object {name!r}: {field} must be a number, got {value!r}") from None


def _pair(name: str, field: str, value: object) -> Pt:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ObjectError(f"object {name!r}: {field} must be an [x, y] pair, got {value!r}")
    return _number(name, field, value[0]), _number(name, field, value[1])


def make_object(
    name: str,
    outline_mm: list[Pt] | list[list[float]],
    *,
    mass_g: float | None = None,
    friction: float | None = None,
    marker_mm: Pt | None = None,
    color_bgr: tuple[int, int, int] | None = None,
    max_width_mm: float = MAX_WIDTH_MM,
    thickness_mm: float = 20.0,
    size: str = "custom",
    marker_in_input_frame: bool = True,
) -> ObjectSpec:
    """Validate an outline and build its spec (CCW, centroid at the origin, convex pieces).

    Raises ObjectError naming the object for: fewer than 3 points, non-finite or zero-area
    outlines, self-intersection, a diameter over `max_width_mm` (it could not turn a full
    revolution in the opening), a marker outside the face, non-positive mass/friction.
    `marker_mm` is given in the input outline's frame and moved with the centroid shift.
    """
    if not isinstance(outline_mm, (list, tuple)):
        raise ObjectError(f"object {name!r}: outline_mm must be a list of [x, y] pairs")
    pts = [_pair(name, f"outline_mm[{i}]", p) for i, p in enumerate(outline_mm)]
    if len(pts) < 3:
        raise ObjectError(f"object {name!r}: outline needs at least 3 points, got {len(pts)}")
    if not all(math.isfinite(c) for p in pts for c in p):
        raise ObjectError(f"object {name!r}: outline has non-finite coordinates")
    # drop repeated consecutive points (and a closing duplicate)
    clean: list[Pt] = []
    for p in pts:
        if not clean or math.dist(p, clean[-1]) > 1e-9:
            clean.append(p)
    if len(clean) > 1 and math.dist(clean[0], clean[-1]) <= 1e-9:
        clean.pop()
    if len(clean) < 3:
        raise ObjectError(f"object {name!r}: outline needs at least 3 distinct points")
    hit = self_intersection(clean)
    if hit is not None:
        raise ObjectError(
            f"object {name!r}: outline is self-intersecting (edges {hit[0]} and {hit[1]} meet)"
        )
    area = polygon_area(clean)
    if abs(area) < 1.0:
        raise ObjectError(f"object {name!r}: outline area {abs(area):.3g} mm^2 is (near) zero")
    if area < 0:
        clean.reverse()
    cx, cy = polygon_centroid(clean)
    outline = [(x - cx, y - cy) for x, y in clean]
    dia = diameter_mm(outline)
    if not dia <= max_width_mm:  # (also catches a diameter that overflowed to nan)
        raise ObjectError(
            f"object {name!r}: diameter {dia:.1f} mm exceeds the {max_width_mm:.0f} mm finger "
            "opening, it could not turn a full revolution"
        )
    if mass_g is None:
        mass_g = abs(area) * thickness_mm * PLA_DENSITY_G_MM3 * PRINT_FILL_FRACTION
    mass_g = _number(name, "mass_g", mass_g)
    if not (math.isfinite(mass_g) and mass_g > 0):
        raise ObjectError(f"object {name!r}: mass_g must be > 0, got {mass_g}")
    if friction is not None:
        friction = _number(name, "friction", friction)
        if not (math.isfinite(friction) and friction > 0):
            raise ObjectError(f"object {name!r}: friction must be > 0, got {friction}")
    if marker_mm is None:
        marker = _default_marker(outline)
    else:
        mx, my = _pair(name, "marker_mm", marker_mm)
        marker = (mx - cx, my - cy) if marker_in_input_frame else (mx, my)
        if not point_in_polygon(marker, outline):
            raise ObjectError(f"object {name!r}: marker_mm {tuple(marker_mm)} is outside the face")
        if math.hypot(*marker) < 1.0:
            raise ObjectError(
                f"object {name!r}: marker_mm is on the centroid; the orientation is undefined"
            )
    if color_bgr is None:
        color_bgr = DEFAULT_COLOR_BGR
    ok = isinstance(color_bgr, (list, tuple)) and len(color_bgr) == 3
    ok = ok and all(isinstance(c, int) and not isinstance(c, bool) for c in color_bgr)
    color = tuple(color_bgr) if ok else ()
    if len(color) != 3 or not all(0 <= c <= 255 for c in color):
        raise ObjectError(f"object {name!r}: color_bgr must be 3 integers in 0-255")
    try:
        pieces = convex_pieces(outline)
    except ValueError as exc:
        raise ObjectError(f"object {name!r}: {exc}") from None
    return ObjectSpec(
        name=name,
        outline_mm=tuple(outline),
        mass_g=float(mass_g),
        friction=None if friction is None else float(friction),
        marker_mm=marker,
        color_bgr=color,  # type: ignore[arg-type]
        size=size,
        pieces_mm=tuple(tuple(p) for p in pieces),
    )


# ---------------------------------------------------------------- the 32 samples


def _n_for_radius(r: float) -> int:
    """Vertices of a regular polygon inscribed in radius r with sagitta < tolerance."""
    return max(12, math.ceil(math.pi / math.acos(1 - CURVE_TOLERANCE_MM / r)))


def _ellipse(a: float, b: float) -> list[Pt]:
    n = _n_for_radius(max(a, b) ** 2 / min(a, b))  # tightest curvature radius a^2/b
    n = min(n, 256)
    return [
        (a * math.cos(2 * math.pi * k / n), b * math.sin(2 * math.pi * k / n)) for k in range(n)
    ]


def _pear() -> list[Pt]:
    """Circles r1 = 9 at (0,0) and r2 = 6 at (0,15) joined by their outer tangents."""
    r1, r2, d = 9.0, 6.0, 15.0
    # outer tangent touches both circles at angle +-alpha from +X (measured at each centre)
    alpha = math.asin((r1 - r2) / d)  # tangent direction tilt
    pts: list[Pt] = []
    # big circle: from angle (alpha - pi) ... going CCW below to alpha (right tangent point)
    a0, a1 = math.pi - alpha, 2 * math.pi + alpha  # lower arc, CCW
    n1 = max(8, math.ceil((a1 - a0) / (2 * math.acos(1 - CURVE_TOLERANCE_MM / r1))))
    for k in range(n1 + 1):
        t = a0 + (a1 - a0) * k / n1
        pts.append((r1 * math.cos(t), r1 * math.sin(t)))
    b0, b1 = alpha, math.pi - alpha  # upper arc of the small circle, CCW
    n2 = max(8, math.ceil((b1 - b0) / (2 * math.acos(1 - CURVE_TOLERANCE_MM / r2))))
    for k in range(n2 + 1):
        t = b0 + (b1 - b0) * k / n2
        pts.append((r2 * math.cos(t), d + r2 * math.sin(t)))
    return pts


def _star(r_out: float = 15.0, r_in: float = 6.0) -> list[Pt]:
    return [
        (
            (r_out if k % 2 == 0 else r_in) * math.cos(math.pi / 2 + k * math.pi / 5),
            (r_out if k % 2 == 0 else r_in) * math.sin(math.pi / 2 + k * math.pi / 5),
        )
        for k in range(10)
    ]


def _large_outline(name: str) -> list[Pt]:
    """Outlines of objects.md, large size (mm)."""
    table: dict[str, list[Pt]] = {
        "triangle": [(-15, -8.66), (15, -8.66), (0, 17.32)],
        "right_triangle": [(0, 0), (30, 0), (0, 20)],
        "square": [(-15, -15), (15, -15), (15, 15), (-15, 15)],
        "rectangle": [(-15, -10), (15, -10), (15, 10), (-15, 10)],
        "long_rectangle": [(-15, -5), (15, -5), (15, 5), (-15, 5)],
        "trapezoid": [(-15, -10), (15, -10), (7.5, 10), (-7.5, 10)],
        "asymmetric_trapezoid": [(0, 0), (30, 0), (15, 20), (0, 20)],
        "l_angle": [(0, 0), (30, 0), (30, 10), (10, 10), (10, 30), (0, 30)],
        "medium_l_angle": [(0, 0), (30, 0), (30, 10), (10, 10), (10, 20), (0, 20)],
        "low_l_angle": [(0, 0), (30, 0), (30, 7.5), (7.5, 7.5), (7.5, 15), (0, 15)],
        "hexagon": [
            (15 * math.cos(k * math.pi / 3), 15 * math.sin(k * math.pi / 3)) for k in range(6)
        ],
    }
    if name in table:
        return [(float(x), float(y)) for x, y in table[name]]
    if name == "star":
        return _star()
    if name == "circle":
        return _ellipse(15.0, 15.0)
    if name == "ellipse":
        return _ellipse(15.0, 10.5)
    if name == "long_ellipse":
        return _ellipse(15.0, 5.0)
    if name == "pear":
        return _pear()
    raise ObjectError(f"unknown sample {name!r}; known: {', '.join(SAMPLE_NAMES)}")


@functools.cache
def sample(name: str, size: str = "large", max_width_mm: float = MAX_WIDTH_MM) -> ObjectSpec:
    """One of the 32 samples (objects.md) by name and size ("large" d=30, "small" d=22.5)."""
    if size not in SIZES:
        raise ObjectError(f"sample {name!r}: size must be 'large' or 'small', got {size!r}")
    s = SIZES[size]
    # homothetic: scaling also scales the chord error, so small curves keep the tolerance
    outline = [(x * s, y * s) for x, y in _large_outline(name)]
    # The marker is placed on the large sample and scaled with it (homothetic samples).
    large = make_object(name, _large_outline(name), max_width_mm=max_width_mm, size="large")
    if s == 1.0:
        return large
    return make_object(
        name,
        outline,
        marker_mm=(large.marker_mm[0] * s, large.marker_mm[1] * s),
        marker_in_input_frame=False,
        max_width_mm=max_width_mm,
        size=size,
    )


def load_custom(path: str | Path, max_width_mm: float = MAX_WIDTH_MM) -> list[ObjectSpec]:
    """Objects from a JSON file `{"objects": [{"name", "outline_mm", "mass_g"?, "friction"?,
    "marker_mm"?, "color_bgr"?}]}`; outlines used as given (no scaling)."""
    p = Path(path)
    try:
        raw = json.loads(p.read_text())
    except FileNotFoundError:
        raise ObjectError(f"{p}: no such shapes file") from None
    except UnicodeDecodeError:
        raise ObjectError(f"{p}: not a text (UTF-8) file") from None
    except json.JSONDecodeError as exc:
        raise ObjectError(f"{p}: not valid JSON: {exc}") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("objects"), list):
        raise ObjectError(f'{p}: expected {{"objects": [...]}}')
    known = {"name", "outline_mm", "mass_g", "friction", "marker_mm", "color_bgr"}
    out: list[ObjectSpec] = []
    names: set[str] = set()
    for i, o in enumerate(raw["objects"]):
        if not isinstance(o, dict) or not isinstance(o.get("name"), str) or not o["name"]:
            raise ObjectError(f"{p}: objects[{i}] needs a non-empty string 'name'")
        name = o["name"]
        extra = set(o) - known
        if extra:
            raise ObjectError(f"{p}: object {name!r}: unknown fields {sorted(extra)}")
        if name in names:
            raise ObjectError(f"{p}: object {name!r} appears twice")
        names.add(name)
        if "outline_mm" not in o:
            raise ObjectError(f"{p}: object {name!r}: missing 'outline_mm'")
        try:
            spec = make_object(
                name,
                o["outline_mm"],
                mass_g=o.get("mass_g"),
                friction=o.get("friction"),
                marker_mm=o.get("marker_mm"),
                color_bgr=o.get("color_bgr"),
                max_width_mm=max_width_mm,
            )
        except ObjectError as exc:
            raise ObjectError(f"{p}: {exc}") from None
        out.append(spec)
    return out


def find_object(
    name: str, size: str = "large", shapes_file: str | Path | None = None
) -> ObjectSpec:
    """A sample by name/size, or the named object of a custom shapes file."""
    if shapes_file:
        objs = {o.name: o for o in load_custom(shapes_file)}
        if name not in objs:
            raise ObjectError(f"{shapes_file}: no object {name!r}; has: {', '.join(objs)}")
        return objs[name]
    return sample(name, size)
