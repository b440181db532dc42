"""The e2e bench's graph as dora-rs nodes (beltgrip/bench/dora.py runs them).

    camera/color, camera/info  -> perception   (our camera.color, camera.info)
    camera/state               -> controller   (hand.state)
    perception/object          -> controller, motor_side   (perception.object)
    controller/command         -> motor_side   (control.command)
    controller/state           -> perception   (control.state, for our node's overlay)
    every one of them          -> recorder     (with the recorder: the e2e graph's)

Each node is its own Python process that dora's daemon starts (`dora run`), as each of
our nodes is its own process that the Launcher starts; each calls the same code our node
calls (Perception.step, ControlStep), and every message crosses as the same MessagePack
bytes our bus carries (schemas/codec.py), as a pyarrow uint8 array. What differs is the
transport (dora's daemon and its shared memory instead of Zenoh) and the few things
beltgrip/bench/dora.py's docstring lists.

This module holds what the nodes share: their parameters (one JSON file the bench
writes), the bytes <-> arrow conversions, and a trace in our runtime's file format
(`<node>.trace.json`: topic, seq, instant, CLOCK_REALTIME ns), so the bench can break a
frame's time into stages as it does for our nodes.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec

if TYPE_CHECKING:  # pyarrow comes with dora-rs: the bench imports this module without it
    import pyarrow as pa


# What the recorder node records, (node, output) -> our topic: every output of the graph,
# as our recorder records every topic of the e2e graph's namespace.
RECORDED: dict[tuple[str, str], str] = {
    ("camera", "info"): "camera.info",
    ("camera", "state"): "hand.state",
    ("camera", "color"): "camera.color",
    ("perception", "object"): "perception.object",
    ("controller", "command"): "control.command",
    ("controller", "state"): "control.state",
}
RECORDING = "recording.mcap"  # the recorder's file, in the run's folder


def input_id(node: str, output: str) -> str:
    """The recorder's input id for `node`'s `output` (an id has no "/")."""
    return f"{node}_{output}"


class RunParams(msgspec.Struct, forbid_unknown_fields=True):
    """What the bench tells every node of one run (written once, read at start)."""

    folder: str  # the run's folder: traces, the camera's report, the motor side's result
    pool_file: str = ""
    phases: list[dict[str, Any]] = []
    start_delay_s: float = 0.5  # as the e2e camera: before camera.info, then 0.2 s more
    info_every: int = 100
    linger_s: float = 1.0  # the camera stays this long after its last frame (see camera)


def load_params(argv: list[str] | None = None) -> RunParams:
    """The run's parameters from the JSON file named by the node's only argument; the
    node's pid is left in the run's folder so the bench can end a node dora did not."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        raise SystemExit("usage: python -m beltgrip.bench.dora_nodes.<node> PARAMS.json")
    p = msgspec.json.decode(Path(args[0]).read_bytes(), type=RunParams)
    pids = Path(p.folder) / "pids"
    pids.mkdir(exist_ok=True)
    (pids / f"{os.getpid()}").write_text(" ".join(sys.argv))
    return p


def to_arrow(data: bytes) -> pa.Array:
    """`data` as a uint8 array without a copy (dora copies it once, into its shared
    memory, as Zenoh copies a frame into its own)."""
    import pyarrow as pa

    return pa.Array.from_buffers(pa.uint8(), len(data), [None, pa.py_buffer(data)])


def view(value: pa.Array) -> memoryview:
    """The bytes of a received uint8 array, without a copy (msgspec decodes from it)."""
    buf = value.buffers()[1]
    mv = memoryview(buf) if buf is not None else memoryview(b"")
    return mv[value.offset : value.offset + len(value)]


def is_timeout(event: dict[str, Any]) -> bool:
    """Whether `node.next(timeout=...)` returned for want of an event: dora 1.1 hands
    back an ERROR event saying so rather than None (None is the end of the stream)."""
    return event.get("type") == "ERROR" and "timed out" in str(event.get("error", ""))


class Trace:
    """Instants of one node's messages, written as our runtime writes its trace."""

    def __init__(self, folder: str, node: str) -> None:
        self.path = Path(folder) / "trace" / f"{node}.trace.json"
        self.events: list[tuple[str, int, str, int]] = []

    def __call__(self, topic: str, seq: int, what: str, t_ns: int | None = None) -> None:
        self.events.append((topic, seq, what, time.time_ns() if t_ns is None else t_ns))

    def write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps({"events": self.events}))
