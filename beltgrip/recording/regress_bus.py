"""`beltgrip regress --bus`: the replay of a recording through real processes (router,
perception and controller launched with the session's parameters, the recorded inputs
fed by `beltgrip replay --lockstep`), compared as the in-process replay is."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from beltgrip.bus.loopback import free_port
from beltgrip.bus.runtime import BusConfig, zenoh_config
from beltgrip.launch import wait_for_endpoint
from beltgrip.lockstep import WATCHDOG_PHASE
from beltgrip.recording.reader import open_recording
from beltgrip.recording.regress import (
    INPUTS,
    RegressError,
    SessionConfig,
    inventory,
    session_config,
)
from beltgrip.recording.regress_compare import COMPARED, RegressReport, Tolerances, compare_outputs
from beltgrip.schemas import topics
from beltgrip.schemas.codec import MessageError, decode
from beltgrip.schemas.messages import HandCommand, NodeStatus


def _bus_pipeline(cfg: SessionConfig, hand_file: Path, port: int) -> dict[str, Any]:
    ep = f"tcp/127.0.0.1:{port}"
    return {
        "namespace": cfg.namespace,
        "hand": str(hand_file),
        "bus": {"connect": [ep]},
        "nodes": {
            "router": {"type": "router", "params": {"listen": [ep]}},
            "perception": {
                "type": "perception",
                "params": {**msgspec.to_builtins(cfg.perception), "overlay_every": 0},
            },
            "controller": {"type": "controller", "params": msgspec.to_builtins(cfg.controller)},
        },
    }


def regress_over_bus(
    path: str | Path,
    tol: Tolerances | None = None,
    pipeline: str | Path | None = None,
    overrides: dict[str, dict[str, Any]] | None = None,
    allow_damaged: bool = False,
    timeout_s: float = 120.0,
) -> RegressReport:
    """The same comparison through processes: `beltgrip launch` of router, perception and
    controller (the session's parameters), then `beltgrip replay --lockstep` of the
    recorded inputs; the outputs are collected from the bus by a client session.

    Lock-step answer: control.command, so the replayer sends frame k+1's hand state only
    after the controller has answered frame k: the order is causal, as with the simulator
    (waiting for perception's answer instead let the next hand state race the observation
    to the controller by another route, and a frame was paired with the next state now
    and then). The controller's watchdog holds carry the last answered seq, so none can be
    taken for an answer. The last answers are awaited here, on the
    collected commands, not by the replayer. Overlays are switched off (not compared).
    """
    tol = tol or Tolerances()
    f = open_recording(path, allow_damaged=allow_damaged)
    try:
        cfg = session_config(f, pipeline, overrides)
        have = inventory(f, cfg)
        expected = sum(
            1
            for m in f.messages()
            if m.channel.topic_name == "control.command"
            and decode(HandCommand, m.data).phase != WATCHDOG_PHASE
        )
        rep = RegressReport(str(f.path), "bus", params_from=cfg.source)
        rep.damage = list(f.report.problems)
        port = free_port()
        got: list[tuple[str, bytes]] = []
        running: set[str] = set()
        lock = threading.Lock()
        with tempfile.TemporaryDirectory(prefix="beltgrip-regress-") as tmp:
            hand_file = Path(tmp) / "hand.toml"
            hand_file.write_text(cfg.hand_text)
            pipe = Path(tmp) / "regress.json"
            pipe.write_text(json.dumps(_bus_pipeline(cfg, hand_file, port), indent=2))
            cmd = [sys.executable, "-m", "beltgrip.cli"]
            launcher = subprocess.Popen(
                [*cmd, "launch", str(pipe)],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            session = None
            try:
                ep = f"tcp/127.0.0.1:{port}"
                if not wait_for_endpoint(ep, 30.0):
                    raise RegressError(f"{path}: --bus: the router did not come up on {ep}")
                bus = BusConfig("client", (ep,), zenoh_config={"connect/timeout_ms": 30000})
                session = zenoh.open(zenoh_config(bus))
                subs = []
                for t in COMPARED:

                    def keep(sample: zenoh.Sample, t: str = t) -> None:
                        with lock:
                            got.append((t, bytes(sample.payload.to_bytes())))

                    subs.append(session.declare_subscriber(topics.wildcard(t, cfg.namespace), keep))

                def status(sample: zenoh.Sample) -> None:
                    try:
                        st = decode(NodeStatus, sample.payload.to_bytes())
                    except MessageError:
                        return
                    if st.state == "running":
                        with lock:
                            running.add(st.node)

                subs.append(
                    session.declare_subscriber(
                        topics.wildcard("node.status", cfg.namespace), status
                    )
                )
                deadline = time.monotonic() + timeout_s
                while not {"perception", "controller"} <= running:
                    if time.monotonic() > deadline or launcher.poll() is not None:
                        raise RegressError(
                            f"{path}: --bus: the perception and controller nodes did not come "
                            f"up (running: {sorted(running)})"
                        )
                    time.sleep(0.05)
                replay = subprocess.run(
                    [
                        *cmd,
                        "replay",
                        str(Path(path).absolute()),
                        "--lockstep",
                        "--connect",
                        ep,
                        "--namespace",
                        cfg.namespace,
                        "--answer",
                        "control.command",
                        "--answer-timeout",
                        "10",
                        *[a for t in INPUTS if t in have for a in ("--topic", t)],
                        *(["--allow-damaged"] if allow_damaged else []),
                    ],  # fmt: skip
                    capture_output=True,
                    text=True,
                    timeout=timeout_s * 10,
                    stdin=subprocess.DEVNULL,
                )
                if replay.returncode != 0:
                    raise RegressError(f"{path}: --bus: replay failed: {replay.stderr[-2000:]}")

                def answers() -> int:
                    with lock:
                        return sum(
                            1
                            for t, d in got
                            if t == "control.command"
                            and decode(HandCommand, d).phase != WATCHDOG_PHASE
                        )

                last, t_last = answers(), time.monotonic()
                while last < expected and time.monotonic() - t_last < min(timeout_s, 10.0):
                    time.sleep(0.1)
                    n = answers()
                    if n != last:
                        last, t_last = n, time.monotonic()
            finally:
                if session is not None:
                    session.close()
                launcher.send_signal(signal.SIGINT)
                try:
                    launcher.communicate(timeout=30)
                except subprocess.TimeoutExpired:
                    launcher.kill()
                    launcher.communicate()
        rep.topics = compare_outputs(f, got, tol)
        rep.frames = sum(1 for m in f.messages() if m.channel.topic_name == "camera.color")
        rep.watchdog_holds = sum(
            1
            for m in f.messages()
            if m.channel.topic_name == "control.command"
            and decode(HandCommand, m.data).phase == WATCHDOG_PHASE
        )
        holds = [
            decode(HandCommand, d).header.seq
            for t, d in got
            if t == "control.command" and decode(HandCommand, d).phase == WATCHDOG_PHASE
        ]
        rep.extra_holds = len(holds)
        if holds:
            rep.damage.append(f"bus watchdog holds at hand-state seqs {sorted(set(holds))}")
        return rep
    finally:
        f.close()
