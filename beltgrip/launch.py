"""The launcher: each node of a pipeline as its own process, logs prefixed, ordered stop.

- Start: the router first (waiting until it accepts connections), then the other nodes.
- Logs: every line a node prints is forwarded as `name | line`.
- A node that exits by itself is reported with its exit code; none is restarted silently.
  If its spec says `on_exit = "stop_all"` the whole pipeline then stops.
- Stop (Ctrl-C, SIGTERM, or `stop_all`): SIGINT to the nodes in rising STOP_RANK order
  (sources first, the recorder after everything it records, the router last), each rank
  given a grace period before SIGKILL, so the recorder closes its file after the last
  message has reached it. A node that runs in the idle class (the recorder) is put back
  in the normal one first, so that a busy CPU cannot starve its stop (bus/priority.py).
Children run in their own process group (a terminal's Ctrl-C reaches only the launcher,
which then stops them in order) and die with the launcher (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from beltgrip.bus.priority import normal_priority
from beltgrip.pipeline import Pipeline, node_module
from beltgrip.signals import StopSignals

GRACE_S = 3.0
ROUTER_RANK = 9
RESEND_S = 0.5  # SIGINT again while a node is still starting up


class NodeProcess:
    """One node of a pipeline file as its own process (`beltgrip node NAME --pipeline F`),
    its merged output kept in `lines`: for a test or a benchmark that kills, stops and
    restarts single nodes (the launcher runs a whole pipeline)."""

    def __init__(self, name: str, pipeline: Path) -> None:
        self.name, self.pipeline = name, pipeline
        self.lines: list[str] = []
        self.proc: subprocess.Popen[str] | None = None
        self.start()

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "beltgrip.cli",
                "node",
                self.name,
                "--pipeline",
                str(self.pipeline),
            ],  # fmt: skip
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        out = self.proc.stdout
        threading.Thread(target=lambda: self.lines.extend(out), daemon=True).start()

    def kill(self) -> None:
        """SIGKILL, as a crash: no clean-up runs."""
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        """SIGINT (a clean stop), SIGKILL after 10 s."""
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()


def _child_setup() -> None:
    """In the child before exec: die with the launcher, and ignore SIGINT until the node
    has installed its own handler (a signal during start-up imports would otherwise kill
    it with a traceback instead of a clean stop; the launcher repeats SIGINT until then)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _endpoint_port(endpoint: str) -> tuple[str, int] | None:
    """('127.0.0.1', 7447) from 'tcp/127.0.0.1:7447' (None for other link kinds)."""
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "tls") or ":" not in addr:
        return None
    host, _, port = addr.rpartition(":")
    host = host.strip("[]")
    if host in ("0.0.0.0", "::"):
        host = "127.0.0.1"
    return host, int(port.split("#")[0])


def wait_for_endpoint(endpoint: str, timeout_s: float) -> bool:
    hp = _endpoint_port(endpoint)
    if hp is None:
        time.sleep(0.5)
        return True
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(hp, timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    rank: int
    on_exit: str
    background: bool = False  # runs in the idle class (its module's BACKGROUND)
    reported: bool = False
    threads: list[threading.Thread] = field(default_factory=list)


class Launcher:
    def __init__(
        self,
        pipeline: Pipeline,
        pipeline_file: Path,
        group: str | None = None,
        out: TextIO = sys.stdout,
        quiet: set[str] | None = None,
    ) -> None:
        self.pipeline = pipeline
        self.pipeline_file = pipeline_file
        self.group = group
        self.out = out
        self.quiet = quiet or set()
        self.children: list[Child] = []
        self.exit_codes: dict[str, int] = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()

    def _say(self, text: str) -> None:
        with self._lock:
            print(f"[launch] {text}", file=self.out, flush=True)

    def _forward(self, name: str, stream: object) -> None:
        for raw in iter(stream.readline, b""):  # type: ignore[attr-defined]
            if name in self.quiet:
                continue
            with self._lock:
                print(f"{name:>12} | {raw.decode(errors='replace').rstrip()}", file=self.out)
                self.out.flush()

    def _spawn(self, name: str) -> Child:
        spec = self.pipeline.spec.nodes[name]
        module = node_module(spec.type)
        cmd = [
            sys.executable,
            "-m",
            "beltgrip.cli",
            "node",
            name,
            "--pipeline",
            str(self.pipeline_file),
        ]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            # Its own process group, so a Ctrl-C at the terminal reaches the launcher
            # alone (it stops the nodes in rank order), but the launcher's session: Linux
            # groups CPU time by session (autogroups, on by default), and a node in its
            # own session competes as a whole group, whatever its own priority. The
            # recorder's idle class then held a woken loop thread off the core for up to
            # a 3 ms slice (hops p99 2.1-3.8 ms against 0.7-1.7 ms in one session; the e2e
            # bench, docs/benchmarks.md).
            process_group=0,
            preexec_fn=_child_setup,
            env=env,
        )
        child = Child(
            name,
            proc,
            getattr(module, "STOP_RANK", 5),
            spec.on_exit,
            background=getattr(module, "BACKGROUND", False),
        )
        t = threading.Thread(target=self._forward, args=(name, proc.stdout), daemon=True)
        t.start()
        child.threads.append(t)
        self._say(f"started {name} ({spec.type}, pid {proc.pid})")
        return child

    def start(self) -> None:
        names = self.pipeline.names(self.group)
        if not names:
            raise RuntimeError(f"no nodes in group {self.group!r}")
        routers = [n for n in names if self.pipeline.spec.nodes[n].type == "router"]
        for name in routers:
            child = self._spawn(name)
            self.children.append(child)
            for ep in self.pipeline.params[name].listen:
                if not wait_for_endpoint(ep, 10.0):
                    raise RuntimeError(f"router {name} is not listening on {ep} after 10 s")
        for name in names:
            if name not in routers:
                self.children.append(self._spawn(name))

    def poll(self) -> bool:
        """Report nodes that exited; True when the pipeline should stop."""
        stop = False
        for c in self.children:
            code = c.proc.poll()
            if code is not None and not c.reported:
                c.reported = True
                self.exit_codes[c.name] = code
                if not self._stop.is_set():
                    self._say(f"node {c.name} exited with code {code}")
                    if c.on_exit == "stop_all":
                        stop = True
        return stop

    def _work_done(self) -> bool:
        """Every node but the routers has exited: nothing is left for the bus to carry."""
        workers = [c for c in self.children if c.rank != ROUTER_RANK]
        return all(c.proc.poll() is not None for c in workers)

    def request_stop(self) -> None:
        self._stop.set()

    def stop(self) -> None:
        self._stop.set()
        for rank in sorted({c.rank for c in self.children}):
            group = [c for c in self.children if c.rank == rank and c.proc.poll() is None]
            for c in group:
                if c.background:
                    # its stop must not wait for idle time that a busy CPU may never
                    # give it (bus/priority.py): what it records has stopped by now
                    for problem in normal_priority(c.proc.pid):
                        self._say(f"{c.name}: {problem}")
            deadline = time.monotonic() + GRACE_S
            while group and time.monotonic() < deadline:
                for c in group:
                    with contextlib.suppress(ProcessLookupError):
                        c.proc.send_signal(signal.SIGINT)
                t_resend = time.monotonic() + RESEND_S
                while group and time.monotonic() < min(t_resend, deadline):
                    group = [c for c in group if c.proc.poll() is None]
                    time.sleep(0.01)
            for c in group:
                self._say(f"{c.name} did not stop within {GRACE_S} s: killed")
                c.proc.kill()
                c.proc.wait()
        for c in self.children:
            for t in c.threads:
                t.join(timeout=1.0)
            if not c.reported:
                c.reported = True
                self.exit_codes[c.name] = c.proc.returncode

    def run(self, until: threading.Event | None = None) -> int:
        """Start, supervise until a stop is asked (or `until` is set), stop in order."""
        is_main = threading.current_thread() is threading.main_thread()
        # beltgrip.signals: the handler only stores the signal; this loop polls it
        signals = StopSignals().install() if is_main else StopSignals()
        try:
            self.start()
            while not self._stop.is_set() and not signals.received:
                if (until and until.is_set()) or self.poll() or self._work_done():
                    break
                self._stop.wait(0.05)
        finally:
            self.stop()
            signals.restore()
        failed = {n: c for n, c in self.exit_codes.items() if c not in (0, -signal.SIGINT)}
        if failed:
            self._say("exit codes: " + ", ".join(f"{n}={c}" for n, c in failed.items()))
            return 1
        self._say("all nodes stopped")
        return 0
