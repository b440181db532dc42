"""Security on loopback: mutual TLS and access control keep the motors to the workstation.

The robot half of pipelines/secure_robot.toml (its router with the generated access
control, and the motor bridge on an emulated bus) runs on a fresh loopback port with
certificates made for the test. Sessions then try to command the motors:
- with the workstation's certificate: the command reaches the motor bridge (its
  `received:control.command` counter rises and the belts move);
- with the robot's own certificate, or with a certificate of the same CA and another
  name: the router drops the command, the bridge never receives it, the belts stay still;
- without a client certificate: the TLS link is refused, no session opens.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
import tomllib
from pathlib import Path

import pytest
import zenoh
from helpers import RX_TIMEOUT_MS, free_port, launch, wait_matched, wait_until

from beltgrip.bus.runtime import BusConfig, zenoh_config
from beltgrip.hand import DEFAULT_HAND_FILE, ConfigError
from beltgrip.pipeline import PIPELINES_DIR, load_pipeline
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import LR, HandCommand, HandState, Header, NodeStatus
from beltgrip.security import acl
from beltgrip.security.certs import make_deployment, make_leaf

ROBOT_FILE = PIPELINES_DIR / "secure_robot.toml"
TLS = "transport/link/tls/"


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("certs")
    make_deployment(d)
    make_leaf(d, "intruder", "beltgrip-intruder")  # signed by the same CA, wrong name
    return d


def session(port: int, certs: Path, who: str | None, timeout_ms: int = 10000) -> zenoh.Session:
    z: dict[str, object] = {
        TLS + "root_ca_certificate": str(certs / "ca.pem"),
        TLS + "enable_mtls": True,
        "connect/timeout_ms": timeout_ms,
    }
    if who:
        z[TLS + "connect_certificate"] = str(certs / f"{who}.pem")
        z[TLS + "connect_private_key"] = str(certs / f"{who}.key")
    return zenoh.open(zenoh_config(BusConfig(connect=(f"tls/localhost:{port}",), zenoh_config=z)))


def robot_pipeline(folder: Path, port: int) -> Path:
    """secure_robot.toml's router and motor bridge (emulated) on loopback `port`."""
    raw = tomllib.loads(ROBOT_FILE.read_text())
    raw["hand"] = str(DEFAULT_HAND_FILE)
    raw["bus"]["connect"] = [f"tls/localhost:{port}"]
    router = raw["nodes"]["router"]
    router["params"]["listen"] = [f"tls/127.0.0.1:{port}"]
    motors = raw["nodes"]["motors"]
    motors["params"] = {"emulate": True, "rate_hz": 100.0, "rx_timeout_ms": RX_TIMEOUT_MS}
    raw["nodes"] = {"router": router, "motors": motors}
    path = folder / "robot.json"
    path.write_text(json.dumps(raw, indent=2))
    return path


def command(seq: int) -> bytes:
    now = time.time_ns()
    return encode(
        HandCommand(
            header=Header(seq=seq, stamp_ns=now),
            finger_vel_mm_s=LR(0.0, 0.0),
            belt_vel_mm_s=LR(-10.0, 10.0),
            deadline_ns=now + 10**9,
        )
    )


def send_commands(s: zenoh.Session, n: int = 30) -> None:
    pub = s.declare_publisher(
        topics.key("control.command"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    # let the declaration reach the router: matched where the identity may publish, a
    # bounded wait where it may not (then nothing ever matches)
    wait_matched(pub, 2.0)
    for k in range(n):
        pub.put(command(k))
        time.sleep(0.01)
    pub.undeclare()


def test_only_the_workstation_identity_reaches_the_motor_bridge(
    tmp_path: Path, certs: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("BELTGRIP_CERT_DIR", str(certs))
    port = free_port()
    proc = launch(robot_pipeline(tmp_path, port))
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    states: list[HandState] = []
    status: list[NodeStatus] = []
    watcher = None
    try:
        watcher = session(port, certs, "workstation")  # the workstation may read all
        watcher.declare_subscriber(
            topics.key("hand.state"),
            lambda s: states.append(decode(HandState, s.payload.to_bytes())),
        )
        watcher.declare_subscriber(
            topics.key("node.status", node="motors"),
            lambda s: status.append(decode(NodeStatus, s.payload.to_bytes())),
        )
        assert wait_until(lambda: len(states) > 5 and status, 30), lines

        def received() -> int:
            return status[-1].counters.get("received:control.command", 0)

        # No client certificate: the TLS handshake is refused, no session at all.
        with pytest.raises(zenoh.ZError):
            session(port, certs, None, timeout_ms=2000)
        # Valid certificates without the right to command: the router drops the puts.
        for who in ("intruder", "robot"):
            s = session(port, certs, who)
            try:
                send_commands(s)
            finally:
                s.close()
        n_status = len(status)
        assert wait_until(lambda: len(status) >= n_status + 2, 5)  # two fresh heartbeats
        assert received() == 0, (status[-1], lines)
        assert all(s.belt_vel_mm_s == LR(0.0, 0.0) for s in states), states[-1]

        # The workstation's identity: the commands reach the bridge and the belts move.
        ws = session(port, certs, "workstation")
        try:
            send_commands(ws)
        finally:
            ws.close()
        assert wait_until(lambda: received() >= 25, 5), (status[-1], lines)
        assert any(s.belt_vel_mm_s.right > 1.0 for s in states)
    finally:
        if watcher is not None:
            watcher.close()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    assert proc.returncode == 0, lines


def test_the_robot_file_embeds_the_generated_access_control() -> None:
    raw = tomllib.loads(ROBOT_FILE.read_text())
    assert raw["nodes"]["router"]["params"]["zenoh"]["access_control"] == acl.access_control()
    # Only the workstation may publish commands and goals.
    for name in ("control.command", "control.goal"):
        assert acl.PUBLISHER[name] == "workstation"
        assert topics.key(name) not in acl.publish_keys("robot")
    assert set(acl.PUBLISHER) == set(topics.TOPICS)  # every topic has an owner


def test_secure_pipelines_take_cert_paths_from_the_environment(
    certs: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("BELTGRIP_CERT_DIR", raising=False)
    monkeypatch.setenv("BELTGRIP_ROBOT_HOST", "robot.example")
    for f in ("secure_robot.toml", "secure_workstation.toml"):
        with pytest.raises(ConfigError, match="BELTGRIP_CERT_DIR is not set"):
            load_pipeline(f).bus_for("recorder" if "workstation" in f else "motors")
    monkeypatch.setenv("BELTGRIP_CERT_DIR", str(certs))
    ws = load_pipeline("secure_workstation.toml").bus_for("controller")
    assert ws.connect == ("tls/robot.example:7447",)
    assert ws.zenoh_config[TLS + "connect_certificate"] == f"{certs}/workstation.pem"
    robot = load_pipeline("secure_robot.toml").bus_for("router")
    assert robot.zenoh_config[TLS + "listen_private_key"] == f"{certs}/robot.key"
    assert all(e.startswith("tls/") for e in robot.listen)  # no plain TCP listener


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) listening on `port`."""
    out = []
    for f in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(f).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, _, p = local.rpartition(":")
            if state == "0A" and int(p, 16) == port:  # 0A: LISTEN
                out.append(addr)
    return out


def test_the_default_simulated_pipeline_listens_on_loopback_only(tmp_path: Path) -> None:
    sim = load_pipeline("sim.toml")
    routers = [n for n, s in sim.spec.nodes.items() if s.type == "router"]
    assert routers
    loopback = ("127.0.0.1", "localhost", "[::1]")
    for r in routers:
        for ep in sim.params[r].listen:
            assert ep.split("/", 1)[1].rsplit(":", 1)[0] in loopback, ep
    for ep in sim.spec.bus.connect:
        assert ep.split("/", 1)[1].rsplit(":", 1)[0] in loopback, ep
    # And Zenoh binds exactly that: run sim.toml's router (on a free port) and look at
    # the kernel's table of listening sockets.
    raw = tomllib.loads((PIPELINES_DIR / "sim.toml").read_text())
    port = free_port()
    ep = raw["nodes"]["router"]["params"]["listen"][0].rsplit(":", 1)[0] + f":{port}"
    raw["nodes"] = {"router": {**raw["nodes"]["router"], "params": {"listen": [ep]}}}
    raw["bus"]["connect"] = [ep]
    raw["hand"] = str(DEFAULT_HAND_FILE)
    path = tmp_path / "router.json"
    path.write_text(json.dumps(raw))
    proc = launch(path)
    try:
        assert wait_until(lambda: bool(_listening(port)), 20)
        assert set(_listening(port)) == {"0100007F"}  # 127.0.0.1, nothing else
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)


ROOT = Path(__file__).resolve().parent.parent
SKIP_DIRS = {".git", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis"}


def test_no_private_key_or_certificate_in_the_repository() -> None:
    found = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.endswith(".egg-info")]
        for f in filenames:
            p = Path(dirpath) / f
            if p.suffix in (".mcap", ".mp4") or p.stat().st_size > 2_000_000:
                continue
            text = p.read_bytes()
            if b"PRIVATE KEY-----" in text and p.suffix != ".py":
                found.append(str(p.relative_to(ROOT)))
            if p.suffix in (".pem", ".key", ".crt", ".p12"):
                found.append(str(p.relative_to(ROOT)))
    assert not found, f"key material in the repository: {found}"
