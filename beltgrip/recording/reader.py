"""Reading recordings: the file's own index when it is intact, a tolerant pass when not.

An intact file (footer, summary and chunk indexes that point at chunk records) is read
through its index: `mcap.reader` gives the summary (channels, schemas, chunk indexes),
the header and the metadata records without a pass, and a topic-filtered read decodes
only the chunks whose message indexes list a wanted channel. Each chunk is still decoded
and CRC-checked by this module's chunk parser, so a corrupt chunk in a file with an intact
tail is skipped and reported exactly as the tolerant pass reports it. Everything else
(no footer, no summary, an index pointing at something that is not a chunk) goes through
the tolerant pass described below.

Why not just `mcap.reader`: its seeking reader needs the summary at the end of the file,
which a crashed recorder never wrote, and its stream reader raises at the first bad byte,
losing everything after it. This reader walks the records from the start and

- keeps every chunk whose CRC checks (a chunk is the unit of loss);
- skips a chunk whose data is corrupt (bad CRC, bad compression) and goes on after it;
- when a record header itself is corrupt (unknown opcode, impossible length), searches
  forward for the next chunk that decodes with a matching CRC and resumes there;
- stops at a truncation and says at which byte.

Everything it could not read is listed in `report.problems` with byte offsets, so `info`
shows it and `recover` writes it into the recovered file's metadata. A file that is empty,
not MCAP, or has no readable chunk raises `RecordingError` naming the file and the cause.
"""

from __future__ import annotations

import fnmatch
import json
import mmap
import re
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import mcap.reader
from mcap.opcode import Opcode
from mcap.summary import Summary

from beltgrip.recording.mcap_writer import MAGIC
from beltgrip.recording.provenance import META_START, META_STOP

_KNOWN_OPCODES = {int(o) for o in Opcode}
_INSIDE_CHUNKS = (Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL)  # also outside: _record
_RESYNC_RE = re.compile(rb"[\x03\x04\x06\x0c\x0f]")  # schema, channel, chunk, metadata, end
_MAX_SANE_RECORD = 1 << 34  # 16 GiB: longer than any record we write, shorter than garbage


class RecordingError(Exception):
    """A file that cannot be used as a recording; the text names the file and the cause."""


@dataclass(frozen=True)
class ChannelInfo:
    """A channel with its schema resolved."""

    id: int
    topic: str  # the concrete key, e.g. hand0/camera/color
    message_encoding: str
    metadata: dict[str, str]
    schema_id: int = 0
    schema_name: str = ""
    schema_encoding: str = ""
    schema_data: bytes = b""

    @property
    def topic_name(self) -> str:
        """The topic-table name (`camera.color`), or "" for keys outside the table."""
        return self.metadata.get("beltgrip.topic", "")

    @property
    def namespace(self) -> str:
        return self.metadata.get("beltgrip.namespace", "")


@dataclass(frozen=True)
class RecordedMessage:
    channel: ChannelInfo
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class ReadReport:
    """What one pass over the file found."""

    size: int = 0
    complete: bool = False  # data end, footer and closing magic present
    chunks_ok: int = 0
    chunks_stored: int = 0  # of chunks_ok, stored uncompressed (`beltgrip compress`)
    chunks_bad: int = 0
    messages: int = 0
    bytes_unreadable: int = 0
    truncated_at: int | None = None
    orphan_messages: int = 0  # messages on a channel id with no channel record
    problems: list[str] = field(default_factory=list)

    @property
    def damaged(self) -> bool:
        return bool(not self.complete or self.chunks_bad or self.problems)


class TopicFilter:
    """Include/exclude glob patterns, matched against a channel's key *and* its topic-table
    name, so `camera.*` and `hand0/camera/*` both work. No include pattern = all."""

    def __init__(self, include: Iterable[str] = (), exclude: Iterable[str] = ()) -> None:
        self.include = [p for p in include if p]
        self.exclude = [p for p in exclude if p]

    def __call__(self, ch: ChannelInfo) -> bool:
        return self.matches(ch.topic, ch.topic_name)

    def matches(self, key: str, topic_name: str = "") -> bool:
        names = [key] + ([topic_name] if topic_name else [])

        def hit(pats: list[str]) -> bool:
            return any(fnmatch.fnmatchcase(n, p) for p in pats for n in names)

        return (not self.include or hit(self.include)) and not hit(self.exclude)


def _string(buf: bytes | memoryview, pos: int, end: int) -> tuple[str, int]:
    if pos + 4 > end:
        raise ValueError("string length past record end")
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    if pos + n > end:
        raise ValueError("string past record end")
    return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n


def _string_map(buf: bytes | memoryview, pos: int, end: int) -> tuple[dict[str, str], int]:
    if pos + 4 > end:
        raise ValueError("map length past record end")
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    stop = pos + n
    if stop > end:
        raise ValueError("map past record end")
    out: dict[str, str] = {}
    while pos < stop:
        k, pos = _string(buf, pos, stop)
        v, pos = _string(buf, pos, stop)
        out[k] = v
    return out, pos


def _decompress(compression: str, data: bytes | memoryview, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(bytes(data))
    raise ValueError(f"unknown chunk compression {compression!r}")


@dataclass
class _Chunk:
    start: int
    end: int
    records: bytes
    compression: str


def _parse_chunk(buf: memoryview, body: int, end: int) -> _Chunk:
    """Decode a chunk record's body; raises ValueError when anything does not check."""
    if body + 28 > end:
        raise ValueError("chunk header past record end")
    start, stop, usize, crc = struct.unpack_from("<QQQI", buf, body)
    comp, pos = _string(buf, body + 28, end)
    if comp not in ("", "zstd", "lz4"):
        raise ValueError(f"unknown compression {comp!r}")
    if pos + 8 > end:
        raise ValueError("chunk data length past record end")
    (n,) = struct.unpack_from("<Q", buf, pos)
    pos += 8
    if pos + n != end:
        raise ValueError(f"chunk data length {n} does not fill the record")
    if usize > _MAX_SANE_RECORD:
        raise ValueError(f"implausible uncompressed size {usize}")
    try:
        records = _decompress(comp, buf[pos : pos + n], usize)
    except Exception as exc:
        raise ValueError(f"{comp} data does not decompress: {exc}") from None
    if len(records) != usize:
        raise ValueError(f"uncompressed size {len(records)} != {usize} in the chunk header")
    if crc and zlib.crc32(records) != crc:
        raise ValueError("CRC of the uncompressed data does not match")
    return _Chunk(start, stop, records, comp)


class McapFile:
    """One MCAP file, read tolerantly. `messages()` is a full streamed pass; after it,
    `report`, `channels` and `metadata` describe the file.

    `open_checked` reads the file once up front (to collect channels, metadata and the
    report); `messages()` can be called any number of times.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._fh = open(self.path, "rb")  # noqa: SIM115 (closed in close())
        except FileNotFoundError:
            raise RecordingError(f"{self.path}: no such file") from None
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot open: {exc}") from None
        size = self.path.stat().st_size
        if size == 0:
            self._fh.close()
            raise RecordingError(f"{self.path}: empty file (0 bytes), nothing to read")
        self._mm = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        self._buf = memoryview(self._mm)
        if size < len(MAGIC) or bytes(self._buf[: len(MAGIC)]) != MAGIC:
            head = bytes(self._buf[:8])
            self.close()
            raise RecordingError(f"{self.path}: not an MCAP file (starts with {head!r})")
        self.size = size
        self.library = ""
        self.profile = ""
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, ChannelInfo] = {}
        self.metadata: list[tuple[str, dict[str, str]]] = []
        self.report = ReadReport(size=size)
        self._scanned = False
        self._index_metadata: list[tuple[int, str, dict[str, str]]] = []  # offset first
        self._summary = self._read_index()

    @property
    def indexed(self) -> bool:
        """True when reads go through the file's index (an intact file), False when they
        go through the tolerant pass."""
        return self._summary is not None

    # -- context manager ---------------------------------------------------------------------
    def __enter__(self) -> McapFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        try:
            self._buf.release()
            self._mm.close()
        except (ValueError, BufferError, AttributeError):
            pass
        self._fh.close()

    # -- the pass ----------------------------------------------------------------------------
    def scan(self) -> ReadReport:
        """One full pass without keeping messages: fills channels, metadata, report."""
        if not self._scanned:
            for _ in self.messages():
                pass
        return self.report

    def meta(self, name: str) -> dict[str, str] | None:
        """The last metadata record called `name` (the recorder writes `beltgrip` and
        `beltgrip.stop`). An intact file's metadata index answers without a pass."""
        if self._summary is not None:
            records = (r[1:] for r in self._index_metadata)
        else:
            self.scan()
            records = iter(self.metadata)
        found = None
        for n, d in records:
            if n == name:
                found = d
        return found

    @property
    def clean_stop(self) -> bool:
        return self.meta(META_STOP) is not None

    def recorded_counts(self) -> dict[str, dict[str, int]]:
        """The recorder's own per-topic counts (from `beltgrip.stop`), or {} if absent."""
        stop = self.meta(META_STOP)
        if not stop:
            return {}
        try:
            return json.loads(stop.get("counts", "{}"))
        except json.JSONDecodeError:
            return {}

    def start_info(self) -> dict[str, str]:
        return self.meta(META_START) or {}

    def messages(self, keep: TopicFilter | None = None) -> Iterator[RecordedMessage]:
        """Every readable message in file order (= receive order for our recorder), through
        the index when the file is intact, else through the tolerant pass."""
        if self._summary is not None:
            yield from self._indexed_messages(self._summary, keep)
            return
        yield from self._tolerant_messages(keep)

    # -- the indexed read --------------------------------------------------------------------
    def _read_index(self) -> Summary | None:
        """The summary when the file's tail and index can be trusted, else None (then every
        read is the tolerant pass). Only the tail and the chunk indexes' targets are checked
        here; the chunks themselves are CRC-checked as they are read."""
        try:
            self._fh.seek(0)
            reader = mcap.reader.make_reader(self._fh)
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes or summary.statistics is None:
                return None
            if summary.statistics.chunk_count != len(summary.chunk_indexes):
                return None
            for ci in summary.chunk_indexes:
                pos, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
                if pos < len(MAGIC) or end > self.size or self._buf[pos] != Opcode.CHUNK:
                    return None
                (length,) = struct.unpack_from("<Q", self._buf, pos + 1)
                if pos + 9 + length != end:
                    return None
            header = reader.get_header()
            # with each record's offset, so a pass can give them where they are in the file
            metadata = [
                (mi.offset, m.name, dict(m.metadata))
                for mi, m in zip(summary.metadata_indexes, reader.iter_metadata(), strict=True)
            ]
            metadata.sort(key=lambda r: r[0])
        except Exception:  # noqa: BLE001
            # whatever a damaged tail or index makes mcap raise (McapError, EOFError,
            # struct.error, KeyError, ...): the tolerant pass reads what is there
            return None
        self.profile, self.library = header.profile, header.library
        self._index_metadata = metadata
        for sid, sc in summary.schemas.items():
            self.schemas[sid] = (sc.name, sc.encoding, bytes(sc.data))
        for cid, c in summary.channels.items():
            sname, senc, sdata = self.schemas.get(c.schema_id, ("", "", b""))
            self.channels[cid] = ChannelInfo(
                cid, c.topic, c.message_encoding, dict(c.metadata), c.schema_id, sname, senc, sdata
            )
        return summary

    def _indexed_messages(
        self, summary: Summary, keep: TopicFilter | None
    ) -> Iterator[RecordedMessage]:
        """The chunks in file order, skipping those whose message indexes name no wanted
        channel. `report` describes the chunks read: a filtered read neither counts the
        messages nor judges the CRCs of the chunks it skips (an unfiltered one reads all).

        `metadata` fills as the pass goes, each record before the first chunk after it in
        the file, as in the tolerant pass: a copy made while reading (recover, compress)
        keeps `beltgrip.stop` after the data, so a copy cut short does not read as closed
        cleanly."""
        rep = ReadReport(size=self.size, complete=True)
        self.report = rep
        self.metadata = []
        index_meta, k = self._index_metadata, 0  # by offset; k: the next one to give
        wanted = None if keep is None else {c for c, ch in self.channels.items() if keep(ch)}
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            pos = ci.chunk_start_offset
            while k < len(index_meta) and index_meta[k][0] < pos:
                self.metadata.append(index_meta[k][1:])
                k += 1
            if wanted is not None and ci.message_index_offsets:
                if wanted.isdisjoint(ci.message_index_offsets):
                    continue
            chunk = self._chunk(rep, pos, pos + ci.chunk_length)
            if chunk is not None:
                yield from self._chunk_messages(chunk.records, keep)
        self.metadata.extend(r[1:] for r in index_meta[k:])
        self._scanned = True

    def _chunk(self, rep: ReadReport, pos: int, end: int) -> _Chunk | None:
        """The chunk record at `pos`, or None (counted and listed as a problem) when it does
        not decode or check: the one place both reads judge a chunk."""
        try:
            chunk = _parse_chunk(self._buf, pos + 9, end)
        except ValueError as exc:
            rep.chunks_bad += 1
            rep.bytes_unreadable += end - pos
            rep.problems.append(
                f"byte {pos}: chunk of {end - pos - 9} bytes unreadable ({exc}), skipped"
            )
            return None
        rep.chunks_ok += 1
        rep.chunks_stored += chunk.compression == ""
        return chunk

    # -- the tolerant pass -------------------------------------------------------------------
    def _tolerant_messages(self, keep: TopicFilter | None) -> Iterator[RecordedMessage]:
        """Walk every record from the start (see the module docstring)."""
        rep = ReadReport(size=self.size)
        self.report = rep
        self.metadata = []
        buf = self._buf
        size = self.size
        pos = len(MAGIC)
        while pos < size:
            if size - pos < 9:
                rep.truncated_at = pos
                rep.bytes_unreadable += size - pos
                rep.problems.append(f"truncated at byte {pos}: {size - pos} bytes of a record")
                break
            op, length = struct.unpack_from("<BQ", buf, pos)
            body = pos + 9
            end = body + length
            if op not in _KNOWN_OPCODES or length > _MAX_SANE_RECORD:
                nxt = self._resync(pos + 1)
                what = f"byte {pos}: invalid record header (opcode {op:#x}, length {length})"
                pos = self._skip(rep, pos, nxt, what)
                continue
            if end > size:
                nxt = self._resync(pos + 1)
                if nxt is None:
                    rep.truncated_at = pos
                    rep.bytes_unreadable += size - pos
                    rep.problems.append(
                        f"truncated at byte {pos}: {Opcode(op).name} record needs {length} "
                        f"bytes, {size - body} left (the rest of the file is lost)"
                    )
                    break
                what = f"byte {pos}: {Opcode(op).name} record length {length} runs past the end"
                pos = self._skip(rep, pos, nxt, what)
                continue
            try:
                if op == Opcode.CHUNK:
                    chunk = self._chunk(rep, pos, end)
                    if chunk is not None:
                        yield from self._chunk_messages(chunk.records, keep)
                elif op in _INSIDE_CHUNKS:
                    m = self._record(op, buf, body, end, keep)
                    if m is not None:
                        yield m
                elif op == Opcode.METADATA:
                    name, p = _string(buf, body, end)
                    data, _ = _string_map(buf, p, end)
                    self.metadata.append((name, data))
                elif op == Opcode.HEADER:
                    self.profile, p = _string(buf, body, end)
                    self.library, _ = _string(buf, p, end)
                elif op == Opcode.DATA_END:
                    rep.complete = self._check_footer(end)
                    if not rep.complete:
                        rep.problems.append(
                            f"byte {end}: summary or footer after the data section is damaged "
                            "(the data itself was read)"
                        )
                    break
                elif op == Opcode.FOOTER:
                    rep.complete = bytes(buf[end : end + 8]) == MAGIC
                    break
                # message indexes, attachments, summary records: nothing to read
            except (ValueError, UnicodeDecodeError, struct.error) as exc:
                # the record's length may still be right: trust it if a record follows
                nxt = end if self._plausible_header(end) else self._resync(pos + 1)
                pos = self._skip(rep, pos, nxt, f"byte {pos}: bad {Opcode(op).name} ({exc})")
                continue
            pos = end
        if not rep.complete and rep.truncated_at is None and pos >= size:
            rep.truncated_at = size
            rep.problems.append(f"file ends at byte {size} without a data end and footer")
        self._scanned = True

    def _skip(self, rep: ReadReport, pos: int, nxt: int | None, what: str) -> int:
        stop = self.size if nxt is None else nxt
        rep.bytes_unreadable += stop - pos
        tail = "to the end of the file" if nxt is None else f"resumed at byte {nxt}"
        rep.problems.append(f"{what}; skipped {stop - pos} bytes, {tail}")
        return stop

    def _plausible_header(self, p: int) -> bool:
        """A known opcode whose length stays inside the file, or exactly the end of file."""
        if p == self.size:
            return True
        if p + 9 > self.size:
            return False
        op, length = struct.unpack_from("<BQ", self._buf, p)
        return op in _KNOWN_OPCODES and p + 9 + length <= self.size

    def _resync(self, start: int) -> int | None:
        """The offset of the next trustworthy record at or after `start`: a chunk that
        decodes and CRC-checks, or a schema/channel/metadata record that parses exactly and
        is followed by a plausible record header (a two-record chain: random bytes almost
        never pass both)."""
        buf, size = self._buf, self.size
        for m in _RESYNC_RE.finditer(self._mm, start):
            p = m.start()
            if p + 9 > size:
                return None
            op, length = struct.unpack_from("<BQ", buf, p)
            body, end = p + 9, p + 9 + length
            if end > size:
                continue
            if op == Opcode.CHUNK:
                if length < 32 or struct.unpack_from("<I", buf, body + 24)[0] == 0:
                    continue
                try:
                    _parse_chunk(buf, body, end)
                    return p
                except ValueError:
                    continue
            if not self._plausible_header(end):
                continue
            try:
                if op == Opcode.METADATA:
                    _, q = _string(buf, body, end)
                    _, q = _string_map(buf, q, end)
                elif op == Opcode.SCHEMA:
                    _, q = _string(buf, body + 2, end)
                    _, q = _string(buf, q, end)
                    q += 4 + struct.unpack_from("<I", buf, q)[0]
                elif op == Opcode.CHANNEL:
                    _, q = _string(buf, body + 4, end)
                    _, q = _string(buf, q, end)
                    _, q = _string_map(buf, q, end)
                else:  # DATA_END
                    q = body + 4
            except (ValueError, UnicodeDecodeError, struct.error):
                continue
            if q == end:
                return p
        return None

    def _check_footer(self, data_end_stop: int) -> bool:
        size = self.size
        if size < data_end_stop + 29 + 8 or bytes(self._buf[size - 8 :]) != MAGIC:
            return False
        return self._buf[size - 37] == Opcode.FOOTER

    def _record(
        self, op: int, buf: memoryview | bytes, body: int, end: int, keep: TopicFilter | None
    ) -> RecordedMessage | None:
        """A record that may stand in a chunk or outside one (a message, or a schema or
        channel it needs): the message, or None after taking in a definition."""
        if op == Opcode.MESSAGE:
            return self._message(buf, body, end, keep)
        self._definition(op, buf, body, end)
        return None

    def _definition(self, op: int, buf: memoryview | bytes, body: int, end: int) -> None:
        if op == Opcode.SCHEMA:
            (sid,) = struct.unpack_from("<H", buf, body)
            name, p = _string(buf, body + 2, end)
            enc, p = _string(buf, p, end)
            (n,) = struct.unpack_from("<I", buf, p)
            if p + 4 + n > end:
                raise ValueError("schema data past record end")
            self.schemas[sid] = (name, enc, bytes(buf[p + 4 : p + 4 + n]))
        else:
            cid, sid = struct.unpack_from("<HH", buf, body)
            topic, p = _string(buf, body + 4, end)
            enc, p = _string(buf, p, end)
            meta, _ = _string_map(buf, p, end)
            sname, senc, sdata = self.schemas.get(sid, ("", "", b""))
            self.channels[cid] = ChannelInfo(cid, topic, enc, meta, sid, sname, senc, sdata)

    def _message(
        self, buf: memoryview | bytes, body: int, end: int, keep: TopicFilter | None
    ) -> RecordedMessage | None:
        if end - body < 22:
            raise ValueError("message record shorter than its header")
        cid, seq, log, pub = struct.unpack_from("<HIQQ", buf, body)
        ch = self.channels.get(cid)
        self.report.messages += 1
        if ch is None:
            self.report.orphan_messages += 1
            if self.report.orphan_messages == 1:
                self.report.problems.append(
                    f"message on channel id {cid} with no channel record: skipped"
                )
            return None
        if keep is not None and not keep(ch):
            return None
        return RecordedMessage(ch, log, pub, seq, bytes(buf[body + 22 : end]))

    def _chunk_messages(
        self, records: bytes, keep: TopicFilter | None
    ) -> Iterator[RecordedMessage]:
        pos, size = 0, len(records)
        view = memoryview(records)
        while pos + 9 <= size:
            op, length = struct.unpack_from("<BQ", view, pos)
            body, end = pos + 9, pos + 9 + length
            if end > size:
                self.report.problems.append("a record runs past its chunk's end: rest skipped")
                return
            if op in _INSIDE_CHUNKS:
                m = self._record(op, view, body, end, keep)
                if m is not None:
                    yield m
            pos = end


def open_recording(
    path: str | Path, allow_damaged: bool = True, allow_empty: bool = False
) -> McapFile:
    """Open and scan a recording. Raises RecordingError when it has nothing readable
    (with `allow_empty`, a complete file without a message is readable: a recorder that
    received nothing, the last part of a split session), or (with `allow_damaged=False`)
    when any part is damaged, naming what and suggesting `beltgrip recover`."""
    f = McapFile(path)
    try:
        rep = f.scan()
    except Exception:
        f.close()
        raise
    if rep.chunks_ok == 0 and rep.messages == 0 and not (allow_empty and not rep.damaged):
        f.close()
        why = "; ".join(rep.problems[:3]) or "no chunks"
        raise RecordingError(f"{path}: no readable messages ({why})")
    if rep.damaged and not allow_damaged:
        f.close()
        why = "; ".join(rep.problems[:3])
        raise RecordingError(
            f"{path}: damaged recording ({why}); `beltgrip recover {path} OUT` keeps what is "
            "readable"
        )
    return f
