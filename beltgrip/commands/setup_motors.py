"""Set up new motors one at a time: ID, baud and the settings the bridge relies on.

A motor out of its box answers as ID 1 at 57,600 bps, whatever its place in the hand.
For each motor (all four in the hand file's order, or those named by --motor), connect
ONLY that motor to the bus adapter, press Enter; this finds it at whatever baud and ID
it has, writes the hand file's ID and baud ([motors]) and the EEPROM settings the motor
bridge relies on (operating mode, drive mode, velocity and current limits, Shutdown bits,
return delay: beltgrip/dynamixel/bridge.py, eeprom_configuration), reads them all back
and prints what changed. Then daisy-chain them and run `beltgrip doctor`.

It refuses, naming what it found, when no motor or more than one answers, or when the
motor is not an XL330-M288-T.

Examples:
  beltgrip setup-motors                                   # all four, prompting for each
  beltgrip setup-motors --motor belt_left --yes           # one, already connected alone
  beltgrip setup-motors --port /dev/ttyUSB1 --hand my_hand.toml

Exit status: 0 when every motor asked for is set up and verified; 1 when one could not be
(the reason is printed, and the ones before it stay set up); 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import sys

from beltgrip.dynamixel.units import ROLES
from beltgrip.hand import ConfigError, load_hand


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--hand", help="hand file (default pipelines/hand.toml)")
    parser.add_argument("--port", default="", help="serial port (default: the hand file's)")
    parser.add_argument(
        "--motor",
        action="append",
        choices=list(ROLES),
        default=[],
        help="set up this motor only (repeatable; default all four, in order)",
    )
    parser.add_argument(
        "--yes",
        action="store_true",
        help="do not wait for Enter before each motor (it is already the only one connected)",
    )


def main(args: argparse.Namespace) -> int:
    from beltgrip.dynamixel.bus import BusError, SdkBus
    from beltgrip.dynamixel.setup import SetupError, setup_motor

    try:
        hand = load_hand(args.hand)
    except ConfigError as exc:
        print(f"beltgrip setup-motors: {exc}", file=sys.stderr)
        return 2
    port = args.port or hand.motors.port
    roles = args.motor or list(ROLES)
    ids = hand.motors.by_role()
    for role in roles:
        if not args.yes:
            prompt = f"Connect ONLY the {role} motor (it becomes ID {ids[role].id}); press Enter"
            try:
                input(prompt + " ")
            except EOFError:
                print("\nbeltgrip setup-motors: no input (use --yes to go on without)")
                return 2
        try:
            bus = SdkBus(port, 57_600, tries=2)
        except BusError as exc:
            print(f"beltgrip setup-motors: {exc}", file=sys.stderr)
            return 2
        try:
            found, changes = setup_motor(bus, hand, role)
        except (SetupError, BusError) as exc:
            print(f"{role}: FAILED: {exc}", file=sys.stderr)
            return 1
        finally:
            bus.close()
        done = ", ".join(f"{c.item} {c.before} -> {c.after}" for c in changes) or "nothing"
        print(f"{role}: set up as {found}; changed: {done}", flush=True)
    if not args.motor:
        print("all four set up: daisy-chain them and run `beltgrip doctor`")
    return 0
