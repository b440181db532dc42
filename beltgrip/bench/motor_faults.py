"""Motor faults as a lab meets them, each tried N times: what the hand did, how long it took.

    python -m beltgrip.bench.motor_faults [--tries 5] [--only kill,silent,overload,late]

The set-up is the robot's: `beltgrip emulator` (four XL330s on a pty, its own process),
a router and the motor bridge node (`beltgrip node`, its own process), and a stand-in for
the controller streaming belts at 20 mm/s. Faults are injected the way a lab meets them:
- kill: the bridge SIGKILLed mid-motion (a crash, an OOM kill, a pulled USB hub);
- silent: one belt motor stops answering for 2 s (a loose cable), then answers again;
- overload: a Shutdown error on one belt (torque off until a reboot), the cause cleared,
  then `beltgrip reboot`;
- late: every reply of one finger motor 40 ms late (a motor answering slowly), 2 s.

Times (all on CLOCK_MONOTONIC / CLOCK_REALTIME, shared by the processes of one machine):
- kill: from the SIGKILL to the belts at 0, i.e. each belt's watchdog expiry as the
  emulator reports it, plus the ramp from 20 mm/s at the belts' acceleration limit;
- silent, overload, late: from the injection to the first HandState (its stamp) whose
  healthy belt reads 0 mm/s, the hold as the motors report it; and from the end of the
  fault (or the reboot) to the first state with every motor ok.
"Lost" is what the fault cost the state stream: HandStates per second during the fault
against the same run before it.

Prints one JSON line per try and a table (min / median / max over the tries). Exit 1 if
any try did not reach its safe state.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from beltgrip.bus.loopback import free_port
from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import units
from beltgrip.hand import DEFAULT_HAND_FILE, HandConfig, load_hand
from beltgrip.launch import NodeProcess

BELT_MM_S = 20.0
RATE_HZ = 100.0
SCENARIOS = ("kill", "silent", "overload", "late")
_TRIP = re.compile(r"motor (\d+): bus watchdog expired at ([0-9.]+)")


@dataclass
class MotorRig:
    """The emulator, a router, the bridge node and a session streaming belt commands.

    Use as a context manager; `fault(line)` writes to the emulator's stdin; `states` are
    (arrival monotonic s, HandState) in arrival order; `trips` the emulator's watchdog
    expiries (motor id, monotonic s)."""

    folder: Path
    rx_timeout_ms: float = 50.0
    hand: HandConfig = field(default_factory=load_hand)
    states: list = field(default_factory=list)
    trips: list[tuple[int, float]] = field(default_factory=list)
    emulator_lines: list[str] = field(default_factory=list)
    streaming: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self.ids = {r: j.dxl_id for r, j in units.joints(self.hand).items()}
        self.lock = threading.Lock()
        self._stop = threading.Event()

    # -- set-up ----------------------------------------------------------------------------
    def __enter__(self) -> MotorRig:
        import zenoh

        from beltgrip.bus.runtime import BusConfig, zenoh_config
        from beltgrip.launch import wait_for_endpoint
        from beltgrip.schemas import topics

        self.link = str(self.folder / "dxl")
        self.emulator = subprocess.Popen(
            [sys.executable, "-m", "beltgrip.cli", "emulator", "--link", self.link],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        if not self.emulator.stdout.readline():  # type: ignore[union-attr]
            raise RuntimeError("beltgrip emulator did not start")
        threading.Thread(target=self._read_emulator, daemon=True).start()
        self.port = free_port()
        ep = f"tcp/127.0.0.1:{self.port}"
        params = {"port": self.link, "rate_hz": RATE_HZ, "rx_timeout_ms": self.rx_timeout_ms}
        doc = {
            "hand": str(DEFAULT_HAND_FILE),
            "bus": {"connect": [ep]},
            "nodes": {
                "router": {"type": "router", "params": {"listen": [ep]}},
                "motors": {"type": "motor_bridge", "params": params},
            },
        }
        pipeline = self.folder / "pipeline.json"
        pipeline.write_text(json.dumps(doc))
        self.router = NodeProcess("router", pipeline)
        if not wait_for_endpoint(ep, 20):
            raise RuntimeError(f"the router did not listen on {ep}")
        self.bridge = NodeProcess("motors", pipeline)
        bus = BusConfig(mode="client", connect=(ep,), zenoh_config={"connect/timeout_ms": 10000})
        self.session = zenoh.open(zenoh_config(bus))
        self.commands = self.session.declare_publisher(
            topics.key("control.command"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._sub = self.session.declare_subscriber(topics.key("hand.state"), self._on_state)
        threading.Thread(target=self._stream, daemon=True).start()
        if not self.wait(lambda: len(self.states) > 5, 30):
            raise RuntimeError(f"no hand state from the bridge: {self.bridge.lines[-5:]}")
        if not self.wait(lambda: self.commands.matching_status.matching, 30):
            raise RuntimeError("the bridge never subscribed to commands")
        self.streaming.set()
        if not self.wait(self.belts_running, 30):
            raise RuntimeError(f"the belts never ran: {self.bridge.lines[-5:]}")
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._sub.undeclare()
        self.session.close()
        self.bridge.stop()
        self.router.stop()
        self.emulator.terminate()
        self.emulator.wait(timeout=10)

    def _read_emulator(self) -> None:
        for line in self.emulator.stderr:  # type: ignore[union-attr]
            self.emulator_lines.append(line)
            m = _TRIP.search(line)
            if m:
                with self.lock:
                    self.trips.append((int(m.group(1)), float(m.group(2))))

    def _on_state(self, sample: Any) -> None:
        from beltgrip.schemas.codec import decode
        from beltgrip.schemas.messages import HandState

        s = decode(HandState, sample.payload.to_bytes())
        with self.lock:
            self.states.append((time.monotonic(), s))

    def _stream(self) -> None:
        """Belts at 20 mm/s while `streaming` is set, every 20 ms: a controller's stream."""
        from beltgrip.schemas.codec import encode
        from beltgrip.schemas.messages import LR, HandCommand, Header

        seq = 0
        while not self._stop.is_set():
            if self.streaming.is_set():
                seq += 1
                now = time.time_ns()
                cmd = HandCommand(
                    Header(seq, now), LR(0.0, 0.0), LR(BELT_MM_S, BELT_MM_S), now + 10**8
                )
                self.commands.put(encode(cmd))
            time.sleep(0.02)

    # -- queries ---------------------------------------------------------------------------
    @staticmethod
    def wait(pred, timeout_s: float) -> bool:  # noqa: ANN001
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pred():
                return True
            time.sleep(0.01)
        return False

    def fault(self, line: str) -> None:
        self.emulator.stdin.write(line + "\n")  # type: ignore[union-attr]
        self.emulator.stdin.flush()  # type: ignore[union-attr]

    def last(self):  # noqa: ANN201 - HandState
        with self.lock:
            return self.states[-1][1]

    def since(self, t: float) -> list:
        with self.lock:
            return [s for a, s in self.states if a >= t]

    def health(self, role: str, s=None):  # noqa: ANN001, ANN201
        return (s or self.last()).health[units.ROLES.index(role)]

    def belts_running(self) -> bool:
        v = self.last().belt_vel_mm_s
        return abs(v.left) > 0.9 * BELT_MM_S and abs(v.right) > 0.9 * BELT_MM_S


# -- scenarios -----------------------------------------------------------------------------
def _first_stamp_s(states: list, pred) -> float | None:  # noqa: ANN001
    for s in states:
        if pred(s):
            return s.header.stamp_ns / 1e9
    return None


def _rate(rig: MotorRig, t0: float, t1: float) -> float:
    with rig.lock:
        n = sum(1 for a, _ in rig.states if t0 <= a < t1)
    return n / (t1 - t0)


def run_kill(rig: MotorRig) -> dict[str, Any]:
    import dynamixel_sdk as sdk

    ramp_s = BELT_MM_S / rig.hand.belt.max_acc_mm_s2
    killed = time.monotonic()
    rig.bridge.kill()
    belts = {rig.ids["belt_left"], rig.ids["belt_right"]}
    rig.wait(lambda: belts <= {i for i, t in rig.trips if t >= killed}, 5)
    with rig.lock:
        trips = {i: t for i, t in rig.trips if i in belts and t >= killed}
    time.sleep(0.3)  # past the trip and the ramp: then read, once (a read feeds the watchdog)
    port = sdk.PortHandler(rig.link)
    port.openPort()
    port.setBaudRate(rig.hand.motors.baud)
    ph = sdk.PacketHandler(2.0)
    vel = [ph.read4ByteTxRx(port, i, ct.item("present_velocity").address)[0] for i in belts]
    torque = [
        ph.read1ByteTxRx(port, rig.ids[r], ct.item("torque_enable").address)[0]
        for r in ("finger_left", "finger_right")
    ]
    port.closePort()
    safe = len(trips) == 2 and all(v == 0 for v in vel) and all(t == 1 for t in torque)
    return {
        "safe": safe,
        "did": "belts stopped by their watchdog, fingers held (torque on)"
        if safe
        else f"belt velocities {vel}, finger torque {torque}, trips {trips}",
        "to_safe_s": max(trips.values()) + ramp_s - killed if len(trips) == 2 else None,
        "to_ok_s": None,
        "lost": "the bridge: no hand state until it is restarted",
    }


def _fault_and_back(rig: MotorRig, inject: str, end: str, fault_s: float) -> dict[str, Any]:
    """Inject, wait `fault_s`, end the fault: the hold's time and the state rate."""
    t_before = time.monotonic()
    time.sleep(1.0)
    normal = _rate(rig, t_before, time.monotonic())
    injected_ns = time.time_ns()
    t_inject = time.monotonic()
    rig.fault(inject)
    time.sleep(fault_s)
    during = _rate(rig, t_inject + min(0.5, fault_s / 2), time.monotonic())
    held = _first_stamp_s(
        [s for s in rig.since(t_inject) if s.header.stamp_ns >= injected_ns],
        lambda s: not s.healthy() and s.belt_vel_mm_s.left == 0.0,
    )
    rig.fault(end)
    return {
        "injected_s": injected_ns / 1e9,
        "held_at_s": held,
        "rate_before_hz": round(normal, 1),
        "rate_during_hz": round(during, 1),
        "back_from_ns": time.time_ns(),
    }


def run_silent(rig: MotorRig) -> dict[str, Any]:
    belt = rig.ids["belt_right"]
    r = _fault_and_back(rig, f"absent {belt} 1", f"absent {belt} 0", 2.0)
    return _finish(rig, r, "both belts held while belt_right was silent, then resumed")


def run_late(rig: MotorRig) -> dict[str, Any]:
    finger = rig.ids["finger_left"]
    r = _fault_and_back(rig, f"delay {finger} 40", f"clear {finger}", 2.0)
    return _finish(rig, r, "bus degraded: the hand held, then resumed")


def run_overload(rig: MotorRig) -> dict[str, Any]:
    belt = rig.ids["belt_left"]
    r = _fault_and_back(rig, f"hw-error {belt} {ct.HW_OVERLOAD}", f"clear {belt}", 1.0)
    time.sleep(0.5)
    still = rig.health("belt_left")
    r["back_from_ns"] = time.time_ns()
    out = subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "reboot", "--connect", f"tcp/127.0.0.1:{rig.port}"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if still.needs_reboot and out.returncode == 0:
        did = "held, torque shown off; still held once the bits cleared; back after reboot"
    else:
        did = f"after clearing: {still}; reboot exit {out.returncode}: {out.stdout.strip()}"
    return _finish(rig, r, did)


def _finish(rig: MotorRig, r: dict[str, Any], did: str) -> dict[str, Any]:
    running = rig.wait(rig.belts_running, 30)
    back = [s for s in rig.since(0.0) if s.header.stamp_ns >= r["back_from_ns"]]
    ok_at = _first_stamp_s(back, lambda s: s.healthy())
    held = r["held_at_s"]
    safe = held is not None and running
    return {
        "safe": safe,
        "did": did if safe else f"held at {held}, running again: {running}",
        "to_safe_s": held - r["injected_s"] if held is not None else None,
        "to_ok_s": ok_at - r["back_from_ns"] / 1e9 if ok_at is not None else None,
        "lost": f"hand state at {r['rate_during_hz']}/s during the fault "
        f"({r['rate_before_hz']}/s before)",
    }


RUNS = {"kill": run_kill, "silent": run_silent, "overload": run_overload, "late": run_late}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tries", type=int, default=5, help="tries per fault (default 5)")
    ap.add_argument("--only", default=",".join(SCENARIOS), help="faults to run, comma-separated")
    args = ap.parse_args(argv)
    chosen = [s.strip() for s in args.only.split(",") if s.strip()]
    bad = [s for s in chosen if s not in RUNS]
    if bad or args.tries < 1:
        print(f"unknown fault(s) {bad}; known: {', '.join(SCENARIOS)}", file=sys.stderr)
        return 2
    results: dict[str, list[dict[str, Any]]] = {}
    for name in chosen:
        for k in range(args.tries):
            with tempfile.TemporaryDirectory() as tmp, MotorRig(Path(tmp)) as rig:
                res = RUNS[name](rig)
            res = {"fault": name, "try": k + 1, **res}
            print(json.dumps(res), flush=True)
            results.setdefault(name, []).append(res)
    print(
        "\n| fault | tries | safe | to safe state, s (min / median / max) | to ok, s | did | lost |"
    )
    print("|---|---|---|---|---|---|---|")
    failed = False
    for name, rs in results.items():
        times = [r["to_safe_s"] for r in rs if r["to_safe_s"] is not None]
        n_safe = sum(r["safe"] for r in rs)
        failed |= n_safe < len(rs)
        span = (
            f"{min(times):.3f} / {statistics.median(times):.3f} / {max(times):.3f}"
            if times
            else "never"
        )
        oks = [r["to_ok_s"] for r in rs if r.get("to_ok_s") is not None]
        ok_span = f"{statistics.median(oks):.2f}" if oks else "-"
        print(
            f"| {name} | {len(rs)} | {n_safe} | {span} | {ok_span} | {rs[0]['did']} "
            f"| {rs[0]['lost']} |"
        )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
