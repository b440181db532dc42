"""A stalled subscriber costs nothing but its own samples (issue 18, item 3).

Real node processes on fresh loopback routers; one subscriber is SIGSTOPped for
`STOP_S` (a stuck process: its socket fills, then the router's queue towards it) and
SIGCONTed. What is compared is the stop window against an equal window just before it,
in the same run, with a generous ratio (no absolute timing): on the topics' old QoS (all
BLOCK) the router waited on the stopped face, the publisher's `put` blocked, and the
publishing loop stood still for about a second (beltgrip/bench/stall.py, and the figures
in schemas/topics.py), so these windows fell to 0.23-0.46
of the one before.

- One machine: simulator (real-time clock), perception, controller, recorder. Perception
  stopped: the simulator's frames and hand state keep their rate on the bus, the
  recorder keeps recording the camera at its rate (counted from the file's receive
  times), and perception's losses are counted in its own NodeStatus (`lost:camera.color`).
- Robot/workstation: pipelines/robot.toml (hardware-in-the-loop simulator for the camera,
  the real motor bridge) and pipelines/workstation.toml, each with its own router.
  Workstation perception stopped: the robot host's loop keeps its rate (the bridge's hand
  state, the simulator's frames, seen on the robot's router).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh
from helpers import client_session, endpoint, free_port, wait_until, write_pipeline
from test_deploy_two_machines import _robot, _workstation

from beltgrip.launch import NodeProcess as Node
from beltgrip.launch import wait_for_endpoint
from beltgrip.recording.reader import McapFile
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode
from beltgrip.schemas.messages import NodeStatus

STOP_S = 3.0  # 2 s left too little margin on the two-router split (old QoS: 0.7)
# The stop window's count over the window before it. With this QoS runs measured 0.75 to
# 1.2 (the stopped process frees a core; the low end is other load on a shared machine);
# the old all-BLOCK QoS measured 0.23-0.33 (simulator), 0.38-0.42 (the bridge's state).
RATIO = 0.6


class Watch:
    """Arrival (wall) times of topics on one router, and the latest status per node."""

    def __init__(self, session: zenoh.Session, names: tuple[str, ...]) -> None:
        self.times: dict[str, list[float]] = {n: [] for n in names}
        self.status: dict[str, NodeStatus] = {}
        self._lock = threading.Lock()
        self._subs = [session.declare_subscriber(topics.key(n), self._arrival(n)) for n in names]
        self._subs.append(
            session.declare_subscriber(topics.wildcard("node.status"), self._on_status)
        )

    def _arrival(self, name: str) -> Callable[[zenoh.Sample], None]:
        def cb(_sample: zenoh.Sample) -> None:
            self.times[name].append(time.time())  # no decoding: a cheap, healthy consumer

        return cb

    def _on_status(self, sample: zenoh.Sample) -> None:
        m = decode(NodeStatus, sample.payload.to_bytes())
        with self._lock:
            self.status[m.node] = m

    def counter(self, node: str, name: str) -> int:
        with self._lock:
            st = self.status.get(node)
            return st.counters.get(name, 0) if st else 0

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def windows(times: list[float], t_stop: float) -> tuple[int, int]:
    """Counts in [t_stop - STOP_S, t_stop) and [t_stop, t_stop + STOP_S)."""
    before = sum(t_stop - STOP_S <= t < t_stop for t in times)
    during = sum(t_stop <= t < t_stop + STOP_S for t in times)
    return before, during


def assert_kept(t_stop: float, **series: list[float]) -> None:
    """Each series (arrival times) kept its rate through the stop window."""
    found = {what: windows(times, t_stop) for what, times in series.items()}
    print(found)
    for what, (before, _during) in found.items():
        assert before > 10, f"{what}: only {before} in the window before the stop"
    bad = {w: c for w, c in found.items() if c[1] < RATIO * c[0]}
    assert not bad, f"(window before the stop, stop window): {bad}"


def stop_for(node: Node) -> float:
    """SIGSTOP `node` for STOP_S, then SIGCONT; returns the wall time of the stop."""
    assert node.proc is not None
    t_stop = time.time()
    node.proc.send_signal(signal.SIGSTOP)
    try:
        time.sleep(STOP_S)
    finally:
        node.proc.send_signal(signal.SIGCONT)
    return t_stop


def logs(nodes: dict[str, Node]) -> dict[str, list[str]]:
    return {n: x.lines[-8:] for n, x in nodes.items()}


@pytest.mark.timeout(240)
def test_stopped_perception_stalls_neither_the_simulator_nor_the_recorder(tmp_path: Path) -> None:
    sim = {
        "object": "square",
        "clock": "realtime",
        "exit_on_end": False,
        "sim": {"stall_s": 1000.0, "timeout_s": 1000.0},  # stopped perception: no verdict
    }
    out = tmp_path / "rec.mcap"
    pipeline, port = write_pipeline(
        tmp_path,
        {
            "sim": {"type": "sim", "params": sim},
            "perception": {"type": "perception", "params": {"overlay_every": 0}},
            "controller": {"type": "controller", "params": {"method": "proposed"}},
            "recorder": {"type": "recorder", "params": {"output": str(out)}},
        },
    )
    nodes = {"router": Node("router", pipeline)}
    assert wait_for_endpoint(endpoint(port), 20)
    nodes |= {n: Node(n, pipeline) for n in ("recorder", "perception", "controller", "sim")}
    session = client_session(port)
    w = Watch(session, ("camera.color", "hand.state"))
    try:
        assert wait_until(
            lambda: (
                w.counter("perception", "received:camera.color") > 20
                and w.counter("controller", "published:control.command") > 20
                and w.counter("recorder", "recorded:" + topics.key("camera.color")) > 20
            ),
            90,
        ), logs(nodes)
        time.sleep(STOP_S + 0.5)  # a full window of the healthy loop before the stop
        lost0 = w.counter("perception", "lost:camera.color")
        t_stop = stop_for(nodes["perception"])
        time.sleep(0.2)  # the last samples of the stop window on their way
        assert_kept(t_stop, sim_frames=w.times["camera.color"], sim_state=w.times["hand.state"])
        # perception resumes, and says what it lost while it was stopped
        got = w.counter("perception", "received:camera.color")
        assert wait_until(
            lambda: (
                w.counter("perception", "lost:camera.color") > lost0
                and w.counter("perception", "received:camera.color") > got
            ),
            20,
        ), (w.status.get("perception"), logs(nodes))
        nodes["recorder"].stop()
        assert nodes["recorder"].proc.returncode == 0, logs(nodes)
    finally:
        w.close()
        session.close()
        for n in ("sim", "controller", "perception", "recorder", "router"):
            nodes[n].stop()
    with McapFile(out) as f:
        recorded = [
            m.log_time / 1e9 for m in f.messages() if m.channel.topic_name == "camera.color"
        ]
    assert_kept(t_stop, recorded_frames=recorded)


@pytest.mark.timeout(240)
def test_stalled_workstation_subscriber_does_not_stall_the_robot(tmp_path: Path) -> None:
    robot_port, ws_port = free_port(), free_port()
    robot_file = _robot(tmp_path, robot_port, str(tmp_path / "motors.pty"))
    ws_file = _workstation(tmp_path, ws_port, robot_port)
    nodes = {"robot.router": Node("router", robot_file)}
    assert wait_for_endpoint(endpoint(robot_port), 20)
    nodes |= {f"robot.{n}": Node(n, robot_file) for n in ("hil", "motor_bridge")}
    nodes["ws.router"] = Node("router", ws_file)
    assert wait_for_endpoint(endpoint(ws_port), 20)
    nodes |= {f"ws.{n}": Node(n, ws_file) for n in ("recorder", "perception", "controller")}
    session = client_session(robot_port)  # an observer on the robot's side
    w = Watch(session, ("camera.color", "hand.state"))
    try:
        assert wait_until(
            lambda: (
                w.counter("perception", "received:camera.color") > 20
                and w.counter("motor_bridge", "received:control.command") > 20
            ),
            90,
        ), logs(nodes)
        time.sleep(STOP_S + 0.5)
        lost0 = w.counter("perception", "lost:camera.color")
        t_stop = stop_for(nodes["ws.perception"])
        time.sleep(0.2)
        assert_kept(t_stop, bridge_state=w.times["hand.state"], hil_frames=w.times["camera.color"])
        assert wait_until(lambda: w.counter("perception", "lost:camera.color") > lost0, 20), (
            w.status.get("perception"),
            logs(nodes),
        )
    finally:
        w.close()
        session.close()
        for n in reversed(list(nodes)):
            nodes[n].stop()
