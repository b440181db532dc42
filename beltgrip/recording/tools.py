"""The offline tools on recordings: info, recover, compress, export (Foxglove, mp4).

All take paths and return plain data (dicts, reports) so the CLI verbs and tests share
them; errors are `RecordingError` naming the file and the cause.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import statistics
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec

from beltgrip.hand import HandConfig, load_hand
from beltgrip.percentile import nearest_rank
from beltgrip.progress import Progress
from beltgrip.recording.accounting import SeqCount, saturating_add, seq_is_copied
from beltgrip.recording.mcap_writer import McapWriter, WriterOptions
from beltgrip.recording.provenance import META_START, META_STOP, wall_time_iso
from beltgrip.recording.reader import (
    ChannelInfo,
    McapFile,
    RecordedMessage,
    RecordingError,
    TopicFilter,
    open_recording,
)
from beltgrip.schemas import topics
from beltgrip.schemas.codec import MessageError, decode
from beltgrip.schemas.messages import (
    ALL_MESSAGES,
    HandState,
    Image,
    Message,
    NodeStatus,
    ObjectObservation,
)
from beltgrip.sim.realtime import WorldTiming, timings_dict

if TYPE_CHECKING:
    from beltgrip.live.view import LiveView, ViewMessage

MESSAGE_TYPES: dict[str, type[Message]] = {c.schema_name(): c for c in ALL_MESSAGES}


def message_type(ch: ChannelInfo) -> type[Message] | None:
    """The project type of a channel, from its schema name (`beltgrip.Image.v1`)."""
    return MESSAGE_TYPES.get(ch.schema_name)


def decode_recorded(m: RecordedMessage) -> Message:
    """Decode a recorded message with its channel's type; MessageError if it is not one."""
    cls = message_type(m.channel)
    if cls is None:
        raise MessageError(m.channel.topic, f"no known type for schema {m.channel.schema_name!r}")
    return decode(cls, m.data, where=m.channel.topic)


# --------------------------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class ChannelSummary(SeqCount):
    """One channel as measured from the file's own messages (sequence, publish time)."""

    key: str
    topic: str
    type: str
    count: int = 0
    bytes: int = 0
    first_ns: int = 0
    last_ns: int = 0

    @property
    def rate_hz(self) -> float:
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass(frozen=True)
class ChannelLosses:
    """What one key lost, and what it skipped on purpose (beltgrip/recording/accounting.py
    says which gap is which)."""

    lost: int = 0  # seq gaps: published, never received
    lost_s: float = 0.0  # the stamp time those gaps span
    unwritten: int = 0  # received by the recorder, not in the file (dropped, disk full)
    skipped: int = 0  # seqs a deriving node did not answer: intended, not a loss
    jumps: int = 0  # a reset or forged seq: not a loss

    @property
    def total(self) -> int:
        return saturating_add(self.lost, self.unwritten)


def channel_losses(c: ChannelSummary | None, rc: dict[str, Any] | None) -> ChannelLosses:
    """The losses of one key: from the recorder's own counts (`rc`, `beltgrip.stop`)
    when the file has them, which see what never reached the file; else (a crashed
    recorder) from the seqs of the messages in the file (`c`).

    Recordings made before skips were told apart from losses counted every gap as
    `seq_gaps`; their gaps on a copied-seq topic are read as skips here, the same rule."""
    if rc:
        copied = seq_is_copied(str(rc.get("topic", "")))
        gaps = int(rc.get("seq_gaps", 0))
        skipped = int(rc.get("seq_skipped", 0)) + (gaps if copied else 0)
        gaps = 0 if copied else gaps
        if "seq_gap_ns" in rc:
            gap_ns = int(rc["seq_gap_ns"])
        else:  # an older recording: the span as measured in the file
            gap_ns = c.seq_gap_ns if c is not None and gaps else 0
        return ChannelLosses(
            lost=gaps,
            lost_s=gap_ns / 1e9,
            unwritten=max(0, int(rc.get("received", 0)) - int(rc.get("written", 0))),
            skipped=skipped,
            jumps=int(rc.get("seq_jumps", 0)),
        )
    if c is None:
        return ChannelLosses()
    return ChannelLosses(
        lost=c.seq_gaps, lost_s=c.seq_gap_s, skipped=c.seq_skipped, jumps=c.seq_jumps
    )


@dataclass
class InfoReport:
    path: str
    size: int
    channels: dict[str, ChannelSummary] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    complete: bool = False
    clean_stop: bool = False
    problems: list[str] = field(default_factory=list)
    chunks_ok: int = 0
    chunks_stored: int = 0
    chunks_bad: int = 0
    bytes_unreadable: int = 0
    recorder_counts: dict[str, dict[str, Any]] = field(default_factory=dict)
    start_meta: dict[str, str] = field(default_factory=dict)
    stop_meta: dict[str, str] = field(default_factory=dict)
    # node -> {topic: n}: the last `superseded:<topic>` counters in each node's recorded
    # NodeStatus (what keep-latest skipped on purpose, as the node itself counted it)
    superseded: dict[str, dict[str, int]] = field(default_factory=dict)
    # ms, one per command the hand states report: exposure to the motors first given it
    # (HandState.command_applied_ns - command_stamp_ns): the delays a controller with
    # actuation_delay_s = "measured" plans for (the median of its last few)
    delays_ms: list[float] = field(default_factory=list)
    # node -> its timing, from the newest recorded NodeStatus (_Worlds) of each simulator
    # that ran on the wall clock (beltgrip.sim.realtime): whether the latencies include
    # its lateness
    worlds: dict[str, WorldTiming] = field(default_factory=dict)

    def delay_ms(self) -> dict[str, float] | None:
        """The loop's delay over the recording (n, p50, p95), or None without any."""
        if not self.delays_ms:
            return None
        d = self.delays_ms
        return {
            "n": len(d),
            "p50": nearest_rank(d, 0.5, 3),  # a delay that was measured, as the p95
            "p95": nearest_rank(d, 0.95, 3),
        }

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.end_ns else 0.0

    def channel_losses(self) -> dict[str, ChannelLosses]:
        """Per key (every channel and every key the recorder counted): see channel_losses."""
        keys = set(self.channels) | set(self.recorder_counts)
        return {
            k: channel_losses(self.channels.get(k), self.recorder_counts.get(k))
            for k in sorted(keys)
        }

    @property
    def losses(self) -> int:
        """Messages lost: seq gaps on the bus plus what the recorder received and did not
        write. Skipped seqs and seq jumps are not losses (accounting.py)."""
        return sum(c.total for c in self.channel_losses().values())

    @property
    def damaged(self) -> bool:
        return bool(not self.complete or self.chunks_bad or self.problems)

    def to_dict(self) -> dict[str, Any]:
        per_key = self.channel_losses()
        return {
            "path": self.path,
            "size_bytes": self.size,
            "duration_s": self.duration_s,
            "start": wall_time_iso(self.start_ns) if self.start_ns else "",
            "complete": self.complete,
            "clean_stop": self.clean_stop,
            "damaged": self.damaged,
            "losses": self.losses,
            "lost_s": sum(c.lost_s for c in per_key.values()),
            "skipped": sum(c.skipped for c in per_key.values()),
            "seq_jumps": sum(c.jumps for c in per_key.values()),
            "superseded": self.superseded,
            "chunks_ok": self.chunks_ok,
            "chunks_stored": self.chunks_stored,
            "chunks_bad": self.chunks_bad,
            "bytes_unreadable": self.bytes_unreadable,
            "problems": self.problems,
            "channels": {
                k: {
                    "topic": c.topic,
                    "type": c.type,
                    "count": c.count,
                    "bytes": c.bytes,
                    "rate_hz": round(c.rate_hz, 3),
                    "seq_gaps": c.seq_gaps,
                    "seq_gap_s": c.seq_gap_s,
                    "seq_skipped": c.seq_skipped,
                    "seq_jumps": c.seq_jumps,
                    "seq_backwards": c.seq_backwards,
                }
                for k, c in sorted(self.channels.items())
            },
            "losses_by_key": {
                k: {
                    "lost": c.lost,
                    "lost_s": c.lost_s,
                    "unwritten": c.unwritten,
                    "skipped": c.skipped,
                    "seq_jumps": c.jumps,
                }
                for k, c in per_key.items()
            },
            "recorder_counts": self.recorder_counts,
            "actuation_delay_ms": self.delay_ms(),
            "simulated_world": timings_dict(self.worlds),
            "git_revision": self.start_meta.get("git_revision", ""),
            "project_version": self.start_meta.get("project_version", ""),
        }

    def text(self) -> str:
        lines = [
            f"file:      {self.path} ({self.size / 1e6:.2f} MB)",
            f"duration:  {self.duration_s:.3f} s"
            + (f" from {wall_time_iso(self.start_ns)}" if self.start_ns else ""),
            f"state:     {'complete' if self.complete else 'INCOMPLETE (no footer)'}, "
            f"{'closed cleanly' if self.clean_stop else 'recorder did NOT close cleanly'}",
        ]
        if self.start_meta:
            lines.append(
                f"recorded:  beltgrip {self.start_meta.get('project_version', '?')} "
                f"rev {self.start_meta.get('git_revision', '?')}, "
                f"pipeline {self.start_meta.get('pipeline_file') or '-'}"
            )
        per_key = self.channel_losses()
        lines.append(
            f"{'key':<30} {'type':<28} {'count':>7} {'rate Hz':>8} {'MB':>8} {'lost':>5} "
            f"{'over s':>7} {'unwr':>5} {'skip':>5}"
        )
        for k, c in sorted(self.channels.items()):
            lo = per_key[k]
            lines.append(
                f"{k:<30} {c.type:<28} {c.count:>7} {c.rate_hz:>8.2f} {c.bytes / 1e6:>8.2f} "
                f"{lo.lost:>5} {lo.lost_s:>7.3f} {lo.unwritten:>5} {lo.skipped:>5}"
            )
        for k, rc in sorted(self.recorder_counts.items()):
            if k not in self.channels:
                lines.append(f"{k:<30} {'(no message written)':<28} received {rc.get('received')}")
        lines.append(
            f"chunks:    {self.chunks_ok} readable, {self.chunks_bad} unreadable, "
            f"{self.bytes_unreadable} bytes unreadable"
        )
        if self.chunks_stored:
            tool = "recover" if self.damaged else "compress"  # compress refuses damage
            out = " OUT" if self.damaged else ""
            lines.append(
                f"           {self.chunks_stored} of them stored uncompressed: "
                f"`beltgrip {tool} {shlex.quote(self.path)}{out}` makes the file smaller"
            )
        if self.losses:
            lost = sum(c.lost for c in per_key.values())
            lost_s = sum(c.lost_s for c in per_key.values())
            unwritten = sum(c.unwritten for c in per_key.values())
            lines.append(
                f"losses:    {self.losses} ({lost} lost on the bus over {lost_s:.3f} s, "
                f"{unwritten} received but not written)"
            )
        else:
            lines.append("losses:    0 (none)")
        skipped = sum(c.skipped for c in per_key.values())
        if skipped:
            lines.append(
                f"skipped:   {skipped} seqs not answered by the nodes that derive them "
                "(keep-latest, overlay_every): intended, not losses"
            )
        for node, by_topic in sorted(self.superseded.items()):
            for t, n in sorted(by_topic.items()):
                lines.append(f"superseded: {node} skipped {n} {t} samples for newer ones")
        delay = self.delay_ms()
        if delay:
            lines.append(
                f"loop delay: {delay['p50']:.1f} ms p50, {delay['p95']:.1f} ms p95, exposure to "
                f"the motors over {delay['n']} commands (the hand states' command times)"
            )
        for node, world in sorted(self.worlds.items()):
            lines.append(f"world:     {node}: {world.text()}")
        jumps = sum(c.jumps for c in per_key.values())
        if jumps:
            lines.append(f"seq jumps: {jumps} (a source reset or a forged seq): not losses")
        for p in self.problems:
            lines.append(f"problem:   {p}")
        if self.damaged:
            lines.append(f"hint:      `beltgrip recover {self.path} OUT.mcap` keeps what is read")
        return "\n".join(lines)


SUPERSEDED = "superseded:"


class _Worlds:
    """Each real-time simulator's timing, from its newest recorded status by the status's
    own stamp (not the order received: a heartbeat made just before a node's last status
    can arrive after it). A status the recorder did not get (node.status may drop) leaves
    the one before it, at most a heartbeat older."""

    def __init__(self) -> None:
        self.timing: dict[str, WorldTiming] = {}
        self._stamp: dict[str, int] = {}

    def note(self, st: NodeStatus) -> None:
        world = WorldTiming.of_status(st.counters, st.gauges)
        if world is not None and st.header.stamp_ns >= self._stamp.get(st.node, -1):
            self.timing[st.node], self._stamp[st.node] = world, st.header.stamp_ns


def simulated_worlds(path: str | Path) -> dict[str, WorldTiming]:
    """Each real-time simulator's timing in a recording, from its newest recorded status:
    reads the node.status channels only (what `beltgrip demo --realtime` reports). A
    status that cannot be decoded is passed over, as in `info`."""
    worlds = _Worlds()
    with open_recording(path) as f:
        for m in f.messages(TopicFilter(include=["node.status"])):
            try:
                st = decode_recorded(m)
            except MessageError:
                continue
            if isinstance(st, NodeStatus):
                worlds.note(st)
    return worlds.timing


def info(path: str | Path) -> InfoReport:
    """Scan a whole file: per-channel counts, rates, bytes and seq accounting measured from
    the messages themselves, plus the recorder's own counts, the nodes' own counts of
    superseded samples (from their recorded NodeStatus) and any damage."""
    with McapFile(path) as f:
        chans: dict[str, ChannelSummary] = {}
        superseded: dict[str, dict[str, int]] = {}
        delays: dict[int, int] = {}  # command stamp -> ns until the motors were given it
        worlds = _Worlds()
        start = end = 0
        for m in f.messages():
            ch = m.channel
            c = chans.get(ch.topic)
            if c is None:
                c = chans[ch.topic] = ChannelSummary(
                    key=ch.topic, topic=ch.topic_name, type=ch.schema_name
                )
                c.first_ns = m.log_time
            c.count += 1
            c.bytes += len(m.data)
            c.first_ns = min(c.first_ns, m.log_time)
            c.last_ns = max(c.last_ns, m.log_time)
            c.count_seq(m.sequence, m.publish_time, seq_is_copied(ch.topic_name))
            start = m.log_time if not start else min(start, m.log_time)
            end = max(end, m.log_time)
            if ch.topic_name == "hand.state":
                try:
                    hs = decode_recorded(m)
                except MessageError:
                    continue  # a bad state costs its delay sample, not the report
                lag = hs.command_delay_ns() if isinstance(hs, HandState) else None
                if lag is not None:
                    delays.setdefault(hs.command_stamp_ns, lag)
            if ch.topic_name == "node.status":
                try:
                    st = decode_recorded(m)
                except MessageError:
                    continue  # a bad heartbeat costs its counters, not the report
                if isinstance(st, NodeStatus):
                    sup = {
                        k[len(SUPERSEDED) :]: v
                        for k, v in st.counters.items()
                        if k.startswith(SUPERSEDED)
                    }
                    if sup:
                        superseded[st.node] = sup
                    worlds.note(st)
        rep = f.report
        return InfoReport(
            path=str(path),
            size=f.size,
            channels=chans,
            start_ns=start,
            end_ns=end,
            complete=rep.complete,
            clean_stop=f.clean_stop,
            problems=list(rep.problems),
            chunks_ok=rep.chunks_ok,
            chunks_stored=rep.chunks_stored,
            chunks_bad=rep.chunks_bad,
            bytes_unreadable=rep.bytes_unreadable,
            recorder_counts=f.recorded_counts(),
            start_meta=f.meta(META_START) or {},
            stop_meta=f.meta(META_STOP) or {},
            superseded=superseded,
            delays_ms=[ns / 1e6 for ns in delays.values()],
            worlds=worlds.timing,
        )


# --------------------------------------------------------------------------------------------
# recover
# --------------------------------------------------------------------------------------------


@dataclass
class RecoverReport:
    source: str
    output: str
    messages: dict[str, int]
    last_log_time_ns: int
    source_complete: bool
    source_clean_stop: bool
    chunks_ok: int
    chunks_bad: int
    bytes_unreadable: int
    problems: list[str]

    def text(self) -> str:
        total = sum(self.messages.values())
        lines = [
            f"recovered {total} messages from {self.source} into {self.output}",
            f"source: {'complete' if self.source_complete else 'incomplete (no footer)'}, "
            f"{'closed cleanly' if self.source_clean_stop else 'recorder did not close cleanly'}",
            f"chunks: {self.chunks_ok} kept, {self.chunks_bad} lost; "
            f"{self.bytes_unreadable} bytes unreadable",
        ]
        if self.last_log_time_ns:
            lines.append(f"last message kept: {wall_time_iso(self.last_log_time_ns)}")
        for k, n in sorted(self.messages.items()):
            lines.append(f"  {k:<32} {n:>8}")
        for p in self.problems:
            lines.append(f"lost: {p}")
        return "\n".join(lines)


def _copy_recording(
    f: McapFile, w: McapWriter, progress: Progress | None = None
) -> tuple[dict[str, int], int]:
    """Every readable message of `f` into `w`, with its schemas, channels and metadata
    (each metadata record where it was in time): the one copy that recover and compress
    share. Returns the messages per topic and the last log time. `progress` advances by
    messages, a batch at a time (a redraw per message would cost more than the copy of a
    small one)."""
    schema_map: dict[int, int] = {}
    chan_map: dict[int, int] = {}
    counts: dict[str, int] = {}
    last = 0
    meta_done = 0
    unshown = 0  # copied, not yet shown on `progress`
    for m in f.messages():
        while meta_done < len(f.metadata):
            w.add_metadata(*f.metadata[meta_done])
            meta_done += 1
        ch = m.channel
        cid = chan_map.get(ch.id)
        if cid is None:
            sid = 0
            if ch.schema_id:
                sid = schema_map.get(ch.schema_id, 0)
                if not sid:
                    sid = w.add_schema(ch.schema_name, ch.schema_encoding, ch.schema_data)
                    schema_map[ch.schema_id] = sid
            cid = chan_map[ch.id] = w.add_channel(ch.topic, sid, ch.message_encoding, ch.metadata)
        w.add_message(cid, m.log_time, m.publish_time, m.sequence, m.data)
        counts[ch.topic] = counts.get(ch.topic, 0) + 1
        last = max(last, m.log_time)
        unshown += 1
        if progress is not None and unshown == 256:
            progress.advance(unshown)
            unshown = 0
    for name, data in f.metadata[meta_done:]:
        w.add_metadata(name, data)
    if progress is not None and unshown:
        progress.advance(unshown)
    return counts, last


def recover(
    src: str | Path, dst: str | Path, options: WriterOptions | None = None
) -> RecoverReport:
    """Write a valid, indexed copy of every readable message of `src` to `dst`, with the
    source's metadata and a `beltgrip.recover` record saying what was lost."""
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise RecordingError(f"{dst}: recover must write a new file, not overwrite its input")
    f = open_recording(src)  # raises when nothing is readable
    try:
        w = McapWriter(dst, options or WriterOptions())
        try:
            counts, last = _copy_recording(f, w)
            rep = f.report
            report = RecoverReport(
                source=str(src),
                output=str(dst),
                messages=counts,
                last_log_time_ns=last,
                source_complete=rep.complete,
                source_clean_stop=f.clean_stop,
                chunks_ok=rep.chunks_ok,
                chunks_bad=rep.chunks_bad,
                bytes_unreadable=rep.bytes_unreadable,
                problems=list(rep.problems),
            )
            w.add_metadata(
                "beltgrip.recover",
                {
                    "source": str(src),
                    "report": json.dumps(report.__dict__),
                },
            )
        finally:
            w.close()
    finally:
        f.close()
    return report


# --------------------------------------------------------------------------------------------
# compress
# --------------------------------------------------------------------------------------------

# What `beltgrip compress` writes: zstd at level 3 with the level's own match table.
# CHOICE, by measurement (`beltgrip compress --level N` on 4 s of the recorder bench's
# noisy 90 fps colour + depth, stored; docs/recording.md): level 1 2.49x in 5.0 s, 3
# 2.57x in 7.8 s, 6 2.67x in 14.4 s, 9 2.69x in 22.5 s. Past 3 each step costs about
# twice the time for 1-4 % of the size; a session takes about twice its length at 3.
COMPRESS_LEVEL = 3


@dataclass
class CompressReport:
    source: str
    output: str
    messages: int
    bytes_in: int
    bytes_out: int
    seconds: float
    skipped: str = ""  # why nothing was written ("" when it was)

    def text(self) -> str:
        if self.skipped:
            return f"{self.source}: {self.skipped}; left as it is"
        ratio = self.bytes_in / self.bytes_out if self.bytes_out else 0.0
        return (
            f"{self.source} -> {self.output}: {self.messages} messages, "
            f"{self.bytes_in / 1e6:.1f} MB -> {self.bytes_out / 1e6:.1f} MB "
            f"({ratio:.2f}x) in {self.seconds:.1f} s"
        )


def compress(
    src: str | Path,
    dst: str | Path | None = None,
    level: int = COMPRESS_LEVEL,
    force: bool = False,
    show_progress: bool = False,
) -> CompressReport:
    """Rewrite a complete recording with zstd at `level`: the same messages (bytes, log
    and publish times, sequences), the channels and schemas they are on, and the metadata
    in its place, plus a `beltgrip.compress` record. `dst` None replaces `src`, and only
    after the copy is on the disk (fsynced) and has been read back whole with the same
    message count, so a failure or a power cut leaves `src` as it was; the copy takes
    `src`'s permissions. A file with no chunk stored uncompressed, or with no message at
    all, is left as it is (`force` recompresses the former). `show_progress` draws a
    progress line on stderr (a session takes about twice its length at level 3).

    Why a tool and not only the recorder: live, the recorder compresses only what its
    share of a core allows (recording/cpu_share.py); at 90 fps colour + depth on two
    cores that is a few chunks in three, so the session is compressed once the loop is
    done. A damaged file is refused (RecordingError naming `beltgrip recover`, which
    also compresses what it keeps)."""
    src = Path(src)
    out = Path(dst) if dst is not None else src.with_name(src.name + ".compress-tmp")
    if dst is not None and src.resolve() == out.resolve():
        raise RecordingError(f"{out}: OUT is IN; give no OUT to compress in place")
    t0 = time.perf_counter()
    bytes_in = src.stat().st_size
    f = open_recording(src, allow_damaged=False, allow_empty=True)
    try:
        why = ""
        if f.report.messages == 0:
            why = "no messages"
        elif f.report.chunks_stored == 0 and not force:
            why = "no chunk stored uncompressed (--force recompresses it)"
        if why:
            return CompressReport(str(src), str(src), f.report.messages, bytes_in, 0, 0.0, why)
        options = WriterOptions(
            compression="zstd", compression_level=level, zstd_hash_log=0, fsync=True
        )
        w = McapWriter(out, options)  # WriterError if it cannot create OUT: nothing to remove
        try:
            bar = None
            if show_progress:  # sys.stderr as it is now, not as it was at import
                bar = Progress(f.report.messages, f"compress {src.name}", sys.stderr)
            counts, _ = _copy_recording(f, w, bar)
            w.add_metadata(
                "beltgrip.compress",
                {"source": str(src), "compression": "zstd", "level": str(level)},
            )
            w.close()
            n = sum(counts.values())
            with open_recording(out, allow_damaged=False) as back:
                if back.report.messages != n:
                    raise RecordingError(
                        f"{out}: read back {back.report.messages} of {n} messages; "
                        f"{src} left as it was"
                    )
            bytes_out = out.stat().st_size
            if dst is None:
                shutil.copymode(src, out)
                out.replace(src)
                dir_fd = os.open(src.parent, os.O_RDONLY)
                try:  # the rename itself on the disk
                    os.fsync(dir_fd)
                finally:
                    os.close(dir_fd)
        except BaseException:  # no copy left behind, whole or partial
            w.abort()  # closes the file if the copy did not (harmless after close)
            out.unlink(missing_ok=True)
            raise
    finally:
        f.close()
    return CompressReport(
        str(src), str(dst or src), n, bytes_in, bytes_out, time.perf_counter() - t0
    )


# --------------------------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------------------------


def _recorded_hand(f: McapFile) -> HandConfig:
    """The hand the recording was made with (its hand file is in the metadata), for the
    view's scene; the default hand when it cannot be read (an old or foreign file)."""
    import tomllib

    for name, data in f.metadata:
        text = data.get("hand_toml", "") if name == "beltgrip" else ""
        if text:
            try:
                return msgspec.convert(tomllib.loads(text), HandConfig)
            except (tomllib.TOMLDecodeError, msgspec.ValidationError):
                break
    return load_hand()


def export_foxglove(
    src: str | Path,
    dst: str | Path,
    keep: TopicFilter | None = None,
    jpeg_quality: int = 90,
    view: bool = True,
) -> dict[str, int]:
    """A copy Foxglove opens: JSON channels for every message, images as
    `foxglove.CompressedImage` (JPEG), and (`view`) the live view's channels made from the
    recorded messages by the live node's own conversion (beltgrip/live/view.py: the Fig. 8
    annotations of every frame, the signals, the scene), so that the layout of
    docs/live-view.md shows a recording as it showed the live session. Returns messages
    written per key."""
    from beltgrip.live.foxglove_schemas import COMPRESSED_IMAGE
    from beltgrip.live.image import compressed_image
    from beltgrip.live.view import CHANNELS, LiveView

    f = open_recording(src)
    counts: dict[str, int] = {}
    try:
        w = McapWriter(dst, WriterOptions(compression="zstd", compression_level=3, zstd_hash_log=0))
        chan: dict[int, int] = {}
        img_schema = 0
        schemas: dict[str, int] = {}
        json_enc = msgspec.json.Encoder()
        live = LiveView(_recorded_hand(f), _recorded_direction(f)) if view else None
        view_chan: dict[str, int] = {}

        def view_channel(name: str, topic: str) -> int:
            cid = view_chan.get(name)
            if cid is None:
                c = CHANNELS[name]
                sid = w.add_schema(c.schema_name, "jsonschema", json.dumps(c.schema).encode())
                cid = view_chan[name] = w.add_channel(topic, sid, "json", {})
            return cid

        try:
            for m in f.messages(keep):
                ch = m.channel
                cls = message_type(ch)
                try:
                    msg = decode_recorded(m) if cls else None
                except MessageError:
                    continue  # undecodable: it cannot be shown as JSON either
                if ch.id not in chan:
                    if cls is Image:
                        if not img_schema:
                            img_schema = w.add_schema(
                                "foxglove.CompressedImage",
                                "jsonschema",
                                json.dumps(COMPRESSED_IMAGE).encode(),
                            )
                        sid = img_schema
                    elif cls is not None:
                        sid = schemas.get(ch.schema_name, 0)
                        if not sid:
                            sid = w.add_schema(ch.schema_name, "jsonschema", ch.schema_data)
                            schemas[ch.schema_name] = sid
                    else:
                        sid = 0
                    chan[ch.id] = w.add_channel(ch.topic, sid, "json", ch.metadata)
                if isinstance(msg, Image):
                    image = compressed_image(msg, jpeg_quality)
                    if image is None:
                        continue
                    payload = image
                elif msg is not None:
                    payload = json_enc.encode(msg)
                else:
                    continue
                w.add_message(chan[ch.id], m.log_time, m.publish_time, m.sequence, payload)
                counts[ch.topic] = counts.get(ch.topic, 0) + 1
                if live is None or msg is None:
                    continue
                try:
                    made = _view_messages(live, ch.topic_name, msg)
                except Exception:  # what the view cannot show, it leaves out
                    made = []
                for vm in made:
                    topic = CHANNELS[vm.channel].topic(_namespace_of(ch))
                    cid = view_channel(vm.channel, topic)
                    w.add_message(cid, m.log_time, m.publish_time, vm.seq, vm.payload)
                    counts[topic] = counts.get(topic, 0) + 1
            for name, data in f.metadata:
                w.add_metadata(name, data)
        finally:
            w.close()
    finally:
        f.close()
    return counts


def _namespace_of(ch: ChannelInfo) -> str:
    """The namespace of a recorded channel: the recorder's metadata, else what its key
    holds before the topic's own key (`hand0` of `hand0/hand/state`)."""
    if ch.namespace:
        return ch.namespace
    rel = topics.topic(ch.topic_name).key if ch.topic_name in topics.TOPICS else ""
    if rel and "*" not in rel and ch.topic.endswith("/" + rel):
        return ch.topic[: -len(rel) - 1]
    return topics.DEFAULT_NAMESPACE


def _view_messages(live: LiveView, topic_name: str, msg: Message) -> list[ViewMessage]:
    """What the live view makes of one recorded message; the scene with every hand state
    and observation (a recording has no rate to keep to)."""
    out = live.feed(topic_name, msg)
    if topic_name in ("hand.state", "perception.object"):
        scene = live.scene()
        if scene is not None:
            out.append(scene)
    return out


def _recorded_direction(f: McapFile) -> str:
    """The rotation direction of the recorded pipeline's perception node (its pipeline
    file is in the recording's metadata), "ccw" (the default) when it cannot be told."""
    import tomllib

    for name, data in f.metadata:
        text = data.get("pipeline_toml", "") if name == "beltgrip" else ""
        if not text:
            continue
        try:
            doc = json.loads(text)
        except ValueError:
            try:
                doc = tomllib.loads(text)
            except tomllib.TOMLDecodeError:
                continue
        for node in (doc.get("nodes") or {}).values():
            if isinstance(node, dict) and node.get("type") == "perception":
                d = (node.get("params") or {}).get("direction", "ccw")
                return d if d in ("ccw", "cw") else "ccw"
    return "ccw"


def _video_frames(f: McapFile) -> Iterator[tuple[int, Any]]:
    """(stamp_ns, BGR frame): the recorded overlay when there is one, else the camera
    with the recorded observation drawn by the overlay's own drawer (overlay.Fig8: the
    same picture, caption and legend, less the prediction, which needs the projection)."""
    from beltgrip.live.image import image_to_bgr
    from beltgrip.perception.overlay import Fig8

    names = {ch.topic_name for ch in f.channels.values()}
    if "perception.overlay" in names:
        for m in f.messages(TopicFilter(["perception.overlay"])):
            img = decode_recorded(m)
            assert isinstance(img, Image)
            yield img.header.stamp_ns, image_to_bgr(img)
        return
    if "camera.color" not in names:
        raise RecordingError(f"{f.path}: no camera.color or perception.overlay to make a video of")
    fig8 = Fig8(_recorded_direction(f))
    obs: dict[int, ObjectObservation] = {}
    pending: list[Image] = []

    def frame_of(img: Image, o: ObjectObservation | None) -> Any:
        frame = image_to_bgr(img)
        return fig8.draw(frame, o) if o is not None else frame

    for m in f.messages(TopicFilter(["camera.color", "perception.object"])):
        try:
            msg = decode_recorded(m)
        except MessageError:
            continue
        if isinstance(msg, ObjectObservation):
            obs[msg.header.seq] = msg
        elif isinstance(msg, Image):
            pending.append(msg)
        # an observation arrives after its frame: emit frames once their answer is in or
        # a later frame has been answered (then this one never will be)
        while pending and (pending[0].header.seq in obs or len(pending) > 8):
            img = pending.pop(0)
            yield img.header.stamp_ns, frame_of(img, obs.pop(img.header.seq, None))
    for img in pending:
        yield img.header.stamp_ns, frame_of(img, obs.get(img.header.seq))


VIDEO_CODEC = "libx264"  # H.264: what browsers, editors' previews and chat tools play


def export_mp4(src: str | Path, dst: str | Path, fps: float | None = None) -> int:
    """The camera with overlay as an H.264 mp4 (yuv420p, the profile every player
    decodes; moov atom first so a browser starts playing before the whole file is
    there); fps from the recorded stamps unless given. Returns the number of frames
    written.

    Encoded with PyAV, whose wheels bundle FFmpeg with libx264: OpenCV's wheels write
    only MPEG-4 Part 2 ("mp4v"), which browsers and previews do not play (issue 19).
    Odd frame sizes are padded by a black row/column (yuv420p needs even ones)."""
    from fractions import Fraction

    import av
    import cv2
    import numpy as np

    f = open_recording(src)
    try:
        stamps = [s for s, _ in _iter_stamps(f)]
        if not stamps:
            raise RecordingError(f"{src}: no frames to make a video of")
        if fps is None:
            dts = [b - a for a, b in zip(stamps, stamps[1:], strict=False) if b > a]
            fps = 1e9 / statistics.median(dts) if dts else 30.0
        # stamps a few ns apart (synthetic data) or hours apart cannot be played back at
        # their own pace anyway
        rate = Fraction(min(max(fps, 1.0), 240.0)).limit_denominator(1001)
        try:
            out = av.open(str(dst), mode="w", format="mp4", options={"movflags": "+faststart"})
        except (OSError, av.FFmpegError) as exc:
            raise RecordingError(f"{dst}: cannot write the video: {exc}") from exc
        n = 0
        try:
            stream = None
            for _, frame in _video_frames(f):
                if frame.ndim == 2:
                    frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
                h, w = frame.shape[:2]
                if h % 2 or w % 2:
                    frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)))
                if stream is None:
                    stream = out.add_stream(VIDEO_CODEC, rate=rate)
                    stream.width, stream.height = frame.shape[1], frame.shape[0]
                    stream.pix_fmt = "yuv420p"
                    # quality 23 is x264's default; "veryfast" keeps a long run's
                    # encoding from adding minutes after the run (issue 19 item 4)
                    stream.options = {"crf": "23", "preset": "veryfast"}
                vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="bgr24")
                for packet in stream.encode(vf):
                    out.mux(packet)
                n += 1
            if stream is not None:
                for packet in stream.encode(None):
                    out.mux(packet)
        finally:
            out.close()
        return n
    finally:
        f.close()


def _iter_stamps(f: McapFile) -> Iterator[tuple[int, int]]:
    names = {ch.topic_name for ch in f.channels.values()}
    topic = "perception.overlay" if "perception.overlay" in names else "camera.color"
    for m in f.messages(TopicFilter([topic])):
        yield m.publish_time, m.sequence
