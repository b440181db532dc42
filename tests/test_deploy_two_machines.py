"""The two-machine deployment on one machine: pipelines/robot.toml and
pipelines/workstation.toml as two launches over loopback TCP, the robot's camera and
motors replaced by the hardware-in-the-loop simulator (simulated camera, emulated motors
on a pty driven by the real motor bridge). Frames flow robot -> workstation, commands
workstation -> robot, and stopping the workstation makes the robot hold the grasp."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import tomllib
from pathlib import Path

from helpers import client_session, endpoint, free_port, launch, wait_until

from beltgrip.bench.netns import hil_stand_in
from beltgrip.dynamixel.units import finger_current_limit_ma
from beltgrip.hand import DEFAULT_HAND_FILE, load_hand
from beltgrip.pipeline import PIPELINES_DIR, load_pipeline
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode
from beltgrip.schemas.messages import HandState, NodeStatus, SimTruth
from beltgrip.sim.model import FINGER_SERVO_ERROR_AT_LIMIT_MM

HAND = load_hand()
# The simulator's finger servo sits FINGER_SERVO_ERROR_AT_LIMIT_MM behind its reference at
# the force limit, i.e. at the bridge's finger current limit (beltgrip.sim.model,
# beltgrip.dynamixel.units.finger_current_limit_ma): mm of relaxation per mA of grip.
SAG_MM_PER_MA = FINGER_SERVO_ERROR_AT_LIMIT_MM / finger_current_limit_ma(HAND)


def _toml(name: str) -> dict:
    return tomllib.loads((PIPELINES_DIR / name).read_text())


def test_pipeline_files_pair_up() -> None:
    """robot.toml listens where workstation.toml connects; each node runs on one side."""
    robot, ws = load_pipeline("robot.toml"), load_pipeline("workstation.toml")
    assert set(robot.names("robot")) == {"router", "capture", "motor_bridge"} == set(robot.names())
    assert set(ws.names("workstation")) == {"router", "perception", "controller", "recorder"}
    assert set(ws.names()) == set(ws.names("workstation"))
    listen = robot.params["router"].listen
    assert listen == ["tcp/0.0.0.0:7447"]  # reachable from the network
    remote = ws.params["router"].zenoh["connect/endpoints"]
    assert [e.rsplit(":", 1)[1] for e in remote] == [e.rsplit(":", 1)[1] for e in listen]
    assert ws.params["router"].listen == ["tcp/127.0.0.1:7447"]  # workstation: loopback only
    assert robot.spec.namespace == ws.spec.namespace
    assert robot.hand_path() == ws.hand_path()
    assert robot.params["motor_bridge"].check_deadline  # stamps are the robot's clock


def _robot(folder: Path, port: int, link: str) -> Path:
    """robot.toml on loopback, the HIL simulator in place of the camera and the motors."""
    doc = _toml("robot.toml")
    doc["hand"] = str(DEFAULT_HAND_FILE)
    doc["bus"]["connect"] = [endpoint(port)]
    nodes = doc["nodes"]
    nodes["router"]["params"]["listen"] = [endpoint(port)]
    del nodes["capture"]
    nodes["hil"] = hil_stand_in(link)
    nodes["motor_bridge"]["params"].update(port=link, port_wait_s=30.0)
    # This machine is shared with other work: pipeline latency can exceed the commands'
    # 100 ms validity here, and whether it does is not what this test checks. The arrival
    # watchdog, which makes the hold, applies either way.
    nodes["motor_bridge"]["params"]["check_deadline"] = False
    path = folder / "robot.json"
    path.write_text(json.dumps(doc))
    return path


def _workstation(folder: Path, port: int, robot_port: int) -> Path:
    doc = _toml("workstation.toml")
    doc["hand"] = str(DEFAULT_HAND_FILE)
    doc["bus"]["connect"] = [endpoint(port)]
    router = doc["nodes"]["router"]["params"]
    router["listen"] = [endpoint(port)]
    router["zenoh"]["connect/endpoints"] = [endpoint(robot_port)]
    doc["nodes"]["recorder"]["params"]["output"] = str(folder / "ws.mcap")
    path = folder / "workstation.json"
    path.write_text(json.dumps(doc))
    return path


def _collect(proc: subprocess.Popen[str]) -> list[str]:
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    return lines


def _width(s: HandState) -> float:
    return s.finger_pos_mm.right - s.finger_pos_mm.left


def test_robot_and_workstation_launches(tmp_path: Path) -> None:
    robot_port, ws_port = free_port(), free_port()
    robot_file = _robot(tmp_path, robot_port, str(tmp_path / "motors.pty"))
    ws_file = _workstation(tmp_path, ws_port, robot_port)
    robot = launch(robot_file, "--only", "robot")
    robot_log = _collect(robot)
    ws: subprocess.Popen[str] | None = None
    ws_log: list[str] = []
    states: list[HandState] = []
    truths: list[SimTruth] = []
    status: dict[str, NodeStatus] = {}
    lock = threading.Lock()

    def on_state(s) -> None:
        with lock:
            states.append(decode(HandState, s.payload.to_bytes()))

    def on_truth(s) -> None:
        with lock:
            truths.append(decode(SimTruth, s.payload.to_bytes()))

    def on_status(s) -> None:
        m = decode(NodeStatus, s.payload.to_bytes())
        with lock:
            status[m.node] = m

    def counter(node: str, name: str) -> int:
        with lock:
            st = status.get(node)
            return st.counters.get(name, 0) if st else 0

    session = client_session(robot_port)  # an observer on the robot's side
    subs = [
        session.declare_subscriber(topics.key("hand.state"), on_state),
        session.declare_subscriber(topics.key("sim.truth"), on_truth),
        session.declare_subscriber(topics.wildcard("node.status"), on_status),
    ]
    try:
        # the robot side alone: motors up, frames published, nobody commanding
        assert wait_until(lambda: len(truths) > 5 and len(states) > 5, 60), robot_log
        ws = launch(ws_file, "--only", "workstation")
        ws_log = _collect(ws)
        # frames one way (the workstation's perception receives the robot's camera), commands
        # the other (the robot's bridge receives them, and the belts turn)
        assert wait_until(
            lambda: (
                counter("perception", "received:camera.color") > 20
                and counter("motor_bridge", "received:control.command") > 20
                and any(s.belt_vel_mm_s.left != 0.0 for s in states[-5:])
            ),
            60,
        ), (ws_log, robot_log)
        with lock:
            tr = truths[-1]
        assert tr.status == "running" and tr.contact_left and tr.contact_right, tr
        # stop the workstation: no more commands reach the robot
        ws.send_signal(signal.SIGINT)
        ws.wait(timeout=30)
        with lock:
            n_stop = len(states)
            width_at_stop = _width(states[-1])
            grip_ma = [max(abs(s.current_ma[k]) for s in states[-10:]) for k in (0, 1)]
        holding0 = counter("motor_bridge", "cycles_holding")
        # within the bridge's 100 ms watchdog the belts stop; then the hold must last
        assert wait_until(lambda: states[-1].belt_vel_mm_s.left == 0.0, 10), states[-1]
        with lock:
            n_held = len(states)
        assert wait_until(lambda: len(states) > n_held + 100, 10)  # ~1 s of motor reads
        assert wait_until(lambda: counter("motor_bridge", "cycles_holding") > holding0 + 50, 5)
        with lock:
            after = states[n_held:]
            during = states[n_stop:]
            tr = truths[-1]
        assert all(s.belt_vel_mm_s.left == s.belt_vel_mm_s.right == 0.0 for s in after)
        assert all(s.finger_vel_mm_s.left == s.finger_vel_mm_s.right == 0.0 for s in after[-20:])
        # fingers do not open: at most by the finger servo's position error at the grip
        # force (the bridge holds at the measured position, the servo sat behind its
        # reference by F x SAG_MM_PER_N), plus a pulse of each encoder
        relax = sum(abs(i) for i in grip_ma[:2]) * SAG_MM_PER_MA + 0.002
        assert max(_width(s) for s in during) <= width_at_stop + relax, (width_at_stop, relax)
        assert all(s.torque_enabled for s in after)
        assert tr.status == "running" and tr.contact_left and tr.contact_right, tr
        for s in subs:
            s.undeclare()
    finally:
        session.close()
        if ws is not None and ws.poll() is None:
            ws.kill()
        robot.send_signal(signal.SIGINT)
        robot.wait(timeout=30)
    assert ws.returncode == 0, ws_log
    assert robot.returncode == 0, robot_log
