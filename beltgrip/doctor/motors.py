"""The motors: port, baud, each motor's presence, model, firmware, settings and health.

Everything is read, nothing written, through the real SDK (SdkBus), so the same checks run
against the hand and against the emulator. What "right" means comes from the one place
each fact lives: IDs, baud and port in the hand file, the settings in the bridge's own
configuration (bridge.eeprom_configuration), the watchdog from command_timeout_ms.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from beltgrip.doctor.check import Check
from beltgrip.dynamixel.bridge import HOMED_MARK, eeprom_configuration, watchdog_units
from beltgrip.dynamixel.bus import BusError, SdkBus
from beltgrip.dynamixel.health import describe_hw_error
from beltgrip.dynamixel.setup import SCAN_BAUDS
from beltgrip.hand import HandConfig

HOT_MARGIN_C = 10  # CHOICE: a motor within 10 degC of its Temperature Limit is flagged
SETUP_HINT = "beltgrip setup-motors --motor {role} (with only that motor connected)"


def check_motors(
    port: str, hand: HandConfig, fingers_calibrated: bool, rate_hz: float = 100.0
) -> list[Check]:
    """Every motor check, in the order a person would fix them (a port first)."""
    baud = hand.motors.baud
    if not os.path.exists(port):
        return [
            Check(
                "motors/port",
                False,
                f"{port} does not exist",
                "plug in the USB adapter (U2D2); see ls /dev/serial/by-id; --port names another",
            )
        ]
    try:
        bus = SdkBus(port, baud, tries=3)
    except BusError as exc:
        return [
            Check(
                "motors/port",
                False,
                f"{port} cannot be opened: {exc}",
                "join the dialout group (sudo usermod -aG dialout $USER) or stop the program"
                " holding it (a running motor bridge?)",
            )
        ]
    out = [Check("motors/port", True, f"{port} opens at {baud} bps")]
    try:
        out += _check_bus(bus, hand, fingers_calibrated, rate_hz)
    finally:
        bus.close()
    return out


def _check_bus(bus: SdkBus, hand: HandConfig, calibrated: bool, rate_hz: float) -> list[Check]:
    baud = hand.motors.baud
    found = bus.broadcast_ping()
    roles = hand.motors.by_role()
    want_ids = {m.id for m in roles.values()}
    out = [
        Check(
            "motors/baud",
            bool(found),
            f"IDs {sorted(found)} answer at {baud} bps" if found else f"no motor answers at {baud}",
            "power the motors (5 V) and check the cable; new motors answer at 57600: "
            "beltgrip setup-motors",
        )
    ]
    other_bauds: dict[int, dict[int, tuple[int, int]]] = {}

    def elsewhere() -> dict[int, dict[int, tuple[int, int]]]:
        """The motors at the other speeds (scanned once, only when one is missing)."""
        if not other_bauds:
            for b in SCAN_BAUDS:
                if b != baud:
                    bus.set_baud(b)
                    other_bauds[b] = bus.broadcast_ping()
            bus.set_baud(baud)
        return other_bauds

    for role, mid in roles.items():
        name = f"motors/{role}"
        if mid.id not in found:
            at = [b for b, ids in elsewhere().items() if mid.id in ids]
            if at:
                out.append(
                    Check(
                        name,
                        False,
                        f"ID {mid.id} absent at {baud} bps; it answers at"
                        f" {at[0]} bps (at the wrong baud)",
                        SETUP_HINT.format(role=role),
                    )
                )
            else:
                out.append(
                    Check(
                        name,
                        False,
                        f"ID {mid.id} does not answer at any baud (absent)",
                        "check its cable in the daisy chain and the 5 V supply; a new"
                        f" motor: {SETUP_HINT.format(role=role)}",
                    )
                )
            continue
        model, fw = found[mid.id]
        if model != hand.motor.model_number:
            out.append(
                Check(
                    name,
                    False,
                    f"ID {mid.id} is model {model}, not an XL330-M288-T"
                    f" ({hand.motor.model_number})",
                    "fit an XL330-M288-T",
                )
            )
            continue
        out.append(Check(name, True, f"ID {mid.id}, model {model} (XL330-M288-T), firmware {fw}"))
        read = _reader(bus, mid.id)
        out += [
            _settings(role, hand, read),
            _health(role, read),
            _watchdog(role, hand, read, rate_hz),
        ]
        if calibrated and role.startswith("finger"):
            out.append(_homed(role, read))
    unknown = sorted(set(found) - want_ids)
    if unknown:
        out.append(
            Check(
                "motors/others",
                False,
                f"IDs {unknown} answer but the hand file has no such motor",
                "a motor not set up yet? beltgrip setup-motors --motor ROLE",
            )
        )
    return out


def _reader(bus: SdkBus, dxl_id: int) -> Callable[[str], int | str]:
    """Read one item, or the failure's text (a check reports it, the doctor goes on)."""

    def read(name: str) -> int | str:
        try:
            return bus.read(dxl_id, name)
        except BusError as exc:
            return f"unreadable ({exc})"

    return read


def _settings(role: str, hand: HandConfig, read: Callable[[str], int | str]) -> Check:
    wrong = []
    for item, want in eeprom_configuration(hand, role):
        got = read(item)
        if got != want:
            wrong.append(f"{item} {got} (want {want})")
    if not wrong:
        return Check(f"motors/{role}: settings", True, "operating mode, limits, shutdown as set up")
    return Check(
        f"motors/{role}: settings",
        False,
        "; ".join(wrong),
        SETUP_HINT.format(role=role) + " (the bridge also writes them at each start)",
    )


def _health(role: str, read: Callable[[str], int | str]) -> Check:
    hw, volts, vmin, vmax = (
        read(n)
        for n in (
            "hardware_error_status",
            "present_input_voltage",
            "min_voltage_limit",
            "max_voltage_limit",
        )
    )
    temp, tmax = read("present_temperature"), read("temperature_limit")
    values = (hw, volts, vmin, vmax, temp, tmax)
    if any(isinstance(v, str) for v in values):
        bad = next(v for v in values if isinstance(v, str))
        return Check(f"motors/{role}: health", False, str(bad), "check the cable")
    assert isinstance(hw, int) and isinstance(volts, int) and isinstance(temp, int)
    assert isinstance(vmin, int) and isinstance(vmax, int) and isinstance(tmax, int)
    detail = f"{volts / 10:.1f} V, {temp} degC"
    if hw:
        return Check(
            f"motors/{role}: health",
            False,
            f"hardware error bits {hw} ({describe_hw_error(hw)}); {detail}",
            "remove the cause (a jam, the supply), then beltgrip reboot --motor ROLE (belts)"
            " or power-cycle and re-home (fingers)",
        )
    if not vmin <= volts <= vmax:
        return Check(
            f"motors/{role}: health",
            False,
            f"supply {volts / 10:.1f} V outside {vmin / 10:.1f}-{vmax / 10:.1f} V",
            "check the 5 V supply",
        )
    if temp >= tmax - HOT_MARGIN_C:
        return Check(
            f"motors/{role}: health",
            False,
            f"{temp} degC, near its {tmax} degC limit",
            "let it cool; look for a finger pressing a stop",
        )
    return Check(f"motors/{role}: health", True, f"{detail}, no hardware error")


def _watchdog(
    role: str, hand: HandConfig, read: Callable[[str], int | str], rate_hz: float
) -> Check:
    name = f"motors/{role}: bus watchdog"
    try:
        units = watchdog_units(hand.motors.command_timeout_ms, rate_hz)
    except ValueError as exc:
        return Check(name, False, str(exc), "change motors.command_timeout_ms in the hand file")
    wd = read("bus_watchdog")
    if wd == -1:
        return Check(
            name,
            False,
            "tripped: a bridge stopped talking without disarming it",
            "starting the motor bridge clears it; is an old bridge hung?",
        )
    state = "off (no bridge running)" if wd == 0 else f"armed at {wd} x 20 ms (a bridge running)"
    return Check(name, isinstance(wd, int), f"{state}; the bridge arms {units} x 20 ms", "")


def _homed(role: str, read: Callable[[str], int | str]) -> Check:
    mark = read(HOMED_MARK[0])
    ok = mark == HOMED_MARK[1]
    return Check(
        f"motors/{role}: homed",
        ok,
        "homed since power-up" if ok else "not homed since its last power-up or reboot",
        "beltgrip calibrate fingers (with the hand empty)",
    )
