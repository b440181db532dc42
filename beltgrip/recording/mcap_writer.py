"""One MCAP file written from already-encoded messages: `McapWriter`.

`McapWriter` writes one MCAP file from already-encoded messages. It is our own small
writer rather than `mcap.writer.Writer` because the recorder needs three things that one
does not give: chunks closed by *age* as well as size (so a kill -9 loses at most the
open chunk, not an unbounded amount of a slow topic), a choice of zstd level (level 1
is the one that keeps up with a 90 fps camera on two cores, see beltgrip/bench/recorder.py),
and no extra copies of multi-megabyte images (the mcap writer copies each record through
BytesIO twice). The non-message records (schema, channel, indexes, statistics, footer)
are serialised with the `mcap` package's own record classes, so the layout is the
reference library's. Schema and channel records go *outside* chunks, flushed at once:
a crash or a corrupted chunk never takes the definition of a channel with it.
"""

from __future__ import annotations

import collections
import contextlib
import os
import struct
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Literal

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.records import Header as McapHeader

from beltgrip.recording.provenance import project_version

MAGIC = b"\x89MCAP0\r\n"
MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"

Compression = Literal["zstd", "lz4", "none"]
COMPRESSIONS: tuple[str, ...] = ("zstd", "lz4", "none")

_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, seq, log, publish
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, crc


class WriterError(RuntimeError):
    """The file cannot be written (bad option, disk full, closed writer)."""


# A chunk goes to the file in slices of this size, one write() each. On a kernel built
# without preemption (CONFIG_PREEMPT_NONE, this project's VM) a task inside a system call
# keeps its core until the call returns, whatever its priority: copying a 1.6-4 MiB chunk
# into the page cache in one call held a core for milliseconds against the loop's woken
# threads, though the recorder runs in the idle class (docs/benchmarks.md). 256 KiB is
# ~0.1 ms of copying here, and the calls' overhead stays under 1 % of the copy's.
WRITE_SLICE_BYTES = 256 * 1024


@dataclass(frozen=True)
class WriterOptions:
    """Chunking and compression of one file.

    `chunk_duration_s` bounds what a kill -9 can lose: the open chunk is written out once
    its oldest message is that old, whatever its size. `chunk_size_bytes` bounds memory
    and the unit a corrupted byte destroys.
    """

    # Chosen by measurement (`python -m beltgrip.bench.recorder`, its `compressions`; the
    # figures are in docs/benchmarks.md): zstd 1 has the best ratio of those compared
    # (2.5x on noisy 848x480 colour + depth) for no more CPU than the faster modes, whose
    # ratio is 1.4-1.5x (zstd's negative levels and lz4 store the literals as they are,
    # and in a noisy image nearly every byte is a literal). The recorder compresses only
    # within its share of a core (RecorderOptions.cpu_share) and stores the rest: with
    # one session for the whole pipeline, storing and compressing gave the 90 fps loop
    # the same latency (docs/benchmarks.md, "Late evening of 2026-12-24").
    compression: Compression = "zstd"
    compression_level: int = 1
    # zstd's match-finder table, for camera images (0: the level's own). Sensor noise
    # breaks nearly every match, so level 1's search (zstd 1.6: a 16k-entry hash table,
    # 64 KiB, beyond the L1 cache; matches from 7 bytes) spends its time probing for
    # matches that are not there. A 1k-entry table (4 KiB, in L1) still finds the long
    # runs that exist (flat background, the same row in the next frame) and leaves the
    # rest to the literals' Huffman coding, which is where a noisy image's ratio comes
    # from. Measured (docs/benchmarks.md): the bench's noisy colour + depth compressed
    # 1.5x faster at 2.42x instead of 2.49x, rendered frames with sensor noise 2.2x
    # faster at the same 1.89x. Writers that are not live (export, the reference
    # recordings) pass 0 and a higher level: there the ratio is worth the CPU.
    zstd_hash_log: int = 10
    compression_threads: int = 0
    chunk_size_bytes: int = 4 * 1024 * 1024
    chunk_duration_s: float = 0.5
    fsync: bool = False

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise WriterError(
                f"compression must be one of {', '.join(COMPRESSIONS)}, got {self.compression!r}"
            )
        if self.chunk_size_bytes <= 0:
            raise WriterError(f"chunk_size_bytes must be > 0, got {self.chunk_size_bytes}")
        if not self.chunk_duration_s > 0:
            raise WriterError(f"chunk_duration_s must be > 0, got {self.chunk_duration_s}")
        if self.zstd_hash_log and not 6 <= self.zstd_hash_log <= 30:
            raise WriterError(f"zstd_hash_log must be 0 or 6..30, got {self.zstd_hash_log}")


def _compressor(opts: WriterOptions) -> tuple[str, Callable[[bytes], bytes]]:
    if opts.compression == "zstd":
        import zstandard

        search = {"hash_log": opts.zstd_hash_log} if opts.zstd_hash_log else {}
        params = zstandard.ZstdCompressionParameters.from_level(
            opts.compression_level, threads=opts.compression_threads, **search
        )
        return "zstd", zstandard.ZstdCompressor(compression_params=params).compress
    if opts.compression == "lz4":
        import lz4.frame

        level = max(0, opts.compression_level)
        return "lz4", lambda data: lz4.frame.compress(data, compression_level=level)
    return "", lambda data: data


class McapWriter:
    """One chunked, indexed MCAP file written from encoded message bytes.

    Not thread-safe: one thread (the recorder's writer thread) calls it.

    `on_chunk_written(counts)` is called once a chunk's bytes have reached the file (and
    the disk, with `fsync`), with `{channel id: (messages, bytes)}` of that chunk: what
    a reader gets back even if a later write fails. A message handed to `add_message` is
    not on disk before then (it sits in the open chunk), so this, not `add_message`, is
    where the recorder counts it written.
    """

    def __init__(
        self,
        path: str | Path,
        options: WriterOptions | None = None,
        on_chunk_written: Callable[[dict[int, tuple[int, int]]], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self.options = options or WriterOptions()
        self._on_chunk_written = on_chunk_written
        self._comp_name, self._compress = _compressor(self.options)
        # Why the next chunk is stored as it is, "" to compress it: set by the recorder
        # (Recorder._choose_storage) while it is behind, at the disk's speed instead of
        # the compressor's, or while its CPU share is spent. Counted per reason.
        self.store_reason = ""
        self.stored_chunks: collections.Counter[str] = collections.Counter()
        try:
            self._f: BinaryIO = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise WriterError(f"{self.path}: cannot create: {exc}") from None
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: collections.Counter[int] = collections.Counter()
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._closed = False
        # the open chunk
        self._parts: list[bytes] = []
        self._chunk_bytes = 0
        self._chunk_index: dict[int, list[tuple[int, int]]] = {}
        self._chunk_counts: dict[int, tuple[int, int]] = {}  # channel -> (messages, bytes)
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_opened_at = 0.0
        self._f.write(MAGIC)
        self._write_record(McapHeader(profile="", library=f"beltgrip/{project_version()}"))
        self._f.flush()

    # -- records outside chunks -------------------------------------------------------------
    def _write_record(self, record: object) -> int:
        """Serialise an `mcap.records` record straight to the file; returns its offset."""
        b = RecordBuilder()
        record.write(b)  # type: ignore[attr-defined]
        offset = self._f.tell()
        self._f.write(b.end())
        return offset

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        self._check_open()
        sid = len(self._schemas) + 1
        schema = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._schemas[sid] = schema
        self._write_record(schema)
        self._f.flush()
        return sid

    def add_channel(
        self, topic: str, schema_id: int, message_encoding: str, metadata: dict[str, str]
    ) -> int:
        self._check_open()
        if schema_id and schema_id not in self._schemas:
            raise WriterError(f"channel {topic!r}: unknown schema id {schema_id}")
        cid = len(self._channels) + 1
        channel = Channel(
            id=cid,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        self._channels[cid] = channel
        self._write_record(channel)
        self._f.flush()
        return cid

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record, after the open chunk (so file order stays time order)."""
        self._check_open()
        self.flush_chunk()
        rec = Metadata(name=name, metadata=dict(data))
        b = RecordBuilder()
        rec.write(b)
        raw = b.end()
        offset = self._f.tell()
        self._f.write(raw)
        self._f.flush()
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(raw), name=name))

    # -- messages ---------------------------------------------------------------------------
    def add_message(
        self, channel_id: int, log_time: int, publish_time: int, sequence: int, data: bytes
    ) -> None:
        self._check_open()
        if channel_id not in self._channels:
            raise WriterError(f"unknown channel id {channel_id}")
        if not self._parts:
            self._chunk_start = self._chunk_end = log_time
            self._chunk_opened_at = time.monotonic()
        self._chunk_index.setdefault(channel_id, []).append((log_time, self._chunk_bytes))
        n, nbytes = self._chunk_counts.get(channel_id, (0, 0))
        self._chunk_counts[channel_id] = (n + 1, nbytes + len(data))
        head = _MSG_HEAD.pack(
            Opcode.MESSAGE,
            22 + len(data),
            channel_id,
            sequence & 0xFFFFFFFF,
            log_time,
            publish_time,
        )
        self._parts.append(head)
        self._parts.append(data)
        self._chunk_bytes += len(head) + len(data)
        self._chunk_start = min(self._chunk_start, log_time)
        self._chunk_end = max(self._chunk_end, log_time)
        if self._message_count == 0:
            self._start_time = log_time
        self._start_time = min(self._start_time, log_time)
        self._end_time = max(self._end_time, log_time)
        self._message_count += 1
        self._channel_counts[channel_id] += 1
        if self._chunk_bytes >= self.options.chunk_size_bytes:
            self.flush_chunk()

    def poll(self) -> None:
        """Write the open chunk out if it is older than `chunk_duration_s` (call often)."""
        if self._parts and (
            time.monotonic() - self._chunk_opened_at >= self.options.chunk_duration_s
        ):
            self.flush_chunk()

    def flush_chunk(self) -> None:
        """Compress and write the open chunk and its message indexes, then flush to the OS
        (which survives a kill -9; `fsync` also survives a power cut).

        The chunk is flushed (and fsynced) before its message indexes are written, and
        reported to `on_chunk_written` then: a complete chunk is readable without its
        indexes (`beltgrip recover` rebuilds them), so a write failing after it does not
        make its messages lost."""
        if not self._parts:
            return
        records = b"".join(self._parts)
        self._parts.clear()
        counts, self._chunk_counts = self._chunk_counts, {}
        crc = zlib.crc32(records)
        if self.store_reason and self._comp_name:
            comp_name, compressed = "", records
            self.stored_chunks[self.store_reason] += 1
        else:
            comp_name, compressed = self._comp_name, self._compress(records)
        comp = comp_name.encode()
        body_len = 8 + 8 + 8 + 4 + 4 + len(comp) + 8 + len(compressed)
        offset = self._f.tell()
        self._f.write(
            _CHUNK_HEAD.pack(
                Opcode.CHUNK, body_len, self._chunk_start, self._chunk_end, len(records), crc
            )
            + struct.pack("<I", len(comp))
            + comp
            + struct.pack("<Q", len(compressed))
        )
        view = memoryview(compressed)
        for i in range(0, len(view), WRITE_SLICE_BYTES):
            self._f.write(view[i : i + WRITE_SLICE_BYTES])
        self._f.flush()
        if self.options.fsync:
            os.fsync(self._f.fileno())
        if self._on_chunk_written is not None:
            self._on_chunk_written(counts)
        chunk_length = self._f.tell() - offset
        index_start = self._f.tell()
        offsets: dict[int, int] = {}
        b = bytearray()
        for cid, entries in self._chunk_index.items():
            offsets[cid] = index_start + len(b)
            n = 16 * len(entries)
            b += struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + n, cid, n)
            for t, o in entries:
                b += struct.pack("<QQ", t, o)
        self._f.write(b)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=self._chunk_start,
                message_end_time=self._chunk_end,
                chunk_start_offset=offset,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=len(b),
                compression=comp_name,
                compressed_size=len(compressed),
                uncompressed_size=len(records),
            )
        )
        self._chunk_index = {}
        self._chunk_bytes = 0
        self._f.flush()

    @property
    def bytes_written(self) -> int:
        """Bytes in the file so far plus the open chunk (uncompressed): the split criterion."""
        return self._f.tell() + self._chunk_bytes

    @property
    def message_count(self) -> int:
        return self._message_count

    @property
    def first_log_time(self) -> int:
        return self._start_time

    def _check_open(self) -> None:
        if self._closed:
            raise WriterError(f"{self.path}: writer is closed")

    # -- end of file ------------------------------------------------------------------------
    def close(self) -> None:
        """Write the last chunk, the summary (schemas, channels, statistics, chunk and
        metadata indexes, summary offsets) and the footer."""
        if self._closed:
            return
        self.flush_chunk()
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self._f.tell()
        sb = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[object]) -> None:
            if not records:
                return
            start = sb.count
            for r in records:
                r.write(sb)  # type: ignore[attr-defined]
            groups.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + start,
                    group_length=sb.count - start,
                )
            )

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(
            Opcode.STATISTICS,
            [
                Statistics(
                    message_count=self._message_count,
                    schema_count=len(self._schemas),
                    channel_count=len(self._channels),
                    attachment_count=0,
                    metadata_count=len(self._metadata_indexes),
                    chunk_count=len(self._chunk_indexes),
                    message_start_time=self._start_time,
                    message_end_time=self._end_time,
                    channel_message_counts=dict(self._channel_counts),
                )
            ],
        )
        group(Opcode.CHUNK_INDEX, list(self._chunk_indexes))
        group(Opcode.METADATA_INDEX, list(self._metadata_indexes))
        summary_offset_start = summary_start + sb.count
        for g in groups:
            g.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc
        )
        self._f.write(summary)
        self._write_record(
            Footer(
                summary_start=summary_start,
                summary_offset_start=summary_offset_start,
                summary_crc=crc,
            )
        )
        self._f.write(MAGIC)
        self._f.flush()
        if self.options.fsync:
            os.fsync(self._f.fileno())
        self._f.close()
        self._closed = True

    def abort(self) -> None:
        """Close the file handle without a summary (tests of crashed files use it)."""
        with contextlib.suppress(Exception):
            self._f.close()
        self._closed = True


# --------------------------------------------------------------------------------------------
# Recorder
# --------------------------------------------------------------------------------------------
