"""`beltgrip doctor`'s camera and bus checks: the camera through pyrealsense2's software
device (a D405's name, serial, firmware and USB type registered on it), the bus against a
listening and a closed loopback port and certificates made by beltgrip.security.certs,
through the CLI for the workstation's view."""

from __future__ import annotations

import datetime
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import free_port, write_pipeline

from beltgrip.capture.settings import CaptureSettings
from beltgrip.doctor.bus import check_certificates, check_router
from beltgrip.hand import load_hand
from beltgrip.pipeline import load_pipeline
from beltgrip.security.certs import make_ca, make_leaf

HAND = load_hand()


def _software_d405(usb: str, fps: int = 90):  # noqa: ANN202 - the SDK's device
    pytest.importorskip("pyrealsense2")
    from beltgrip.capture.frames import Intrinsics
    from beltgrip.capture.synthetic import SyntheticD405

    c = HAND.camera
    syn = SyntheticD405(Intrinsics(c.width, c.height, c.fx, c.fy, c.cx, c.cy), fps)
    rs = syn.rs
    syn.device.register_info(rs.camera_info.firmware_version, "5.16.0.1")
    syn.device.register_info(rs.camera_info.usb_type_descriptor, usb)
    return syn


def test_the_camera_checks_name_usb_2_and_a_missing_mode() -> None:
    from beltgrip.doctor.camera import check_device

    good = {c.name: c for c in check_device(_software_d405("3.2").device, CaptureSettings(), HAND)}
    assert all(c.ok for c in good.values()), [c.line() for c in good.values()]
    assert "SYNTH0001" in good["camera"].detail and good["camera: firmware"].detail == "5.16.0.1"
    assert "color bgr8 848x480@90" in good["camera: modes"].detail
    bad = {
        c.name: c
        for c in check_device(_software_d405("2.1", fps=30).device, CaptureSettings(), HAND)
    }
    assert not bad["camera: USB"].ok and "USB 3" in bad["camera: USB"].hint
    assert not bad["camera: modes"].ok
    assert "missing color bgr8 848x480@90" in bad["camera: modes"].detail
    # asking for what it has passes
    ok30 = check_device(_software_d405("3.2", fps=30).device, CaptureSettings(fps=30), HAND)
    assert all(c.ok for c in ok30)


def _client_pipeline(tmp_path: Path, port: int, zenoh: dict | None = None) -> Path:
    doc_path, _ = write_pipeline(tmp_path, {}, port=port)
    doc = json.loads(doc_path.read_text())
    doc["nodes"] = {"probe": {"type": "probe", "params": {"topic": "hand.state"}}}
    doc["bus"]["zenoh"] = zenoh or {}
    doc_path.write_text(json.dumps(doc))
    return doc_path


def test_the_router_is_reachable_or_named(tmp_path: Path) -> None:
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen()
        up = srv.getsockname()[1]
        (ok,) = check_router(load_pipeline(_client_pipeline(tmp_path, up)))
        assert ok.ok and ok.detail == "reachable"
    down = free_port()
    (bad,) = check_router(load_pipeline(_client_pipeline(tmp_path, down)))
    assert not bad.ok and f"127.0.0.1:{down}" in bad.name and "robot side" in bad.hint


def test_certificates_valid_expiring_and_missing(tmp_path: Path) -> None:
    certs = tmp_path / "certs"
    make_ca(certs, days=400)
    make_leaf(certs, "workstation", "beltgrip-workstation", days=20)
    tls = "transport/link/tls/"
    zenoh = {
        tls + "root_ca_certificate": str(certs / "ca.pem"),
        tls + "connect_certificate": str(certs / "workstation.pem"),
        tls + "listen_certificate": str(certs / "absent.pem"),
    }
    checks = {
        c.name: c for c in check_certificates(load_pipeline(_client_pipeline(tmp_path, 1, zenoh)))
    }
    assert checks["bus: root_ca_certificate"].ok  # 400 days
    leaf = checks["bus: connect_certificate"]
    assert not leaf.ok and "valid for 20 more days" in leaf.detail  # under 30: renew
    assert not checks["bus: listen_certificate"].ok
    later = datetime.datetime.now(datetime.UTC) + datetime.timedelta(days=500)
    expired = {
        c.name: c
        for c in check_certificates(load_pipeline(_client_pipeline(tmp_path, 1, zenoh)), now=later)
    }
    assert "expired" in expired["bus: root_ca_certificate"].detail


def test_doctor_on_the_workstation_names_an_unreachable_robot(tmp_path: Path) -> None:
    pipeline = _client_pipeline(tmp_path, free_port())
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "beltgrip.cli",
            "doctor",
            "--pipeline",
            str(pipeline),
            "--no-motors",
            "--no-camera",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1
    assert "[FAIL] bus: tcp/127.0.0.1:" in r.stdout and "unreachable" in r.stdout
