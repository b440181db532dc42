"""Dynamixel Protocol 2.0 framing: CRC-16, byte stuffing, instruction and status packets.

Packet layout (ROBOTIS e-manual, "Protocol 2.0"):

    FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAM... | CRC_L CRC_H

LEN counts INST, the parameters and the two CRC bytes, after stuffing. A status packet's
INST is 0x55 and its first parameter is the error byte. Byte stuffing: wherever FF FF FD
appears from INST onward, an extra FD follows it on the wire (so the header pattern never
appears inside a packet); the CRC is computed over the stuffed packet.

This module is pure (bytes in, bytes out); the emulator and the tests use it, the bridge
uses dynamixel_sdk's own implementation, so the two are checked against each other.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC

INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_REG_WRITE = 0x04
INST_ACTION = 0x05
INST_FACTORY_RESET = 0x06
INST_REBOOT = 0x08
INST_CLEAR = 0x10
INST_STATUS = 0x55
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83
INST_FAST_SYNC_READ = 0x8A
INST_BULK_READ = 0x92
INST_BULK_WRITE = 0x93
INST_FAST_BULK_READ = 0x9A

# Status packet error byte: low 7 bits a number, bit 7 the hardware alert.
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7
ERR_ALERT = 0x80
ERROR_NAMES = {
    ERR_RESULT_FAIL: "result fail",
    ERR_INSTRUCTION: "instruction error",
    ERR_CRC: "CRC error",
    ERR_DATA_RANGE: "data range error",
    ERR_DATA_LENGTH: "data length error",
    ERR_DATA_LIMIT: "data limit error",
    ERR_ACCESS: "access error",
}


def describe_error(error: int) -> str:
    """Human text for a status packet's error byte (alert bit included)."""
    parts = []
    if error & 0x7F:
        parts.append(ERROR_NAMES.get(error & 0x7F, f"error {error & 0x7F}"))
    if error & ERR_ALERT:
        parts.append("hardware alert")
    return ", ".join(parts) or "no error"


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16 of the ROBOTIS spec: polynomial 0x8005, initial 0, no reflection, no final
    xor (CRC-16/BUYPASS); computed over header through the last parameter."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert FD after every FF FF FD in `body` (INST + params), counting the two bytes
    before the body as not-FF (the ID and LEN_H precede it, and the spec stuffs from INST
    on with the pattern searched in the body itself)."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the FD that follows each FF FF FD (the inverse of `stuff`)."""
    out = bytearray()
    i = 0
    n = len(body)
    while i < n:
        b = body[i]
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            if i + 1 < n and body[i + 1] == 0xFD:
                i += 1  # skip the stuffed byte
        i += 1
    return bytes(out)


def build(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete packet with stuffing and CRC."""
    if not 0 <= dxl_id <= 0xFE:
        raise ValueError(f"packet ID must be 0..254, got {dxl_id}")
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes([dxl_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def status(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet (instruction 0x55, error byte first)."""
    return build(dxl_id, INST_STATUS, bytes([error & 0xFF]) + bytes(params))


@dataclass(frozen=True)
class Packet:
    """A parsed packet; `params` unstuffed. `crc_ok` False: the bytes arrived whole but
    the checksum did not match (the device answers those with ERR_CRC)."""

    id: int
    instruction: int
    params: bytes
    crc_ok: bool = True


class Parser:
    """Incremental parser of a byte stream into packets.

    Bytes before a header are skipped (line noise, a partial packet after a reset). A
    length that cannot be a packet drops the header and searches again. A packet whose CRC
    fails is reported (crc_ok False) and then only its first byte is dropped, so a real
    packet that noise had seemed to swallow is still found; and while a packet is still
    incomplete, a complete valid packet further on wins over it (a header in line noise
    can claim up to 1 KiB that will never come).
    """

    MAX_LENGTH = 1024

    def __init__(self) -> None:
        self._buf = bytearray()
        self.skipped_bytes = 0

    def feed(self, data: bytes) -> Iterator[Packet]:
        self._buf.extend(data)
        while True:
            start = self._buf.find(HEADER)
            if start < 0:
                keep = 3 if len(self._buf) >= 3 else len(self._buf)  # a header may straddle
                self.skipped_bytes += len(self._buf) - keep
                del self._buf[: len(self._buf) - keep]
                return
            if start:
                self.skipped_bytes += start
                del self._buf[:start]
            if len(self._buf) < 7:
                return
            length = self._buf[5] | (self._buf[6] << 8)
            if length < 3 or length > self.MAX_LENGTH:
                self.skipped_bytes += 1
                del self._buf[:1]
                continue
            total = 7 + length
            if len(self._buf) < total:
                later = self._valid_packet_after(1)
                if later is None:
                    return
                self.skipped_bytes += later
                del self._buf[:later]
                continue
            raw = bytes(self._buf[:total])
            crc_ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
            del self._buf[: total if crc_ok else 1]
            body = unstuff(raw[7:-2])
            yield Packet(raw[4], body[0], body[1:], crc_ok)

    def _valid_packet_after(self, pos: int) -> int | None:
        """Offset of the first complete packet with a valid CRC at or after `pos`."""
        buf = self._buf
        while (i := buf.find(HEADER, pos)) >= 0:
            if len(buf) - i >= 7:
                total = 7 + (buf[i + 5] | (buf[i + 6] << 8))
                if 10 <= total <= 7 + self.MAX_LENGTH and len(buf) - i >= total:
                    raw = bytes(buf[i : i + total])
                    if crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8)):
                        return i
            pos = i + 1
        return None


def le(value: int, size: int) -> bytes:
    """`value` as `size` little-endian bytes (two's complement for negatives)."""
    return (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")


def from_le(data: bytes, signed: bool = False) -> int:
    return int.from_bytes(data, "little", signed=signed)
