"""The robot/workstation split between two real network stacks, and its link cut.

    python -m beltgrip.bench.netns [--seconds 20] [--cut-s 2]       (as root)

Why: on loopback the robot and the workstation share one network stack, so the link a lab
first loses in the field (a pulled cable, Wi-Fi roaming) is never exercised. Here the
robot side (pipelines/secure_robot.toml: router, motor bridge; the hardware-in-the-loop
simulator in place of the camera and the motors) runs in one network namespace and the
workstation side (pipelines/secure_workstation.toml: perception, controller, recorder) in
another, joined by a veth pair, with mutual TLS over it as deployed. `ip link set ... down`
on the robot's end of the veth is the pulled cable.

The benchmark runs the same two pipelines twice, once over loopback (both launches in this
machine's own network namespace, the workstation connecting to 127.0.0.1) and once across
the namespaces, and prints one JSON object per run plus a table: frame-to-command latency,
the receipt of each control.command on the robot side (an observer session in the robot's
namespace, beside the motor bridge) minus its header stamp, the frame's exposure on
CLOCK_REALTIME, which every namespace shares. With `--cut-s` > 0 the namespace run also
cuts the link that long, halfway through, and reports how long the robot went without a
fresh command and how many stale ones arrived after the restore (its latency figures then
include the backlog delivered after the restore: measure without `--cut-s` for the steady
state). `--compression none` keeps the recorder from loading a small machine.

The namespace plumbing (`Link`, `netns_unavailable`) and the pipeline files are shared
with tests/test_deploy_netns.py, so the test and the figures run the same deployment.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from beltgrip.bus.loopback import free_port
from beltgrip.hand import DEFAULT_HAND_FILE
from beltgrip.percentile import nearest_rank
from beltgrip.pipeline import PIPELINES_DIR

PORT = 7447  # the secure pipelines' port: a fresh namespace has nothing else on it
_serial = itertools.count()


def netns_unavailable() -> str | None:
    """Why two network namespaces and a veth pair cannot be made here, or None if they can.

    Tried, not guessed: a container may run as root and still lack CAP_SYS_ADMIN or
    CAP_NET_ADMIN, or have no veth driver."""
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    try:
        with Link():
            pass
    except (OSError, subprocess.CalledProcessError) as exc:
        err = getattr(exc, "stderr", "") or str(exc)
        return f"cannot make network namespaces and a veth pair here: {err.strip()}"
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


@dataclass
class Link:
    """Two network namespaces, robot and workstation, joined by a veth pair on a /30.

    Names carry the pid and a serial, so concurrent runs never share one; the addresses
    are 10.a.b.1 (robot) and 10.a.b.2 (workstation) on a /30 chosen from the pid, inside
    the namespaces only, so nothing on the host's own interfaces can collide or be
    reached. Each namespace has its own loopback up: the robot's nodes reach their router
    through it. Leaving the context deletes both namespaces, which deletes the veth pair."""

    robot_ns: str = ""
    ws_ns: str = ""
    robot_if: str = ""
    ws_if: str = ""
    robot_ip: str = ""
    ws_ip: str = ""
    _made: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        pid, k = os.getpid(), next(_serial)
        tag = f"{pid}{k}"
        self.robot_ns = self.robot_ns or f"bg{tag}r"
        self.ws_ns = self.ws_ns or f"bg{tag}w"
        self.robot_if = self.robot_if or f"bgr{tag}"[:15]
        self.ws_if = self.ws_if or f"bgw{tag}"[:15]
        n = (pid * 8 + k) % (1 << 14)  # 16384 /30s in 10.64.0.0/10 .. 10.127.255.252
        base = f"10.{64 + (n >> 8)}.{n & 0xFF}"
        self.robot_ip = self.robot_ip or f"{base}.1"
        self.ws_ip = self.ws_ip or f"{base}.2"

    def __enter__(self) -> Link:
        try:
            for ns in (self.robot_ns, self.ws_ns):
                _ip("netns", "add", ns)
                self._made.append(ns)
                _ip("-n", ns, "link", "set", "lo", "up")
            _ip(
                "link", "add", self.robot_if, "netns", self.robot_ns,
                "type", "veth", "peer", "name", self.ws_if, "netns", self.ws_ns,
            )  # fmt: skip
            for ns, dev, ip in (
                (self.robot_ns, self.robot_if, self.robot_ip),
                (self.ws_ns, self.ws_if, self.ws_ip),
            ):
                _ip("-n", ns, "addr", "add", f"{ip}/30", "dev", dev)
                _ip("-n", ns, "link", "set", dev, "up")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        while self._made:
            ns = self._made.pop()
            with contextlib.suppress(subprocess.CalledProcessError, OSError):
                _ip("netns", "del", ns)

    def exec(self, side: str, argv: list[str]) -> list[str]:
        """`argv` run inside the robot's or the workstation's namespace."""
        ns = self.robot_ns if side == "robot" else self.ws_ns
        return ["ip", "netns", "exec", ns, *argv]

    def set_up(self, up: bool) -> None:
        """Plug or pull the cable: the robot's end of the veth up or down (the other end
        then loses carrier, as a NIC does when the cable is pulled)."""
        _ip("-n", self.robot_ns, "link", "set", self.robot_if, "up" if up else "down")


def hil_stand_in(link: str) -> dict[str, Any]:
    """The robot pipeline's node spec for the hardware-in-the-loop simulator standing in for
    the camera and the hand, its motors emulated on the pty `link`: a circle, which keeps
    its width while it turns, so the grasp stays and the loop keeps going for as long as
    a deployment test needs; the trial's end does not end the pipeline."""
    return {
        "type": "hil_sim",
        "group": "robot",
        "params": {
            "object": "circle",
            "size": "large",
            "port_link": link,
            "exit_on_end": False,
            "sim": {"noise_sigma": 2.0},
        },
    }


def robot_pipeline(folder: Path, port: int = PORT, listen_host: str = "0.0.0.0") -> Path:
    """pipelines/secure_robot.toml with the hardware-in-the-loop simulator in place of the
    camera, its emulated motors on a pty in `folder` driven by the real motor bridge.
    Everything else (mutual TLS, access control, deadline checks) as deployed."""
    doc = tomllib.loads((PIPELINES_DIR / "secure_robot.toml").read_text())
    doc["hand"] = str(DEFAULT_HAND_FILE)
    doc["bus"]["connect"] = [f"tls/localhost:{port}"]
    nodes = doc["nodes"]
    nodes["router"]["params"]["listen"] = [f"tls/{listen_host}:{port}"]
    del nodes["camera"]
    link = str(folder / "motors.pty")
    nodes["hil"] = hil_stand_in(link)
    nodes["motors"]["params"] = {"port": link, "port_wait_s": 30.0}
    path = folder / "robot.json"
    path.write_text(json.dumps(doc, indent=2))
    return path


def workstation_pipeline(folder: Path, recording: Path, port: int = PORT) -> Path:
    """pipelines/secure_workstation.toml as deployed; the robot's address comes from
    BELTGRIP_ROBOT_HOST, the recording goes to `recording`; and the controller turning
    until stopped (paper VII-A, `continuous`) rather than one revolution, so the loop
    keeps going for as long as a deployment test needs: with the one-revolution goal, a
    link cut late in the revolution came back to "goal_reached", belts still, which read
    as a loop that had not resumed."""
    doc = tomllib.loads((PIPELINES_DIR / "secure_workstation.toml").read_text())
    doc["hand"] = str(DEFAULT_HAND_FILE)
    doc["bus"]["connect"] = [f"tls/${{BELTGRIP_ROBOT_HOST}}:{port}"]
    doc["nodes"]["recorder"]["params"]["output"] = str(recording)
    doc["nodes"]["controller"].setdefault("params", {})["continuous"] = True
    path = folder / "workstation.json"
    path.write_text(json.dumps(doc, indent=2))
    return path


# -- the observer: a session on the robot's side that prints what reaches the robot ---------
def observe(connect: str, certs: Path) -> int:
    """Print one JSON line per hand.state, control.command, sim.truth and node status that
    reaches the robot's router, with this process's receipt time `t` (CLOCK_REALTIME ns).

    Run inside the robot's namespace, beside the motor bridge: it sees the commands when
    the bridge does, and the hand state as the bridge read it from the motors, also while
    the link to the workstation is down. Stops on SIGINT/SIGTERM or a closed stdout."""
    import zenoh

    from beltgrip.bus.runtime import BusConfig, zenoh_config
    from beltgrip.schemas import topics
    from beltgrip.schemas.codec import decode
    from beltgrip.schemas.messages import HandCommand, HandState, NodeStatus, SimTruth

    tls = "transport/link/tls/"
    bus = BusConfig(
        connect=(connect,),
        zenoh_config={
            tls + "root_ca_certificate": str(certs / "ca.pem"),
            tls + "enable_mtls": True,
            tls + "connect_certificate": str(certs / "robot.pem"),
            tls + "connect_private_key": str(certs / "robot.key"),
            "connect/timeout_ms": 30000,
        },
    )
    lock = threading.Lock()
    stop = threading.Event()

    def emit(rec: dict[str, Any]) -> None:
        line = json.dumps(rec)
        with lock:
            try:
                sys.stdout.write(line + "\n")
                sys.stdout.flush()
            except (BrokenPipeError, ValueError):
                stop.set()

    def on_state(s: zenoh.Sample) -> None:
        t = time.time_ns()
        m = decode(HandState, s.payload.to_bytes())
        emit(
            {
                "k": "state", "t": t, "seq": m.header.seq, "stamp": m.header.stamp_ns,
                "belt": [m.belt_vel_mm_s.left, m.belt_vel_mm_s.right],
                "finger": [m.finger_pos_mm.left, m.finger_pos_mm.right],
                "finger_vel": [m.finger_vel_mm_s.left, m.finger_vel_mm_s.right],
                "current": list(m.current_ma[:2]), "torque": m.torque_enabled,
            }
        )  # fmt: skip

    def on_cmd(s: zenoh.Sample) -> None:
        t = time.time_ns()
        m = decode(HandCommand, s.payload.to_bytes())
        emit(
            {
                "k": "cmd", "t": t, "seq": m.header.seq, "stamp": m.header.stamp_ns,
                "deadline": m.deadline_ns,
                "belt": [m.belt_vel_mm_s.left, m.belt_vel_mm_s.right],
                "phase": m.phase,
            }
        )  # fmt: skip

    def on_truth(s: zenoh.Sample) -> None:
        m = decode(SimTruth, s.payload.to_bytes())
        emit(
            {
                "k": "truth", "t": time.time_ns(), "seq": m.header.seq, "status": m.status,
                "contact": [m.contact_left, m.contact_right],
            }
        )  # fmt: skip

    def on_status(s: zenoh.Sample) -> None:
        m = decode(NodeStatus, s.payload.to_bytes())
        emit({"k": "status", "t": time.time_ns(), "node": m.node, "counters": dict(m.counters)})

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = zenoh.open(zenoh_config(bus))
    try:
        subs = [
            session.declare_subscriber(topics.key("hand.state"), on_state),
            session.declare_subscriber(topics.key("control.command"), on_cmd),
            session.declare_subscriber(topics.key("sim.truth"), on_truth),
            session.declare_subscriber(topics.wildcard("node.status"), on_status),
        ]
        emit({"k": "ready", "t": time.time_ns()})
        while not stop.wait(0.2):
            pass
        for sub in subs:
            sub.undeclare()
    finally:
        session.close()
    return 0


class Observed:
    """What the observer printed, parsed as it arrives (a reader thread)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lock = threading.Lock()
        self.states: list[dict[str, Any]] = []
        self.cmds: list[dict[str, Any]] = []
        self.truths: list[dict[str, Any]] = []
        self.status: dict[str, dict[str, int]] = {}
        self.other: list[str] = []
        self.ready = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                with self.lock:
                    self.other.append(line)
                continue
            with self.lock:
                k = rec.get("k")
                if k == "state":
                    self.states.append(rec)
                elif k == "cmd":
                    self.cmds.append(rec)
                elif k == "truth":
                    self.truths.append(rec)
                elif k == "status":
                    self.status[rec["node"]] = rec["counters"]
                elif k == "ready":
                    self.ready.set()

    def counter(self, node: str, name: str) -> int:
        with self.lock:
            return self.status.get(node, {}).get(name, 0)


def observer_argv(connect: str, certs: Path) -> list[str]:
    return [sys.executable, "-m", "beltgrip.bench.netns", "observe", connect, str(certs)]


def launch_argv(pipeline: Path) -> list[str]:
    return [sys.executable, "-m", "beltgrip.cli", "launch", str(pipeline)]


def popen(argv: list[str], env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **env},
    )


def collect(proc: subprocess.Popen[str]) -> list[str]:
    lines: list[str] = []
    assert proc.stdout is not None
    out = proc.stdout
    threading.Thread(target=lambda: lines.extend(out), daemon=True).start()
    return lines


def stop(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> int:
    """SIGINT, then SIGKILL after `timeout_s`; the exit code (negative if killed)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


# -- the benchmark ------------------------------------------------------------------------
@dataclass
class Split:
    """A running robot/workstation split: both launches and the robot-side observer.

    `link` None runs both sides in this machine's own network namespace over loopback,
    the workstation connecting to 127.0.0.1, as tests/test_security_tls.py does."""

    folder: Path
    link: Link | None = None
    recorder: dict[str, Any] = field(default_factory=dict)  # extra recorder params
    port: int = 0
    procs: dict[str, subprocess.Popen[str]] = field(default_factory=dict)
    logs: dict[str, list[str]] = field(default_factory=dict)
    obs: Observed | None = None

    def __enter__(self) -> Split:
        from beltgrip.security.certs import make_deployment

        host = self.link.robot_ip if self.link else "127.0.0.1"
        self.port = PORT if self.link else free_port()
        certs = self.folder / "certs"
        make_deployment(certs, (host,))
        env = {"BELTGRIP_CERT_DIR": str(certs), "BELTGRIP_ROBOT_HOST": host}
        robot = robot_pipeline(self.folder, self.port, "0.0.0.0" if self.link else "127.0.0.1")
        ws = workstation_pipeline(self.folder, self.recording, self.port)
        if self.recorder:
            doc = json.loads(ws.read_text())
            doc["nodes"]["recorder"]["params"].update(self.recorder)
            ws.write_text(json.dumps(doc, indent=2))

        def run(side: str, argv: list[str]) -> subprocess.Popen[str]:
            return popen(self.link.exec(side, argv) if self.link else argv, env)

        try:
            self.procs["robot"] = run("robot", launch_argv(robot))
            self.logs["robot"] = collect(self.procs["robot"])
            obs = run("robot", observer_argv(f"tls/localhost:{self.port}", certs))
            self.procs["observer"] = obs
            self.obs = Observed(obs)
            self.procs["workstation"] = run("ws", launch_argv(ws))
            self.logs["workstation"] = collect(self.procs["workstation"])
        except BaseException:
            self.close()
            raise
        return self

    @property
    def recording(self) -> Path:
        return self.folder / "ws.mcap"

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> dict[str, int]:
        """Stop the workstation, the observer, then the robot; their exit codes."""
        return {
            name: stop(self.procs[name])
            for name in ("workstation", "observer", "robot")
            if name in self.procs
        }

    def wait_flowing(self, timeout_s: float) -> bool:
        """Until commands reach the robot in time and the belts turn."""
        obs = self.obs
        assert obs is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with obs.lock:
                fresh = sum(1 for c in obs.cmds[-50:] if c["t"] <= c["deadline"])
                moving = any(s["belt"][0] != 0.0 for s in obs.states[-5:])
            if fresh >= 20 and moving:
                return True
            if any(p.poll() is not None for p in self.procs.values()):
                return False
            time.sleep(0.1)
        return False

    def tail(self, n: int = 30) -> str:
        return "\n".join(f"--- {name}\n" + "".join(lines[-n:]) for name, lines in self.logs.items())


def measure(link: Link | None, seconds: float, cut_s: float, compression: str) -> dict[str, Any]:
    """One run: wait for the loop, then `seconds` of frame-to-command latency on the robot
    side; a cut of `cut_s` halfway when > 0 (namespaces only)."""
    with tempfile.TemporaryDirectory(prefix="beltgrip-netns-") as tmp:
        split = Split(Path(tmp), link, {"compression": compression})
        with split:
            obs = split.obs
            assert obs is not None
            if not split.wait_flowing(90):
                return {"mode": "netns" if link else "loopback", "error": split.tail()}
            t0 = time.time_ns()
            cut = (0, 0)
            if cut_s > 0 and link is not None:
                time.sleep(seconds / 2)
                t_cut = time.time_ns()
                link.set_up(False)
                time.sleep(cut_s)
                link.set_up(True)
                cut = (t_cut, time.time_ns())
                time.sleep(seconds / 2)
            else:
                time.sleep(seconds)
            t1 = time.time_ns()
            rc = split.close()
        with obs.lock:
            cmds = [c for c in obs.cmds if t0 <= c["t"] <= t1]
            states = [s for s in obs.states if t0 <= s["t"] <= t1]
            bridge = dict(obs.status.get("motors", {}))
    fresh = [c for c in cmds if c["t"] <= c["deadline"]]
    lat = [(c["t"] - c["stamp"]) / 1e6 for c in cmds]
    out: dict[str, Any] = {
        "mode": "netns" if link else "loopback",
        "seconds": round((t1 - t0) / 1e9, 1),
        "commands": len(cmds),
        "command_hz": round(len(cmds) / ((t1 - t0) / 1e9), 1),
        "late_on_arrival": len(cmds) - len(fresh),
        "frame_to_command_ms": {
            "p50": nearest_rank(lat, 0.5, 1),
            "p90": nearest_rank(lat, 0.9, 1),
            "p99": nearest_rank(lat, 0.99, 1),
            "max": round(max(lat), 1) if lat else None,
        },
        "hand_states": len(states),
        "bridge_commands_rejected": bridge.get("commands_rejected", 0),
        "exit_codes": rc,
    }
    if cut[0]:
        t_cut, t_up = cut
        before = [c["t"] for c in fresh if c["t"] < t_cut]
        after = [c for c in fresh if c["t"] > t_up]
        held = [s["stamp"] for s in states if s["stamp"] > t_cut and s["belt"] == [0.0, 0.0]]
        out["cut"] = {
            "cut_s": round((t_up - t_cut) / 1e9, 2),
            "last_fresh_command_before_cut_ms": round((t_cut - before[-1]) / 1e6, 1)
            if before
            else None,
            "belts_zero_after_cut_ms": round((held[0] - t_cut) / 1e6, 1) if held else None,
            "first_fresh_command_after_restore_ms": round((after[0]["t"] - t_up) / 1e6, 1)
            if after
            else None,
            "stale_commands_after_restore": sum(
                1 for c in cmds if c["t"] > t_up and c["t"] > c["deadline"]
            ),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["observe"]:
        return observe(argv[1], Path(argv[2]))
    ap = argparse.ArgumentParser(
        prog="python -m beltgrip.bench.netns", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--seconds", type=float, default=20.0, help="measured seconds per run")
    ap.add_argument("--cut-s", type=float, default=0.0, help="cut the netns link this long")
    ap.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    ap.add_argument("--only", choices=["loopback", "netns"], default=None)
    args = ap.parse_args(argv)
    why = netns_unavailable()
    results = []
    if args.only != "netns":
        results.append(measure(None, args.seconds, 0.0, args.compression))
        print(json.dumps(results[-1]), flush=True)
    if args.only != "loopback":
        if why:
            print(json.dumps({"mode": "netns", "skipped": why}), flush=True)
        else:
            with Link() as link:
                results.append(measure(link, args.seconds, args.cut_s, args.compression))
            print(json.dumps(results[-1]), flush=True)
    print(f"{'mode':<9} {'commands':>8} {'Hz':>6} {'p50 ms':>7} {'p90 ms':>7} {'p99 ms':>7}")
    for r in results:
        if "error" in r:
            print(f"{r['mode']:<9} failed")
            continue
        f = r["frame_to_command_ms"]
        print(
            f"{r['mode']:<9} {r['commands']:>8} {r['command_hz']:>6} "
            f"{f['p50']!s:>7} {f['p90']!s:>7} {f['p99']!s:>7}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
