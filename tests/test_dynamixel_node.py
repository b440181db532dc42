"""The motor_bridge node over Zenoh (emulated bus inside the node) gives the same states as
MotorBridge in-process under the same command stream, rejects bad commands, and holds
when the commands stop."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import zenoh
from helpers import (
    RX_TIMEOUT_MS,
    client_session,
    emulated_hand,
    launch,
    stop_launch,
    wait_matched,
    wait_until,
    write_pipeline,
)

from beltgrip.dynamixel.bridge import MotorBridge
from beltgrip.dynamixel.bus import SdkBus
from beltgrip.hand import load_hand
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import LR, HandCommand, HandState, Header, NodeStatus

HAND = load_hand()
STREAM_S = 0.6  # long enough for the fingers to reach their clamped top speed (0.17 s)
SETTLE_S = 20.0  # the most a loaded machine may take to get there or to hold


def command(seq: int, deadline_ns: int | None = None) -> HandCommand:
    now = time.time_ns()
    return HandCommand(
        header=Header(seq=seq, stamp_ns=now),
        finger_vel_mm_s=LR(100.0, -100.0),  # closing, far above the 6.8 mm/s limit
        belt_vel_mm_s=LR(-5.0, 5.0),
        deadline_ns=now + 10**9 if deadline_ns is None else deadline_ns,
    )


def in_process() -> tuple[HandState, HandState, HandState]:
    """The bridge in this process: its first state, its state once the fingers run at
    their clamped top speed under the command stream, and its state once it holds."""
    with emulated_hand((-20.0, 20.0)) as emu:
        bus = SdkBus(emu.port, HAND.motors.baud, rx_timeout_ms=RX_TIMEOUT_MS)
        # this loop sleeps 10 ms a cycle, so it is not a 100 Hz bridge: judged at the
        # rate it runs (a loaded machine must not make it a degraded bus)
        bridge = MotorBridge(bus, HAND, rate_hz=50.0)
        first = bridge.start()
        t0 = time.monotonic()
        seq = 0
        state = first
        speeds: list[float] = []
        # stream until the finger speed has stopped changing (top speed reached), however
        # slowly this machine runs; bounded so a bridge that never gets there fails
        while time.monotonic() - t0 < STREAM_S or not at_top_speed(speeds):
            assert time.monotonic() - t0 < SETTLE_S, speeds[-10:]
            seq += 1
            bridge.submit(command(seq))
            state = bridge.cycle().state or state
            speeds.append(state.finger_vel_mm_s.left)
            time.sleep(0.01)
        streaming = state
        t1 = time.monotonic()
        while not held(state):
            assert time.monotonic() - t1 < SETTLE_S, state
            state = bridge.cycle().state or state
            time.sleep(0.01)
        bus.close()
    return first, streaming, state


def at_top_speed(speeds: list[float]) -> bool:
    return len(speeds) >= 5 and speeds[-1] > 6.0 and len(set(speeds[-5:])) == 1


def held(s: HandState) -> bool:
    return s.belt_vel_mm_s == LR(0.0, 0.0) and s.finger_vel_mm_s == LR(0.0, 0.0)


def test_node_matches_in_process(tmp_path: Path) -> None:
    params = {"emulate": True, "rate_hz": 100.0, "rx_timeout_ms": RX_TIMEOUT_MS}
    pipeline, port = write_pipeline(
        tmp_path, {"motors": {"type": "motor_bridge", "params": params}}
    )
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    states: list[HandState] = []
    status: list[NodeStatus] = []
    session = client_session(port)
    try:
        subs = [
            session.declare_subscriber(
                topics.key("hand.state"),
                lambda s: states.append(decode(HandState, s.payload.to_bytes())),
            ),
            session.declare_subscriber(
                topics.key("node.status", node="motors"),
                lambda s: status.append(decode(NodeStatus, s.payload.to_bytes())),
            ),
        ]
        pub = session.declare_publisher(
            topics.key("control.command"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        assert wait_until(lambda: len(states) > 5, 30), lines
        assert wait_matched(pub), lines  # the node's command subscription has reached us
        first = states[0]
        pub.put(b"\x01 not a command")  # the runtime counts and drops it
        pub.put(encode(command(0, deadline_ns=0)))  # well-formed but no deadline: rejected
        ref_first, ref_streaming, ref_held = in_process()
        # stream until the node's fingers run at the in-process top speed (exact counts)
        t0 = time.monotonic()
        seq = 0
        while states[-1].finger_vel_mm_s != ref_streaming.finger_vel_mm_s:
            assert time.monotonic() - t0 < SETTLE_S, (states[-1], ref_streaming, lines)
            seq += 1
            pub.put(encode(command(seq)))
            time.sleep(0.01)
        streaming = states[-1]
        assert wait_until(lambda: held(states[-1]), SETTLE_S), (states[-1], lines)
        held_state = states[-1]
        assert wait_until(
            lambda: (
                status
                and status[-1].counters.get("commands_rejected", 0) == 1
                and status[-1].counters.get("rejected:control.command", 0) == 1
            ),
            5,
        ), (status[-1:], lines)
        # the bus timings are gauges and the cycle rate a rate, not counters
        assert wait_until(lambda: "cycles" in status[-1].rates_hz, 5), (status[-1:], lines)
        last_status = status[-1]
        assert last_status.rates_hz["cycles"] > 0
        assert last_status.gauges["read_us"] > 0 and last_status.gauges["write_us"] > 0
        assert not {"read_us", "write_us"} & set(last_status.counters)
        for s in subs:
            s.undeclare()
    finally:
        session.close()
        stop_launch(proc, lines)
    # Start-up state: same positions, torque on, no errors.
    assert first.finger_pos_mm == ref_first.finger_pos_mm == LR(-20.0, 20.0)
    assert first.torque_enabled and ref_first.torque_enabled
    # Under the stream: the clamped finger speed (an exact count of 0.229 rpm units) and
    # the commanded belt speed, identical on both paths.
    assert streaming.finger_vel_mm_s == ref_streaming.finger_vel_mm_s
    assert streaming.finger_vel_mm_s.left > 6.0 and streaming.finger_vel_mm_s.right < -6.0
    assert streaming.belt_vel_mm_s == ref_streaming.belt_vel_mm_s
    # After the commands stop: belts stopped and fingers held on both paths.
    assert held(held_state) and held(ref_held)
    assert proc.returncode == 0, lines
