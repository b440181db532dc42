"""The dora graph's camera: the e2e bench camera's frames, rates and stamps, on dora.

The same loop as beltgrip/bench/e2e_camera.py's `publisher_run`: the pool's frames
(848x480 bgr8) phase by phase at each rate, each restamped with the wall clock just
before it is encoded and sent, its hand state sent first with the same stamp, camera
info at start and every `info_every` frames. It writes the same report (per phase: sent,
late, achieved rate). The outputs carry each message as our bus would (MessagePack).
"""

from __future__ import annotations

import json
import pickle
import time
from pathlib import Path

import msgspec

from beltgrip.bench.dora_nodes import Trace, load_params, to_arrow
from beltgrip.bench.e2e_camera import playback_order
from beltgrip.schemas.codec import encode
from beltgrip.schemas.messages import CameraInfo, HandState, Header, Image


def main() -> int:
    p = load_params()
    with open(p.pool_file, "rb") as f:
        pool = pickle.load(f)
    info: CameraInfo = pool["info"]
    states: list[HandState] = pool["states"]
    datas: list[bytes] = pool["datas"]
    w, h = pool["width"], pool["height"]
    trace = Trace(p.folder, "bench_camera")
    from dora import Node  # after the heavy imports: dora starts the graph once all are up

    node = Node()
    time.sleep(p.start_delay_s)
    node.send_output("info", to_arrow(encode(info)))
    time.sleep(0.2)
    total = sum(ph["count"] for ph in p.phases)
    order = playback_order(len(datas), total)
    report = []
    for ph in p.phases:
        period = 1.0 / ph["rate_hz"]
        t_start = time.monotonic()
        late = sent = 0
        for k in range(ph["count"]):
            seq = ph["first_seq"] + k
            due = t_start + k * period
            dt = due - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            elif dt < -period:
                late += 1
            if p.info_every and seq % p.info_every == 0:
                node.send_output("info", to_arrow(encode(info)))
            idx = order[seq]
            stamp = time.time_ns()
            trace("camera.color", seq, "stamp", stamp)
            hdr = Header(seq=seq, stamp_ns=stamp, frame_id="camera_color")
            node.send_output(
                "state", to_arrow(encode(msgspec.structs.replace(states[idx], header=hdr)))
            )
            trace("camera.color", seq, "put_start")
            node.send_output("color", to_arrow(encode(Image(hdr, w, h, "bgr8", w * 3, datas[idx]))))
            trace("camera.color", seq, "put_end")
            sent += 1
        wall = time.monotonic() - t_start
        report.append({**ph, "sent": sent, "late": late, "achieved_hz": round(sent / wall, 2)})
    Path(p.folder, "publisher.json").write_text(json.dumps(report))
    trace.write()
    # Leaving at once would close the inputs downstream while the last frames are still on
    # their way; the e2e bench likewise waits for the last command before it stops.
    time.sleep(p.linger_s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
