"""`beltgrip calibrate camera` as a process, against a real Zenoh router on loopback with
a publisher of rendered frames of a mis-mounted camera: the file it writes, its exit
codes, its refusals."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from helpers import BusCamera
from test_calibration_camera import (
    MOUNTS,
    NOMINAL,
    TOL_DEG,
    TOL_MM,
    camera_info,
    target_frames,
)

from beltgrip.calibration import store
from beltgrip.calibration.camera import difference, face_placement
from beltgrip.hand import load_hand
from beltgrip.sim.target import perturbed

HAND = load_hand()
MOUNT = MOUNTS[2]


def calibrate_cli(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "calibrate", "camera", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def Camera(port: int) -> BusCamera:  # noqa: N802 - reads as the camera it stands for
    """The mis-mounted camera's rendered target frames on the bus, as capture publishes
    them (the device's intrinsics, the nominal pose in CameraInfo)."""
    return BusCamera(port, target_frames(MOUNT, face_placement(HAND), n=4), camera_info())


def test_the_command_measures_the_mount_and_writes_the_pipelines_file(
    calibration_bus, tmp_path
) -> None:
    pipeline, port = calibration_bus
    with Camera(port):
        done = calibrate_cli("--pipeline", str(pipeline), "--frames", "5", "--serial", "SN42")
        refused = calibrate_cli(
            "--pipeline", str(pipeline), "--frames", "2", "--file", str(tmp_path / "no.toml"),
            "--max-reprojection-px", "0.001",
        )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "reprojection" in done.stdout and "from nominal" in done.stdout
    cal = store.load_calibration(tmp_path / "cal.toml")
    assert cal.camera is not None and cal.hand == "hand0"
    assert cal.camera.serial == "SN42" and cal.camera.views == 5
    assert "ChArUco 9x7" in cal.camera.target and 0 < cal.camera.reprojection_px < 0.5
    dt, deg = difference(np.array(cal.camera.T_hand_camera), perturbed(NOMINAL, *MOUNT))
    assert np.linalg.norm(dt) < TOL_MM and deg < TOL_DEG
    # above the reprojection limit: exit 1, the reason, nothing written
    assert refused.returncode == 1, refused.stdout + refused.stderr
    assert "refused: reprojection error" in refused.stderr
    assert not (tmp_path / "no.toml").exists()


def test_no_camera_on_the_bus_is_exit_1_within_the_timeout(calibration_bus, tmp_path) -> None:
    pipeline, _ = calibration_bus
    r = calibrate_cli("--pipeline", str(pipeline), "--timeout-s", "2", "--namespace", "nobody")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "no camera frame on nobody/" in r.stderr
    assert not (tmp_path / "cal.toml").exists()


def test_help_bad_arguments_and_the_printable_target(tmp_path: Path) -> None:
    h = calibrate_cli("--help")
    assert h.returncode == 0 and "--placement" in h.stdout and "Exit status" in h.stdout
    bad = calibrate_cli("--squares", "9by7", "--connect", "tcp/127.0.0.1:1")
    assert bad.returncode == 2 and "--squares must be COLSxROWS" in bad.stderr
    nofile = calibrate_cli("--connect", "tcp/127.0.0.1:1")
    assert nofile.returncode == 2 and "no calibration file" in nofile.stderr
    out = tmp_path / "target.png"
    w = calibrate_cli("--write-target", str(out), "--dpi", "300")
    assert w.returncode == 0 and out.stat().st_size > 0, w.stderr
    from PIL import Image

    ppm, margin = 300 / 25.4, round(3 * 300 / 25.4)
    with Image.open(out) as img:  # the card: the board and its 3 mm margins, at 300 dpi
        assert round(img.info["dpi"][0]) == 300
        assert img.size == (round(49.5 * ppm) + 2 * margin, round(38.5 * ppm) + 2 * margin)
