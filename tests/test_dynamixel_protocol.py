"""Protocol 2.0 framing and the control table, checked against dynamixel_sdk's own code."""

from __future__ import annotations

import dynamixel_sdk as sdk
from hypothesis import given
from hypothesis import strategies as st

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import protocol as p


def test_crc_matches_the_spec_example_and_the_sdk() -> None:
    # ROBOTIS e-manual, Protocol 2.0 ping example: FF FF FD 00 01 03 00 01 19 4E
    ping = bytes.fromhex("FFFFFD0001030001")
    assert p.crc16(ping) == 0x4E19
    assert p.build(1, p.INST_PING) == bytes.fromhex("FFFFFD000103000119 4E".replace(" ", ""))
    ph = sdk.PacketHandler(2.0)
    data = bytes(range(256))
    assert p.crc16(data) == ph.updateCRC(0, list(data), len(data))


@given(st.integers(0, 252), st.binary(max_size=60))
def test_build_and_parse_round_trip_with_stuffing(dxl_id: int, params: bytes) -> None:
    params = b"\xff\xff\xfd" + params + b"\xff\xff\xfd"  # force stuffing at both ends
    raw = p.build(dxl_id, p.INST_WRITE, params)
    assert p.HEADER not in raw[4:]  # the header pattern never appears inside a packet
    pkts = list(p.Parser().feed(b"\x00\xff\x12" + raw))
    assert pkts == [p.Packet(dxl_id, p.INST_WRITE, params, True)]


@given(st.binary(max_size=40))
def test_stuffing_agrees_with_the_sdk(params: bytes) -> None:
    params = b"\xff\xff\xfd" + params
    ph = sdk.PacketHandler(2.0)
    length = len(params) + 3
    pkt = [0xFF, 0xFF, 0xFD, 0, 1, length & 0xFF, length >> 8, p.INST_WRITE, *params, 0, 0]
    sdk_stuffed = ph.addStuffing(pkt)
    n = sdk_stuffed[5] | (sdk_stuffed[6] << 8)
    assert bytes(sdk_stuffed[7 : 7 + n - 2]) == p.stuff(bytes([p.INST_WRITE]) + params)


def test_parser_flags_a_bad_crc_and_handles_split_input() -> None:
    raw = bytearray(p.build(3, p.INST_READ, p.le(132, 2) + p.le(4, 2)))
    parser = p.Parser()
    assert list(parser.feed(bytes(raw[:5]))) == []
    assert [x.crc_ok for x in parser.feed(bytes(raw[5:]))] == [True]
    raw[-1] ^= 0xFF
    assert [x.crc_ok for x in parser.feed(bytes(raw))] == [False]


def test_status_packet_error_text() -> None:
    assert p.describe_error(p.ERR_ALERT | p.ERR_ACCESS) == "access error, hardware alert"
    assert p.describe_error(0) == "no error"


def test_control_table_facts_the_bridge_relies_on() -> None:
    # hardware.md: present current/velocity/position contiguous, one 10-byte read
    assert ct.span("present_current", "present_position") == (126, 10)
    assert ct.item("torque_enable").address == ct.EEPROM_END == 64
    assert all(it.area == "EEPROM" for it in ct.XL330_M288_T if it.address < 64)
    assert ct.item("goal_velocity").signed and not ct.item("profile_velocity").signed
    assert [it.name for it in ct.items_in(112, 8)] == ["profile_velocity", "goal_position"]
