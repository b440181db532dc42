"""The bus: the router reachable, the TLS certificates valid and not near expiry."""

from __future__ import annotations

import datetime
import socket
import subprocess
from pathlib import Path

from beltgrip.doctor.check import Check
from beltgrip.pipeline import Pipeline

EXPIRY_WARN_DAYS = 30  # CHOICE: a month to renew (beltgrip certs makes new ones)
CONNECT_TIMEOUT_S = 2.0
CERT_KEYS = ("root_ca_certificate", "connect_certificate", "listen_certificate")


def _host_port(endpoint: str) -> tuple[str, int] | None:
    """("host", port) of a tcp/ or tls/ Zenoh endpoint, None for others."""
    proto, _, rest = endpoint.partition("/")
    if proto not in ("tcp", "tls") or ":" not in rest:
        return None
    host, _, port = rest.split("#")[0].rpartition(":")
    try:
        return host.strip("[]"), int(port)
    except ValueError:
        return None


def check_router(pipeline: Pipeline) -> list[Check]:
    """Each endpoint of `bus.connect` accepts a TCP connection (a client pipeline only)."""
    bus = pipeline.spec.bus
    if bus.mode != "client" or not bus.connect:
        return [Check("bus: router", True, f"{bus.mode} mode, no router to reach")]
    out = []
    for ep in bus.connect:
        hp = _host_port(ep)
        if hp is None:
            out.append(Check(f"bus: {ep}", True, "not a TCP endpoint: not checked"))
            continue
        try:
            with socket.create_connection(hp, timeout=CONNECT_TIMEOUT_S):
                pass
            out.append(Check(f"bus: {ep}", True, "reachable"))
        except OSError as exc:
            out.append(
                Check(
                    f"bus: {ep}",
                    False,
                    f"unreachable: {exc}",
                    "start the robot side first (beltgrip launch pipelines/robot.toml"
                    " --only robot); check the address and the firewall",
                )
            )
    return out


def cert_expiry(path: Path) -> datetime.datetime:
    """notAfter of a PEM certificate (openssl, as beltgrip.security.certs makes them)."""
    r = subprocess.run(
        ["openssl", "x509", "-enddate", "-noout", "-in", str(path)],
        capture_output=True,
        text=True,
        timeout=10,
        check=False,
    )
    if r.returncode != 0 or "notAfter=" not in r.stdout:
        raise ValueError(r.stderr.strip() or "not a certificate")
    text = r.stdout.strip().split("=", 1)[1]
    when = datetime.datetime.strptime(text.replace("  ", " "), "%b %d %H:%M:%S %Y %Z")
    return when.replace(tzinfo=datetime.UTC)


def check_certificates(pipeline: Pipeline, now: datetime.datetime | None = None) -> list[Check]:
    now = now or datetime.datetime.now(datetime.UTC)
    files = {
        k.rsplit("/", 1)[-1]: v
        for k, v in pipeline.spec.bus.zenoh.items()
        if k.rsplit("/", 1)[-1] in CERT_KEYS and isinstance(v, str)
    }
    if not files:
        return []
    out = []
    for key, value in files.items():
        path = Path(value)
        name = f"bus: {key}"
        if not path.exists():
            out.append(
                Check(
                    name,
                    False,
                    f"{path} does not exist",
                    "python -m beltgrip.security.certs makes them (docs/real-hand.md)",
                )
            )
            continue
        try:
            until = cert_expiry(path)
        except ValueError as exc:
            out.append(Check(name, False, f"{path}: {exc}", "make it again"))
            continue
        days = (until - now).total_seconds() / 86400
        ok = days > EXPIRY_WARN_DAYS
        state = "expired" if days < 0 else f"valid for {days:.0f} more days"
        out.append(
            Check(
                name,
                ok,
                f"{path.name}: {state} (until {until:%Y-%m-%d})",
                "renew them: python -m beltgrip.security.certs OUT_DIR",
            )
        )
    return out
