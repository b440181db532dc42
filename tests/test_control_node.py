"""The controller node over Zenoh gives the same commands as the Controller in-process."""

from __future__ import annotations

import signal
import threading
from pathlib import Path

from helpers import client_session, launch, stop_launch, wait_matched, wait_until, write_pipeline
from test_control_controller import hand_state, observation, rect

from beltgrip.control.controller import Controller, ControllerParams
from beltgrip.hand import load_hand
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import ControllerState, Goal, HandCommand, Header, NodeStatus


def test_node_matches_in_process_and_holds_on_silence(tmp_path: Path) -> None:
    # state_wait_s: the node holds an observation until a hand state as new arrives (its
    # rule, nodes/controller.py); long here, so each frame pairs with its own state
    # whichever sample the bus delivers first, without the test sleeping between them
    params = {
        "method": "proposed",
        "observation_timeout_s": 0.3,
        "tick_s": 0.05,
        "state_wait_s": 10.0,
    }
    pipeline, port = write_pipeline(tmp_path, {"ctrl": {"type": "controller", "params": params}})
    proc = launch(pipeline)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    cmds: list[HandCommand] = []
    states: list[ControllerState] = []
    lock = threading.Lock()

    def on_cmd(sample) -> None:
        with lock:
            cmds.append(decode(HandCommand, sample.payload.to_bytes()))

    def on_state(sample) -> None:
        with lock:
            states.append(decode(ControllerState, sample.payload.to_bytes()))

    session = client_session(port)
    try:
        subs = [
            session.declare_subscriber(topics.key("control.command"), on_cmd),
            session.declare_subscriber(topics.key("control.state"), on_state),
        ]
        pub_state = session.declare_publisher(topics.key("hand.state"))
        pub_obs = session.declare_publisher(topics.key("perception.object"))
        # The node is in its loop (subscribed) once it reports itself running.
        status: list[NodeStatus] = []
        subs.append(session.declare_subscriber(
            topics.key("node.status", node="ctrl"),
            lambda smp: status.append(decode(NodeStatus, smp.payload.to_bytes())),
        ))  # fmt: skip
        assert wait_until(lambda: any(st.state == "running" for st in status), 30), lines

        def heard(n: int) -> bool:
            """The node's heartbeat reports at least n hand states received."""
            return bool(status) and status[-1].counters.get("received:hand.state", 0) >= n

        # No observation yet: nothing to hold (the motor bridge keeps the hand still).
        assert not cmds

        frames = [
            (hand_state(k, b=(-0.1 * k, 0.1 * k), bv=(-5.0, 5.0)),
             observation(k, rect(0.3 + 0.012 * k), 0.012 * k))
            for k in range(8)
        ]  # fmt: skip
        pub_obs.put(b"\x00not a message")  # counted and dropped by the runtime
        # A new publisher's first samples can race its declaration through the router:
        # send the first hand state early (hand.state keeps only the latest anyway).
        assert wait_matched(pub_state) and wait_matched(pub_obs), lines
        pub_state.put(encode(frames[0][0]))
        assert wait_until(lambda: heard(1), 30), lines
        for k, (hs, obs) in enumerate(frames):
            # the observation first: Zenoh orders samples per key, not across keys, and
            # the node waits for the frame's own state (state_wait_s above)
            pub_obs.put(encode(obs))
            pub_state.put(encode(hs))
            assert wait_until(
                lambda k=k: (
                    sum(c.header.seq == k and c.phase != "no_observation" for c in cmds) == 1
                ),
                10,
            ), lines
        ref = Controller(
            ControllerParams(method="proposed", observation_timeout_s=0.3), load_hand()
        )
        want = [ref.step(obs, hs) for hs, obs in frames]
        with lock:
            got_c = [c for c in cmds if c.phase != "no_observation"]
            got_s = [s for s in states if s.phase != "no_observation"]
        assert got_c == [w[0] for w in want]
        assert got_s == [w[1] for w in want]
        # silence: the watchdog holds (belts stopped, fingers held)
        assert wait_until(lambda: any(c.phase == "no_observation" for c in cmds), 5)
        hold = next(c for c in cmds if c.phase == "no_observation")
        assert (hold.finger_vel_mm_s.left, hold.belt_vel_mm_s.right) == (0.0, 0.0)
        # it answers no new frame: the last observation's seq, never a lock-step's next
        assert hold.header.seq == frames[-1][1].header.seq
        for s in subs:
            s.undeclare()
    finally:
        session.close()
        code = stop_launch(proc, lines)
        reader.join(2)
    assert code == 0, lines
    assert any("rejected bad message" in x for x in lines), lines


def test_node_refuses_goals_outside_the_workspace_counts_them_and_logs_once(
    tmp_path: Path,
) -> None:
    """A finite but absurd goal (x = 1e300 mm) was taken and the belts ran flat out. Now
    the node refuses it with the reason, keeps its goal (its next command is the default
    goal's), counts each refusal, logs only the first of a run, and keeps running."""
    pipeline, port = write_pipeline(tmp_path, {"ctrl": {"type": "controller"}})
    proc = launch(pipeline)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    cmds: list[HandCommand] = []
    status: list[NodeStatus] = []
    session = client_session(port)
    try:
        subs = [
            session.declare_subscriber(
                topics.key("control.command"),
                lambda s: cmds.append(decode(HandCommand, s.payload.to_bytes())),
            ),
            session.declare_subscriber(
                topics.key("node.status", node="ctrl"),
                lambda s: status.append(decode(NodeStatus, s.payload.to_bytes())),
            ),
        ]
        assert wait_until(lambda: any(s.state == "running" for s in status), 30), lines
        pub_goal = session.declare_publisher(topics.key("control.goal"))
        pub_state = session.declare_publisher(topics.key("hand.state"))
        pub_obs = session.declare_publisher(topics.key("perception.object"))
        # a new publisher's first samples can race its declaration through the router
        assert all(wait_matched(p) for p in (pub_goal, pub_state, pub_obs)), lines
        hs, obs = hand_state(0), observation(0, rect(0.3, c=(1.0, -43.0)), 0.0)
        pub_state.put(encode(hs))  # long before the observation it is paired with
        h = Header(seq=0, stamp_ns=0)
        absurd = [Goal(header=h, x_mm=1e300, y_mm=-41.0, theta_rad=0.0),
                  Goal(header=h, x_mm=0.0, y_mm=500.0, theta_rad=0.0)]  # fmt: skip

        def counted() -> dict[str, int]:
            c = status[-1].counters
            return {k: c.get(k, 0) for k in ("goals", "goals_rejected")}

        # one at a time: control.goal keeps only the latest sample (a newer goal replaces
        # one not yet handled); a goal is handled once it is counted, refused or taken
        for n, g in enumerate(absurd, 1):
            pub_goal.put(encode(g))
            assert wait_until(lambda n=n: sum(counted().values()) == n, 30), lines
        assert counted() == {"goals": 0, "goals_rejected": 2}, lines
        pub_obs.put(encode(obs))
        assert wait_until(lambda: any(c.header.seq == 0 for c in cmds), 10), lines
        want, _ = Controller(ControllerParams(), load_hand()).step(obs, hs)
        assert next(c for c in cmds if c.header.seq == 0) == want
        for s in subs:
            s.undeclare()
    finally:
        session.close()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
        reader.join(2)
    assert proc.returncode == 0, lines
    refused = [x for x in lines if "refused" in x]
    assert len(refused) == 1 and "x_mm = 1e+300 is outside" in refused[0], lines
