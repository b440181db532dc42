"""The bus alone: what the e2e graph's three hops cost in raw zenoh-python, no codec, no work.

    python -m beltgrip.bench.bus_floor [--rates 30,60,90] [--seconds 8] [--warmup 2]

The e2e section's path is camera -> perception -> controller -> motor side, one Zenoh hop
each, every process a peer introduced by a router (pipelines/sim.toml's bus). Its target
is the in-process floor plus 1 ms at p50; what the three hops cost with nothing else
done is a floor of its own, below which no pipeline of separate processes on this bus
and this machine can go. This script measures it in the same shape:

- a router process, and three more: a source that puts a frame-sized payload (848x480x3
  bytes and a 16-byte seq and stamp) at each rate in turn, and two relays that, on each
  sample, copy the payload out of Zenoh (as a node must to read it) and put an
  observation-sized, then a command-sized, payload carrying the same seq and stamp;
- this process as the motor side, a peer like the others: frame -> reply latency is its
  receipt time less the stamp (CLOCK_REALTIME, one host).

Each hop is a callback putting straight from Zenoh's thread: no decode, no hand-off to
a node's loop, no perception or controller, no recorder. The keys are this run's own, the
publishers take the QoS of the topics they stand for (the topics table), and the peers
run with sim.toml's bus settings on a free loopback port. Prints JSON: per rate the
frames sent and answered and the frame -> reply latency (n, p50, p99, max, mean ms).
`measure()` is what `beltgrip bench` calls.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import threading
import time
from typing import Any

import zenoh

from beltgrip.bench import free_port
from beltgrip.bench.e2e import stats_ms
from beltgrip.bench.e2e_camera import plan
from beltgrip.bus.runtime import BusConfig, publisher_qos, zenoh_config
from beltgrip.pipeline import PIPELINES_DIR, load_pipeline, node_module
from beltgrip.schemas import topics

FRAME_BYTES = 848 * 480 * 3
OBSERVATION_BYTES = 2048  # an ObjectObservation with its ~100-point contours, encoded
COMMAND_BYTES = 128
HEADER = struct.Struct("<qq")  # seq, stamp_ns (CLOCK_REALTIME)
NAMESPACE = "busfloor"
# (the key it reads, the topic it stands for and writes, payload bytes) of each relay
RELAYS = {
    "perception": ("camera.color", "perception.object", OBSERVATION_BYTES),
    "controller": ("perception.object", "control.command", COMMAND_BYTES),
}
READY_KEY = f"{NAMESPACE}/ready"


def buses(port: int) -> tuple[BusConfig, BusConfig]:
    """(a peer's, the router's) bus: sim.toml's, as the e2e graph runs, on `port`."""
    p = load_pipeline(PIPELINES_DIR / "sim.toml")
    ep = f"tcp/127.0.0.1:{port}"
    router = node_module("router")
    return p.bus(connect=(ep,)), router.bus_config(router.Params(listen=[ep]), p.bus())


def _publisher(session: zenoh.Session, name: str) -> zenoh.Publisher:
    return session.declare_publisher(
        topics.key(name, NAMESPACE), **publisher_qos(topics.topic(name))
    )


def _child(role: str, port: int, phases: str) -> int:
    """One process of the graph: the router, the source or a relay (`RELAYS`)."""
    if role == "router":
        with zenoh.open(zenoh_config(buses(port)[1])):
            sys.stdin.read()  # until the parent closes our stdin
        return 0
    session = zenoh.open(zenoh_config(buses(port)[0]))
    if role in RELAYS:
        src, dst, size = RELAYS[role]
        pub = _publisher(session, dst)
        pad = bytes(size - HEADER.size)

        def relay(s: zenoh.Sample) -> None:
            data = s.payload.to_bytes()  # the copy out of Zenoh a node makes to read it
            pub.put(data[: HEADER.size] + pad)

        session.declare_subscriber(topics.key(src, NAMESPACE), relay)
        token = session.liveliness().declare_token(f"{READY_KEY}/{role}")
        sys.stdin.read()
        token.undeclare()
    elif role == "source":
        pub = _publisher(session, "camera.color")
        frame = bytearray(FRAME_BYTES + HEADER.size)
        time.sleep(0.5)  # the peers' links (warm-up frames are not counted either)
        t0 = time.monotonic()
        for ph in json.loads(phases):
            period = 1.0 / ph["rate_hz"]
            for k in range(ph["count"]):
                dt = t0 + k * period - time.monotonic()
                if dt > 0:
                    time.sleep(dt)
                HEADER.pack_into(frame, 0, ph["first_seq"] + k, time.time_ns())
                pub.put(frame)
            t0 += ph["count"] * period
    else:
        raise SystemExit(f"unknown role {role!r}")
    session.close()
    return 0


def _spawn(role: str, port: int, phases: list[dict[str, Any]] | None = None) -> subprocess.Popen:
    argv = [sys.executable, "-m", "beltgrip.bench.bus_floor", "--role", role, "--port", str(port)]
    if phases is not None:
        argv += ["--phases", json.dumps(phases)]
    return subprocess.Popen(argv, stdin=subprocess.PIPE, text=True)


def measure(
    rates_hz: list[float], seconds: float, warmup_s: float, start_timeout_s: float = 30.0
) -> dict[str, Any]:
    """The raw three-hop chain at each rate: frames sent, answered, frame -> reply ms."""
    phases = plan(rates_hz, seconds, warmup_s)
    port = free_port()
    arrived: dict[int, int] = {}  # seq -> frame -> reply ns
    ready: set[str] = set()  # the relays whose liveliness token this session sees
    lock = threading.Lock()
    procs = [_spawn("router", port)]
    session: zenoh.Session | None = None
    try:
        deadline = time.monotonic() + start_timeout_s
        while session is None:
            try:
                session = zenoh.open(zenoh_config(buses(port)[0]))
            except zenoh.ZError:  # the router not listening yet
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

        def on_reply(s: zenoh.Sample) -> None:
            rx = time.time_ns()
            seq, stamp = HEADER.unpack_from(s.payload.to_bytes())
            with lock:
                arrived.setdefault(seq, rx - stamp)

        session.declare_subscriber(topics.key("control.command", NAMESPACE), on_reply)
        procs += [_spawn(role, port) for role in RELAYS]
        while len(ready) < len(RELAYS):  # each relay's token: its subscriber is declared
            if time.monotonic() > deadline:
                raise RuntimeError(f"relays not ready after {start_timeout_s} s: {ready}")
            for r in session.liveliness().get(f"{READY_KEY}/*", timeout=1.0):
                if r.ok is not None:
                    ready.add(str(r.ok.key_expr).rsplit("/", 1)[-1])
            time.sleep(0.05)
        source = _spawn("source", port, phases)
        procs.append(source)
        source.wait(timeout=sum(p["count"] / p["rate_hz"] for p in phases) + start_timeout_s)
        if source.returncode != 0:
            raise RuntimeError(f"the source failed ({source.returncode})")
        time.sleep(0.5)  # the last replies
    finally:
        if session is not None:
            session.close()
        for p in procs:
            if p.poll() is None:
                p.stdin.close()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    out: dict[str, Any] = {"bus": buses(port)[0].mode, "hops": 3, "phases": {}}
    for ph in phases:
        if ph["name"] == "warmup":
            continue
        seqs = range(ph["first_seq"], ph["first_seq"] + ph["count"])
        lat = [arrived[s] / 1e6 for s in seqs if s in arrived]
        out["phases"][ph["name"]] = {
            "rate_hz": ph["rate_hz"],
            "published": ph["count"],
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
    a = ap.parse_args(argv)
    if a.role:
        return _child(a.role, a.port, a.phases)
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
