"""The recorder node: every topic of the namespace (or a filtered set) into MCAP.

Thin shell around `beltgrip.recording.recorder.Recorder`: a raw subscription to the
namespace wildcard hands each sample's bytes, untouched, to the recorder's queue; a tick
publishes the per-topic counts into the node's status counters (`recorded:<key>`,
`lost:<key>`, `dropped:<key>`, `skipped:<key>`, `seq_jumps:<key>`) and gauges
(`lost_s:<key>`, the time the gaps span) and logs a progress line, so a loss is visible
while it happens, not only at the end. What is a loss and what an intended skip:
beltgrip/recording/accounting.py. On stop it drains the queue, closes the file and prints
the loss table.
Right after subscribing it counts `subscribed` and publishes its status: a lock-step
simulator holds frame 0 until it sees that (nodes/sim.py), so no frame precedes it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Literal

import msgspec

from beltgrip.bus.priority import scheduling_class
from beltgrip.bus.runtime import NodeContext
from beltgrip.recording.mcap_writer import WriterError, WriterOptions
from beltgrip.recording.provenance import provenance
from beltgrip.recording.reader import TopicFilter
from beltgrip.recording.recorder import (
    DEFAULT_CPU_SHARE,
    Recorder,
    RecorderOptions,
    TopicStats,
)
from beltgrip.schemas import topics

STOP_RANK = 8  # after every node it records, before the router (9)
# The lowest CPU priority (bus/runtime.run_node): recording must never slow the loop it
# records. On two cores it took a core's worth of slices from perception at 90 fps.
BACKGROUND = True


class Params(msgspec.Struct, forbid_unknown_fields=True):
    # Output file; a relative one is relative to the folder `beltgrip launch` was started
    # in, as any output path of the command line is (see output_path); `{time}` becomes
    # the start time (YYYYmmdd-HHMMSS) so repeated runs do not overwrite each other.
    output: str = "runs/session-{time}.mcap"
    include: list[str] = []  # glob patterns on topic names or keys; empty: all
    exclude: list[str] = []
    # chosen by measurement: beltgrip/recording/mcap_writer.py, WriterOptions
    compression: Literal["zstd", "lz4", "none"] = WriterOptions().compression
    compression_level: int = WriterOptions().compression_level
    zstd_hash_log: int = WriterOptions().zstd_hash_log  # 0: the level's own
    compression_threads: int = 0
    # The most of one core the recorder may spend; over it, chunks are stored as they are
    # (recording/cpu_share.py) and `beltgrip compress` makes the file smaller afterwards.
    # The core count or more: every chunk compressed, whatever it costs.
    cpu_share: float = DEFAULT_CPU_SHARE
    chunk_size_mb: float = 4.0
    chunk_duration_s: float = 0.5  # what a kill -9 can lose at most (plus the queue)
    split_size_mb: float = 0.0  # 0: one file
    split_duration_s: float = 0.0
    queue_mb: float = 256.0
    # A full queue drops (counted as `dropped:<key>`): the subscriber callback never
    # waits, so a recorder that falls behind loses its own samples and holds up nothing
    # else (a waiting subscriber stalls the publishers, schemas/topics.py). "block" stays
    # readable, for the pipelines stored in older recordings (regress rebuilds them), and
    # is refused when the node runs.
    on_full: Literal["block", "drop"] = "drop"
    fsync: bool = False
    pipeline_file: str = ""  # stored in the metadata (relative to the pipeline folder)
    progress_every_s: float = 5.0


def output_path(template: str, now: float | None = None, cwd: Path | None = None) -> Path:
    """Where the recorder writes: `template` with `{time}` filled in; a relative path is
    resolved against the working directory (`cwd`, default the process's: the launcher's
    children inherit it), not against the pipeline file's folder. A pipeline file's inputs
    (hand file, shapes, a replayed file) travel with it and stay relative to it; a run's
    output is the user's, so it lands where they ran it (the shipped pipelines write
    `runs/`, which git ignores), as `demo --out` and `record -o` do. Relative to the
    pipeline file, `launch pipelines/sim.toml` wrote 28 MB into the source tree."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now or time.time()))
    p = Path(template.replace("{time}", stamp)).expanduser()
    return p if p.is_absolute() else (cwd or Path.cwd()) / p


def recorder_options(params: Params) -> RecorderOptions:
    mb = 1024 * 1024
    return RecorderOptions(
        writer=WriterOptions(
            compression=params.compression,
            compression_level=params.compression_level,
            zstd_hash_log=params.zstd_hash_log,
            compression_threads=params.compression_threads,
            chunk_size_bytes=int(params.chunk_size_mb * mb),
            chunk_duration_s=params.chunk_duration_s,
            fsync=params.fsync,
        ),
        split_bytes=int(params.split_size_mb * mb) if params.split_size_mb > 0 else None,
        split_duration_s=params.split_duration_s if params.split_duration_s > 0 else None,
        queue_bytes=int(params.queue_mb * mb),
        cpu_share=params.cpu_share,
        on_full="drop",  # a bus subscriber never waits (see Params.queue_mb)
    )


def status_counters(stats: dict[str, TopicStats]) -> dict[str, int]:
    """The NodeStatus counters of the recorder, per key: `recorded` (on disk), `lost`
    (dropped + seq gaps), `dropped` (of those, lost here at the recorder: its queue was
    full, or a write error; the rest went missing on the bus), `skipped` (seqs a deriving
    node skipped on purpose, not losses) and `seq_jumps` (a reset or forged seq). Each is
    bounded by the accounting's COUNTER_MAX, so a forged header cannot make the heartbeat
    unserialisable."""
    out: dict[str, int] = {}
    for key, s in stats.items():
        out[f"recorded:{key}"] = s.written
        out[f"lost:{key}"] = s.lost
        if s.dropped:
            out[f"dropped:{key}"] = s.dropped
        if s.seq_skipped:
            out[f"skipped:{key}"] = s.seq_skipped
        if s.seq_jumps:
            out[f"seq_jumps:{key}"] = s.seq_jumps
    return out


def status_gauges(stats: dict[str, TopicStats]) -> dict[str, float]:
    """`lost_s:<key>`: the stamp time the key's seq gaps span (a link cut of 2 s reads
    about 2), beside the `lost:<key>` count; only for keys with a gap."""
    return {f"lost_s:{k}": s.seq_gap_s for k, s in stats.items() if s.seq_gaps}


def progress_line(stats: dict[str, TopicStats], max_queue_bytes: int) -> str:
    st = stats.values()
    n = sum(s.written for s in st)
    lost = sum(s.lost for s in st)
    gap_s = sum(s.seq_gap_s for s in st)
    skipped = sum(s.seq_skipped for s in st)
    return (
        f"{n} messages written, {lost} lost (seq gaps over {gap_s:.3f} s), "
        f"{skipped} skipped upstream, queue {max_queue_bytes >> 20} MiB max"
    )


def run(ctx: NodeContext, params: Params) -> int:
    if params.on_full == "block":
        ctx.error(
            "on_full = block is no longer supported: a recorder that waits stalls the "
            'publishers (schemas/topics.py); remove it or set "drop"'
        )
        return 2
    out = output_path(params.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    pipeline_file = (
        ctx.pipeline_dir / params.pipeline_file if params.pipeline_file else ctx.pipeline_path
    )
    hand_file = ctx.hand_path
    try:
        rec = Recorder(
            out,
            ctx.namespace,
            recorder_options(params),
            provenance(pipeline_file, hand_file, ctx.namespace),
        )
    except WriterError as exc:
        ctx.error(f"cannot record: {exc}")
        return 1
    keep = TopicFilter(params.include, params.exclude)
    ns = ctx.namespace
    accepted: dict[str, bool] = {}

    def on_raw(key: str, data: bytes, t_ns: int) -> None:
        ok = accepted.get(key)
        if ok is None:
            t = topics.topic_of_key(key, ns)
            ok = accepted[key] = keep.matches(key, t.name if t else "")
        if ok:
            rec.receive(key, data, t_ns)

    ctx.subscribe_raw(topics.namespace_wildcard(ns), on_raw)
    # Say so at once (not at the next heartbeat): a lock-step simulator holds frame 0
    # until every recorder of its pipeline reports `subscribed` (nodes/sim.py).
    ctx.count("subscribed")
    ctx.publish_status()
    ctx.ready()  # subscribed: the idle class from now on (BACKGROUND)
    ctx.log(f"recording {topics.namespace_wildcard(ns)} to {out}")
    shown: dict[str, int] = {}
    last_progress = time.monotonic()
    for ev in ctx.events(timeout_s=0.5):
        if ev.topic != "tick" and time.monotonic() - last_progress < 0.5:
            continue
        stats = rec.stats()
        for c, value in status_counters(stats).items():
            if value != shown.get(c, 0):
                ctx.count(c, value - shown.get(c, 0))
                shown[c] = value
        for g, v in status_gauges(stats).items():
            ctx.gauge(g, v)
        if rec.error:
            ctx.error(f"recording stopped: {rec.error}")
            break
        if time.monotonic() - last_progress >= params.progress_every_s:
            last_progress = time.monotonic()
            ctx.log(progress_line(stats, rec.max_queue_bytes))
    # the launcher puts a recorder back in the normal class for its stop (bus/priority.py)
    ctx.log(f"stopping in the {scheduling_class()} scheduling class")
    summary = rec.close()
    for line in summary.lines():
        ctx.log(line)
    return 1 if summary.error else 0
