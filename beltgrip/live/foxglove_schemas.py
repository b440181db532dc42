"""JSON Schemas of the Foxglove message types the live view sends, and of our own signals.

Every view message is JSON with a `jsonschema` schema, live and in an export alike: a
plain JSON message is what any WebSocket client and Foxglove's plots read without a
protobuf decoder, and the export (which has never needed the SDK) writes the same bytes.
Foxglove recognises its own types by schema name (`foxglove.CompressedImage`,
`foxglove.ImageAnnotations`, `foxglove.SceneUpdate`) in JSON as in protobuf; in JSON,
times are `{sec, nsec}`, bytes are base64 strings (marked `contentEncoding: base64`,
which is how Foxglove knows to decode them), enums are their integer values and colours
are RGBA in 0..1.

The schemas below are written out with the field names and nesting of Foxglove's own
(https://docs.foxglove.dev/docs/visualization/message-schemas); every field of each type
is listed and sent, empty where unused, so no reader has to guess a default.
tests/test_live_schemas.py checks the names and nesting against the protobuf descriptors
that the installed foxglove-sdk advertises for the same types.
"""

from __future__ import annotations

import typing
from typing import Any

import msgspec


def _num(desc: str = "") -> dict[str, Any]:
    return {"type": "number", "description": desc} if desc else {"type": "number"}


def _obj(title: str, props: dict[str, Any], desc: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"title": title, "type": "object", "properties": props}
    if desc:
        out["description"] = desc
    out["required"] = list(props)
    return out


def _arr(items: dict[str, Any], desc: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"type": "array", "items": items}
    if desc:
        out["description"] = desc
    return out


def _enum(title: str, values: dict[str, int]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": k, "const": v} for k, v in values.items()]}


TIME: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
DURATION: dict[str, Any] = {
    "type": "object",
    "title": "duration",
    "properties": {
        "sec": {"type": "integer"},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
COLOR = _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()}, "RGBA, 0..1")
POINT2 = _obj("foxglove.Point2", {"x": _num(), "y": _num()})
POINT3 = _obj("foxglove.Point3", {"x": _num(), "y": _num(), "z": _num()})
VECTOR3 = _obj("foxglove.Vector3", {"x": _num(), "y": _num(), "z": _num()})
QUATERNION = _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})
POSE = _obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
KEY_VALUE = _obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})
METADATA = _arr(KEY_VALUE)

COMPRESSED_IMAGE = _obj(
    "foxglove.CompressedImage",
    {
        "timestamp": TIME,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
    "A compressed image (JPEG)",
)

# foxglove.PointsAnnotationType
POINTS, LINE_LOOP, LINE_STRIP, LINE_LIST = 1, 2, 3, 4
CIRCLE_ANNOTATION = _obj(
    "foxglove.CircleAnnotation",
    {
        "timestamp": TIME,
        "position": POINT2,
        "diameter": _num("px"),
        "thickness": _num("px"),
        "fill_color": COLOR,
        "outline_color": COLOR,
        "metadata": METADATA,
    },
)
POINTS_ANNOTATION = _obj(
    "foxglove.PointsAnnotation",
    {
        "timestamp": TIME,
        "type": _enum(
            "foxglove.PointsAnnotationType",
            {"UNKNOWN": 0, "POINTS": 1, "LINE_LOOP": 2, "LINE_STRIP": 3, "LINE_LIST": 4},
        ),
        "points": _arr(POINT2),
        "outline_color": COLOR,
        "outline_colors": _arr(COLOR),
        "fill_color": COLOR,
        "thickness": _num("px"),
        "metadata": METADATA,
    },
)
TEXT_ANNOTATION = _obj(
    "foxglove.TextAnnotation",
    {
        "timestamp": TIME,
        "position": POINT2,
        "text": {"type": "string"},
        "font_size": _num("px"),
        "text_color": COLOR,
        "background_color": COLOR,
        "metadata": METADATA,
    },
)
IMAGE_ANNOTATIONS = _obj(
    "foxglove.ImageAnnotations",
    {
        "timestamp": TIME,
        "circles": _arr(CIRCLE_ANNOTATION),
        "points": _arr(POINTS_ANNOTATION),
        "texts": _arr(TEXT_ANNOTATION),
        "metadata": METADATA,
    },
    "The paper's Fig. 8 on the camera image, in pixels (origin: the top-left pixel's corner)",
)

# foxglove.LinePrimitive type
LINE_PRIM_STRIP, LINE_PRIM_LOOP, LINE_PRIM_LIST = 0, 1, 2
ARROW_PRIMITIVE = _obj(
    "foxglove.ArrowPrimitive",
    {
        "pose": POSE,
        "shaft_length": _num(),
        "shaft_diameter": _num(),
        "head_length": _num(),
        "head_diameter": _num(),
        "color": COLOR,
    },
)
CUBE_PRIMITIVE = _obj("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
SPHERE_PRIMITIVE = _obj("foxglove.SpherePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
LINE_PRIMITIVE = _obj(
    "foxglove.LinePrimitive",
    {
        "type": _enum(
            "foxglove.LinePrimitiveLineType", {"LINE_STRIP": 0, "LINE_LOOP": 1, "LINE_LIST": 2}
        ),
        "pose": POSE,
        "thickness": _num(),
        "scale_invariant": {"type": "boolean"},
        "points": _arr(POINT3),
        "color": COLOR,
        "colors": _arr(COLOR),
        "indices": _arr({"type": "integer", "minimum": 0}),
    },
)
TEXT_PRIMITIVE = _obj(
    "foxglove.TextPrimitive",
    {
        "pose": POSE,
        "billboard": {"type": "boolean"},
        "font_size": _num(),
        "scale_invariant": {"type": "boolean"},
        "color": COLOR,
        "text": {"type": "string"},
    },
)
SCENE_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": DURATION,
        "frame_locked": {"type": "boolean"},
        "metadata": METADATA,
        "arrows": _arr(ARROW_PRIMITIVE),
        "cubes": _arr(CUBE_PRIMITIVE),
        "spheres": _arr(SPHERE_PRIMITIVE),
        "cylinders": _arr({"type": "object"}),  # never sent non-empty
        "lines": _arr(LINE_PRIMITIVE),
        "triangles": _arr({"type": "object"}),
        "texts": _arr(TEXT_PRIMITIVE),
        "models": _arr({"type": "object"}),
    },
)
SCENE_ENTITY_DELETION = _obj(
    "foxglove.SceneEntityDeletion",
    {
        "timestamp": TIME,
        "type": _enum("foxglove.SceneEntityDeletionType", {"MATCHING_ID": 0, "ALL": 1}),
        "id": {"type": "string"},
    },
)
SCENE_UPDATE = _obj(
    "foxglove.SceneUpdate",
    {"deletions": _arr(SCENE_ENTITY_DELETION), "entities": _arr(SCENE_ENTITY)},
    "The hand seen from the camera, in hand millimetres (frame `hand`: X right, Y up)",
)


# ----------------------------------------------------------------------------------------
# our signals: flat msgspec Structs, one schema each
# ----------------------------------------------------------------------------------------

_JSON_TYPES = {int: "integer", float: "number", bool: "boolean", str: "string"}


def struct_schema(cls: type[msgspec.Struct], title: str) -> dict[str, Any]:
    """The JSON Schema of a flat signal Struct: a `timestamp` ({sec, nsec}) and scalar
    fields. Flat and without `$ref`, so every field shows in Foxglove's message-path
    completion and plots; the description is the Struct's docstring (units are in the
    field names, as in schemas/messages.py)."""
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {}
    for name in cls.__struct_fields__:
        hint = hints[name]
        if name == "timestamp":
            props[name] = TIME
        elif hint in _JSON_TYPES:
            props[name] = {"type": _JSON_TYPES[hint]}
        else:
            raise TypeError(f"{cls.__name__}.{name}: {hint} is not a flat signal field")
    doc = " ".join((cls.__doc__ or "").split())
    return {"title": title, "description": doc, "type": "object", "properties": props,
            "required": list(props)}  # fmt: skip
