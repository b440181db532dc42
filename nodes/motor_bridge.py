"""The motor bridge node: control.command -> four XL330-M288-T -> hand.state.

A thin loop around `beltgrip.dynamixel.bridge.MotorBridge` (all logic, safety included,
lives there): it cycles the bus at `rate_hz` (one sync read, one bulk write), publishes
a HandState every cycle (with each motor's health, faults included), hands every command
to the bridge (which rejects and counts bad ones), logs each change of a motor's health
(fault, recovered) and counts faults by motor in NodeStatus.

Reboots: a motor with a Shutdown error (overload, overheating, electrical shock) keeps its
torque off until rebooted, and the bridge never reboots one on its own (the cause, e.g. a
finger pressing a jammed object, may still be there). The operator asks for it with
`beltgrip reboot-motors` (a MotorRequest on motors.request) once the cause is fixed.

Timing figures go into NodeStatus: gauges `read_us`, `write_us` (the last cycle's sync
read and bulk write), and the rate `cycles` (cycles per second over the last second).

`emulate = true` runs an emulated bus (beltgrip.dynamixel.emulator) on a pty inside the
node and drives it through the real SDK: a pipeline without hardware, and the node test.
"""

from __future__ import annotations

import os
import time

import msgspec

from beltgrip.bus.runtime import NodeContext
from beltgrip.calibration import store
from beltgrip.calibration.fingers import zero_pulses
from beltgrip.dynamixel import units
from beltgrip.dynamixel.bridge import MotorBridge, StartupError
from beltgrip.dynamixel.bus import BusError, SdkBus
from beltgrip.hand import ConfigError
from beltgrip.schemas.messages import HandCommand, MotorRequest

STOP_RANK = 1  # stops with the controller: belts stop and fingers hold before the bus goes


class Params(msgspec.Struct, forbid_unknown_fields=True):
    port: str = ""  # "" = the hand file's motors.port
    baud: int = 0  # 0 = the hand file's motors.baud
    rate_hz: float = 100.0  # bus cycles per second
    tries: int = 3  # attempts per bus operation before a fault is reported
    rx_timeout_ms: float = 0.0  # 0 = the SDK's (~34 ms); lower only with a 1 ms latency timer
    # False when command stamps are not on this machine's wall clock (a simulator's clock):
    # then only the arrival timeout (hand file command_timeout_ms) applies.
    check_deadline: bool = True
    emulate: bool = False  # run an emulated bus on a pty inside the node
    emulate_finger_start_mm: tuple[float, float] = (-20.0, 20.0)  # emulated fingers' start X
    # Wait up to this long for `port` to appear: a bus made by another process (the
    # hardware-in-the-loop simulator's pty, started alongside) or a USB adapter being
    # plugged in. 0: the port must exist at start.
    port_wait_s: float = 0.0


def _wait_for_port(ctx: NodeContext, port: str, timeout_s: float) -> bool:
    """True once `port` exists (False after `timeout_s`, or if the node is stopped)."""
    deadline = time.monotonic() + timeout_s
    while not os.path.exists(port):
        if time.monotonic() > deadline or ctx.stopping.wait(0.05):
            return False
    return True


def run(ctx: NodeContext, params: Params) -> int:
    if ctx.hand is None:
        ctx.error("the motor bridge needs the hand configuration (pipeline `hand`)")
        return 2
    if params.rate_hz <= 0:
        ctx.error(f"rate_hz must be > 0, got {params.rate_hz}")
        return 2
    hand = ctx.hand
    try:
        cal, line = store.for_node(ctx.calibration_path)
    except ConfigError as exc:
        ctx.error(str(exc))
        return 2
    zero = None
    if cal is not None and cal.fingers is not None:
        zero = zero_pulses(cal.fingers)
        ctx.log(f"{line}; finger zeros (open stops) at {zero} pulses")
    else:
        ctx.log(f"{line}; no finger calibration: pulse 0 is taken as each open stop")
    emu = None
    port = params.port or hand.motors.port
    if params.emulate:
        from beltgrip.dynamixel.emulator import Emulator

        js = units.joints(hand)
        start = dict(
            zip(("finger_left", "finger_right"), params.emulate_finger_start_mm, strict=True)
        )
        emu = Emulator(
            [j.dxl_id for j in js.values()],
            positions={js[r].dxl_id: js[r].mm_to_pulses(mm) for r, mm in start.items()},
            baud=params.baud or hand.motors.baud,
        ).start()
        port = emu.port
        ctx.log(f"emulated bus on {port}")
    if params.port_wait_s > 0 and not _wait_for_port(ctx, port, params.port_wait_s):
        ctx.error(f"{port} did not appear within {params.port_wait_s} s")
        return 2
    try:
        bus = SdkBus(
            port,
            params.baud or hand.motors.baud,
            tries=params.tries,
            rx_timeout_ms=params.rx_timeout_ms or None,
        )
    except BusError as exc:
        ctx.error(str(exc))
        if emu:
            emu.close()
        return 2
    try:
        bridge = MotorBridge(
            bus,
            hand,
            check_deadline=params.check_deadline,
            rate_hz=params.rate_hz,
            finger_zero_pulses=zero,
        )
    except ValueError as exc:  # the watchdog cannot be set from these settings
        ctx.error(str(exc))
        bus.close()
        if emu:
            emu.close()
        return 2
    try:
        return _loop(ctx, params, bridge)
    except StartupError as exc:
        ctx.error(f"start-up failed: {exc}")
        return 2
    finally:
        faults = bridge.stop() if bridge.torque else {}
        for where, text in faults.items():
            ctx.error(f"shutdown: {where}: {text}")
        bus.close()
        if emu:
            emu.close()


def _loop(ctx: NodeContext, params: Params, bridge: MotorBridge) -> int:
    # Declared before start(): once start() arms the bus watchdog, the next packet must
    # follow within its time, and declaring on a loaded machine can take longer.
    pub = ctx.publisher("hand.state")
    ctx.subscribe("control.command")
    ctx.subscribe("motors.request")
    first = bridge.start()
    pub.put(first)
    ctx.log(
        f"4 motors up, cycling at {params.rate_hz} Hz, bus watchdog {bridge.watchdog_units * 20} ms"
    )
    period = 1.0 / params.rate_hz
    next_t = time.monotonic()
    window_t, window_n = next_t, 0
    last_rejection = ""
    for ev in ctx.events(timeout_s=period / 2):
        if isinstance(ev.msg, MotorRequest):
            _reboot(ctx, bridge, ev.msg)
        if isinstance(ev.msg, HandCommand):
            problem = bridge.submit(ev.msg)
            if problem:
                ctx.count("commands_rejected")
                if problem != last_rejection:
                    ctx.error(f"command seq {ev.msg.header.seq} rejected: {problem}")
                    last_rejection = problem
        now = time.monotonic()
        if now < next_t:
            continue
        next_t = max(next_t + period, now)
        report = bridge.cycle()
        ctx.count("cycles")
        ctx.gauge("read_us", report.read_s * 1e6)
        ctx.gauge("write_us", report.write_s * 1e6)
        window_n += 1
        if now - window_t >= 1.0:
            ctx.rate("cycles", window_n / (now - window_t))
            window_t, window_n = now, 0
        pub.put(report.state)
        if report.holding:
            ctx.count("cycles_holding")
        for role in report.faults:
            ctx.count(f"fault:{role}")
        for event in bridge.health.events:
            (ctx.log if ": recovered" in event else ctx.error)(event)
    return 0


def _reboot(ctx: NodeContext, bridge: MotorBridge, req: MotorRequest) -> None:
    """An operator's reboot request: which motors, then the result, in the log."""
    roles = [req.motor] if req.motor else None
    wanted = req.motor or ", ".join(bridge.health.needing_reboot()) or "none needed"
    ctx.log(f"reboot requested (seq {req.header.seq}): {wanted}")
    ctx.count("reboot_requests")
    for role, why in bridge.reboot(roles).items():
        ctx.error(f"reboot of {role} failed: {why}")
