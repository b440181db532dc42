"""A synthetic camera: numbered frames of a given size, for link checks and benchmarks.

Each frame's header carries its seq and the wall-clock stamp at publication, so a
`probe` downstream can count losses and measure latency. With `echo_topic` set it waits
for each frame to come back (a `probe` with `echo_to`) before sending the next, and
reports the round-trip times.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import msgspec
import numpy as np

from beltgrip.bus.runtime import NodeContext
from beltgrip.schemas.messages import Header, Image

STOP_RANK = 0


class Params(msgspec.Struct, forbid_unknown_fields=True):
    topic: str = "camera.color"
    width: int = 848
    height: int = 480
    count: int = 100
    rate_hz: float = 0.0  # 0: as fast as the bus takes them
    echo_topic: str = ""  # wait for each frame to come back on this topic
    echo_timeout_s: float = 2.0
    start_delay_s: float = 0.5  # let subscribers' declarations propagate first
    report: str = ""  # JSON report path (relative to the pipeline file's folder)


def make_frame(seq: int, width: int, height: int, stamp_ns: int) -> Image:
    """A bgr8 frame whose first bytes encode seq, so corruption is detectable."""
    data = bytearray(np.full((height, width, 3), seq % 251, np.uint8).tobytes())
    data[:8] = seq.to_bytes(8, "little")
    return Image(
        header=Header(seq=seq, stamp_ns=stamp_ns, frame_id="test_pattern"),
        width=width,
        height=height,
        encoding="bgr8",
        step=width * 3,
        data=bytes(data),
    )


def run(ctx: NodeContext, params: Params) -> int:
    # as fast as the bus takes them, or one echo at a time: the consumers set the pace
    paced = params.rate_hz <= 0 or bool(params.echo_topic)
    pub = ctx.publisher(params.topic, paced_by_consumers=paced)
    if params.echo_topic:
        ctx.subscribe(params.echo_topic)
    time.sleep(params.start_delay_s)
    rtt_ns: list[int] = []
    lost_echo = 0
    period = 1.0 / params.rate_hz if params.rate_hz > 0 else 0.0
    t_next = time.monotonic()
    sent = 0
    for seq in range(params.count):
        if ctx.stopping.is_set():
            break
        if period:
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
        t0 = time.time_ns()
        pub.put(make_frame(seq, params.width, params.height, t0))
        sent += 1
        if params.echo_topic:
            for ev in ctx.events(timeout_s=params.echo_timeout_s):
                if ev.msg is None:
                    lost_echo += 1
                    break
                if ev.msg.header.seq == seq:
                    rtt_ns.append(time.time_ns() - t0)
                    break
    out: dict[str, object] = {"sent": sent}
    if params.echo_topic:
        out.update(echoed=len(rtt_ns), echo_lost=lost_echo)
    if rtt_ns:
        ms = np.array(rtt_ns) / 1e6
        out["rtt_ms"] = {
            "p50": float(np.percentile(ms, 50)),
            "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max()),
        }
    if params.report:
        (ctx.pipeline_dir / Path(params.report)).write_text(json.dumps(out, indent=2))
    ctx.log(json.dumps(out))
    return 0
