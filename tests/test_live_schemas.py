"""The live view's schemas are Foxglove's, and the layout names what the view sends.

Our JSON Schemas of foxglove.CompressedImage, ImageAnnotations and SceneUpdate are
written out (beltgrip/live/foxglove_schemas.py); here every field, its nesting, kind and
enum values are checked against the protobuf descriptors the installed foxglove-sdk
advertises for the same types, both ways: a field Foxglove renamed, or one it added that
we do not send, fails. And every topic and field the layout file (docs/foxglove-layout.json)
asks for is one a view channel carries, so the layout cannot drift from the view."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from beltgrip.live import foxglove_schemas as fs
from beltgrip.live.view import CHANNELS

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / "docs" / "foxglove-layout.json"

_SCALARS = {
    "TYPE_DOUBLE": "number",
    "TYPE_FLOAT": "number",
    "TYPE_BOOL": "boolean",
    "TYPE_STRING": "string",
    "TYPE_BYTES": "string",
    "TYPE_UINT32": "integer",
    "TYPE_INT32": "integer",
    "TYPE_UINT64": "integer",
    "TYPE_INT64": "integer",
    "TYPE_FIXED32": "integer",
    "TYPE_FIXED64": "integer",
}


def _descriptor(type_name: str) -> Any:
    foxglove_messages = pytest.importorskip("foxglove.messages")
    pytest.importorskip("google.protobuf")
    from google.protobuf import descriptor_pb2, descriptor_pool

    schema = getattr(foxglove_messages, type_name).get_schema()
    assert schema.encoding == "protobuf" and schema.name == f"foxglove.{type_name}"
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return pool.FindMessageTypeByName(f"foxglove.{type_name}")


def _compare(ours: dict[str, Any], desc: Any, where: str, problems: list[str]) -> None:
    from google.protobuf.descriptor import FieldDescriptor

    type_names = {v: k for k, v in FieldDescriptor.__dict__.items() if k.startswith("TYPE_")}
    props = ours.get("properties")
    if props is None:
        return  # a placeholder for a primitive never sent (cylinders, models, ...)
    theirs = {f.name: f for f in desc.fields}
    for name in sorted(set(theirs) - set(props)):
        problems.append(f"{where}.{name}: in Foxglove's schema, not in ours")
    for name, sch in props.items():
        f = theirs.get(name)
        if f is None:
            problems.append(f"{where}.{name}: not a field of {desc.full_name}")
            continue
        repeated = bool(f.is_repeated)
        if repeated != (sch.get("type") == "array"):
            problems.append(f"{where}.{name}: repeated {repeated}, ours {sch.get('type')}")
            continue
        item = sch["items"] if repeated else sch
        kind = type_names[f.type]
        if kind == "TYPE_MESSAGE":
            full = f.message_type.full_name
            if full in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
                if set(item.get("properties", {})) != {"sec", "nsec"}:
                    problems.append(f"{where}.{name}: a time is {{sec, nsec}} in JSON")
            else:
                if item.get("title", full) != full:
                    problems.append(f"{where}.{name}: ours {item.get('title')}, theirs {full}")
                _compare(item, f.message_type, f"{where}.{name}", problems)
        elif kind == "TYPE_ENUM":
            values = {v.number for v in f.enum_type.values}
            mine = {o["const"] for o in item.get("oneOf", [])}
            if mine != values:
                problems.append(f"{where}.{name}: enum {sorted(mine)} vs {sorted(values)}")
        else:
            if item.get("type") != _SCALARS[kind]:
                problems.append(f"{where}.{name}: {kind} is {_SCALARS[kind]} in JSON")
            if kind == "TYPE_BYTES" and item.get("contentEncoding") != "base64":
                problems.append(f"{where}.{name}: bytes need contentEncoding base64")


@pytest.mark.parametrize(
    "type_name, ours",
    [
        ("CompressedImage", fs.COMPRESSED_IMAGE),
        ("ImageAnnotations", fs.IMAGE_ANNOTATIONS),
        ("SceneUpdate", fs.SCENE_UPDATE),
    ],
)
def test_our_schemas_are_foxgloves(type_name: str, ours: dict[str, Any]) -> None:
    problems: list[str] = []
    _compare(ours, _descriptor(type_name), type_name, problems)
    assert not problems, "\n".join(problems)


def test_the_comparison_sees_a_wrong_field() -> None:
    bad = json.loads(json.dumps(fs.COMPRESSED_IMAGE))
    bad["properties"]["fromat"] = bad["properties"].pop("format")
    problems: list[str] = []
    _compare(bad, _descriptor("CompressedImage"), "CompressedImage", problems)
    assert any("fromat" in p for p in problems) and any(".format" in p for p in problems)


def _layout_refs(node: Any) -> list[str]:
    """Every topic or message path the layout's panels name."""
    out: list[str] = []
    if isinstance(node, dict):
        for k, v in node.items():
            if k in ("value", "topicPath", "imageTopic") and isinstance(v, str):
                out.append(v)
            elif k in ("topics", "annotations") and isinstance(v, dict):
                out += list(v)
            else:
                out += _layout_refs(v)
    elif isinstance(node, list):
        for v in node:
            out += _layout_refs(v)
    return out


def test_the_layout_shows_only_what_the_view_sends() -> None:
    layout = json.loads(LAYOUT.read_text())
    fields = {c.topic(): c.schema["properties"] for c in CHANNELS.values()}
    refs = _layout_refs(layout["configById"])
    assert len(refs) >= 12, refs
    for ref in refs:
        topic, _, path = ref.partition(".")
        assert topic in fields, f"{LAYOUT.name}: {ref}: no view channel {topic}"
        if path:
            assert path in fields[topic], f"{LAYOUT.name}: {ref}: {topic} has no field {path}"
    panels = {k.split("!")[0] for k in layout["configById"]}
    assert {"Image", "Plot", "3D", "StateTransitions"} <= panels
