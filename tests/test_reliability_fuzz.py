"""Every parser of outside input, fuzzed: no crash, one clear error type each.

| input                         | parser                                 | the one error     |
|-------------------------------|----------------------------------------|-------------------|
| bus message bytes             | schemas.codec.decode (every type)      | MessageError      |
| pipeline file (TOML / JSON)   | beltgrip.pipeline.load_pipeline        | ConfigError       |
| custom objects file (JSON)    | beltgrip.sim.objects.load_custom       | ObjectError       |
| serial bytes to the emulator  | dynamixel.protocol.Parser + Emulator   | none: answered or |
|                               |                                        | ignored, never an |
|                               |                                        | exception         |

Random bytes alone mostly fail at the first byte, so each parser is also fed *structured*
input: a valid document or message with one field replaced by an arbitrary value, which
reaches the validation behind the syntax.
"""

from __future__ import annotations

import json
import math
from typing import Any

import msgpack
import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_schemas import EXAMPLES

from beltgrip.dynamixel import protocol as p
from beltgrip.dynamixel.emulator import Emulator
from beltgrip.hand import ConfigError
from beltgrip.pipeline import load_pipeline
from beltgrip.schemas.codec import MessageError, decode, encode
from beltgrip.sim.objects import ObjectError, load_custom

FAST = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Arbitrary JSON-like values (what a hand-edited file or a forged message can hold).
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),  # what msgpack can carry
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path into a nested dict/list document."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


def _replace(doc: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    doc = json.loads(json.dumps(doc)) if not isinstance(doc, bytes) else doc
    cur = doc
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return doc


# -- bus messages ---------------------------------------------------------------------------
@FAST
@given(msg=st.sampled_from(EXAMPLES), data=st.data(), value=values)
def test_a_message_with_any_field_replaced_decodes_valid_or_raises_message_error(
    msg, data, value
) -> None:
    doc = msgpack.unpackb(encode(msg), raw=False)
    if isinstance(doc.get("data"), bytes):
        doc["data"] = list(doc["data"][:4])  # keep the path list small and JSON-able
    path = data.draw(st.sampled_from(_paths(doc)))
    raw = msgpack.packb(_replace(doc, path, value))
    try:
        out = decode(type(msg), raw, where="fuzz")
    except MessageError as exc:
        assert str(exc).startswith("fuzz: ")
        return
    assert isinstance(out, type(msg))
    cmd_like = [getattr(out, f) for f in ("finger_vel_mm_s", "belt_vel_mm_s") if hasattr(out, f)]
    assert all(pair.finite() for pair in cmd_like)  # a decoded command is always finite


# -- pipeline files -------------------------------------------------------------------------
BASE_PIPELINE = {
    "namespace": "hand0",
    "hand": "hand.toml",
    "bus": {"connect": ["tcp/127.0.0.1:7447"]},
    "nodes": {
        "router": {"type": "router", "params": {"listen": ["tcp/127.0.0.1:7447"]}},
        "controller": {"type": "controller", "params": {"method": "proposed"}},
        "sim": {"type": "sim", "params": {"object": "square", "sim": {"noise_sigma": 2.0}}},
    },
}


@FAST
@given(data=st.data(), value=values)
def test_a_pipeline_with_any_field_replaced_loads_or_raises_config_error(
    tmp_path_factory: pytest.TempPathFactory, data, value
) -> None:
    path = data.draw(st.sampled_from(_paths(BASE_PIPELINE)))
    doc = _replace(BASE_PIPELINE, path, value)
    f = tmp_path_factory.mktemp("p") / "pipeline.json"
    try:
        text = json.dumps(doc, allow_nan=True)
    except (TypeError, ValueError):
        return
    f.write_text(text)
    try:
        load_pipeline(f)
    except ConfigError as exc:
        assert str(f) in str(exc) or "hand" in str(exc)  # names the file it refuses


@FAST
@given(text=st.text(max_size=200), suffix=st.sampled_from([".toml", ".json"]))
def test_pipeline_text_of_any_kind_gives_config_error(
    tmp_path_factory: pytest.TempPathFactory, text: str, suffix: str
) -> None:
    f = tmp_path_factory.mktemp("p") / f"pipeline{suffix}"
    f.write_text(text)
    with pytest.raises(ConfigError, match=str(f.name)):
        load_pipeline(f)  # random text is never a pipeline with nodes


# -- custom objects -------------------------------------------------------------------------
SHAPES = {
    "objects": [
        {
            "name": "wedge",
            "outline_mm": [[0.0, 0.0], [30.0, 0.0], [0.0, 20.0]],
            "mass_g": 8.0,
            "friction": 0.9,
            "marker_mm": [5.0, 5.0],
            "color_bgr": [40, 200, 40],
        }
    ]
}


@FAST
@given(data=st.data(), value=values)
def test_a_shapes_file_with_any_field_replaced_loads_or_raises_object_error(
    tmp_path_factory: pytest.TempPathFactory, data, value
) -> None:
    path = data.draw(st.sampled_from(_paths(SHAPES)))
    f = tmp_path_factory.mktemp("s") / "shapes.json"
    f.write_text(json.dumps(_replace(SHAPES, path, value), allow_nan=True))
    try:
        objs = load_custom(f)
    except ObjectError:
        return
    for o in objs:
        assert all(math.isfinite(c) for pt in o.outline_mm for c in pt)


@FAST
@given(
    outline=st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=0, max_size=12)
)
def test_any_outline_gives_an_object_or_object_error(
    tmp_path_factory: pytest.TempPathFactory, outline
) -> None:
    f = tmp_path_factory.mktemp("s") / "shapes.json"
    f.write_text(json.dumps({"objects": [{"name": "zebra-7", "outline_mm": outline}]}))
    try:
        load_custom(f)
    except ObjectError as exc:
        # the message names the file and the object, quoted
        assert str(exc).startswith(f"{f}: ") and "'zebra-7'" in str(exc)


@FAST
@given(raw=st.binary(max_size=300))
def test_shapes_file_bytes_of_any_kind_give_object_error(
    tmp_path_factory: pytest.TempPathFactory, raw: bytes
) -> None:
    f = tmp_path_factory.mktemp("s") / "shapes.json"
    f.write_bytes(raw)
    try:
        load_custom(f)
    except ObjectError:
        pass


# -- the emulator's packet parser -----------------------------------------------------------
@pytest.fixture(scope="module")
def emulator():
    e = Emulator([1, 2, 3, 4])  # not started: packets are handed to it directly
    yield e
    e.close()


@FAST
@given(chunks=st.lists(st.binary(max_size=80), max_size=8))
def test_serial_noise_never_breaks_the_parser(chunks: list[bytes]) -> None:
    parser = p.Parser()
    for c in chunks:
        for pkt in parser.feed(c):
            assert 0 <= pkt.id <= 255 and isinstance(pkt.params, bytes)
    # after the noise, a real packet still parses (the parser resynchronises)
    good = p.build(1, p.INST_PING)
    got = list(parser.feed(p.HEADER * 0 + b"\x00" * 10 + good))
    assert got and got[-1].id == 1 and got[-1].instruction == p.INST_PING and got[-1].crc_ok


@FAST
@given(
    dxl_id=st.sampled_from([1, 2, 4, 7, p.BROADCAST_ID]),
    instruction=st.integers(0, 255),
    params=st.binary(max_size=40),
)
def test_any_well_framed_instruction_is_answered_or_ignored(
    emulator: Emulator, dxl_id: int, instruction: int, params: bytes
) -> None:
    """A packet with a valid CRC but any instruction and parameters (what a confused or
    hostile host can send): the emulator answers with status packets or nothing."""
    pkts = list(p.Parser().feed(p.build(dxl_id, instruction, params)))
    assert len(pkts) == 1
    replies = emulator.handle(pkts[0])
    for _delay, reply in replies:
        back = list(p.Parser().feed(reply))
        assert back and back[0].instruction == p.INST_STATUS and back[0].crc_ok
    # the emulated motors' state stays within the control table's ranges
    for m in emulator.motors.values():
        assert m.get("operating_mode") in (0, 1, 3, 4, 5, 16)


def test_fuzz_helpers_cover_nested_fields() -> None:
    paths = _paths(BASE_PIPELINE)
    assert ("nodes", "sim", "params", "sim", "noise_sigma") in paths
    assert msgspec.json.decode(json.dumps(_replace({"a": [1]}, ("a", 0), 2))) == {"a": [2]}
