"""Make the certificates of a robot/workstation deployment with the openssl CLI.

    python -m beltgrip.security.certs OUT_DIR [--robot-host NAME ...]

writes a private certificate authority and one key pair per identity, each certificate
signed by that CA and carrying its identity as the subject's common name (CN), which is
what Zenoh's access control matches (`cert_common_names`):

    ca.pem, ca.key                      the CA (keep ca.key offline after signing)
    robot.pem, robot.key                CN beltgrip-robot: the router and robot nodes
    workstation.pem, workstation.key    CN beltgrip-workstation: may command the motors

Every leaf certificate is valid for TLS server and client use (the router listens with
the robot's pair, every node connects with its host's pair) and names the hosts it may
serve as subject alternative names (`--robot-host`, plus localhost and 127.0.0.1 so the
loopback test verifies the server name like a deployment does).

Why the openssl CLI: it is on every Linux robot and CI image, and generating keys with it
adds no Python dependency. Keys are written with mode 0600 and never belong in the
repository (pipelines name them through `${BELTGRIP_CERT_DIR}`).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROBOT_CN = "beltgrip-robot"
WORKSTATION_CN = "beltgrip-workstation"
IDENTITIES = {"robot": ROBOT_CN, "workstation": WORKSTATION_CN}
DEFAULT_HOSTS = ("localhost", "127.0.0.1")


class CertError(RuntimeError):
    """openssl is missing or refused a step; the message names the step."""


def _openssl(*args: str, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertError("the openssl command is not installed (apt-get install openssl)")
    res = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        raise CertError(f"openssl {args[0]} failed: {res.stderr.strip()}")


def _san(hosts: tuple[str, ...]) -> str:
    parts = []
    for h in hosts:
        is_ip = h.replace(".", "").isdigit() or ":" in h
        parts.append(f"IP:{h}" if is_ip else f"DNS:{h}")
    return ",".join(parts)


def make_ca(out: Path, name: str = "ca", cn: str = "beltgrip-ca", days: int = 825) -> Path:
    """A self-signed CA key pair `<name>.key`, `<name>.pem` in `out`; returns the pem."""
    out.mkdir(parents=True, exist_ok=True)
    _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", f"{name}.key", cwd=out)
    os.chmod(out / f"{name}.key", 0o600)
    _openssl(
        "req", "-x509", "-new", "-key", f"{name}.key", "-sha256", "-days", str(days),
        "-subj", f"/CN={cn}", "-addext", "basicConstraints=critical,CA:TRUE",
        "-addext", "keyUsage=critical,keyCertSign,cRLSign", "-out", f"{name}.pem",
        cwd=out,
    )  # fmt: skip
    return out / f"{name}.pem"


def make_leaf(
    out: Path,
    name: str,
    cn: str,
    hosts: tuple[str, ...] = DEFAULT_HOSTS,
    ca: str = "ca",
    days: int = 825,
) -> tuple[Path, Path]:
    """A key pair `<name>.key`, `<name>.pem` signed by `<ca>.pem` in `out`, CN `cn`, for
    TLS server and client use on `hosts`; returns (certificate, key)."""
    _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", f"{name}.key", cwd=out)
    os.chmod(out / f"{name}.key", 0o600)
    ext = (
        "basicConstraints=critical,CA:FALSE\n"
        "keyUsage=critical,digitalSignature,keyEncipherment\n"
        "extendedKeyUsage=serverAuth,clientAuth\n"
        f"subjectAltName={_san(hosts)}\n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        extfile = Path(tmp) / "ext.cnf"
        csr = Path(tmp) / "leaf.csr"
        extfile.write_text(ext)
        _openssl(
            "req", "-new", "-key", f"{name}.key", "-subj", f"/CN={cn}", "-out", str(csr),
            cwd=out,
        )  # fmt: skip
        _openssl(
            "x509", "-req", "-in", str(csr), "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
            "-CAcreateserial", "-days", str(days), "-sha256", "-extfile", str(extfile),
            "-out", f"{name}.pem",
            cwd=out,
        )  # fmt: skip
    return out / f"{name}.pem", out / f"{name}.key"


def make_deployment(out: Path, robot_hosts: tuple[str, ...] = ()) -> dict[str, Path]:
    """The CA and the robot's and workstation's key pairs in `out` (see the module
    docstring); returns {"ca": ..., "robot": ..., "workstation": ...} certificate paths."""
    hosts = tuple(dict.fromkeys((*robot_hosts, *DEFAULT_HOSTS)))
    paths = {"ca": make_ca(out)}
    for ident, cn in IDENTITIES.items():
        paths[ident] = make_leaf(out, ident, cn, hosts)[0]
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m beltgrip.security.certs",
        description="Make a CA and the robot's and workstation's TLS key pairs (openssl).",
    )
    ap.add_argument(
        "out", type=Path, help="folder for ca.pem, robot.pem/.key, workstation.pem/.key"
    )
    ap.add_argument(
        "--robot-host",
        action="append",
        default=[],
        help="a DNS name or IP the workstation uses to reach the robot (repeatable)",
    )
    args = ap.parse_args(argv)
    try:
        paths = make_deployment(args.out, tuple(args.robot_host))
    except CertError as exc:
        print(f"certs: {exc}", file=sys.stderr)
        return 1
    for ident, p in paths.items():
        print(f"{ident}: {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
