"""Bad input over the bus: a rogue publisher and bad commands, against real node processes.

- A rogue session sends garbage on every topic of the table (empty, random bytes, bytes
  msgpack never uses, another message type, wrong field types, an invariant broken, a
  10 000-deep nesting, 2 MB of noise). Every node keeps running, every garbage sample a
  node subscribes to is counted in its `rejected:<topic>` counter, and none is handled.
- Commands that are non-finite, late or from the future never reach the (emulated)
  motors; an out-of-range one reaches them clamped to the hand file's limits.
"""

from __future__ import annotations

import math
import random
import struct
import threading
import time
from pathlib import Path

import msgpack
import zenoh
from helpers import (
    RX_TIMEOUT_MS,
    client_session,
    launch,
    stop_launch,
    wait_matched,
    wait_until,
    write_pipeline,
)

from beltgrip.hand import load_hand
from beltgrip.schemas import topics
from beltgrip.schemas.codec import MessageError, decode, encode
from beltgrip.schemas.messages import LR, Goal, HandCommand, HandState, Header, NodeStatus

HAND = load_hand()
SUBSCRIBED = {
    "perception": ("camera.color", "camera.depth", "camera.info", "control.state"),
    "controller": ("hand.state", "control.goal", "perception.object"),
    "motors": ("control.command",),
}

EMULATED_MOTORS = {"emulate": True, "rx_timeout_ms": RX_TIMEOUT_MS}


def garbage(topic_name: str) -> list[bytes]:
    """Payloads that are not a valid message of `topic_name`'s type."""
    rng = random.Random(topic_name)
    other = Goal(header=Header(seq=1, stamp_ns=1), x_mm=0.0, y_mm=0.0, theta_rad=0.0)
    wrong_type = encode(other) if topics.topic(topic_name).type is not Goal else b"\x80"
    return [
        b"",
        rng.randbytes(64),
        b"\xc1",  # a byte msgpack never uses
        wrong_type,  # a valid message of another type
        msgpack.packb({"header": "not a header"}),
        msgpack.packb({"header": {"seq": -1, "stamp_ns": 0}}),  # invariant broken
        b"\x91" * 10_000 + b"\xc0",  # arrays nested 10 000 deep
        rng.randbytes(2_000_000),
    ]


def statuses(session) -> dict[str, NodeStatus]:
    got: dict[str, NodeStatus] = {}

    def on(sample) -> None:
        try:
            st = decode(NodeStatus, sample.payload.to_bytes())
        except MessageError:
            return  # the rogue's own garbage on node.status
        got[st.node] = st

    session.declare_subscriber(topics.wildcard("node.status"), on)
    return got


def test_rogue_publisher_on_every_topic_is_counted_and_survived(tmp_path: Path) -> None:
    pipeline, port = write_pipeline(
        tmp_path,
        {
            "perception": {"type": "perception"},
            "controller": {"type": "controller"},
            "motors": {
                "type": "motor_bridge",
                "params": {"emulate": True, "rx_timeout_ms": RX_TIMEOUT_MS},
            },
            "recorder": {"type": "recorder", "params": {"output": str(tmp_path / "rogue.mcap")}},
        },
    )
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    session = client_session(port)
    try:
        st = statuses(session)
        nodes = ("perception", "controller", "motors", "recorder")
        # every node past its first heartbeat ("starting") is in its loop, subscribed
        assert wait_until(lambda: all(n in st and st[n].header.seq >= 3 for n in nodes), 40), lines
        sent = 0
        for name in topics.TOPICS:
            key = topics.key(name, node="rogue") if "*" in topics.topic(name).key else None
            for payload in garbage(name):
                # BLOCK, as every topic of ours: Zenoh's default for put drops samples
                # when the link is congested, and 2 MB ones congest a slow machine's
                session.put(
                    key or topics.key(name),
                    payload,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
                sent += 1
        want = {n: {f"rejected:{t}": len(garbage(t)) for t in ts} for n, ts in SUBSCRIBED.items()}

        def counted() -> bool:
            return all(
                all(st[n].counters.get(c, 0) == k for c, k in cs.items()) for n, cs in want.items()
            )

        assert wait_until(counted, 30), ({n: st[n].counters for n in want}, lines[-20:])
        # nothing handled: no garbage reached a node's loop as a message
        for n, ts in SUBSCRIBED.items():
            for t in ts:
                assert st[n].counters.get(f"received:{t}", 0) == 0 or t in (
                    "hand.state",  # the motors' own states reach the controller
                    "control.command",  # and the controller's holds the motors
                    "control.state",
                ), (n, t, st[n].counters)
        seqs = {n: st[n].header.seq for n in nodes}
        assert wait_until(lambda: all(st[n].header.seq > seqs[n] + 1 for n in nodes), 10)
        assert all(st[n].state == "running" for n in nodes), st
        assert proc.poll() is None
    finally:
        session.close()
        rc = stop_launch(proc, lines)
    assert rc == 0, lines[-30:]
    assert not [x for x in lines if "Traceback" in x], lines


def _cmd(stamp_ns: int, deadline_ns: int, belt: float = 10.0, finger: float = 0.0) -> HandCommand:
    return HandCommand(
        header=Header(seq=1, stamp_ns=stamp_ns),
        finger_vel_mm_s=LR(-finger, finger),
        belt_vel_mm_s=LR(-belt, belt),
        deadline_ns=deadline_ns,
    )


def nan_command_bytes() -> bytes:
    """A HandCommand's bytes with a NaN belt velocity (cannot be built, only forged)."""
    raw = msgpack.unpackb(encode(_cmd(time.time_ns(), time.time_ns() + 10**8)))
    raw["belt_vel_mm_s"]["right"] = math.nan
    data = msgpack.packb(raw)
    assert struct.pack(">d", math.nan) in data
    return data


def test_bad_commands_never_reach_the_motors(tmp_path: Path) -> None:
    pipeline, port = write_pipeline(
        tmp_path,
        {
            "motors": {
                "type": "motor_bridge",
                "params": {"emulate": True, "rx_timeout_ms": RX_TIMEOUT_MS},
            }
        },
    )
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    states: list[HandState] = []
    session = client_session(port)
    try:
        st = statuses(session)
        session.declare_subscriber(
            topics.key("hand.state"),
            lambda s: states.append(decode(HandState, s.payload.to_bytes())),
        )
        pub = session.declare_publisher(
            topics.key("control.command"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        assert wait_until(lambda: len(states) > 5 and "motors" in st, 30), lines
        assert wait_matched(pub), lines

        def stream(make, seconds: float = 0.4) -> None:
            t0 = time.monotonic()
            while time.monotonic() - t0 < seconds:
                pub.put(make())
                time.sleep(0.01)

        now = time.time_ns
        stream(nan_command_bytes)  # non-finite: refused by the decoder
        stream(lambda: encode(_cmd(now() - 10**9, now() - 10**8)))  # late: past its deadline
        stream(lambda: encode(_cmd(now() + 10**10, now() + 10**10 + 10**8)))  # future
        n_bad = len(states)
        time.sleep(0.2)
        moved = [s for s in states[:n_bad] if s.belt_vel_mm_s != LR(0.0, 0.0)]
        assert not moved, moved[0]
        assert all(s.finger_vel_mm_s == LR(0.0, 0.0) for s in states[:n_bad])
        # out of range: reaches the motors clamped to the hand file's limits
        n0 = len(states)
        stream(lambda: encode(_cmd(now(), now() + 10**8, belt=1e6, finger=1e6)), 1.5)
        ranged = states[n0:]
        assert max(s.belt_vel_mm_s.right for s in ranged) > 0.5 * HAND.belt.max_vel_mm_s
        for s in ranged:
            assert abs(s.belt_vel_mm_s.left) <= HAND.belt.max_vel_mm_s + 1.0
            assert abs(s.finger_vel_mm_s.right) <= HAND.finger.max_vel_mm_s + 0.1
            width = s.finger_pos_mm.right - s.finger_pos_mm.left
            assert HAND.geometry.min_width_mm - 0.1 <= width <= HAND.geometry.max_width_mm + 0.1
        c = st["motors"]
        assert wait_until(lambda: st["motors"].header.seq > c.header.seq, 3)
        counters = st["motors"].counters
        assert counters.get("rejected:control.command", 0) >= 10  # the NaN ones
        assert counters.get("commands_rejected", 0) >= 10  # the future ones
        assert any("in the future" in x for x in lines), lines
        assert proc.poll() is None
    finally:
        session.close()
        rc = stop_launch(proc, lines)
    assert rc == 0, lines[-30:]
