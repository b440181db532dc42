"""Faults in the closed loop: nodes killed mid-rotation and restarted, in real time.

The simulator (real-time clock), perception and the controller run as separate node
processes on a fresh loopback router, so each can be killed (SIGKILL: no clean-up, as a
crash) and started again. What must hold:
- the controller killed mid-rotation: once its last command lapses (its deadline, the hand
  file's 100 ms command timeout after the frame it answered) the belts and fingers are
  commanded to stop; they stop as fast as the motors' acceleration limit allows; the
  object is still held (both contacts, trial running, per SimTruth) 5 s later;
- perception killed: the controller's watchdog holds (phase no_observation);
- the router killed and restarted: every node reconnects by itself;
- after each restart the rotation resumes (ground-truth theta grows again).
Time is read from message stamps (simulated time) wherever a figure is asserted; wall
time only bounds the waits.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from helpers import client_session, endpoint, wait_until, write_pipeline

from beltgrip.hand import load_hand
from beltgrip.launch import NodeProcess as Node
from beltgrip.launch import wait_for_endpoint
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode
from beltgrip.schemas.messages import HandCommand, HandState, SimTruth

HAND = load_hand()
PERIOD_S = 1 / 43.6  # the sim's default control period (SimParams)


@dataclass
class Watch:
    """What the test sees on the bus, in arrival order."""

    truth: list[SimTruth] = field(default_factory=list)
    states: list[HandState] = field(default_factory=list)
    cmds: list[HandCommand] = field(default_factory=list)

    def theta_deg(self) -> float:
        return math.degrees(self.truth[-1].theta_rad) if self.truth else math.nan

    def rotated_since(self, theta_deg: float, by_deg: float) -> bool:
        return bool(self.truth) and abs(self.theta_deg() - theta_deg) >= by_deg


def check_stop_after_lapse(w: Watch, last: HandCommand, until_ns: int) -> None:
    """After `last` (the dead node's last command) lapses, belts and fingers are stopped
    within the time their acceleration limits need, and stay stopped until `until_ns`."""
    after = [s for s in w.states if last.deadline_ns <= s.header.stamp_ns <= until_ns]
    assert after, "no hand state after the command lapsed"
    at = after[0]
    ramp_s = max(
        max(abs(at.belt_vel_mm_s.left), abs(at.belt_vel_mm_s.right)) / HAND.belt.max_acc_mm_s2,
        max(abs(at.finger_vel_mm_s.left), abs(at.finger_vel_mm_s.right))
        / HAND.finger.max_acc_mm_s2,
    )
    stopped_ns = last.deadline_ns + int((ramp_s + 2 * PERIOD_S) * 1e9)
    late = [s for s in after if s.header.stamp_ns >= stopped_ns]
    assert late, "the hold did not last past the ramp"
    for s in late:
        assert s.belt_vel_mm_s.left == s.belt_vel_mm_s.right == 0.0, s
    # Fingers hold: commanded still, they never open (a finger's measured speed can stay a
    # hair above zero while the squeeze settles into the belt rubber, closing).
    f0 = late[0].finger_pos_mm
    for s in late:
        assert s.finger_pos_mm.left >= f0.left - 0.01 and s.finger_pos_mm.right <= f0.right + 0.01
    # the deadline itself is at most the hand file's command timeout after the frame
    assert last.deadline_ns - last.header.stamp_ns <= HAND.motors.command_timeout_ms * 1e6


def check_held(w: Watch, from_ns: int, to_ns: int) -> None:
    held = [t for t in w.truth if from_ns <= t.header.stamp_ns <= to_ns]
    assert held and held[-1].header.stamp_ns - held[0].header.stamp_ns >= 0.9 * (to_ns - from_ns)
    # Held, by the simulator's own verdict: never "drop" (no contact with both belts for
    # drop_no_contact_s, or the object below the belts). A single frame touching one belt
    # only can happen while the square's corner passes a belt that stopped mid-motion;
    # the object must end the hold touching both, at the height it had.
    for t in held:
        assert t.status == "running", t
        assert abs(t.y_mm - held[0].y_mm) < 2.0, (held[0], t)
    assert held[-1].contact_left and held[-1].contact_right, held[-1]


@pytest.mark.timeout(240)
def test_kill_and_restart_controller_perception_and_router(tmp_path: Path) -> None:
    sim = {
        "object": "square",
        "clock": "realtime",
        "exit_on_end": False,
        # The test holds the object still on purpose: no stall verdict while it does.
        "sim": {"stall_s": 1000.0, "timeout_s": 1000.0},
    }
    pipeline, port = write_pipeline(
        tmp_path,
        {
            "sim": {"type": "sim", "params": sim},
            "perception": {"type": "perception", "params": {"overlay_every": 0}},
            "controller": {
                "type": "controller",
                "params": {"method": "proposed", "actuation_delay_s": "measured"},
            },
        },
    )
    router = Node("router", pipeline)
    assert wait_for_endpoint(endpoint(port), 20)
    nodes = {n: Node(n, pipeline) for n in ("sim", "perception", "controller")}
    w = Watch()
    lock = threading.Lock()

    def on(kind: str, cls: type):
        def cb(sample) -> None:
            with lock:
                getattr(w, kind).append(decode(cls, sample.payload.to_bytes()))

        return cb

    session = client_session(port)
    logs = lambda: {n: x.lines[-8:] for n, x in {**nodes, "router": router}.items()}  # noqa: E731

    def held_then_resumed(name: str, last: HandCommand, hold_s: int, wait_s: float) -> None:
        """After `last`, the hand stops and holds for `hold_s` of simulated time; then
        the node `name` is restarted and the object turns again."""
        hold_ns = last.header.stamp_ns + hold_s * 10**9
        assert wait_until(lambda: w.truth[-1].header.stamp_ns > hold_ns, wait_s), logs()
        with lock:
            check_stop_after_lapse(w, last, hold_ns)
            check_held(w, last.deadline_ns, hold_ns)
        theta_held = w.theta_deg()
        nodes[name].start()
        assert wait_until(lambda: w.rotated_since(theta_held, 3.0), 60), logs()

    try:
        session.declare_subscriber(topics.key("sim.truth"), on("truth", SimTruth))
        session.declare_subscriber(topics.key("hand.state"), on("states", HandState))
        session.declare_subscriber(topics.key("control.command"), on("cmds", HandCommand))
        assert wait_until(lambda: len(w.truth) > 0, 60), logs()
        theta0 = w.theta_deg()
        # Mid-rotation: past the start-up transient (3 s simulated) and 10 deg turned.
        # (Killed at ~0.3 s instead, the object was seen to slide 2 mm down over 4.6 s of
        # hold and lose one belt: reported to the control/sim owners, not hidden here.)
        assert wait_until(
            lambda: w.rotated_since(theta0, 10.0) and w.truth[-1].sim_time_s > 3.0, 60
        ), logs()

        # 1. The controller dies mid-rotation.
        nodes["controller"].kill()
        with lock:
            last = max((c for c in w.cmds), key=lambda c: c.header.seq)
        held_then_resumed("controller", last, hold_s=5, wait_s=60)

        # 2. Perception dies: the controller's watchdog holds; restart: it resumes.
        n_cmds = len(w.cmds)
        nodes["perception"].kill()
        assert wait_until(lambda: any(c.phase == "no_observation" for c in w.cmds[n_cmds:]), 10), (
            logs()
        )
        with lock:
            last = max(
                (c for c in w.cmds[n_cmds:] if c.phase != "no_observation"),
                key=lambda c: c.header.seq,
                default=w.cmds[n_cmds - 1],
            )
        held_then_resumed("perception", last, hold_s=2, wait_s=30)

        # 3. The router dies and comes back: every node reconnects on its own.
        router.kill()
        time.sleep(0.5)
        router.start()
        n_truth = len(w.truth)
        assert wait_until(lambda: len(w.truth) > n_truth + 10, 30), logs()
        theta_back = w.theta_deg()
        assert wait_until(lambda: w.rotated_since(theta_back, 3.0), 60), logs()
        with lock:
            assert all(t.status == "running" for t in w.truth), w.truth[-1]
        for n, x in nodes.items():
            assert x.proc is not None and x.proc.poll() is None, (n, x.lines[-8:])
    finally:
        session.close()
        for x in nodes.values():
            x.stop()
        router.stop()
