"""The hil_sim node over Zenoh, with the real motor_bridge node on its pty, gives the same
frames and truth as HilSim with a MotorBridge in-process, and stamps on the bus clock."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from helpers import client_session, launch, stop_launch, wait_until, write_pipeline

from beltgrip.dynamixel.bridge import MotorBridge
from beltgrip.dynamixel.bus import SdkBus
from beltgrip.dynamixel.hil import HilSim
from beltgrip.hand import load_hand
from beltgrip.nodes.hil_sim import Params
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode
from beltgrip.schemas.messages import HandState, Image, NodeStatus, SimTruth
from beltgrip.sim.objects import sample
from beltgrip.sim.realtime import WorldTiming
from beltgrip.sim.simulator import SimParams, Simulator

HAND = load_hand()
N = 25  # frames compared
SIM = {"noise_sigma": 2.0}


def in_process() -> tuple[dict[int, bytes], dict[int, SimTruth], HandState]:
    """Same start, motors held by the bridge (no command): frames 0..N, each period in
    the node's parts."""
    sim = Simulator(HAND, sample("circle", "small"), SimParams(**SIM), seed=3)
    images, truths = {}, {}
    with HilSim(HAND, sim) as hil:
        bus = SdkBus(hil.port, HAND.motors.baud)
        bridge = MotorBridge(bus, HAND)
        first = bridge.start()
        bridge.cycle()
        part = hil.part_steps(Params().part_ms)
        for k in range(N + 1):
            while k and not hil.step_part(part):
                pass
            images[k] = sim.render()[0].data
            truths[k] = sim.truth()
        bus.close()
    return images, truths, first


def _run_hil(
    tmp_path: Path,
    hil: dict,
    on: dict[str, Callable[[Any], None]],
    done: Callable[[], bool],
) -> list[str]:
    """The hil_sim node (`hil`, its port link made here) with the real motor_bridge node
    on its pty, launched; `on`: key -> callback, subscribed from a client session until
    `done` (asserted within 60 s); then stopped with SIGINT. The launcher's lines, after
    its exit status 0 is asserted."""
    link = str(tmp_path / "motors.pty")
    bridge = {"port": link, "port_wait_s": 30.0}  # the SDK's rx timeout: a loaded machine
    pipeline, port = write_pipeline(
        tmp_path,
        {
            "hil": {"type": "hil_sim", "params": {**hil, "port_link": link}},
            "motors": {"type": "motor_bridge", "params": bridge},
        },
    )
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    session = client_session(port)
    subs = [session.declare_subscriber(key, cb) for key, cb in on.items()]
    try:
        assert wait_until(done, 60), lines
        for sub in subs:
            sub.undeclare()
    finally:
        session.close()
        code = stop_launch(proc, lines)
    assert code == 0, lines
    return lines


def test_node_matches_in_process(tmp_path: Path) -> None:
    hil = {"object": "circle", "size": "small", "seed": 3, "sim": SIM,
           "exit_on_end": False,
           # the schedule kept however late a frame is, so the stamps below are exact
           "max_lag_frames": 0.0,
           # frame 0 waits until this test's subscribers are surely declared (loaded CI)
           "start_delay_s": 3.0}  # fmt: skip
    t_start_ns = time.time_ns()
    images: dict[int, Image] = {}
    truths: dict[int, SimTruth] = {}
    states: list[HandState] = []
    lock = threading.Lock()

    def keep(store: dict, cls: type):
        def on(s) -> None:
            m = decode(cls, s.payload.to_bytes())
            with lock:
                store.setdefault(m.header.seq, m)

        return on

    def on_state(s) -> None:
        states.append(decode(HandState, s.payload.to_bytes()))

    lines = _run_hil(
        tmp_path,
        hil,
        {
            topics.key("camera.color"): keep(images, Image),
            topics.key("sim.truth"): keep(truths, SimTruth),
            topics.key("hand.state"): on_state,
        },
        lambda: len([k for k in truths if k > N]) > 0,
    )
    ref_images, ref_truths, ref_first = in_process()
    seqs = sorted(k for k in truths if k <= N)
    assert len(seqs) >= N // 2, (seqs, lines)  # the first few may precede the subscription
    # camera.color is a DROP topic (schemas/topics.py): Zenoh may drop a 1.2 MB frame for
    # a subscriber that falls behind, as designed (a fresh-clone suite once lacked the
    # image of a truth it had, 2026-12-24). Every frame that arrived must match.
    framed = [k for k in seqs if k in images]
    assert len(framed) >= N // 2, (framed, seqs, lines)
    for k in seqs:
        got, ref = truths[k], ref_truths[k]
        assert (got.x_mm, got.y_mm, got.theta_rad, got.status, got.contact_left) == (
            ref.x_mm, ref.y_mm, ref.theta_rad, ref.status, ref.contact_left
        ), k  # fmt: skip
    for k in framed:
        assert images[k].data == ref_images[k], f"frame {k} differs"
    # stamps: on CLOCK_REALTIME (bus_clock), frame k exactly k periods after frame 0
    k0, k1 = seqs[0], seqs[-1]
    t0 = truths[k0].header.stamp_ns - ref_truths[k0].header.stamp_ns
    assert t_start_ns < t0 < time.time_ns()
    assert truths[k1].header.stamp_ns - t0 == ref_truths[k1].header.stamp_ns
    kf = framed[-1]
    assert (images[kf].header.seq, images[kf].header.stamp_ns) == (kf, truths[kf].header.stamp_ns)
    # the bridge node read the simulator's grasp over the protocol, as in-process (the
    # held fingers stay within a pulse of it)
    pulse = HAND.finger.lead_mm / HAND.motor.pulses_per_rev
    assert states
    for a, b in ((states[0].finger_pos_mm, ref_first.finger_pos_mm),
                 (states[-1].finger_pos_mm, ref_first.finger_pos_mm)):  # fmt: skip
        assert abs(a.left - b.left) <= pulse and abs(a.right - b.right) <= pulse
    assert states[-1].torque_enabled and states[-1].belt_vel_mm_s.left == 0.0


def test_a_frame_late_beyond_the_lag_slips_the_schedule_by_the_excess() -> None:
    """nodes/hil_sim.frame_timing: early -> wait; late within the lag -> catch up (no wait,
    no slip); later -> the schedule moves on by the excess only; 0 never slips."""
    from beltgrip.nodes.hil_sim import frame_timing

    assert frame_timing(due_s=10.0, now_s=9.99, max_lag_s=0.046) == (pytest.approx(0.01), 0.0)
    assert frame_timing(10.0, 10.03, 0.046) == (0.0, 0.0)
    wait, slip = frame_timing(10.0, 10.5, 0.046)
    assert wait == 0.0 and slip == pytest.approx(0.454)
    assert frame_timing(10.0, 10.5, 0.0) == (0.0, 0.0)


def test_a_part_of_no_length_is_refused_by_name() -> None:
    for bad in (0.0, -5.0, float("nan")):
        with pytest.raises(ValueError, match="part_ms must be > 0"):
            Params(part_ms=bad)
    assert Params(part_ms=100.0).part_ms == 100.0  # longer than a period: one part a period


def test_a_simulator_that_cannot_keep_real_time_slows_its_world(tmp_path: Path) -> None:
    """Through the node, with the real bridge: a period no machine can simulate and
    render a noisy 848x480 frame in (0.5 ms) makes every frame late. The node counts
    slips, and the stamps of consecutive frames then run further apart than a period
    (the world slowed), rather than falling ever further behind the wall clock."""
    sim = {**SIM, "control_period_s": 0.0005}
    truths: dict[int, int] = {}
    status: list[NodeStatus] = []
    lock = threading.Lock()

    def on_truth(s) -> None:
        m = decode(SimTruth, s.payload.to_bytes())
        with lock:
            truths[m.header.seq] = m.header.stamp_ns

    def on_status(s) -> None:
        m = decode(NodeStatus, s.payload.to_bytes())
        if m.node == "hil":
            with lock:
                status.append(m)

    lines = _run_hil(
        tmp_path,
        {"sim": sim, "exit_on_end": False, "start_delay_s": 3.0},
        {topics.key("sim.truth"): on_truth, topics.wildcard("node.status"): on_status},
        lambda: bool(status) and status[-1].counters.get("slips", 0) >= 5 and len(truths) > 20,
    )
    last = status[-1]
    assert last.counters["slipped_us"] > 0 and last.counters["slips"] >= 5
    # and it says so: the real-time factor on its status, the sentence in its log at stop
    world = WorldTiming.of_status(last.counters, last.gauges)
    assert world is not None and not world.kept_real_time, last
    assert 0 < world.real_time_factor < 1, world
    assert any("[hil] the simulated world fell behind real time" in ln for ln in lines), lines
    period_ns = int(sim["control_period_s"] * 1e9)
    with lock:
        gaps = [truths[k + 1] - truths[k] for k in sorted(truths) if k + 1 in truths]
    assert gaps and all(g >= period_ns for g in gaps)
    assert any(g > period_ns for g in gaps)  # a slip moved the stamps on
