"""The dora graph's perception: nodes/perception.py's loop on dora's events.

The same per-frame work as our node: decode the frame, `Perception.step` with the newest
camera info (sim.toml's parameters and hand, as the e2e bench runs them; no depth, no
overlay, as there), encode and send the observation. The newest frame only, as our node
subscribes camera.color with keep="latest": the dataflow gives its colour input a queue
of one, so dora drops a frame a newer one overtook. It also takes the controller's
state, as our node does for its overlay (decoded and kept, nothing more).
"""

from __future__ import annotations

import time

from beltgrip.bench.dora_nodes import Trace, is_timeout, load_params, to_arrow, view
from beltgrip.lockstep import paired_depth
from beltgrip.perception.pipeline import Perception
from beltgrip.pipeline import load_pipeline
from beltgrip.schemas.codec import MessageError, decode, encode
from beltgrip.schemas.messages import CameraInfo, ControllerState, Image


def main() -> int:
    p = load_params()
    base = load_pipeline("sim.toml")
    perception = Perception(base.params["perception"], base.hand())
    trace = Trace(p.folder, "perception")
    from dora import Node

    node = Node()
    info: CameraInfo | None = None
    frames = 0
    controller_states = 0  # decoded and counted; our node keeps the newest for its overlay
    try:
        for event in node:
            kind = event["type"]
            if kind == "STOP":
                break
            if kind == "INPUT_CLOSED" and event["id"] == "color":
                break  # the camera is done (the controller's state would keep us waiting)
            if kind != "INPUT":
                if kind == "ERROR" and not is_timeout(event):
                    print(f"[perception] {event.get('error', '')[:300]}", flush=True)
                continue
            arrived = time.time_ns()
            name = event["id"]
            try:
                if name == "color":
                    msg = decode(Image, view(event["value"]), "camera.color")
                    seq = msg.header.seq
                    trace("camera.color", seq, "arrived", arrived)
                    trace("camera.color", seq, "decoded")
                    obs = perception.step(msg, info, paired_depth(None, msg))
                    frames += 1
                    t0 = time.time_ns()
                    node.send_output("object", to_arrow(encode(obs)))
                    trace("perception.object", seq, "put_start", t0)
                    trace("perception.object", seq, "put_end")
                elif name == "info":
                    info = decode(CameraInfo, view(event["value"]), "camera.info")
                elif name == "control_state":
                    decode(ControllerState, view(event["value"]), "control.state")
                    controller_states += 1
            except MessageError as exc:
                print(f"[perception] rejected: {exc}", flush=True)
    finally:
        trace.write()
    print(f"[perception] {frames} frames, {controller_states} controller states", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
