"""`beltgrip demo --live` through the command line: it prints the address, runs the trial
with the live node in its pipeline, then keeps serving the run (a replay of its
recording); a WebSocket client connected there gets the view's channels and the run's
images and signals, and Ctrl-C ends it with 0."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from foxglove_ws import open_client
from helpers import free_port, wait_until

from beltgrip.live.view import CHANNELS

pytest.importorskip("foxglove")


def test_demo_live_serves_the_run_until_ctrl_c(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "demo"
    proc = subprocess.Popen(
        [sys.executable, "-m", "beltgrip.cli", "demo", "--live", "--live-port", str(port),
         "--goal-deg", "15", "--no-video", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()  # type: ignore[arg-type]
    topics = {name: c.topic() for name, c in CHANNELS.items()}
    try:
        # the run itself (its live node's log line is checked below), then the replay
        replaying = wait_until(lambda: any("replaying the run" in ln for ln in lines), 180)
        assert replaying, "".join(lines[-40:])
        c = open_client(port, timeout_s=30)
        assert c.pump(lambda: set(topics.values()) <= set(c.channels), 60), c.channels
        c.subscribe([topics["image"], topics["perception"], topics["hand"]])

        def shown() -> bool:
            return all(c.of(topics[n]) for n in ("image", "perception", "hand"))

        assert c.pump(shown, 120), {n: len(c.of(t)) for n, t in topics.items()}
        c.close()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            tail = "".join(lines[-40:])
            raise AssertionError(f"demo --live did not stop on SIGINT:\n{tail}") from None
    text = "".join(lines)
    assert code == 0, text[-3000:]
    assert f"live view on ws://127.0.0.1:{port}" in text
    assert json.loads((out / "summary.json").read_text())["frames"] > 0
    # the run's own live node served during the run, on the same port
    assert f"live view on ws://127.0.0.1:{port}" in (out / "nodes.log").read_text()
    image = c.of(topics["image"])[0].json()
    assert image["format"] == "jpeg" and image["data"]


def test_demo_live_refuses_a_taken_port(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(
            [sys.executable, "-m", "beltgrip.cli", "demo", "--live", "--live-port", str(port),
             "--out", str(tmp_path / "o")],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert r.returncode == 2 and f"--live-port {port}" in r.stderr, r.stderr
