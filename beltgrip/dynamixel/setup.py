"""Setting up a motor out of its box: find it, give it its ID and baud, write the settings
the bridge relies on, and read everything back.

One motor at a time, as LeRobot's `setup-motors` does: a new XL330 answers as ID 1 at
57,600 bps, so two new motors on one bus are indistinguishable. The user connects only
the motor being set up; `find_only_motor` scans every baud an XL330 has with a broadcast
ping and refuses unless exactly one motor answers.

What is written, each from its one source: the ID and baud of the hand file's [motors]
table, then the EEPROM part of the bridge's own configuration (bridge.eeprom_configuration:
operating mode, drive mode, velocity and current limits, the Shutdown bits, return delay),
so a motor is right at power-up, before the bridge runs, and `beltgrip doctor` can check
it against the same list.
"""

from __future__ import annotations

from dataclasses import dataclass

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel.bridge import eeprom_configuration
from beltgrip.dynamixel.bus import BusError, SdkBus
from beltgrip.hand import HandConfig

# The factory's speed first (a new motor), then the others, fastest first.
SCAN_BAUDS = (57_600, *sorted((b for b in ct.BAUD_RATES.values() if b != 57_600), reverse=True))


class SetupError(RuntimeError):
    """A motor that cannot be set up; the message says what to do."""


@dataclass(frozen=True)
class Found:
    baud: int
    dxl_id: int
    model: int
    firmware: int

    def __str__(self) -> str:
        return f"ID {self.dxl_id} at {self.baud} bps (model {self.model}, firmware {self.firmware})"


def scan(bus: SdkBus, bauds: tuple[int, ...] = SCAN_BAUDS) -> list[Found]:
    """Every motor that answers a broadcast ping at each speed of `bauds`."""
    out = []
    for baud in bauds:
        bus.set_baud(baud)
        for dxl_id, (model, fw) in sorted(bus.broadcast_ping().items()):
            out.append(Found(baud, dxl_id, model, fw))
    return out


def find_only_motor(bus: SdkBus, hand: HandConfig, role: str) -> Found:
    """The one motor on the bus, of the hand's model; SetupError otherwise."""
    found = scan(bus)
    if not found:
        raise SetupError(
            f"no motor answers at any baud ({', '.join(map(str, SCAN_BAUDS))}): is the"
            f" {role} motor connected, powered (5 V) and the only one on the bus?"
        )
    if len(found) > 1:
        raise SetupError(
            f"{len(found)} motors answer ({'; '.join(map(str, found))}): connect only the"
            f" {role} motor, then run this again"
        )
    (m,) = found
    if m.model != hand.motor.model_number:
        raise SetupError(
            f"the motor found ({m}) is model {m.model}, not an XL330-M288-T"
            f" ({hand.motor.model_number}): this hand's {role} must be one"
        )
    return m


@dataclass(frozen=True)
class Change:
    item: str
    before: int
    after: int


def targets(hand: HandConfig, role: str) -> list[tuple[str, int]]:
    """(item, value) a set-up motor holds in EEPROM: its ID, baud and the bridge's list."""
    dxl_id = hand.motors.by_role()[role].id
    base = [("id", dxl_id), ("baud_rate", ct.baud_code(hand.motors.baud))]
    return base + eeprom_configuration(hand, role)


def setup_motor(bus: SdkBus, hand: HandConfig, role: str) -> tuple[Found, list[Change]]:
    """Find the only motor, move it to `role`'s ID and the hand's baud, write the rest,
    read it all back. Returns what was found and what changed."""
    m = find_only_motor(bus, hand, role)
    want = dict(targets(hand, role))
    dxl_id, baud = m.dxl_id, m.baud
    bus.set_baud(baud)
    try:
        before = {name: bus.read(dxl_id, name) for name in want}
        bus.write(dxl_id, "torque_enable", 0)  # EEPROM is writable with torque off only
        if want["id"] != dxl_id:
            bus.write(dxl_id, "id", want["id"])
            dxl_id = want["id"]
        if want["baud_rate"] != before["baud_rate"]:
            bus.write(dxl_id, "baud_rate", want["baud_rate"])
            baud = hand.motors.baud
            bus.set_baud(baud)
        for name, value in want.items():
            if name not in ("id", "baud_rate") and before[name] != value:
                bus.write(dxl_id, name, value)
        got = {name: bus.read(dxl_id, name) for name in want}
    except BusError as exc:
        raise SetupError(f"the {role} motor ({m}) refused its set-up: {exc}") from None
    wrong = {n: (got[n], v) for n, v in want.items() if got[n] != v}
    if wrong:
        text = ", ".join(f"{n} reads {g}, written {w}" for n, (g, w) in wrong.items())
        raise SetupError(f"the {role} motor did not keep its settings: {text}")
    changes = [Change(n, before[n], got[n]) for n in want if before[n] != got[n]]
    return Found(baud, dxl_id, m.model, m.firmware), changes
