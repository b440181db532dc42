"""The dora graph's recorder: nodes/recorder.py's Recorder on dora's events.

Every output of the graph (the frames, camera info, hand states, observations, commands
and controller states) into one MCAP file, under our bus's keys for those topics, with
sim.toml's recorder parameters (the same compression and the same 30 % share of a core
as the e2e section's recorder), so that the two graphs differ in their transport alone.
As our node, it runs in the idle scheduling class (bus/priority.lower_priority) and never
holds up a sender: each input's queue keeps every message (what the recorder's own queue
cannot take, it drops and counts, as our node's). The payload is copied out of dora's
shared memory before it is queued, as ours is copied out of Zenoh's.
"""

from __future__ import annotations

import time
from pathlib import Path

from beltgrip.bench.dora_nodes import RECORDED, RECORDING, input_id, is_timeout, load_params, view
from beltgrip.bus.priority import lower_priority
from beltgrip.nodes.recorder import recorder_options
from beltgrip.pipeline import load_pipeline
from beltgrip.recording.recorder import Recorder
from beltgrip.schemas import topics


def main() -> int:
    p = load_params()
    lower_priority()  # before Recorder starts its writer thread, which inherits it
    base = load_pipeline("sim.toml")
    ns = topics.DEFAULT_NAMESPACE
    keys = {input_id(src, out): topics.key(name, ns) for (src, out), name in RECORDED.items()}
    rec = Recorder(Path(p.folder) / RECORDING, ns, recorder_options(base.params["recorder"]))
    from dora import Node

    node = Node()
    for event in node:
        kind = event["type"]
        if kind == "STOP":
            break
        if kind == "INPUT":
            rec.receive(keys[event["id"]], bytes(view(event["value"])), time.time_ns())
        elif kind == "ERROR" and not is_timeout(event):
            print(f"[recorder] {event.get('error', '')[:300]}", flush=True)
    summary = rec.close()
    for line in summary.lines():
        print(f"[recorder] {line}", flush=True)
    return 1 if summary.error else 0


if __name__ == "__main__":
    raise SystemExit(main())
