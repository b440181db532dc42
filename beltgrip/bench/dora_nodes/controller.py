"""The dora graph's controller: nodes/controller.py's answering rules on dora's events.

The same `beltgrip.lockstep.ControlStep` with sim.toml's controller parameters, and the
node's own rule of when to answer, `beltgrip.lockstep.StateWait`: an observation is
answered once a hand state stamped at or after it has arrived, waiting at most
`state_wait_s` (or until a newer observation overtakes it). The command is sent, then
the ControllerState, as our node puts them. Not
carried over: the watchdog's holds when observations stop (the bench never stops them,
and the motor side does not count such holds as answers) and goals (none are sent).
"""

from __future__ import annotations

import time

from beltgrip.bench.dora_nodes import Trace, is_timeout, load_params, to_arrow, view
from beltgrip.lockstep import ControlStep, StateWait
from beltgrip.pipeline import load_pipeline
from beltgrip.schemas.codec import MessageError, decode, encode
from beltgrip.schemas.messages import HandState, ObjectObservation


def main() -> int:
    p = load_params()
    base = load_pipeline("sim.toml")
    params = base.params["controller"]
    step = ControlStep(params, base.hand(), params.state_history, on_error=print)
    trace = Trace(p.folder, "controller")
    from dora import Node

    node = Node()
    wait = StateWait(step, params.state_wait_s)
    waits = 0

    def answer(due: list[tuple[ObjectObservation, bool]]) -> None:
        nonlocal waits
        for obs, waited_out in due:
            waits += waited_out
            cmd, cs = step.answer(obs, step.latest)
            t0 = time.time_ns()
            node.send_output("command", to_arrow(encode(cmd)))
            t1 = time.time_ns()
            node.send_output("state", to_arrow(encode(cs)))
            trace("control.command", obs.header.seq, "put_start", t0)
            trace("control.command", obs.header.seq, "put_end", t1)

    try:
        while True:
            # block, except while an observation waits for its hand state (dora's timed
            # wait returns an ERROR event; a blocking one costs nothing)
            left = wait.left_s(time.monotonic())
            event = node.next() if left is None else node.next(timeout=max(left, 1e-4))
            if event is None or event["type"] == "STOP":
                break
            kind = event["type"]
            if kind == "INPUT":
                arrived = time.time_ns()
                try:
                    if event["id"] == "state":
                        answer(wait.state(decode(HandState, view(event["value"]), "hand.state")))
                    elif event["id"] == "object":
                        obs = decode(ObjectObservation, view(event["value"]), "perception.object")
                        trace("perception.object", obs.header.seq, "arrived", arrived)
                        trace("perception.object", obs.header.seq, "decoded")
                        answer(wait.observation(obs, time.monotonic()))
                except MessageError as exc:
                    print(f"[controller] rejected: {exc}", flush=True)
            elif kind == "ERROR" and not is_timeout(event):
                print(f"[controller] {str(event.get('error', ''))[:300]}", flush=True)
            answer(wait.due(time.monotonic()))
        if wait.pending is not None:  # the last frame's answer, if dora still takes it
            try:
                answer(wait.flush())
            except Exception as exc:  # whatever dora raises once the graph is stopping
                print(f"[controller] last answer not sent: {exc}", flush=True)
    finally:
        trace.write()
    print(f"[controller] {waits} state-wait timeouts", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
