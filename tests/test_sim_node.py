"""The sim node over Zenoh (lock-step) gives the same frames as the Simulator in-process."""

from __future__ import annotations

import threading
from pathlib import Path

import zenoh
from helpers import client_session, launch, wait_until, write_pipeline

from beltgrip.hand import load_hand
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import LR, HandCommand, HandState, Header, Image, SimTruth
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator


def answer(seq: int, stamp_ns: int) -> HandCommand:
    v = 8.0 if seq % 5 else 4.0  # varying, so a mis-paired command would show
    return HandCommand(Header(seq, stamp_ns), LR(0.1, -0.1), LR(-v, v), stamp_ns + 10**9)


def test_lockstep_node_matches_in_process(tmp_path: Path) -> None:
    sim_params = {"goal_deg": 6.0, "noise_sigma": 2.0}
    params = {"object": "circle", "size": "small", "seed": 7, "sim": sim_params,
              "command_timeout_s": 5.0}  # fmt: skip
    pipeline, port = write_pipeline(tmp_path, {"sim": {"type": "sim", "params": params}})
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    order: list[str] = []
    states: dict[int, HandState] = {}
    truths: dict[int, SimTruth] = {}
    images: dict[int, bytes] = {}
    lock = threading.Lock()
    try:
        session = client_session(port)
    except Exception:
        proc.kill()
        raise AssertionError("".join(lines) or "no output from launch") from None
    pub = session.declare_publisher(
        topics.key("control.command"), congestion_control=zenoh.CongestionControl.BLOCK
    )

    def on_state(s) -> None:
        m = decode(HandState, s.payload.to_bytes())
        with lock:
            states.setdefault(m.header.seq, m)

    def on_color(s) -> None:
        m = decode(Image, s.payload.to_bytes())
        with lock:
            first = m.header.seq not in images
            images.setdefault(m.header.seq, m.data)
        if first:
            pub.put(encode(answer(m.header.seq, m.header.stamp_ns)))

    def on_truth(s) -> None:
        m = decode(SimTruth, s.payload.to_bytes())
        with lock:
            truths.setdefault(m.header.seq, m)

    state_key, color_key = topics.key("hand.state"), topics.key("camera.color")

    def on_any(s) -> None:
        # one subscriber sees samples in arrival order (separate ones may run concurrently)
        k = str(s.key_expr)
        if k in (state_key, color_key):
            cls = HandState if k == state_key else Image
            m = decode(cls, s.payload.to_bytes())
            with lock:
                order.append(f"{'state' if k == state_key else 'color'}{m.header.seq}")

    subs = [
        session.declare_subscriber(topics.namespace_wildcard(), on_any),
        session.declare_subscriber(topics.key("hand.state"), on_state),
        session.declare_subscriber(topics.key("camera.color"), on_color),
        session.declare_subscriber(topics.key("sim.truth"), on_truth),
    ]
    try:
        assert wait_until(lambda: proc.poll() is not None, 60), lines
        assert proc.returncode == 0, lines
        ref = Simulator(load_hand(), sample("circle", "small"), SimParams(**sim_params), seed=7)
        want_t, want_s, want_i = [], [], []
        while True:
            want_t.append(ref.truth())
            want_s.append(ref.hand_state())
            want_i.append(ref.render()[0].data)
            if ref.status != "running":
                break
            ref.step(answer(ref.seq, ref.stamp_ns))
        n = len(want_t)
        assert want_t[-1].status == "success" and n > 3
        assert wait_until(lambda: len(truths) == n, 5)
        with lock:
            assert [truths[k] for k in range(n)] == want_t
            assert [states[k] for k in range(n)] == want_s
            assert all(images[k] == want_i[k] for k in range(n))
            # hand.state is published before camera.color for every frame
            for k in range(n):
                assert order.index(f"state{k}") < order.index(f"color{k}")
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        if proc.poll() is None:
            proc.kill()
