"""Shared test plumbing: unique loopback ports, throw-away pipelines, client sessions.

Every test that touches Zenoh builds its own pipeline on a port no other test uses and
talks to it over loopback only; every wait is bounded.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from beltgrip.bus.loopback import free_port
from beltgrip.bus.runtime import BusConfig, zenoh_config
from beltgrip.dynamixel import units
from beltgrip.dynamixel.emulator import Emulator
from beltgrip.hand import DEFAULT_HAND_FILE, load_hand

# How long the motor bridge waits for a status packet from an emulator that runs in a
# test's own process: generous, since on a loaded CI machine a thread may not run for tens
# of ms, and a missing reply (the fault tests' subject) then costs this long per try.
RX_TIMEOUT_MS = 50.0


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def write_pipeline(
    folder: Path, nodes: dict[str, dict[str, Any]], port: int | None = None, **top: Any
) -> tuple[Path, int]:
    """A JSON pipeline in `folder` with a router on a fresh loopback port plus `nodes`."""
    port = port or free_port()
    doc = {
        "hand": str(DEFAULT_HAND_FILE),
        "bus": {"connect": [endpoint(port)]},
        "nodes": {
            "router": {"type": "router", "params": {"listen": [endpoint(port)]}},
            **nodes,
        },
        **top,
    }
    path = folder / "pipeline.json"
    path.write_text(json.dumps(doc, indent=2))
    return path, port


def launch(pipeline: Path, *args: str, **popen: Any) -> subprocess.Popen[str]:
    """`beltgrip launch` as a child process (stdout and stderr merged, text); `popen`
    goes to Popen (process_group=0: as a shell starts a job)."""
    return subprocess.Popen(
        [sys.executable, "-m", "beltgrip.cli", "launch", str(pipeline), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        **popen,
    )


def client_session(port: int) -> zenoh.Session:
    bus = BusConfig(
        mode="client", connect=(endpoint(port),), zenoh_config={"connect/timeout_ms": 10000}
    )
    return zenoh.open(zenoh_config(bus))


def emulated_hand(fingers_mm: tuple[float, float] = (-20.0, 20.0)) -> Emulator:
    """An emulator of the hand file's four motors, fingers at `fingers_mm` (not started:
    use it as a context manager)."""
    hand = load_hand()
    js = units.joints(hand)
    start = {
        js["finger_left"].dxl_id: js["finger_left"].mm_to_pulses(fingers_mm[0]),
        js["finger_right"].dxl_id: js["finger_right"].mm_to_pulses(fingers_mm[1]),
    }
    return Emulator([j.dxl_id for j in js.values()], positions=start, baud=hand.motors.baud)


def wait_matched(pub: zenoh.Publisher, timeout_s: float = 30.0) -> bool:
    """Wait until `pub` has a matching subscriber. A sample put before a new subscriber's
    declaration has reached the publisher through the router is not delivered, so a test
    that counts what a node received must not publish earlier."""
    return wait_until(lambda: pub.matching_status.matching, timeout_s)


def stop_launch(proc: subprocess.Popen[str], lines: list[str], timeout_s: float = 60.0) -> int:
    """SIGINT to a `launch` child and its exit code; on a timeout, kill it and fail with
    the tail of its output (which node did not stop)."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise AssertionError(
            f"launch did not stop within {timeout_s} s of SIGINT:\n" + "".join(lines[-40:])
        ) from None


def wait_until(pred: Callable[[], bool], timeout_s: float, step_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


class BusCamera:
    """A camera on the bus for the tools that read it: camera.info then camera.color of
    `frames` (BGR arrays, in turn) at 30 Hz, each CameraInfo `info` with the frame's
    header, as the capture node publishes them. A context manager."""

    def __init__(self, port: int, frames: list[Any], info: Any) -> None:
        import msgspec

        from beltgrip.capture.frames import color_image
        from beltgrip.schemas import topics
        from beltgrip.schemas.codec import encode
        from beltgrip.schemas.messages import Header

        self.session = client_session(port)
        pubs = {
            n: self.session.declare_publisher(topics.key(f"camera.{n}")) for n in ("info", "color")
        }
        self.stop = threading.Event()

        def run() -> None:
            seq = 0
            while not self.stop.wait(1 / 30):
                seq += 1
                header = Header(seq=seq, stamp_ns=seq * 33_000_000, frame_id="camera")
                pubs["info"].put(encode(msgspec.structs.replace(info, header=header)))
                pubs["color"].put(encode(color_image(header, frames[seq % len(frames)])))

        self.thread = threading.Thread(target=run, daemon=True)

    def __enter__(self) -> BusCamera:
        self.thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop.set()
        self.thread.join(10)
        self.session.close()
