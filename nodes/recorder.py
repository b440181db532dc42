"""The recorder node: every topic of the namespace (or a filtered set) into MCAP.

Thin shell around `beltgrip.recording.writer.Recorder`: a raw subscription to the
namespace wildcard hands each sample's bytes, untouched, to the recorder's queue; a tick
publishes the per-topic counts into the node's status counters (`recorded:<key>`,
`lost:<key>`) and logs a progress line, so a loss is visible while it happens, not only
at the end. On stop it drains the queue, closes the file and prints the loss table.
Right after subscribing it counts `subscribed` and publishes its status: a lock-step
simulator holds frame 0 until it sees that (nodes/sim.py), so no frame precedes it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Literal

import msgspec

from beltgrip.nodes.runtime import NodeContext
from beltgrip.recording.reader import TopicFilter
from beltgrip.recording.writer import (
    Recorder,
    RecorderOptions,
    WriterError,
    WriterOptions,
    provenance,
)
from beltgrip.schemas import topics

STOP_RANK = 8  # after every node it records, before the router (9)


class Params(msgspec.Struct, forbid_unknown_fields=True):
    # Output file, relative to the pipeline file's folder; `{time}` becomes the start time
    # (YYYYmmdd-HHMMSS) so repeated runs do not overwrite each other.
    output: str = "recordings/session-{time}.mcap"
    include: list[str] = []  # glob patterns on topic names or keys; empty: all
    exclude: list[str] = []
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    compression_level: int = 1  # zstd 1 keeps up with the camera on two cores (bench)
    compression_threads: int = 0
    chunk_size_mb: float = 4.0
    chunk_duration_s: float = 0.5  # what a kill -9 can lose at most (plus the queue)
    split_size_mb: float = 0.0  # 0: one file
    split_duration_s: float = 0.0
    queue_mb: float = 256.0
    on_full: Literal["block", "drop"] = "block"
    fsync: bool = False
    pipeline_file: str = ""  # stored in the metadata (relative to the pipeline folder)
    progress_every_s: float = 5.0


def output_path(ctx_dir: Path, template: str, now: float | None = None) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now or time.time()))
    p = Path(template.replace("{time}", stamp))
    return p if p.is_absolute() else ctx_dir / p


def recorder_options(params: Params) -> RecorderOptions:
    mb = 1024 * 1024
    return RecorderOptions(
        writer=WriterOptions(
            compression=params.compression,
            compression_level=params.compression_level,
            compression_threads=params.compression_threads,
            chunk_size_bytes=int(params.chunk_size_mb * mb),
            chunk_duration_s=params.chunk_duration_s,
            fsync=params.fsync,
        ),
        split_bytes=int(params.split_size_mb * mb) if params.split_size_mb > 0 else None,
        split_duration_s=params.split_duration_s if params.split_duration_s > 0 else None,
        queue_bytes=int(params.queue_mb * mb),
        on_full=params.on_full,
    )


def run(ctx: NodeContext, params: Params) -> int:
    out = output_path(ctx.pipeline_dir, params.output)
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
    ctx.log(f"recording {topics.namespace_wildcard(ns)} to {out}")
    shown: dict[str, int] = {}
    last_progress = time.monotonic()
    for ev in ctx.events(timeout_s=0.5):
        if ev.topic != "tick" and time.monotonic() - last_progress < 0.5:
            continue
        stats = rec.stats()
        for key, s in stats.items():
            for name, value in (("recorded", s.written), ("lost", s.lost)):
                c = f"{name}:{key}"
                if value != shown.get(c, 0):
                    ctx.count(c, value - shown.get(c, 0))
                    shown[c] = value
        if rec.error:
            ctx.error(f"recording stopped: {rec.error}")
            break
        if time.monotonic() - last_progress >= params.progress_every_s:
            last_progress = time.monotonic()
            n = sum(s.written for s in stats.values())
            lost = sum(s.lost for s in stats.values())
            ctx.log(f"{n} messages written, {lost} lost, queue {rec.max_queue_bytes >> 20} MiB max")
    summary = rec.close()
    for line in summary.lines():
        ctx.log(line)
    return 1 if summary.error else 0
