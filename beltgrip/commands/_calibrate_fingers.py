"""Home the fingers: find each one's open stop and closed end, store the zero and stroke.

With the hand EMPTY and the motor bridge stopped (the serial port takes one program),
both fingers close slowly under a low current limit until each stalls against a gauge
block held between them (--gauge-mm, its width), or against each other (--gauge-mm 0),
then open until each stalls against its open stop, and back off 0.5 mm. The encoder
readings at the ends go into the calibration file's [fingers] section; the motor bridge
counts each finger's X from its open stop (-+max_width/2) with them.

The readings hold while the motors stay powered: an XL330 forgets its turn count at a
power cycle or a reboot. Each finger motor's LED is lit once it is homed; the bridge
refuses to start on a calibration whose fingers' LEDs are dark, so run this again after
every power-up. It refuses to write a result whose closed width (from the open stops,
the strokes and the hand file's lead) is more than 1 mm off the gauge.

Examples:
  beltgrip calibrate fingers --gauge-mm 20                  # pipelines/robot.toml's hand
  beltgrip calibrate fingers --port /tmp/ttyDXL --file /tmp/cal.toml --yes
"""

from __future__ import annotations

import argparse
import sys

from beltgrip.calibration.fingers import DEFAULT_SPEED_MM_S
from beltgrip.commands._calibrate_common import calibration_file
from beltgrip.pipeline import PIPELINES_DIR, load_pipeline


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--pipeline",
        default=str(PIPELINES_DIR / "robot.toml"),
        help="the hand's pipeline (default pipelines/robot.toml): hand file, calibration path",
    )
    parser.add_argument("--file", default="", help="calibration file (default: the pipeline's)")
    parser.add_argument("--port", default="", help="serial port (default: the pipeline's)")
    parser.add_argument(
        "--gauge-mm",
        type=float,
        default=0.0,
        help="width of the gauge block between the fingers (default 0: they close on each other)",
    )
    parser.add_argument(
        "--speed-mm-s",
        type=float,
        default=DEFAULT_SPEED_MM_S,
        help=f"finger speed while homing (default {DEFAULT_SPEED_MM_S})",
    )
    parser.add_argument(
        "--current-ma",
        type=float,
        default=None,
        help="current limit while homing (default: the bridge's squeeze limit, the force cap)",
    )
    parser.add_argument(
        "--yes", action="store_true", help="do not wait for Enter (the hand is empty, gauge placed)"
    )


def main(args: argparse.Namespace) -> int:
    from beltgrip.calibration.fingers import FingerHoming, HomingError, HomingSettingsError
    from beltgrip.calibration.store import update_calibration
    from beltgrip.dynamixel.bus import BusError, SdkBus

    pipeline = load_pipeline(args.pipeline)
    path = calibration_file(args.file, pipeline.path)
    hand = pipeline.hand()
    bridge = next(
        (pipeline.params[n] for n, s in pipeline.spec.nodes.items() if s.type == "motor_bridge"),
        None,
    )
    port = args.port or (bridge.port if bridge else "") or hand.motors.port
    if not args.yes:
        what = (
            f"a {args.gauge_mm} mm gauge block between the fingers" if args.gauge_mm else "nothing"
        )
        try:
            input(f"The hand must hold {what}; the fingers will close and open. Enter to go on ")
        except EOFError:
            print("\nbeltgrip calibrate fingers: no input (use --yes)", file=sys.stderr)
            return 2
    try:
        bus = SdkBus(port, hand.motors.baud, tries=3)
    except BusError as exc:
        print(f"beltgrip calibrate fingers: {exc}", file=sys.stderr)
        return 2
    try:
        homing = FingerHoming(
            bus,
            hand,
            gauge_mm=args.gauge_mm,
            speed_mm_s=args.speed_mm_s,
            current_ma=args.current_ma,
        )
        fingers = homing.run()
    except HomingSettingsError as exc:
        print(f"beltgrip calibrate fingers: {exc}", file=sys.stderr)
        return 2
    except HomingError as exc:
        print(f"beltgrip calibrate fingers: {exc}", file=sys.stderr)
        return 1
    except BusError as exc:
        print(f"beltgrip calibrate fingers: the bus failed: {exc}", file=sys.stderr)
        return 1
    finally:
        bus.close()
    update_calibration(path, hand=pipeline.spec.namespace, fingers=fingers)
    for role, c in fingers.by_role().items():
        print(
            f"{role}: open stop at {c.open_pulses} pulses, closed at {c.closed_pulses},"
            f" stroke {c.stroke_mm:.2f} mm"
        )
    print(f"closed width {fingers.width_error_mm:+.2f} mm off the gauge; written to {path}")
    return 0
