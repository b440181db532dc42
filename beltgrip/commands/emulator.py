"""Emulate the hand's four XL330-M288-T motors (Dynamixel Protocol 2.0) on a pseudo-terminal.

Prints the pty's device path (and makes --link point at it), then answers the real
dynamixel_sdk as the motors would until Ctrl-C. Point the motor bridge at it with the
node's `port` parameter, or any Dynamixel tool that accepts a device path.

The motors are as `beltgrip setup-motors` leaves them (the hand file's IDs and baud, the
bridge's EEPROM settings). To rehearse a bring-up without hardware: --factory is one
motor as it comes out of its box (ID 1, 57,600 bps), for `beltgrip setup-motors --port`;
--gauge-mm W gives the fingers their end stops (the open stops and a W mm gauge block
between them), for `beltgrip calibrate fingers --port`.

Faults can be injected from the start: --absent ID, --drop ID:N (next N replies lost),
--corrupt ID:N (next N replies with a bad CRC), --delay ID:MS, --hw-error ID:BITS
(Hardware Error Status bits, e.g. 32 = overload). While it runs, one command per line on
stdin changes them: `delay ID MS`, `drop ID N`, `corrupt ID N`, `absent ID 0|1`,
`hw-error ID BITS`, `clear ID` (what each did is printed to stderr). Each bus watchdog
expiry is printed to stderr with its time on the system's monotonic clock.

Exit status: 0 after Ctrl-C / SIGTERM, 2 for bad arguments or hand file.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

from beltgrip.dynamixel import units
from beltgrip.dynamixel.emulator import Emulator, finger_stops
from beltgrip.dynamixel.setup import targets
from beltgrip.hand import ConfigError, load_hand
from beltgrip.signals import StopSignals


def _pair(text: str) -> tuple[int, float]:
    try:
        a, b = text.split(":")
        return int(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ID:VALUE, got {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--hand", help="hand file (default pipelines/hand.toml): motor IDs")
    parser.add_argument("--link", help="also make this path a symlink to the pty")
    parser.add_argument(
        "--finger-start-mm",
        nargs=2,
        type=float,
        default=(-20.0, 20.0),
        metavar=("LEFT", "RIGHT"),
        help="start X of the left and right finger in mm (default -20 20)",
    )
    parser.add_argument(
        "--factory",
        action="store_true",
        help="one motor as it comes from its box (ID 1, 57600 bps), for setup-motors",
    )
    parser.add_argument(
        "--gauge-mm",
        type=float,
        default=None,
        help="give the fingers end stops: the open stops and a gauge block this wide",
    )
    parser.add_argument("--absent", type=int, action="append", default=[], metavar="ID",
                        help="a motor that never answers (repeatable)")  # fmt: skip
    for flag, what in (
        ("--drop", "lose the next N replies of motor ID"),
        ("--corrupt", "send the next N replies of motor ID with a bad CRC"),
        ("--delay", "delay every reply of motor ID by MS milliseconds"),
        ("--hw-error", "set Hardware Error Status of motor ID to BITS (32 = overload)"),
    ):
        parser.add_argument(flag, type=_pair, action="append", default=[],
                            metavar="ID:N", help=f"{what} (repeatable)")  # fmt: skip


def main(args: argparse.Namespace) -> int:
    try:
        hand = load_hand(args.hand)
    except ConfigError as exc:
        print(f"beltgrip emulator: {exc}", file=sys.stderr)
        return 2
    js = units.joints(hand)
    ids = [j.dxl_id for j in js.values()]
    left, right = args.finger_start_mm
    positions = {
        js["finger_left"].dxl_id: js["finger_left"].mm_to_pulses(left),
        js["finger_right"].dxl_id: js["finger_right"].mm_to_pulses(right),
    }
    if args.factory:
        emu = Emulator([1], link=args.link)
    else:
        stops = finger_stops(hand, args.gauge_mm) if args.gauge_mm is not None else None
        emu = Emulator(ids, positions=positions, link=args.link, stops=stops)
        for role, j in js.items():
            for name, value in targets(hand, role):
                emu.motors[j.dxl_id].set(name, value)
    try:
        for i in args.absent:
            emu.faults[i].absent = True
        for i, n in args.drop:
            emu.faults[i].drop_next = int(n)
        for i, n in args.corrupt:
            emu.faults[i].corrupt_next = int(n)
        for i, ms in args.delay:
            emu.faults[i].delay_s = ms / 1000.0
        for i, bits in args.hw_error:
            emu.set_hardware_error(i, int(bits))
    except KeyError as exc:
        print(f"beltgrip emulator: no motor with ID {exc} (IDs: {ids})", file=sys.stderr)
        emu.close()
        return 2
    signals = StopSignals().install()  # a handler must not set an Event (beltgrip.signals)
    emu.start()
    threading.Thread(target=_commands_from_stdin, args=(emu,), daemon=True).start()
    print(emu.port + (f" (linked from {args.link})" if args.link else ""), flush=True)
    reported = {i: 0 for i in emu.motors}
    while not signals.received:
        time.sleep(0.1)
        with emu.lock:
            trips = {i: list(m.watchdog_trips) for i, m in emu.motors.items()}
        for i, times in trips.items():
            for t in times[reported.get(i, 0) :]:  # monotonic: comparable across processes
                print(f"motor {i}: bus watchdog expired at {t:.6f}", file=sys.stderr, flush=True)
            reported[i] = len(times)  # by ID: a motor set up here answers to its new one
    signals.restore()
    emu.close()
    print(f"served {emu.stats.packets} packets, {emu.stats.replies} replies", file=sys.stderr)
    return 0


def _commands_from_stdin(emu: Emulator) -> None:
    """Fault changes at run time, one per line (module docstring); ends at EOF."""
    for line in sys.stdin:
        try:
            done = emu.command(line)
        except ValueError as exc:
            print(f"beltgrip emulator: {exc}", file=sys.stderr, flush=True)
            continue
        if done:
            print(f"beltgrip emulator: {done}", file=sys.stderr, flush=True)
