"""Benchmark: the motor bridge's cycle against the pty emulator at 4 Mbps, through the
real dynamixel_sdk, beside the wire-time limit of the same packets.

The emulator runs in its own process (`beltgrip emulator`), so the measured time is the
bridge's side: SDK packet building, pyserial, the pty, the emulator's answer, parsing.
A pty has no baud rate, so the figure is the software cost, not a 4 Mbps bus; the
wire-time figures are computed from the packet sizes at 10 bits per byte.

    python -m beltgrip.bench.motor_bridge [--cycles 2000]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from beltgrip.dynamixel.bridge import MotorBridge
from beltgrip.dynamixel.bus import SdkBus
from beltgrip.hand import load_hand
from beltgrip.schemas.messages import LR, HandCommand, Header


def wire_ms(n_bytes: int, baud: int) -> float:
    return n_bytes * 10 / baud * 1000


def packet_bytes(n: int) -> dict[str, int]:
    """Bytes on the wire per cycle for n motors (no stuffing)."""
    return {
        "sync_read_10B": 14 + n + n * (11 + 10),  # instruction + one status per motor
        "sync_write_4B": 14 + n * (1 + 4),
        "bulk_write_goals": 10 + 2 * (5 + 8) + (n - 2) * (5 + 4),  # what the bridge sends
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=2000)
    args = ap.parse_args(argv)
    hand = load_hand()
    baud = hand.motors.baud
    link = Path(tempfile.mkdtemp()) / "dxl"
    emu = subprocess.Popen(
        [sys.executable, "-m", "beltgrip.cli", "emulator", "--link", str(link)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        emu.stdout.readline()  # the pty path: the emulator is serving
        bus = SdkBus(str(link), baud, rx_timeout_ms=5)
        bridge = MotorBridge(bus, hand)
        bridge.start()
        now = time.time_ns()
        cmd = HandCommand(
            header=Header(seq=1, stamp_ns=now),
            finger_vel_mm_s=LR(1.0, -1.0),
            belt_vel_mm_s=LR(-10.0, 10.0),
            deadline_ns=now + 10**12,
        )
        reads, writes, totals, faults = [], [], [], 0
        for _ in range(args.cycles):
            bridge.submit(cmd)
            t = time.perf_counter()
            rep = bridge.cycle()
            totals.append(time.perf_counter() - t)
            reads.append(rep.read_s)
            writes.append(rep.write_s)
            faults += bool(rep.faults)
        bridge.stop()
        bus.close()
    finally:
        emu.terminate()
        emu.wait(timeout=10)

    def ms(xs: list[float]) -> dict[str, float]:
        xs = sorted(xs)
        return {
            "median_ms": round(statistics.median(xs) * 1000, 4),
            "p99_ms": round(xs[int(0.99 * (len(xs) - 1))] * 1000, 4),
            "max_ms": round(xs[-1] * 1000, 4),
        }

    pb = packet_bytes(4)
    out = {
        "cycles": args.cycles,
        "cycles_with_faults": faults,
        "baud": baud,
        "read": ms(reads),
        "write": ms(writes),
        "cycle": ms(totals),
        "cycle_rate_hz_at_median": round(1 / statistics.median(totals), 1),
        "wire_bytes": pb,
        "wire_limit_ms": {
            "sync_read_plus_sync_write_4B": round(
                wire_ms(pb["sync_read_10B"] + pb["sync_write_4B"], baud), 4
            ),
            "sync_read_plus_bridge_bulk_write": round(
                wire_ms(pb["sync_read_10B"] + pb["bulk_write_goals"], baud), 4
            ),
        },
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
