"""The bus alone: what the e2e graph's three hops cost in raw zenoh-python, no codec, no work.

    python -m beltgrip.bench.bus_floor [--rates 30,60,90] [--seconds 8] [--warmup 2]

The e2e section's path is camera -> perception -> controller -> motor side, one Zenoh hop
each, every process a peer introduced by a router (pipelines/sim.toml's bus). Its target
is the in-process floor plus 1 ms at p50; what the three hops cost with nothing else
done is a floor of its own, below which no pipeline of separate processes on this bus
and this machine can go. This script measures it in the same shape, five processes:

- a router, and three peers: a source that puts a frame-sized payload (the hand file's
  camera, bgr8, and a 16-byte seq and stamp) at each rate in turn, and two relays that,
  on each sample, copy the payload out of Zenoh (as a node must to read it) and put an
  observation-sized, then a command-sized, payload carrying the same seq and stamp;
- this process as the motor side, the fourth peer: frame -> reply latency is its receipt
  time less the stamp (CLOCK_REALTIME, one host).

Each hop is a callback putting straight from Zenoh's thread: no decode, no hand-off to
a node's loop, no perception or controller, no recorder. The keys are under a namespace
of this run's own (its port), the publishers take the QoS of the topics they stand for
(the topics table), and the peers run with sim.toml's bus settings on a free loopback
port. The source starts once its publisher matches the first relay's subscriber, and
reports per rate what it sent, how many frames it sent late (over a period behind their
time) and the rate it achieved, as the e2e bench's camera does. Prints JSON: per rate
those, the frames answered and the frame -> reply latency (n, p50, p99, max, mean ms).
`measure()` is what `beltgrip bench` calls.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from beltgrip.bench.pacing import paced_seqs, plan
from beltgrip.bus.loopback import free_port
from beltgrip.bus.runtime import BusConfig, publisher_qos, zenoh_config
from beltgrip.hand import load_hand
from beltgrip.pipeline import PIPELINES_DIR, load_pipeline, node_module
from beltgrip.schemas import topics

OBSERVATION_BYTES = 2048  # an ObjectObservation with its ~100-point contours, encoded
COMMAND_BYTES = 128
HEADER = struct.Struct("<qq")  # seq, stamp_ns (CLOCK_REALTIME)
# (the key it reads, the topic it stands for and writes, payload bytes) of each relay
RELAYS = {
    "perception": ("camera.color", "perception.object", OBSERVATION_BYTES),
    "controller": ("perception.object", "control.command", COMMAND_BYTES),
}


def namespace(port: int) -> str:
    """This run's keys: under a namespace of its own, whatever else shares the machine."""
    return f"busfloor{port}"


def buses(port: int) -> tuple[BusConfig, BusConfig]:
    """(a peer's, the router's) bus: sim.toml's, as the e2e graph runs, on `port`."""
    p = load_pipeline(PIPELINES_DIR / "sim.toml")
    ep = f"tcp/127.0.0.1:{port}"
    router = node_module("router")
    return p.bus(connect=(ep,)), router.bus_config(router.Params(listen=[ep]), p.bus())


def _publisher(session: zenoh.Session, port: int, name: str) -> zenoh.Publisher:
    return session.declare_publisher(
        topics.key(name, namespace(port)), **publisher_qos(topics.topic(name))
    )


def _ready_key(port: int) -> str:
    return f"{namespace(port)}/ready"


def _child(role: str, port: int, phases: str, report: str) -> int:
    """One process of the graph: the router, the source or a relay (`RELAYS`)."""
    if role == "router":
        with zenoh.open(zenoh_config(buses(port)[1])):
            sys.stdin.read()  # until the parent closes our stdin
        return 0
    session = zenoh.open(zenoh_config(buses(port)[0]))
    if role in RELAYS:
        src, dst, size = RELAYS[role]
        pub = _publisher(session, port, dst)
        pad = bytes(size - HEADER.size)

        def relay(s: zenoh.Sample) -> None:
            data = s.payload.to_bytes()  # the copy out of Zenoh a node makes to read it
            pub.put(data[: HEADER.size] + pad)

        session.declare_subscriber(topics.key(src, namespace(port)), relay)
        token = session.liveliness().declare_token(f"{_ready_key(port)}/{role}")
        sys.stdin.read()
        token.undeclare()
    elif role == "source":
        _source(session, port, json.loads(phases), Path(report))
    else:
        raise SystemExit(f"unknown role {role!r}")
    session.close()
    return 0


def _source(session: zenoh.Session, port: int, phases: list[dict[str, Any]], report: Path) -> None:
    """Each phase at its rate (the bench cameras' pacing), each frame stamped when its time
    comes; what was sent, late and achieved per phase into `report` (JSON)."""
    pub = _publisher(session, port, "camera.color")
    deadline = time.monotonic() + 10.0
    while not pub.matching_status.matching:  # the first relay's subscriber, linked
        if time.monotonic() > deadline:
            raise SystemExit("no subscriber matched the frames within 10 s")
        time.sleep(0.01)
    frame = bytearray(load_hand().camera.bgr8_bytes + HEADER.size)
    sent: list[dict[str, Any]] = []
    for seq in paced_seqs(phases, sent):
        HEADER.pack_into(frame, 0, seq, time.time_ns())
        pub.put(frame)
    report.write_text(json.dumps(sent))


def _spawn(role: str, port: int, *extra: str) -> subprocess.Popen:
    """A child of the graph; its stdout is not this script's (which carries the JSON)."""
    argv = [sys.executable, "-m", "beltgrip.bench.bus_floor", "--role", role, "--port", str(port)]
    return subprocess.Popen(
        [*argv, *extra], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True
    )


def _check_alive(procs: dict[str, subprocess.Popen]) -> None:
    """RuntimeError naming a child of the graph that has exited before its time."""
    for role, p in procs.items():
        if p.poll() is not None:
            raise RuntimeError(f"the {role} process exited ({p.returncode}) during the run")


def measure(
    rates_hz: list[float], seconds: float, warmup_s: float, start_timeout_s: float = 30.0
) -> dict[str, Any]:
    """The raw three-hop chain at each rate: frames sent, answered, frame -> reply ms."""
    from beltgrip.bench.e2e import stats_ms  # not in the children: numpy, the simulator

    phases = plan(rates_hz, seconds, warmup_s)
    port = free_port()
    peer = buses(port)[0]
    arrived: dict[int, int] = {}  # seq -> frame -> reply ns
    ready: set[str] = set()  # the relays whose liveliness token this session sees
    lock = threading.Lock()
    procs = {"router": _spawn("router", port)}
    session: zenoh.Session | None = None
    with tempfile.TemporaryDirectory(prefix="beltgrip-bus-floor-") as tmp:
        report = Path(tmp) / "sent.json"
        try:
            session = zenoh.open(zenoh_config(peer))  # links as the router is up

            def on_reply(s: zenoh.Sample) -> None:
                rx = time.time_ns()
                seq, stamp = HEADER.unpack_from(s.payload.to_bytes())
                with lock:
                    arrived.setdefault(seq, rx - stamp)

            session.declare_subscriber(topics.key("control.command", namespace(port)), on_reply)
            procs |= {role: _spawn(role, port) for role in RELAYS}
            deadline = time.monotonic() + start_timeout_s
            while len(ready) < len(RELAYS):  # each relay's token: its subscriber is declared
                _check_alive(procs)
                if time.monotonic() > deadline:
                    raise RuntimeError(f"relays not ready after {start_timeout_s} s: {ready}")
                for r in session.liveliness().get(f"{_ready_key(port)}/*", timeout=1.0):
                    if r.ok is not None:
                        ready.add(str(r.ok.key_expr).rsplit("/", 1)[-1])
                time.sleep(0.05)
            source = _spawn("source", port, "--phases", json.dumps(phases), "--report", str(report))
            procs["source"] = source
            source.wait(timeout=sum(p["count"] / p["rate_hz"] for p in phases) + start_timeout_s)
            if source.returncode != 0:
                raise RuntimeError(f"the source failed ({source.returncode})")
            time.sleep(0.5)  # the last replies
            _check_alive({k: v for k, v in procs.items() if k != "source"})
            sent = json.loads(report.read_text())
        finally:
            if session is not None:
                session.close()
            for p in procs.values():
                if p.poll() is None:
                    p.stdin.close()
            for p in procs.values():
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    out: dict[str, Any] = {"bus": peer.mode, "hops": 3, "phases": {}}
    for ph in sent:
        if ph["name"] == "warmup":
            continue
        seqs = range(ph["first_seq"], ph["first_seq"] + ph["count"])
        lat = [arrived[s] / 1e6 for s in seqs if s in arrived]
        out["phases"][ph["name"]] = {
            "rate_hz": ph["rate_hz"],
            "published": ph["count"],
            "publisher_late": ph["late"],
            "publisher_achieved_hz": ph["achieved_hz"],
            "unanswered": ph["count"] - len(lat),
            "frame_to_reply": stats_ms(lat),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="30,60,90", help="comma-separated frame rates (Hz)")
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds per rate")
    ap.add_argument("--warmup", type=float, default=2.0, help="warm-up seconds (not counted)")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--phases", default="[]", help=argparse.SUPPRESS)
    ap.add_argument("--report", default="", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role:
        return _child(a.role, a.port, a.phases, a.report)
    try:
        rates = [float(x) for x in a.rates.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--rates: not a list of numbers: {a.rates!r}")
    if not rates or a.seconds <= 0 or a.warmup < 0 or not all(r > 0 for r in rates):
        ap.error("--rates and --seconds must be positive, --warmup not negative")
    out = measure(rates, a.seconds, a.warmup)
    out["cpu_count"] = os.cpu_count()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
