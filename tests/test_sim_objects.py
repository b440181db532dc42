"""The 32 samples and custom objects: geometry, normalisation, convex pieces, errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from beltgrip.sim.objects import (
    SAMPLE_NAMES,
    ObjectError,
    convex_pieces,
    load_custom,
    point_in_polygon,
    polygon_area,
    polygon_centroid,
    sample,
)


def test_sample_names_are_objects_md_in_order() -> None:
    assert SAMPLE_NAMES[:3] == ("triangle", "right_triangle", "square")
    assert SAMPLE_NAMES[-1] == "pear" and len(SAMPLE_NAMES) == 16


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_samples_are_normalised_and_homothetic(name: str) -> None:
    big, small = sample(name, "large"), sample(name, "small")
    for o in (big, small):
        assert polygon_area(o.outline_mm) > 0  # CCW
        cx, cy = polygon_centroid(list(o.outline_mm))
        assert abs(cx) < 1e-9 and abs(cy) < 1e-9
        assert point_in_polygon(o.marker_mm, o.outline_mm)
        # the convex pieces tile the outline exactly
        assert sum(polygon_area(p) for p in o.pieces_mm) == pytest.approx(o.area_mm2, rel=1e-9)
        for p in o.pieces_mm:
            n = len(p)
            for i in range(n):
                (ax, ay), (bx, by), (qx, qy) = p[i], p[(i + 1) % n], p[(i + 2) % n]
                assert (bx - ax) * (qy - ay) - (by - ay) * (qx - ax) >= -1e-9
        assert 1.0 < o.mass_g < 20.0  # a printed PLA part of this size
    assert small.area_mm2 == pytest.approx(0.75**2 * big.area_mm2, rel=1e-9)
    assert small.marker_mm == pytest.approx((0.75 * big.marker_mm[0], 0.75 * big.marker_mm[1]))


def test_outline_dimensions_follow_objects_md() -> None:
    sq = sample("square")
    xs = [p[0] for p in sq.outline_mm]
    assert max(xs) - min(xs) == pytest.approx(30.0)
    assert sample("square", "small").area_mm2 == pytest.approx(22.5**2)
    assert sample("l_angle").area_mm2 == pytest.approx(30 * 10 + 10 * 20)
    circ = sample("circle")
    # polygon error under 0.05 mm: every vertex on r=15, every edge midpoint within 0.05
    pts = circ.outline_mm
    for i, (x, y) in enumerate(pts):
        assert math.hypot(x, y) == pytest.approx(15.0, abs=1e-6)
        nx, ny = pts[(i + 1) % len(pts)]
        assert 15.0 - math.hypot((x + nx) / 2, (y + ny) / 2) < 0.05
    assert len(sample("l_angle").pieces_mm) >= 2  # concave: split
    assert len(sample("star").pieces_mm) >= 5


def test_hertel_mehlhorn_on_a_comb() -> None:
    comb = [(0, 0), (40, 0), (40, 20), (30, 20), (30, 5), (25, 5), (25, 20), (15, 20),
            (15, 5), (10, 5), (10, 20), (0, 20)]  # fmt: skip
    pieces = convex_pieces([(float(x), float(y)) for x, y in comb])
    assert sum(polygon_area(p) for p in pieces) == pytest.approx(polygon_area(comb))
    assert 4 <= len(pieces) <= 8


def _write(tmp_path: Path, objs: list[dict]) -> Path:
    p = tmp_path / "shapes.json"
    p.write_text(json.dumps({"objects": objs}))
    return p


def test_custom_objects_either_winding_and_defaults(tmp_path: Path) -> None:
    cw = [[0, 0], [0, 20], [25, 20], [25, 0]]  # clockwise
    p = _write(
        tmp_path,
        [
            {"name": "plate", "outline_mm": cw, "mass_g": 8.0, "friction": 0.7,
             "marker_mm": [20, 10]},
            {"name": "notch", "outline_mm": [[0, 0], [20, 0], [20, 20], [10, 8], [0, 20]]},
        ],
    )  # fmt: skip
    plate, notch = load_custom(p)
    assert polygon_area(plate.outline_mm) == pytest.approx(500.0)
    assert (plate.mass_g, plate.friction) == (8.0, 0.7)
    assert plate.marker_mm == pytest.approx((20 - 12.5, 10 - 10))  # moved with the centroid
    # no friction given: the hand file's (sim/model.py object_friction)
    assert notch.friction is None and notch.mass_g > 0 and len(notch.pieces_mm) >= 2


@pytest.mark.parametrize(
    ("outline", "words"),
    [
        ([[0, 0], [10, 0]], "at least 3"),
        ([[0, 0], [20, 20], [20, 0], [0, 20]], "self-intersecting"),
        ([[0, 0], [70, 0], [70, 10], [0, 10]], "opening"),
        ([[0, 0], [10, 0], [20, 0]], "zero"),
        ("nope", "pairs"),
    ],
)
def test_invalid_custom_outlines_name_the_object(tmp_path: Path, outline, words: str) -> None:
    p = _write(tmp_path, [{"name": "bad_one", "outline_mm": outline}])
    with pytest.raises(ObjectError, match=words) as exc:
        load_custom(p)
    assert "bad_one" in str(exc.value)


def test_bad_files_and_fields(tmp_path: Path) -> None:
    with pytest.raises(ObjectError, match="no such"):
        load_custom(tmp_path / "none.json")
    p = _write(tmp_path, [{"name": "a", "outline_mm": [[0, 0], [9, 0], [0, 9]], "colour": 1}])
    with pytest.raises(ObjectError, match="unknown fields"):
        load_custom(p)
    p = _write(tmp_path, [{"name": "a", "outline_mm": [[0, 0], [9, 0], [0, 9]],
                           "marker_mm": [50, 50]}])  # fmt: skip
    with pytest.raises(ObjectError, match="outside"):
        load_custom(p)
    with pytest.raises(ObjectError, match="unknown sample"):
        sample("dodecahedron")
    with pytest.raises(ObjectError, match="size"):
        sample("square", "huge")


def test_an_outline_too_large_to_measure_is_refused() -> None:
    from beltgrip.sim.objects import ObjectError, make_object

    with pytest.raises(ObjectError, match="exceeds"):
        make_object("huge", [(0, 0), (1e308, 0), (0, 1e308)])


def test_the_default_opening_is_the_hand_files() -> None:
    """MAX_WIDTH_MM restates pipelines/hand.toml's opening for the hand-free catalogue;
    if the hand file changed alone, samples would be checked against the old hand."""
    from beltgrip.hand import load_hand
    from beltgrip.sim.objects import MAX_WIDTH_MM

    assert MAX_WIDTH_MM == load_hand().geometry.max_width_mm
