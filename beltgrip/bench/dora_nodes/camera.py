"""The dora graph's camera: the e2e bench camera's frames, rates and stamps, on dora.

The same frames as beltgrip/bench/e2e_camera.py's `publisher_run`, from the same
`paced_frames`: the pool's frames (848x480 bgr8) phase by phase at each rate, each
restamped with the wall clock just before it is encoded and sent, its hand state sent
right after it with the same stamp (as the bench camera does, and for its reason),
camera info at start and every `info_every` frames. It
writes the same report (per phase: sent, late, achieved rate). The outputs carry each
message as our bus would (MessagePack).
"""

from __future__ import annotations

import json
import pickle
import time
from pathlib import Path

from beltgrip.bench.dora_nodes import Trace, load_params, to_arrow
from beltgrip.bench.e2e_camera import paced_frames
from beltgrip.schemas.codec import encode
from beltgrip.schemas.messages import CameraInfo


def main() -> int:
    p = load_params()
    with open(p.pool_file, "rb") as f:
        pool = pickle.load(f)
    info: CameraInfo = pool["info"]
    trace = Trace(p.folder, "bench_camera")
    from dora import Node  # after the heavy imports: dora starts the graph once all are up

    node = Node()
    time.sleep(p.start_delay_s)
    node.send_output("info", to_arrow(encode(info)))
    time.sleep(0.2)
    report: list[dict] = []
    for info_due, state, image in paced_frames(pool, p.phases, p.info_every, report):
        seq = image.header.seq
        if info_due:
            node.send_output("info", to_arrow(encode(info)))
        trace("camera.color", seq, "stamp", image.header.stamp_ns)
        trace("camera.color", seq, "put_start")
        node.send_output("color", to_arrow(encode(image)))
        trace("camera.color", seq, "put_end")
        node.send_output("state", to_arrow(encode(state)))  # after the frame: paced_frames
    Path(p.folder, "publisher.json").write_text(json.dumps(report))
    trace.write()
    # Leaving at once would close the inputs downstream while the last frames are still on
    # their way; the e2e bench likewise waits for the last command before it stops.
    time.sleep(p.linger_s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
