"""Where a frame's time goes on its way from the camera to the motor side, stage by stage.

The nodes write traces when `BELTGRIP_TRACE_DIR` is set (beltgrip/bus/runtime.py): for
each message, by topic and header seq, the instants it was put, arrived on Zenoh's
thread, was decoded, and was taken by the node's loop. Every message derived from a frame
copies its header, so a frame's seq names its observation and its command too, and all
the instants are on one host's CLOCK_REALTIME. `breakdown` joins the traces into the
stages of each frame (their sum is the frame's whole latency, exactly) and gives each
stage's p50 / p99 / mean over the frames; e2e.measure calls it per phase.

The stages, in path order:

- `state_first`: from the frame's stamp to its put (the name is from when the bench
  camera put the frame's hand state in between; now the state follows the frame, and
  the key stays so that earlier figures compare);
- `camera_put`: encoding the frame and handing it to Zenoh;
- `to_perception`: from the put's return to perception's Zenoh thread (the router's hop);
- `perception_decode`: copying the payload out of Zenoh and decoding it;
- `perception_handoff`: from Zenoh's thread to the node's loop (queue, wake-up, GIL);
- `perception`: the perception step (the node's own work);
- `observation_put`, `to_controller`, `controller_decode`, `controller_handoff`: the same
  for the observation;
- `controller`: the controller's step (and any wait for a hand state as new);
- `command_put`, `to_motor_side`: the command back.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

# (stage, (node, topic, instant) where it starts, (node, topic, instant) where it ends);
# "camera" is the bench camera node, "motor_side" the bench's own subscriber.
# (name, from instant, to instant); an instant is (node, topic, what)
Stage = tuple[str, tuple[str, str, str], tuple[str, str, str]]
STAGES: tuple[Stage, ...] = (
    ("state_first", ("camera", "camera.color", "stamp"), ("camera", "camera.color", "put_start")),
    ("camera_put", ("camera", "camera.color", "put_start"), ("camera", "camera.color", "put_end")),
    (
        "to_perception",
        ("camera", "camera.color", "put_end"),
        ("perception", "camera.color", "arrived"),
    ),
    (
        "perception_decode",
        ("perception", "camera.color", "arrived"),
        ("perception", "camera.color", "decoded"),
    ),
    (
        "perception_handoff",
        ("perception", "camera.color", "decoded"),
        ("perception", "camera.color", "dequeued"),
    ),
    (
        "perception",
        ("perception", "camera.color", "dequeued"),
        ("perception", "perception.object", "put_start"),
    ),
    (
        "observation_put",
        ("perception", "perception.object", "put_start"),
        ("perception", "perception.object", "put_end"),
    ),
    (
        "to_controller",
        ("perception", "perception.object", "put_end"),
        ("controller", "perception.object", "arrived"),
    ),
    (
        "controller_decode",
        ("controller", "perception.object", "arrived"),
        ("controller", "perception.object", "decoded"),
    ),
    (
        "controller_handoff",
        ("controller", "perception.object", "decoded"),
        ("controller", "perception.object", "dequeued"),
    ),
    (
        "controller",
        ("controller", "perception.object", "dequeued"),
        ("controller", "control.command", "put_start"),
    ),
    (
        "command_put",
        ("controller", "control.command", "put_start"),
        ("controller", "control.command", "put_end"),
    ),
    (
        "to_motor_side",
        ("controller", "control.command", "put_end"),
        ("motor_side", "control.command", "arrived"),
    ),
)

Instants = dict[tuple[str, str, int, str], int]  # (node, topic, seq, instant) -> ns


def read_traces(folder: Path, nodes: Mapping[str, str]) -> Instants:
    """The trace files in `folder` of the nodes named in `nodes` (role -> node name), as
    one table; the first instant of each (topic, seq, instant) counts (a frame answered
    twice is answered when first answered). A node without a file adds nothing."""
    out: Instants = {}
    for role, name in nodes.items():
        path = folder / f"{name}.trace.json"
        if not path.exists():
            continue
        for topic, seq, what, t_ns in json.loads(path.read_text())["events"]:
            out.setdefault((role, topic, int(seq), what), int(t_ns))
    return out


def breakdown(
    instants: Instants, seqs: Iterable[int], table: tuple[Stage, ...] | None = None
) -> dict[str, Any]:
    """Each stage's p50 / p99 / mean (ms) over the frames of `seqs` whose every instant was
    traced (a frame superseded or lost on the way has no complete path, and is counted in
    `incomplete`), and the whole path's figures over the same frames. `table`: the stages
    (default STAGES, our graph's; the dora bench passes its own)."""
    table = STAGES if table is None else table
    per_stage: dict[str, list[float]] = {name: [] for name, _, _ in table}
    total: list[float] = []
    incomplete = 0
    for s in seqs:
        times = []
        for _, a, b in table:
            ta = instants.get((a[0], a[1], s, a[2]))
            tb = instants.get((b[0], b[1], s, b[2]))
            if ta is None or tb is None:
                break
            times.append((tb - ta) / 1e6)
        else:
            for (name, _, _), t in zip(table, times, strict=True):
                per_stage[name].append(t)
            total.append(sum(times))
            continue
        incomplete += 1

    def stats(v: list[float]) -> dict[str, float]:
        a = np.asarray(v)
        return {
            "p50_ms": round(float(np.median(a)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3),
            "mean_ms": round(float(a.mean()), 3),
        }

    if not total:
        return {"frames": 0, "incomplete": incomplete}
    return {
        "frames": len(total),
        "incomplete": incomplete,
        "stages": {name: stats(v) for name, v in per_stage.items()},
        "whole_path": stats(total),
    }
