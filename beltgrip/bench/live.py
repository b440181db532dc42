"""What the live view costs the loop: frame-to-command latency with and without it.

    python -m beltgrip.bench.live [--rate 60] [--seconds 8] [--repeats 2]

The end-to-end bench (beltgrip/bench/e2e.py: the bench camera, perception, controller
and recorder of pipelines/sim.toml, over Zenoh on loopback) run in variants, one after
the other and `--repeats` times round, so that the spread between repeats of one variant
shows the noise the differences are to be read against:

- `without`: the pipeline as shipped;
- `idle`: plus the live view node (nodes/foxglove.py, its defaults), no viewer;
- `subscriber`: plus a node that only counts the camera frames (nodes/probe.py): what
  any further consumer of the frames costs, the reference for the next two;
- `stuck`: plus the live view node and a WebSocket client that subscribes to every
  channel and then never reads (its socket fills; the SDK drops its oldest messages);
- `watching`: plus the node and a client that reads everything (a person watching),
  counting what it receives.

Each client is a process of its own (`--client`), as a viewer is: in this process it
would hold the interpreter lock while the motor side time-stamps commands.

Prints JSON: per variant and repeat, the frame-to-command latency (ms: p50, p99, max,
mean), the p50 of the stages the frames cross (beltgrip/bench/stages.py), the frames lost
at perception and at the controller, and what the watching client received. A
measurement, not a test: no thresholds.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from beltgrip.bench import e2e
from beltgrip.bus.loopback import free_port

# The Foxglove WebSocket protocol; the SDK's server calls it foxglove.sdk.v1 and refuses
# the old name alone (tests/foxglove_ws.py)
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
VARIANTS = ("without", "idle", "subscriber", "stuck", "watching")


def client(port: int, read: bool) -> dict[str, int]:
    """A viewer of ws://127.0.0.1:PORT that subscribes to every advertised channel; with
    `read` it then reads everything until SIGTERM/SIGINT, counting binary messages per
    channel; without, it reads nothing more (a stuck viewer) until then."""
    from websockets.sync.client import connect

    ws = connect(
        f"ws://127.0.0.1:{port}",
        subprotocols=SUBPROTOCOLS,  # type: ignore[arg-type]
        max_size=None,
        max_queue=64 if read else 1,
        compression=None,
        proxy=None,
        open_timeout=10,
        legacy=True,
    )
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    channels: dict[int, str] = {}
    deadline = time.monotonic() + 10
    while len(channels) < 8 and time.monotonic() < deadline:
        try:
            frame = ws.recv(timeout=0.5)
        except TimeoutError:
            continue
        if isinstance(frame, str):
            doc = json.loads(frame)
            if doc.get("op") == "advertise":
                channels.update({c["id"]: c["topic"] for c in doc["channels"]})
    topic_of = {i: topic for i, topic in enumerate(channels.values(), 1)}
    subs = [{"id": i, "channelId": cid} for i, cid in enumerate(channels, 1)]
    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    print("subscribed", flush=True)
    counts: dict[str, int] = {}
    while not stop.is_set():
        if not read:
            stop.wait(0.2)
            continue
        try:
            frame = ws.recv(timeout=0.2)
        except TimeoutError:
            continue
        except Exception:
            break
        if isinstance(frame, bytes) and frame[:1] == b"\x01":
            t = topic_of.get(int.from_bytes(frame[1:5], "little"), "?")
            counts[t] = counts.get(t, 0) + 1
    ws.close()
    return counts


def _start_client(port: int, read: bool) -> Callable[[], dict[str, int]]:
    """`client` in a process of its own, once it has subscribed; returns its stop, which
    gives what it counted."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "beltgrip.bench.live", "--client", str(port)]
        + (["--read"] if read else []),
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if line.strip() != "subscribed":
        proc.kill()
        raise RuntimeError(f"the bench's viewer did not subscribe: {line!r}")

    def stop() -> dict[str, int]:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
        return json.loads(out.strip().splitlines()[-1]) if out.strip() else {}

    return stop


def _variant(name: str, rate: float, seconds: float) -> dict[str, Any]:
    extra: dict[str, Any] = {}
    hook = None
    counts: dict[str, int] = {}
    port = free_port()
    if name in ("idle", "stuck", "watching"):
        extra["live"] = {"type": "foxglove", "params": {"port": port}}
    if name == "subscriber":
        extra["probe"] = {"type": "probe", "params": {"topic": "camera.color"}}
    if name in ("stuck", "watching"):

        def hook() -> Callable[[], None]:
            stop = _start_client(port, read=name == "watching")
            time.sleep(1.0)  # the node subscribes to the camera once its image is watched

            def undo() -> None:
                counts.update(stop())

            return undo

    out = e2e.measure((rate,), seconds, extra_nodes=extra or None, while_running=hook)
    (phase,) = out["phases"].values()
    stages = phase["stages"].get("stages", {})
    figures: dict[str, Any] = {
        "frame_to_command_ms": phase["frame_to_command"],
        "stage_p50_ms": {k: v["p50_ms"] for k, v in stages.items()},
        "published": phase["published"],
        "lost_at_perception": phase["lost_at_perception"],
        "lost_at_controller": phase["lost_at_controller"],
        "launcher_exit_codes": out["launcher_exit_codes"],
    }
    if name == "watching":
        figures["watching_client_received"] = counts
    return figures


def measure(
    rate: float = 60.0,
    seconds: float = 8.0,
    repeats: int = 2,
    variants: tuple[str, ...] = VARIANTS,
) -> dict[str, Any]:
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in variants}
    for _ in range(repeats):
        for name in runs:
            runs[name].append(_variant(name, rate, seconds))
    summary = {
        name: {
            k: [r["frame_to_command_ms"].get(k) for r in rs]
            for k in ("p50_ms", "p99_ms", "max_ms", "mean_ms")
        }
        for name, rs in runs.items()
    }
    return {"rate_hz": rate, "seconds": seconds, "summary_ms": summary, "runs": runs}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=60.0, help="camera frame rate (Hz)")
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds per run")
    ap.add_argument("--repeats", type=int, default=2, help="rounds of the variants")
    ap.add_argument(
        "--variants",
        default=",".join(VARIANTS),
        help=f"which, comma-separated (default {','.join(VARIANTS)})",
    )
    ap.add_argument("--client", type=int, metavar="PORT", help=argparse.SUPPRESS)
    ap.add_argument("--read", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.client:
        print(json.dumps(client(a.client, a.read)), flush=True)
        return 0
    if a.rate <= 0 or a.seconds <= 0 or a.repeats < 1:
        ap.error("--rate, --seconds and --repeats must be positive")
    variants = tuple(v.strip() for v in a.variants.split(",") if v.strip())
    if not variants or set(variants) - set(VARIANTS):
        ap.error(f"--variants: choose from {', '.join(VARIANTS)}")
    out = measure(a.rate, a.seconds, a.repeats, variants)
    out["cpu_count"] = os.cpu_count()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
