"""The dora graph's motor side: where a frame's command arrives, and when.

As the e2e bench's own subscriber (`_MotorSide`): the arrival instant of each command is
taken first thing (before decoding), and latency = arrival - the frame's stamp (the
command carries its frame's header; one host, one CLOCK_REALTIME); the first answer of a
seq counts, holds that answer no frame (`no_observation`) do not. It also takes the
observations, to count frames lost at perception and their processing time. Everything
goes to `motor_side.json` in the run's folder when the graph ends.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from beltgrip.bench.dora_nodes import is_timeout, load_params, view
from beltgrip.schemas.codec import MessageError, decode
from beltgrip.schemas.messages import HandCommand, ObjectObservation

NOT_FRAME_ANSWERS = {"no_observation"}  # as beltgrip/bench/e2e.py's


def main() -> int:
    p = load_params()
    from dora import Node

    node = Node()
    cmd_ms: dict[int, float] = {}
    cmd_arrived: dict[int, int] = {}
    obs: set[int] = set()
    obs_found = 0
    proc_ms: list[float] = []
    bad = 0
    try:
        for event in node:
            kind = event["type"]
            if kind == "STOP":
                break
            if kind != "INPUT":
                if kind == "ERROR" and not is_timeout(event):
                    print(f"[motor_side] {str(event.get('error', ''))[:300]}", flush=True)
                continue
            t = time.time_ns()
            try:
                if event["id"] == "command":
                    c = decode(HandCommand, view(event["value"]), "control.command")
                    if c.phase in NOT_FRAME_ANSWERS:
                        continue
                    cmd_ms.setdefault(c.header.seq, (t - c.header.stamp_ns) / 1e6)
                    cmd_arrived.setdefault(c.header.seq, t)
                elif event["id"] == "object":
                    o = decode(ObjectObservation, view(event["value"]), "perception.object")
                    obs.add(o.header.seq)
                    obs_found += o.found
                    proc_ms.append(o.processing_ms)
            except MessageError:
                bad += 1
    finally:
        result = {
            "cmd_ms": cmd_ms,
            "cmd_arrived": cmd_arrived,
            "obs": sorted(obs),
            "obs_found": obs_found,
            "proc_ms": proc_ms,
            "bad": bad,
        }
        Path(p.folder, "motor_side.json").write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
