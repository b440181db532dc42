"""The sim node over Zenoh (lock-step) gives the same frames as the Simulator in-process;
in real time it obeys commands by the motor bridge's rule."""

from __future__ import annotations

import json
import signal
import threading
from pathlib import Path

import msgspec
import pytest
import zenoh
from helpers import (
    client_session,
    endpoint,
    free_port,
    launch,
    stop_launch,
    wait_until,
    write_pipeline,
)
from mcap.reader import make_reader

from beltgrip.hand import load_hand
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import (
    LR,
    HandCommand,
    HandState,
    Header,
    Image,
    NodeStatus,
    SimTruth,
)
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator

HAND = load_hand()


def answer(seq: int, stamp_ns: int) -> HandCommand:
    v = 8.0 if seq % 5 else 4.0  # varying, so a mis-paired command would show
    return HandCommand(Header(seq, stamp_ns), LR(0.1, -0.1), LR(-v, v), stamp_ns + 10**9)


def test_lockstep_node_matches_in_process(tmp_path: Path) -> None:
    sim_params = {"goal_deg": 6.0, "noise_sigma": 2.0, "depth": True}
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

    names = {
        topics.key("hand.state"): "state",
        topics.key("camera.color"): "color",
        topics.key("camera.depth"): "depth",
    }
    depths: dict[int, bytes] = {}

    def on_any(s) -> None:
        # one subscriber sees samples in arrival order (separate ones may run concurrently)
        name = names.get(str(s.key_expr))
        if name is not None:
            m = decode(HandState if name == "state" else Image, s.payload.to_bytes())
            with lock:
                order.append(f"{name}{m.header.seq}")
                if name == "depth":
                    depths.setdefault(m.header.seq, m.data)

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
        want_t, want_s, want_i, want_d = [], [], [], []
        while True:
            want_t.append(ref.truth())
            want_s.append(ref.hand_state())
            color, depth = ref.render()
            assert depth is not None
            want_i.append(color.data)
            want_d.append(depth.data)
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
            assert all(depths[k] == want_d[k] for k in range(n))
            # hand.state, then camera.depth, then camera.color for every frame: the
            # perception node uses a depth frame only if it is there when the colour
            # frame with its seq arrives
            for k in range(n):
                assert order.index(f"state{k}") < order.index(f"depth{k}")
                assert order.index(f"depth{k}") < order.index(f"color{k}")
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        if proc.poll() is None:
            proc.kill()


def test_lockstep_holds_frame_0_until_the_recorder_has_subscribed(tmp_path: Path) -> None:
    """The frame-0 handshake waits for the controller only; a recorder that subscribed
    after it missed frame 0 of every topic, and no loss counter saw it. The sim now holds
    frame 0 until each recorder of its pipeline reports `subscribed`: started 2 s after
    the sim (another host group), the recorder still gets every topic from seq 0."""
    rec_file = tmp_path / "late.mcap"
    params = {"object": "circle", "size": "small", "sim": {"goal_deg": 4.0},
              "first_command_timeout_s": 60.0}  # fmt: skip
    nodes = {
        "sim": {"type": "sim", "group": "robot", "params": params},
        "recorder": {"type": "recorder", "params": {"output": str(rec_file)}},
    }
    pipeline, port = write_pipeline(tmp_path, nodes)
    doc = json.loads(pipeline.read_text())
    doc["nodes"]["router"]["group"] = "robot"
    pipeline.write_text(json.dumps(doc))
    sim_proc = launch(pipeline, "--only", "robot")
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(sim_proc.stdout), daemon=True).start()
    session = client_session(port)
    pub = session.declare_publisher(
        topics.key("control.command"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    seen: list[int] = []

    def on_color(s) -> None:
        m = decode(Image, s.payload.to_bytes())
        if m.header.seq not in seen:
            seen.append(m.header.seq)
            pub.put(encode(answer(m.header.seq, m.header.stamp_ns)))

    sub = session.declare_subscriber(topics.key("camera.color"), on_color)
    # the sim's heartbeats: one counting a node.status it received shows the sim set up
    # and listening for its recorders, its frames free to flow were it not holding them
    sim_heard: list[int] = []
    status_sub = session.declare_subscriber(
        topics.key("node.status", node="sim"),
        lambda s: sim_heard.append(
            decode(NodeStatus, s.payload.to_bytes()).counters.get("received:node.status", 0)
        ),
    )
    rec_proc = None
    rec_lines: list[str] = []
    try:
        assert wait_until(lambda: any(n > 0 for n in sim_heard), 60), "".join(lines)
        assert seen == [], f"frames before the recorder subscribed: {seen}" + "".join(lines)
        rec_proc = launch(pipeline, "--only", "workstation")
        threading.Thread(target=lambda: rec_lines.extend(rec_proc.stdout), daemon=True).start()
        assert wait_until(lambda: sim_proc.poll() is not None, 90), "".join(lines)
        assert sim_proc.returncode == 0, "".join(lines)
        assert stop_launch(rec_proc, rec_lines) == 0, "".join(rec_lines)
        first: dict[str, int] = {}
        with rec_file.open("rb") as f:
            for _, channel, message in make_reader(f).iter_messages():
                if "/status" in channel.topic:
                    continue  # heartbeats carry their own node's seq
                seq = msgspec.msgpack.decode(message.data)["header"]["seq"]
                first[channel.topic] = min(seq, first.get(channel.topic, seq))
        assert {"camera/color", "hand/state", "sim/truth"} <= {t.split("/", 1)[1] for t in first}
        assert all(s == 0 for s in first.values()), first
    finally:
        sub.undeclare()
        status_sub.undeclare()
        session.close()
        for p in (sim_proc, rec_proc):
            if p is not None and p.poll() is None:
                p.kill()


def test_realtime_commands_as_on_the_bridge_a_forged_one_cannot_take_over(
    tmp_path: Path,
) -> None:
    """The real-time simulator used to keep the command with the highest header.seq, with
    no expiry by arrival: one forged command (seq = deadline = 2^62, fingers opening) was
    obeyed for ever and the square fell. Now the bridge's rule (beltgrip.validity):
    - alone, the forged command moves the hand for one arrival timeout (100 ms), then the
      hand holds: 2 s of frames later the square is still held, the fingers still;
    - the honest commands that follow it are obeyed (the newest received, whatever seq);
    - one stamped in the future is refused and counted."""
    params = {"object": "square", "size": "large", "clock": "realtime"}
    pipeline, port = write_pipeline(tmp_path, {"sim": {"type": "sim", "params": params}})
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    states: list[HandState] = []
    truths: list[SimTruth] = []
    status: list[NodeStatus] = []
    honest = threading.Event()
    lock = threading.Lock()
    session = client_session(port)
    pub = session.declare_publisher(
        topics.key("control.command"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    belts = LR(-3.0, 3.0)  # what the honest commands ask: the object turns slowly

    def on_state(s) -> None:
        m = decode(HandState, s.payload.to_bytes())
        with lock:
            states.append(m)
        if honest.is_set():  # answer each frame, as a controller does
            h = m.header
            pub.put(encode(HandCommand(h, LR(0.0, 0.0), belts, h.stamp_ns + 10**8)))

    def on_truth(s) -> None:
        with lock:
            truths.append(decode(SimTruth, s.payload.to_bytes()))

    def on_status(s) -> None:
        with lock:
            status.append(decode(NodeStatus, s.payload.to_bytes()))

    subs = [
        session.declare_subscriber(topics.key("hand.state"), on_state),
        session.declare_subscriber(topics.key("sim.truth"), on_truth),
        session.declare_subscriber(topics.key("node.status", node="sim"), on_status),
    ]

    def latest() -> HandState:
        with lock:
            return states[-1]

    def forged() -> HandCommand:
        h = latest().header
        opening = LR(-HAND.finger.max_vel_mm_s, HAND.finger.max_vel_mm_s)
        return HandCommand(Header(2**62, h.stamp_ns), opening, LR(0.0, 0.0), 2**62)

    try:
        assert wait_until(lambda: len(states) > 10, 60), lines
        pub.put(encode(forged()))
        k0 = latest().header.seq
        frames_2s = int(2.0 / SimParams().control_period_s)
        assert wait_until(
            lambda: latest().header.seq >= k0 + frames_2s or proc.poll() is not None, 60
        )
        with lock:
            assert truths[-1].status == "running", (truths[-1], lines)
            fv = states[-1].finger_vel_mm_s  # held (the model's residue: ~1e-11 mm/s)
            assert abs(fv.left) < 0.01 and abs(fv.right) < 0.01, states[-1]
        pub.put(encode(forged()))
        honest.set()

        def obeyed() -> bool:
            v = latest().belt_vel_mm_s
            return abs(v.left - belts.left) < 0.1 and abs(v.right - belts.right) < 0.1

        assert wait_until(obeyed, 30), (latest(), lines)
        h = latest().header
        pub.put(encode(HandCommand(Header(h.seq, 2**62), LR(0.0, 0.0), LR(3.0, -3.0), 2**62)))
        assert wait_until(
            lambda: any(st.counters.get("commands_rejected", 0) >= 1 for st in list(status)), 30
        ), lines
        with lock:  # the refused command never turned the belts its way
            after = [s.belt_vel_mm_s for s in states if s.header.seq > h.seq]
        assert after and all(v.left < 0 < v.right for v in after), after
        with lock:
            assert truths[-1].status == "running", truths[-1]
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    assert any("command refused: stamped" in x for x in lines), lines


def test_frames_refuse_a_clock_offset_with_the_hand_state_published() -> None:
    """hil_sim moves its stamps onto the bus clock and leaves the hand state to the motor
    bridge. A source that also published the simulator's state with an offset would
    publish command times on another clock than the state's stamp (restamp leaves them),
    so Frames refuses the offset by name; without the state it is taken."""
    from beltgrip.bus.runtime import BusConfig, NodeContext, zenoh_config
    from beltgrip.nodes.sim import Frames

    session = zenoh.open(zenoh_config(BusConfig(mode="peer", listen=(endpoint(free_port()),))))
    ctx = NodeContext("frames-test", session, "", HAND, None)
    try:
        sim = Simulator(HAND, sample("circle"), SimParams(), seed=0)
        with_state = Frames(ctx, sim, 1, paced_by_consumers=False)
        with pytest.raises(ValueError, match="command times would be on another clock"):
            with_state.offset_ns = 10**18
        assert with_state.offset_ns == 0
        without = Frames(ctx, sim, 1, paced_by_consumers=False, with_state=False)
        without.offset_ns = 10**18
        assert without.offset_ns == 10**18
    finally:
        ctx.close()
        session.close()
