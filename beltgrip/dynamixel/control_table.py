"""The XL330-M288-T control table as data.

One row per item: address, size, access, memory area, value range, default. The emulator
builds its memory from this table and validates writes against it; the bridge names items
by these rows instead of spelling addresses. Source: the ROBOTIS e-manual page for the
XL330-M288-T.

Ranges are the static ranges of the e-manual. Some items are bounded at run time by other
items (Goal Velocity by Velocity Limit, Goal Current by Current Limit, Goal Position by the
position limits in position mode): `dynamic_limit` in the emulator applies those.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

Access = Literal["R", "RW"]
Area = Literal["EEPROM", "RAM"]


@dataclass(frozen=True)
class Item:
    """One control-table item.

    `signed` says how the little-endian bytes are to be read: the SDK's `getData` and
    `readNByteTxRx` return them unsigned, so position, velocity and current need a sign
    conversion (see beltgrip.dynamixel.units.to_signed).
    """

    name: str
    address: int
    size: Literal[1, 2, 4]
    access: Access
    area: Area
    minimum: int
    maximum: int
    default: int
    signed: bool = False

    @property
    def end(self) -> int:
        return self.address + self.size


def _item(
    memory: str,
    name: str,
    addr: int,
    size: int,
    access: Access,
    lo: int,
    hi: int,
    default: int,
    signed: bool = False,
) -> Item:
    return Item(name, addr, size, access, memory, lo, hi, default, signed)  # type: ignore[arg-type]


_e = functools.partial(_item, "EEPROM")  # an EEPROM item: writable only with torque off
_r = functools.partial(_item, "RAM")


MODEL_NUMBER_XL330_M288_T = 1200

# Operating Mode values (address 11).
MODE_CURRENT = 0
MODE_VELOCITY = 1
MODE_POSITION = 3
MODE_EXTENDED_POSITION = 4
MODE_CURRENT_BASED_POSITION = 5
MODE_PWM = 16
OPERATING_MODES = (
    MODE_CURRENT,
    MODE_VELOCITY,
    MODE_POSITION,
    MODE_EXTENDED_POSITION,
    MODE_CURRENT_BASED_POSITION,
    MODE_PWM,
)

# Hardware Error Status bits (address 70).
HW_INPUT_VOLTAGE = 1 << 0
HW_OVERHEATING = 1 << 2
HW_ENCODER = 1 << 3
HW_ELECTRICAL_SHOCK = 1 << 4
HW_OVERLOAD = 1 << 5
HW_ERROR_NAMES = {
    HW_INPUT_VOLTAGE: "input voltage",
    HW_OVERHEATING: "overheating",
    HW_ENCODER: "motor encoder",
    HW_ELECTRICAL_SHOCK: "electrical shock",
    HW_OVERLOAD: "overload",
}

# Baud Rate (address 8) values and the bus speed each selects (XL330 e-manual).
BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000}


def baud_code(baud: int) -> int:
    """The Baud Rate item's value for a bus speed; ValueError naming the speeds there are."""
    for code, b in BAUD_RATES.items():
        if b == baud:
            return code
    raise ValueError(
        f"an XL330 has no baud rate {baud}; it has {', '.join(map(str, BAUD_RATES.values()))}"
    )


EXTENDED_POSITION_RANGE = 1_048_575  # +-256 revolutions of 4096 pulses, minus one

XL330_M288_T: tuple[Item, ...] = (
    # EEPROM: writable only while Torque Enable is 0.
    _e("model_number", 0, 2, "R", 0, 65535, MODEL_NUMBER_XL330_M288_T),
    _e("model_information", 2, 4, "R", 0, 2**32 - 1, 0),
    _e("firmware_version", 6, 1, "R", 0, 255, 46),
    _e("id", 7, 1, "RW", 0, 252, 1),
    _e("baud_rate", 8, 1, "RW", 0, 6, 1),
    _e("return_delay_time", 9, 1, "RW", 0, 254, 250),
    _e("drive_mode", 10, 1, "RW", 0, 13, 0),
    _e("operating_mode", 11, 1, "RW", 0, 16, MODE_POSITION),
    _e("secondary_id", 12, 1, "RW", 0, 255, 255),
    _e("protocol_type", 13, 1, "RW", 1, 2, 2),
    _e("homing_offset", 20, 4, "RW", -1_044_479, 1_044_479, 0, signed=True),
    _e("moving_threshold", 24, 4, "RW", 0, 1023, 10),
    _e("temperature_limit", 31, 1, "RW", 0, 100, 70),
    _e("max_voltage_limit", 32, 2, "RW", 31, 70, 70),
    _e("min_voltage_limit", 34, 2, "RW", 31, 70, 35),
    _e("pwm_limit", 36, 2, "RW", 0, 885, 885),
    _e("current_limit", 38, 2, "RW", 0, 1750, 1750),
    _e("velocity_limit", 44, 4, "RW", 0, 2047, 445),
    _e("max_position_limit", 48, 4, "RW", 0, 4095, 4095),
    _e("min_position_limit", 52, 4, "RW", 0, 4095, 0),
    _e("startup_configuration", 60, 1, "RW", 0, 3, 0),
    _e("pwm_slope", 62, 1, "RW", 1, 255, 140),
    _e("shutdown", 63, 1, "RW", 0, 255, HW_OVERHEATING | HW_ELECTRICAL_SHOCK | HW_OVERLOAD),
    # RAM
    _r("torque_enable", 64, 1, "RW", 0, 1, 0),
    _r("led", 65, 1, "RW", 0, 1, 0),
    _r("status_return_level", 68, 1, "RW", 0, 2, 2),
    _r("registered_instruction", 69, 1, "R", 0, 1, 0),
    _r("hardware_error_status", 70, 1, "R", 0, 255, 0),
    _r("velocity_i_gain", 76, 2, "RW", 0, 16383, 1600),
    _r("velocity_p_gain", 78, 2, "RW", 0, 16383, 180),
    _r("position_d_gain", 80, 2, "RW", 0, 16383, 0),
    _r("position_i_gain", 82, 2, "RW", 0, 16383, 0),
    _r("position_p_gain", 84, 2, "RW", 0, 16383, 400),
    _r("feedforward_2nd_gain", 88, 2, "RW", 0, 16383, 0),
    _r("feedforward_1st_gain", 90, 2, "RW", 0, 16383, 0),
    # Reads -1 after it expired (writes take 0..127 only): signed, so that reads as -1.
    _r("bus_watchdog", 98, 1, "RW", 0, 127, 0, signed=True),
    _r("goal_pwm", 100, 2, "RW", -885, 885, 0, signed=True),
    _r("goal_current", 102, 2, "RW", -1750, 1750, 0, signed=True),
    _r("goal_velocity", 104, 4, "RW", -2047, 2047, 0, signed=True),
    _r("profile_acceleration", 108, 4, "RW", 0, 32767, 0),
    _r("profile_velocity", 112, 4, "RW", 0, 32767, 0),
    _r(
        "goal_position",
        116,
        4,
        "RW",
        -EXTENDED_POSITION_RANGE,
        EXTENDED_POSITION_RANGE,
        0,
        signed=True,
    ),
    _r("realtime_tick", 120, 2, "R", 0, 32767, 0),
    _r("moving", 122, 1, "R", 0, 1, 0),
    _r("moving_status", 123, 1, "R", 0, 255, 0),
    _r("present_pwm", 124, 2, "R", -885, 885, 0, signed=True),
    _r("present_current", 126, 2, "R", -1750, 1750, 0, signed=True),
    _r("present_velocity", 128, 4, "R", -(2**31), 2**31 - 1, 0, signed=True),
    _r("present_position", 132, 4, "R", -(2**31), 2**31 - 1, 0, signed=True),
    _r("velocity_trajectory", 136, 4, "R", -(2**31), 2**31 - 1, 0, signed=True),
    _r("position_trajectory", 140, 4, "R", -(2**31), 2**31 - 1, 0, signed=True),
    _r("present_input_voltage", 144, 2, "R", 0, 100, 50),
    _r("present_temperature", 146, 1, "R", 0, 100, 30),
    _r("backup_ready", 147, 1, "R", 0, 1, 0),
)

WATCHDOG_UNIT_S = 0.020  # one Bus Watchdog unit (e-manual)

TABLE: dict[str, Item] = {it.name: it for it in XL330_M288_T}
BY_ADDRESS: dict[int, Item] = {it.address: it for it in XL330_M288_T}
TABLE_SIZE = 148  # bytes of the emulated memory (the indirect-address area is not emulated)

EEPROM_END = TABLE["torque_enable"].address  # items below address 64 are EEPROM


def item(name: str) -> Item:
    """The row named `name`; a KeyError lists the known names."""
    try:
        return TABLE[name]
    except KeyError:
        raise KeyError(f"no control-table item {name!r}; known: {', '.join(TABLE)}") from None


def items_in(address: int, length: int) -> list[Item]:
    """Items that overlap the byte range [address, address + length)."""
    end = address + length
    return [it for it in XL330_M288_T if it.address < end and it.end > address]


def span(first: str, last: str) -> tuple[int, int]:
    """(address, length) of the contiguous range from item `first` through item `last`."""
    a, b = item(first), item(last)
    if b.end <= a.address:
        raise ValueError(f"{last} does not follow {first}")
    return a.address, b.end - a.address


def _check_table() -> None:
    """No two items overlap, and every item fits the emulated memory (checked on import)."""
    last_end = 0
    for it in sorted(XL330_M288_T, key=lambda i: i.address):
        if it.address < last_end:
            raise AssertionError(f"control table: {it.name} overlaps the previous item")
        if it.end > TABLE_SIZE:
            raise AssertionError(f"control table: {it.name} past the emulated memory")
        if not it.minimum <= it.default <= it.maximum:
            raise AssertionError(f"control table: {it.name} default outside its range")
        last_end = it.end


_check_table()
