"""Counts what arrives on a topic: messages, seq gaps, latency from the header stamp.

For link checks (`is the robot's camera reaching the workstation?`) and tests. With
`echo_to` set it republishes each message on that topic (round-trip measurements).
Writes its report as JSON when it stops, or when `expect` messages have arrived.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import msgspec
import numpy as np

from beltgrip.bus.runtime import NodeContext

STOP_RANK = 2


class Params(msgspec.Struct, forbid_unknown_fields=True):
    topic: str = "camera.color"
    echo_to: str = ""
    expect: int = 0  # stop after this many messages (0: run until stopped)
    report: str = ""


def run(ctx: NodeContext, params: Params) -> int:
    ctx.subscribe(params.topic)
    # the echo paces its source (test_pattern waits for it): it waits rather than drop
    echo = ctx.publisher(params.echo_to, paced_by_consumers=True) if params.echo_to else None
    seqs: list[int] = []
    lat_ms: list[float] = []
    for ev in ctx.events(timeout_s=0.2):
        if ev.msg is None:
            continue
        h = ev.msg.header
        seqs.append(h.seq)
        lat_ms.append((time.time_ns() - h.stamp_ns) / 1e6)
        if echo:
            echo.put(ev.msg)
        if params.expect and len(seqs) >= params.expect:
            break
    gaps = sum(1 for a, b in zip(seqs, seqs[1:], strict=False) if b != a + 1)
    report = {
        "topic": params.topic,
        "received": len(seqs),
        "first_seq": seqs[0] if seqs else None,
        "last_seq": seqs[-1] if seqs else None,
        "gaps": gaps,
        "missing": (seqs[-1] - seqs[0] + 1 - len(set(seqs))) if seqs else 0,
        "rejected": ctx.counters.get(f"rejected:{params.topic}", 0),
    }
    if lat_ms:
        a = np.array(lat_ms)
        report["latency_ms"] = {"p50": float(np.median(a)), "p99": float(np.percentile(a, 99))}
    ctx.log(json.dumps(report))
    if params.report:
        (ctx.pipeline_dir / Path(params.report)).write_text(json.dumps(report, indent=2))
    return 0
