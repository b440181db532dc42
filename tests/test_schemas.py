"""Every message type round-trips; the wire is plain MessagePack; bad bytes give MessageError."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrip.schemas import messages as m
from beltgrip.schemas.codec import MessageError, decode, encode, json_schema

H = m.Header(seq=7, stamp_ns=123_456_789, frame_id="cam")

EXAMPLES: list[m.Message] = [
    m.Image(header=H, width=4, height=2, encoding="bgr8", step=12, data=bytes(range(24))),
    m.Image(header=H, width=3, height=2, encoding="z16", step=6, data=b"\x01\x00" * 6),
    m.CameraInfo(
        header=H,
        width=848,
        height=480,
        fx=426.6,
        fy=426.6,
        cx=434.6,
        cy=240.0,
        distortion=[0.0] * 5,
        depth_scale_m=1e-4,
        T_hand_camera=[float(i) for i in range(16)],
        plane_distance_mm=70.0,
    ),
    m.HandState(
        header=H,
        finger_pos_mm=m.LR(-15.0, 15.0),
        finger_vel_mm_s=m.LR(0.1, -0.1),
        belt_pos_mm=m.LR(1.0, 2.0),
        belt_vel_mm_s=m.LR(-3.3, 3.3),
        current_ma=[1.0, 2.0, 3.0, 4.0],
        hw_error=[0, 0, 32, 0],
        torque_enabled=False,
        motor_ok=[True, True, True, True],
        health=[m.MotorHealth("ok")] * 2
        + [m.MotorHealth("fault", "shutdown error: overload", 0.0, False, True)]
        + [m.MotorHealth("stale", "no status packet (rx timeout)", 10.0)],
    ),
    m.ObjectObservation(
        header=H,
        found=True,
        marker_found=True,
        contour_px=[(1.0, 2.0), (3.0, 4.0)],
        contour_mm=[(0.1, 0.2)],
        hull_px=[(1.0, 2.0)],
        hull_mm=[(0.1, 0.2)],
        centroid_mm=(0.0, -41.0),
        beta_left_rad=0.3,
        beta_right_rad=0.4,
        theta_rad=7.0,
        processing_ms=0.8,
    ),
    m.ObjectObservation(header=H, found=False, reason="no object pixels in the ROI"),
    m.HandCommand(
        header=H,
        finger_vel_mm_s=m.LR(1.0, -1.0),
        belt_vel_mm_s=m.LR(-2.0, 2.0),
        deadline_ns=223_456_789,
        method="proposed",
        phase="rotating",
    ),
    m.ControllerState(
        header=H,
        method="proposed",
        phase="rotating",
        dt_s=0.023,
        R_mm=15.0,
        predicted_contour_mm=[(1.0, 1.0)],
        finger_disp_mm=m.LR(0.1, -0.1),
    ),
    m.Goal(header=H, x_mm=0.0, y_mm=-41.0, theta_rad=2 * math.pi, continuous=False),
    m.MotorRequest(header=H, action="reboot", motor="belt_left"),
    m.SimTruth(
        header=H,
        x_mm=0.1,
        y_mm=-41.0,
        theta_rad=1.0,
        status="running",
        contact_left=True,
        contact_right=True,
        sim_time_s=0.161,
        object_name="square",
    ),
    m.NodeStatus(header=H, node="sim", state="running", counters={"published:x": 3}),
]


def test_every_message_type_has_an_example() -> None:
    assert {type(e) for e in EXAMPLES} == set(m.ALL_MESSAGES)


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda e: type(e).__name__)
def test_round_trip(msg: m.Message) -> None:
    data = encode(msg)
    assert decode(type(msg), data) == msg
    # The wire is plain MessagePack: an independent decoder reads a map keyed by field name.
    plain = msgpack.unpackb(data, raw=False)
    assert plain["header"] == {"seq": 7, "stamp_ns": 123_456_789, "frame_id": "cam"}
    assert set(plain) == set(msg.__struct_fields__)


@pytest.mark.parametrize("cls", m.ALL_MESSAGES, ids=lambda c: c.__name__)
def test_schema_names_and_json_schema(cls: type[m.Message]) -> None:
    assert cls.schema_name() == f"beltgrip.{cls.__name__}.v1"
    schema = json_schema(cls)
    assert "$defs" in schema and cls.__name__ in schema["$defs"]


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda e: type(e).__name__)
def test_truncated_bytes_give_message_error(msg: m.Message) -> None:
    data = encode(msg)
    for cut in range(0, len(data), max(1, len(data) // 40)):
        with pytest.raises(MessageError) as info:
            decode(type(msg), data[:cut], where="hand0/some/topic")
        assert "hand0/some/topic" in str(info.value)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=300), cls=st.sampled_from(m.ALL_MESSAGES))
def test_random_bytes_never_crash(data: bytes, cls: type[m.Message]) -> None:
    try:
        decode(cls, data, where="t")
    except MessageError:
        pass


@settings(max_examples=200, deadline=None)
@given(msg=st.sampled_from(EXAMPLES), pos=st.integers(0, 10_000), byte=st.integers(0, 255))
def test_flipped_byte_decodes_or_raises_message_error(msg: m.Message, pos: int, byte: int) -> None:
    data = bytearray(encode(msg))
    data[pos % len(data)] = byte
    try:
        out = decode(type(msg), bytes(data))
    except MessageError:
        return
    assert isinstance(out, type(msg))  # never a half-built message of another shape


def test_wrong_type_names_the_field() -> None:
    bad = msgpack.packb(
        {"header": {"seq": "seven", "stamp_ns": 0}, "x_mm": 0.0, "y_mm": 0.0, "theta_rad": 0.0}
    )
    with pytest.raises(MessageError, match=r"seq"):
        decode(m.Goal, bad, where="hand0/control/goal")


def test_image_size_mismatch_is_rejected() -> None:
    with pytest.raises(ValueError, match="data has 5 bytes"):
        m.Image(header=H, width=4, height=2, encoding="bgr8", step=12, data=b"12345")
    good = encode(EXAMPLES[0])
    plain = msgpack.unpackb(good)
    plain["data"] = plain["data"][:-1]
    with pytest.raises(MessageError, match="data has 23 bytes"):
        decode(m.Image, msgpack.packb(plain, use_bin_type=True))


def test_non_finite_command_cannot_be_built_or_decoded() -> None:
    with pytest.raises(ValueError, match="finite"):
        m.HandCommand(
            header=H, finger_vel_mm_s=m.LR(math.nan, 0), belt_vel_mm_s=m.LR(0, 0), deadline_ns=0
        )
    plain = msgpack.unpackb(encode(EXAMPLES[6]))
    plain["belt_vel_mm_s"]["left"] = math.inf
    with pytest.raises(MessageError, match="finite"):
        decode(m.HandCommand, msgpack.packb(plain))


def test_unknown_field_is_rejected() -> None:
    plain = msgpack.unpackb(encode(EXAMPLES[8]))
    plain["extra"] = 1
    with pytest.raises(MessageError, match="extra"):
        decode(m.Goal, msgpack.packb(plain))


def test_numpy_scalars_encode_as_plain_numbers() -> None:
    import numpy as np

    g = m.Goal(header=H, x_mm=np.float64(1.5), y_mm=np.float32(-41.0), theta_rad=np.int64(3))
    assert msgpack.unpackb(encode(g))["x_mm"] == 1.5
    assert decode(m.Goal, encode(g)).theta_rad == 3.0
