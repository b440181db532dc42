"""Check a real hand: motors, camera, calibration and bus, one line each with a hint.

Reads only; it changes nothing on the hand. Run it on the robot (motors and camera are
there) after `beltgrip setup-motors` and `beltgrip calibrate`, and whenever the hand
"does not move":

- motors: the serial port, the baud, each motor's presence, model, firmware and ID, its
  settings against the hand file and the bridge's configuration (operating mode, limits,
  shutdown bits), the bus watchdog, supply voltage and temperature, hardware-error bits,
  and for a calibrated hand whether the fingers were homed since power-up;
- camera: found, its serial and firmware, on USB 3, the modes the capture node asks for;
- calibration: the pipeline's file, its parts, made with the camera connected;
- bus: each router endpoint of `bus.connect` reachable, TLS certificates valid for more
  than 30 days.

Stop the motor bridge first: the serial port takes one program at a time.

Examples:
  beltgrip doctor                                          # pipelines/robot.toml
  beltgrip doctor --port /tmp/ttyDXL --no-camera           # against `beltgrip emulator`
  beltgrip doctor --pipeline pipelines/workstation.toml --no-motors --no-camera

Exit status: 0 when every check passes; 1 when one fails (each is named, with a hint);
2 for bad arguments (a pipeline that cannot be read).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from beltgrip.hand import ConfigError
from beltgrip.pipeline import PIPELINES_DIR, Pipeline, load_pipeline


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--pipeline",
        default=str(PIPELINES_DIR / "robot.toml"),
        help="the hand's pipeline (default pipelines/robot.toml): hand file, calibration,"
        " capture settings, bus",
    )
    parser.add_argument("--port", default="", help="serial port (default: the pipeline's)")
    parser.add_argument("--no-motors", action="store_true", help="skip the motor checks")
    parser.add_argument("--no-camera", action="store_true", help="skip the camera checks")
    parser.add_argument("--no-bus", action="store_true", help="skip the bus checks")


def _node_params(pipeline: Pipeline, node_type: str) -> Any:
    """The params of the pipeline's (first) node of `node_type`, or None."""
    for name, spec in pipeline.spec.nodes.items():
        if spec.type == node_type:
            return pipeline.params[name]
    return None


def main(args: argparse.Namespace) -> int:
    from beltgrip.capture.settings import CaptureSettings
    from beltgrip.doctor.bus import check_certificates, check_router
    from beltgrip.doctor.calibration import check_calibration
    from beltgrip.doctor.check import Check, failed

    try:
        pipeline = load_pipeline(args.pipeline)
        hand = pipeline.hand()
    except ConfigError as exc:
        print(f"beltgrip doctor: {exc}", file=sys.stderr)
        return 2
    cal_path = pipeline.calibration_path()
    checks: list[Check] = []

    def show(new: list[Check]) -> None:
        for c in new:
            print(c.line(), flush=True)
        checks.extend(new)

    if not args.no_motors:
        from beltgrip.doctor.motors import check_motors

        bridge = _node_params(pipeline, "motor_bridge")
        port = args.port or (bridge.port if bridge else "") or hand.motors.port
        has_fingers = False
        if cal_path is not None and cal_path.exists():
            from beltgrip.calibration.store import load_calibration

            try:
                has_fingers = load_calibration(cal_path).fingers is not None
            except ConfigError:
                pass  # the calibration checks report it
        show(check_motors(port, hand, has_fingers, bridge.rate_hz if bridge else 100.0))
    serial = ""
    if not args.no_camera:
        from beltgrip.doctor.camera import check_camera

        settings = _node_params(pipeline, "capture") or CaptureSettings()
        camera_checks, serial = check_camera(settings, hand)
        show(camera_checks)
    show(check_calibration(cal_path, serial, pipeline.spec.namespace))
    if not args.no_bus:
        show(check_router(pipeline) + check_certificates(pipeline))
    bad = failed(checks)
    if bad:
        print(f"{len(bad)} of {len(checks)} checks failed: {', '.join(c.name for c in bad)}")
        return 1
    print(f"all {len(checks)} checks passed")
    return 0
