"""Reboot motors that a Shutdown error turned off, through the running motor bridge.

An overload, overheating or electrical-shock error turns an XL330's torque off until it
is rebooted; the bridge holds the hand and never reboots a motor on its own (the cause,
e.g. a belt jammed against the object, may still be there). Once the cause is fixed, this
asks the bridge (a MotorRequest on the bus) to reboot and re-configure the motors whose
health says needs_reboot, or the one named by --motor, then watches the hand state until
they are ok again.

Finger motors are refused by the bridge: a reboot loses their turn count (see
beltgrip/dynamixel/bridge.py, MotorBridge.reboot).

Examples:
  beltgrip reboot --pipeline pipelines/robot.toml
  beltgrip reboot --connect tcp/192.168.1.20:7447 --motor belt_left

Exit status: 0 when every motor is ok afterwards; 1 when one still is not after
--timeout-s (the reasons are printed), or no hand state arrived; 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

from beltgrip.dynamixel.units import ROLES
from beltgrip.hand import ConfigError
from beltgrip.recording.cli_common import add_bus_arguments, bus_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument(
        "--motor",
        choices=list(ROLES),
        default="",
        help="reboot this motor (default: every motor whose health says needs_reboot)",
    )
    parser.add_argument(
        "--timeout-s",
        type=float,
        default=10.0,
        help="how long to wait for the motors to be ok again (default 10)",
    )


def main(args: argparse.Namespace) -> int:
    import zenoh

    from beltgrip.bus.runtime import zenoh_config
    from beltgrip.schemas import topics
    from beltgrip.schemas.codec import MessageError, decode, encode
    from beltgrip.schemas.messages import HandState, Header, MotorRequest

    if not args.timeout_s > 0:
        print("beltgrip reboot: --timeout-s must be > 0", file=sys.stderr)
        return 2
    try:
        choice = bus_from_args(args)
    except ConfigError as exc:
        print(f"beltgrip reboot: {exc}", file=sys.stderr)
        return 2
    try:
        session = zenoh.open(zenoh_config(choice.bus))
    except Exception as exc:
        print(f"beltgrip reboot: cannot open the bus: {exc}", file=sys.stderr)
        return 1
    states: list[HandState] = []
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        try:
            s = decode(HandState, sample.payload.to_bytes())
        except MessageError:
            return
        with lock:
            states.append(s)

    sub = session.declare_subscriber(topics.key("hand.state", choice.namespace), on_state)
    try:
        pub = session.declare_publisher(
            topics.key("motors.request", choice.namespace),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        deadline = time.monotonic() + args.timeout_s
        while not states and time.monotonic() < deadline:
            time.sleep(0.02)
        if not states:
            print("beltgrip reboot: no hand state on the bus: is the motor bridge running?")
            return 1
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.02)  # the bridge's subscription must have reached us
        req = MotorRequest(
            header=Header(seq=1, stamp_ns=time.time_ns(), frame_id="reboot"),
            action="reboot",
            motor=args.motor,
        )
        pub.put(encode(req))
        sent = time.monotonic()
        print(f"reboot requested: {args.motor or 'every motor that needs it'}", flush=True)
        last = None
        while time.monotonic() < deadline:
            with lock:
                last = states[-1]
            # after the request, and every motor ok (a reboot first passes through fault)
            if time.monotonic() - sent > 0.2 and last.healthy():
                print("every motor ok")
                return 0
            time.sleep(0.05)
        for role, h in zip(ROLES, last.health if last else [], strict=False):
            if h.state != "ok":
                print(f"{role}: {h.state}: {h.reason}")
        return 1
    finally:
        sub.undeclare()
        session.close()
