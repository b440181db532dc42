"""Bus -> MCAP: the threaded `Recorder` (raw bytes in, losses counted) over McapWriter.

`Recorder` sits between the bus and the writer: it accepts `(key, bytes, receive_ns)`
from the subscriber thread, queues them (bounded in bytes; when full it *drops* the
sample and counts it as `queue_full`, a loss at the recorder: the caller, Zenoh's
receive thread, never waits, so a writer that falls behind (lz4 or zstd on a busy
machine, a slow disk) costs the recording its own samples and never the camera or the
control loop; under BLOCK it had held the camera back, 1.2 s frame to command in the
hardware-in-the-loop run), and a writer thread decodes only each message's header (seq,
stamp) and writes it. Per topic it counts received, written (in a chunk that reached
the file), dropped, and the seq accounting of beltgrip/recording/accounting.py (gaps
lost on the bus with the time they span, apart from a node's intended skips and from
reset or forged seqs), so nothing is lost silently and nothing intended reads as a
loss; the counts are readable live (`stats()`) and stored in the file's metadata on
close.

File contents (what `beltgrip info` and independent readers see):
- one channel per concrete key (e.g. `hand0/camera/color`), message encoding `msgpack`,
  schema encoding `jsonschema` from schemas/codec.json_schema, schema name
  `Message.schema_name()` (`beltgrip.Image.v1`); keys that are not in the topic table are
  recorded too, on a channel with no schema;
- log time = receive time (wall clock, ns), publish time = the message header's stamp_ns,
  sequence = header.seq (mod 2**32, the field's width);
- metadata `beltgrip` (written first, so a crashed file still has it): pipeline file path
  and text, hand configuration text, project version, git revision, namespace, start wall
  time, options; metadata `beltgrip.stop` (written on close): stop wall time and the
  per-topic counts as JSON. A file without `beltgrip.stop` did not close cleanly.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import msgspec

from beltgrip.recording.accounting import SeqCount, saturating_add, seq_is_copied
from beltgrip.recording.cpu_share import CpuShare, check_share
from beltgrip.recording.mcap_writer import (
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    McapWriter,
    WriterError,
    WriterOptions,
)
from beltgrip.recording.provenance import META_START, META_STOP, provenance, wall_time_iso
from beltgrip.schemas import topics
from beltgrip.schemas.codec import json_schema
from beltgrip.schemas.messages import Header


class _Headed(msgspec.Struct):
    """Just the header of any bus message: msgspec skips the other fields (an image's
    `data` is one length-prefixed blob, skipped without being read)."""

    header: Header


_header_decoder = msgspec.msgpack.Decoder(_Headed)


# CHOICE: issue 20's budget for the recorder on two cores, where the loop's nodes need
# the rest (RecorderOptions.cpu_share).
DEFAULT_CPU_SHARE = 0.30

# Why a chunk was stored uncompressed (RecordingSummary.stored_chunks)
STORED_BEHIND = "behind"
STORED_OVER_SHARE = "over cpu share"


def read_header(data: bytes | memoryview) -> Header:
    """The header of any encoded bus message without decoding the rest; raises
    msgspec.DecodeError / ValidationError / ValueError on bytes that are not one."""
    return _header_decoder.decode(data).header


@dataclass
class TopicStats(SeqCount):
    """Counts for one channel (concrete key): the seq accounting (`SeqCount`: gaps, their
    span, skips, jumps) plus what the recorder itself did.

    `written` counts messages in chunks that reached the file (flushed to the OS, fsynced
    with `fsync`), not those still in the open chunk: after a disk-full error, `written`
    is what a reader or `beltgrip recover` gets back. While recording, `received -
    written` includes messages queued or in the open chunk, which are not lost: `lost`
    counts only what will never be written (dropped when the queue was full or after an
    error, and seq gaps upstream). Once the recorder has closed, any message still
    unwritten (a write error) is lost too: see `lost_at_close`. Skipped seqs (a node's
    intended skipping, `SeqCount`) are never losses."""

    topic: str = ""
    received: int = 0
    written: int = 0
    dropped: int = 0  # never written: the queue was full, or after an error
    queue_full: int = 0  # of `dropped`: the queue was full (the writer fell behind)
    undecodable: int = 0
    bytes: int = 0

    @property
    def lost(self) -> int:
        return saturating_add(self.dropped, self.seq_gaps)

    @property
    def pending(self) -> int:
        """Received, not dropped, not yet on disk (queued, in the open chunk, or unwritten
        after an error)."""
        return self.received - self.written - self.dropped

    @property
    def lost_at_close(self) -> int:
        return saturating_add(self.lost, self.pending)


@dataclass(frozen=True)
class RecorderOptions:
    """What the recorder writes and how it splits files.

    `queue_bytes` is the most received-but-unwritten data held in memory (256 MiB is about
    1.4 s of 848x480 colour + depth at 90 fps); when it is full, `on_full="drop"` drops
    the sample and counts it (`queue_full`, a loss at the recorder). `"block"` makes the
    caller wait instead: only for a producer that may wait (a bench feeding it from a
    thread), never for a bus subscriber, whose wait would stall the session's receive
    thread and, through the routers, the publishers (schemas/topics.py); the recorder
    node always drops.
    """

    writer: WriterOptions = field(default_factory=WriterOptions)
    split_bytes: int | None = None
    split_duration_s: float | None = None
    queue_bytes: int = 256 * 1024 * 1024
    on_full: Literal["block", "drop"] = "drop"
    # Behind by more than this (received, not yet written): chunks are stored
    # uncompressed until the queue is below it again, so a writer that cannot compress as
    # fast as the camera sends (a busy machine, the recorder at the lowest CPU priority)
    # catches up at the disk's speed, about 25x the compressor's on two cores, instead of
    # filling its memory queue and dropping. The file grows; nothing is lost.
    spill_bytes: int = 32 * 1024 * 1024
    # The most of one core the recorder's process may spend (recording/cpu_share.py):
    # over it, chunks are stored as they are until it is back within it. None compresses
    # every chunk whatever it costs.
    cpu_share: float | None = DEFAULT_CPU_SHARE

    def __post_init__(self) -> None:
        if self.spill_bytes <= 0:
            raise WriterError(f"spill_bytes must be > 0, got {self.spill_bytes}")
        if self.cpu_share is not None:
            try:
                check_share(self.cpu_share)
            except ValueError as exc:
                raise WriterError(str(exc)) from None
        if self.split_bytes is not None and self.split_bytes <= 0:
            raise WriterError(f"split_bytes must be > 0, got {self.split_bytes}")
        if self.split_duration_s is not None and not self.split_duration_s > 0:
            raise WriterError(f"split_duration_s must be > 0, got {self.split_duration_s}")
        if self.on_full not in ("block", "drop"):
            raise WriterError(f"on_full must be 'block' or 'drop', got {self.on_full!r}")


def split_path(path: Path, index: int) -> Path:
    """File `index` of a split recording: `run.mcap` -> `run_000.mcap`, `run_001.mcap`..."""
    return path.with_name(f"{path.stem}_{index:03d}{path.suffix or '.mcap'}")


@dataclass
class RecordingSummary:
    files: list[Path]
    stats: dict[str, TopicStats]
    error: str = ""
    max_queue_bytes: int = 0
    blocked: int = 0
    # chunks stored as they were, per reason: STORED_BEHIND (to catch up, spill_bytes),
    # STORED_OVER_SHARE (the CPU share was spent, cpu_share)
    stored_chunks: dict[str, int] = field(default_factory=dict)

    @property
    def uncompressed_chunks(self) -> int:
        return sum(self.stored_chunks.values())

    def lines(self) -> list[str]:
        """The table printed when the recorder stops.

        Losses (dropped, unwritten, seq gaps with the time they span) are apart from what
        is not a loss: seqs a node skipped on purpose (`skipped`) and jumps of a reset or
        forged seq (`jumps`), so a healthy run says "no losses"."""
        out = [
            f"{'topic':<34} {'received':>9} {'written':>9} {'dropped':>8} {'seq gaps':>9} "
            f"{'over s':>8} {'skipped':>8} {'jumps':>6}"
        ]
        for key in sorted(self.stats):
            s = self.stats[key]
            out.append(
                f"{key:<34} {s.received:>9} {s.written:>9} {s.dropped:>8} {s.seq_gaps:>9} "
                f"{s.seq_gap_s:>8.3f} {s.seq_skipped:>8} {s.seq_jumps:>6}"
            )
        st = self.stats.values()
        lost = sum(s.lost_at_close for s in st)
        gaps, gap_s = sum(s.seq_gaps for s in st), sum(s.seq_gap_s for s in st)
        unwritten = sum(s.dropped + s.pending for s in st)
        out.append(f"files: {', '.join(str(f) for f in self.files)}")
        if lost == 0:
            out.append("no losses")
        else:
            out.append(
                f"LOST {lost} messages: {gaps} missing on the bus over {gap_s:.3f} s, "
                f"{unwritten} received but not written (see table)"
            )
        skipped = sum(s.seq_skipped for s in st)
        if skipped:
            out.append(
                f"{skipped} seqs skipped by the nodes that derive them (keep-latest, "
                "overlay_every): intended, not losses"
            )
        jumps = sum(s.seq_jumps for s in st)
        if jumps:
            out.append(f"{jumps} seq jumps (a source reset or a forged seq): not counted as losses")
        full = sum(s.queue_full for s in st)
        if full:
            out.append(
                f"{full} messages dropped at the recorder, its queue full (the writer fell "
                "behind): lost here, not on the bus, and no publisher was held back"
            )
        if self.blocked:
            out.append(f"queue full {self.blocked} times: the producer was held back")
        if self.stored_chunks.get(STORED_BEHIND):
            out.append(
                f"{self.stored_chunks[STORED_BEHIND]} chunks stored uncompressed to catch "
                "up (the writer fell behind the compressor): a larger file, nothing lost"
            )
        if self.stored_chunks.get(STORED_OVER_SHARE):
            out.append(
                f"{self.stored_chunks[STORED_OVER_SHARE]} chunks stored uncompressed to "
                "stay within the recorder's CPU share: `beltgrip compress` makes the file "
                "smaller afterwards"
            )
        if self.error:
            out.append(f"ERROR: {self.error}")
        return out


class Recorder:
    """Bus -> MCAP with a writer thread; `receive` is safe to call from any thread."""

    def __init__(
        self,
        path: str | Path,
        namespace: str = topics.DEFAULT_NAMESPACE,
        options: RecorderOptions | None = None,
        info: dict[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.namespace = namespace
        self.options = options or RecorderOptions()
        self._info = dict(info or provenance(namespace=namespace))
        self._start_ns = time.time_ns()
        self._cv = threading.Condition()
        self._queue: collections.deque[tuple[str, bytes, int]] = collections.deque()
        self._queued_bytes = 0
        self.max_queue_bytes = 0
        self.blocked = 0
        # of closed files (McapWriter counts the open one's)
        self.stored_chunks: collections.Counter[str] = collections.Counter()
        share = self.options.cpu_share
        self._cpu_share = CpuShare(share) if share is not None else None
        self._closing = False
        self.error = ""
        self._stats: dict[str, TopicStats] = {}
        self._files: list[Path] = []
        self._file_index = 0
        self._writer: McapWriter | None = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._channel_keys: dict[int, str] = {}
        self._file_counts: dict[str, int] = {}
        self._open_file()  # fail here, in the caller's thread, if the path is unusable
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    # -- producer side ----------------------------------------------------------------------
    def receive(self, key: str, data: bytes, log_time_ns: int | None = None) -> None:
        """Take one sample. Drops and counts it (or, `on_full="block"`, waits) when the
        queue is full."""
        t = time.time_ns() if log_time_ns is None else log_time_ns
        # the header is decoded here, before any drop, so seq gaps measure what was lost
        # *upstream* (on the bus) and never double-count the recorder's own drops
        try:
            head: Header | None = read_header(data)
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError):
            head = None
        with self._cv:
            st = self._stat(key)
            st.received += 1
            if head is None:
                st.undecodable += 1
            else:
                st.count_seq(head.seq, head.stamp_ns, seq_is_copied(st.topic))
            if self._closing or self.error:
                st.dropped += 1
                return
            if self._queued_bytes + len(data) > self.options.queue_bytes and self._queue:
                if self.options.on_full == "drop":
                    st.dropped += 1
                    st.queue_full += 1
                    return
                self.blocked += 1
                while (
                    self._queued_bytes + len(data) > self.options.queue_bytes
                    and self._queue
                    and not self.error
                ):
                    self._cv.wait(0.05)
            self._queue.append((key, data, t))
            self._queued_bytes += len(data)
            self.max_queue_bytes = max(self.max_queue_bytes, self._queued_bytes)
            self._cv.notify_all()

    def _stat(self, key: str) -> TopicStats:
        st = self._stats.get(key)
        if st is None:
            t = topics.topic_of_key(key, self.namespace)
            st = self._stats[key] = TopicStats(topic=t.name if t else "")
        return st

    def stats(self) -> dict[str, TopicStats]:
        """A snapshot of the per-topic counts (live: for heartbeats and progress lines)."""
        with self._cv:
            return {k: TopicStats(**asdict(v)) for k, v in self._stats.items()}

    @property
    def files(self) -> list[Path]:
        return list(self._files)

    # -- writer thread ----------------------------------------------------------------------
    def _open_file(self) -> None:
        split = self.options.split_bytes or self.options.split_duration_s
        path = split_path(self.path, self._file_index) if split else self.path
        self._writer = McapWriter(path, self.options.writer, self._chunk_written)
        self._files.append(path)
        self._schema_ids = {}
        self._channel_ids = {}
        self._channel_keys = {}
        self._file_counts = {}
        meta = dict(self._info)
        meta.update(
            start_wall_time=wall_time_iso(self._start_ns),
            start_wall_time_ns=str(self._start_ns),
            file_index=str(self._file_index),
            file_start_wall_time_ns=str(time.time_ns()),
            options=json.dumps(asdict(self.options)),
        )
        self._writer.add_metadata(META_START, meta)

    def _close_file(self, next_file: Path | None) -> None:
        w = self._writer
        if w is None:
            return
        w.flush_chunk()  # first: the counts below then include the last chunk as written
        now = time.time_ns()
        meta = {
            "stop_wall_time": wall_time_iso(now),
            "stop_wall_time_ns": str(now),
            "counts": json.dumps({k: asdict(v) for k, v in sorted(self.stats().items())}),
            "file_messages": json.dumps(dict(sorted(self._file_counts.items()))),
            "next_file": str(next_file or ""),
            "error": self.error,
        }
        w.add_metadata(META_STOP, meta)
        w.close()
        self.stored_chunks.update(w.stored_chunks)
        self._writer = None

    def _channel(self, key: str) -> int:
        cid = self._channel_ids.get(key)
        if cid is not None:
            return cid
        assert self._writer is not None
        t = topics.topic_of_key(key, self.namespace)
        schema_id = 0
        meta = {"beltgrip.namespace": self.namespace, "beltgrip.topic": t.name if t else ""}
        if t is not None:
            name = t.type.schema_name()
            schema_id = self._schema_ids.get(name, 0)
            if not schema_id:
                data = json.dumps(json_schema(t.type), sort_keys=True).encode()
                schema_id = self._writer.add_schema(name, SCHEMA_ENCODING, data)
                self._schema_ids[name] = schema_id
            meta["beltgrip.type"] = name
        cid = self._writer.add_channel(key, schema_id, MESSAGE_ENCODING, meta)
        self._channel_ids[key] = cid
        self._channel_keys[cid] = key
        return cid

    def _chunk_written(self, counts: dict[int, tuple[int, int]]) -> None:
        """McapWriter's report of a chunk on disk: only now are its messages `written`."""
        with self._cv:
            for cid, (n, nbytes) in counts.items():
                key = self._channel_keys[cid]
                st = self._stats[key]
                st.written += n
                st.bytes += nbytes
                self._file_counts[key] = self._file_counts.get(key, 0) + n

    def _write_one(self, key: str, data: bytes, log_time: int) -> None:
        seq, stamp = 0, log_time
        try:
            h = read_header(data)
            seq, stamp = h.seq, max(0, h.stamp_ns)
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError):
            pass  # counted as undecodable on receipt; written as received
        assert self._writer is not None
        self._writer.add_message(self._channel(key), log_time, stamp, seq, data)

    def _maybe_split(self) -> None:
        w = self._writer
        assert w is not None
        o = self.options
        due = (o.split_bytes is not None and w.bytes_written >= o.split_bytes) or (
            o.split_duration_s is not None
            and w.message_count > 0
            and time.time_ns() - w.first_log_time >= o.split_duration_s * 1e9
        )
        if due:
            self._file_index += 1
            nxt = split_path(self.path, self._file_index)
            self._close_file(nxt)
            self._open_file()

    def _choose_storage(self) -> None:
        """Store chunks uncompressed while more than `spill_bytes` wait, or while the
        process is over its CPU share (RecorderOptions)."""
        with self._cv:
            behind = self._queued_bytes > self.options.spill_bytes
        if self._writer is not None:
            over = self._cpu_share is not None and not self._cpu_share.allows()
            self._writer.store_reason = (
                STORED_BEHIND if behind else STORED_OVER_SHARE if over else ""
            )

    def _run(self) -> None:
        period = min(0.1, self.options.writer.chunk_duration_s / 4)
        while True:
            with self._cv:
                if not self._queue and not self._closing:
                    self._cv.wait(period)
                batch = list(self._queue)
                self._queue.clear()
                closing = self._closing
            handed = 0  # messages of the batch given to the writer
            try:
                self._choose_storage()
                for i, (key, data, t) in enumerate(batch):
                    self._write_one(key, data, t)
                    handed = i + 1
                    with self._cv:
                        self._queued_bytes -= len(data)
                        self._cv.notify_all()
                    if i % 8 == 7:
                        self._maybe_split()
                        self._choose_storage()
                assert self._writer is not None
                self._writer.poll()
                self._maybe_split()
                self._choose_storage()
            except Exception as exc:  # disk full, I/O error: stop writing, count the rest
                with self._cv:
                    self.error = f"{type(exc).__name__}: {exc}"
                    # never given to the writer: dropped. Given to it but not in a chunk
                    # that reached the file (the one that failed): neither written nor
                    # dropped, so `pending`, and lost at close.
                    for key, _data, _t in [*batch[handed:], *self._queue]:
                        self._stats[key].dropped += 1
                    self._queue.clear()
                    self._queued_bytes = 0
                    self._cv.notify_all()
                return
            if closing and not batch:
                return

    def close(self) -> RecordingSummary:
        """Drain the queue, write the stop metadata and the summary; returns the counts."""
        with self._cv:
            self._closing = True
            self._cv.notify_all()
        self._thread.join()
        try:
            self._close_file(None)
        except Exception as exc:
            self.error = self.error or f"{type(exc).__name__}: {exc}"
            if self._writer is not None:
                self._writer.abort()
        return RecordingSummary(
            files=list(self._files),
            stats=self.stats(),
            error=self.error,
            max_queue_bytes=self.max_queue_bytes,
            blocked=self.blocked,
            stored_chunks=dict(self.stored_chunks),
        )
