"""The motor health rules (beltgrip.dynamixel.health), with stamps given: no bus, no clock."""

from __future__ import annotations

import pytest

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel.health import HealthMonitor, MotorRead

MS = 1_000_000
ROLES = ["a", "b"]
GOOD = MotorRead(torque_on=True, hw_error=0, bus_watchdog=5)


def monitor(min_rate_hz: float = 1.0) -> HealthMonitor:
    """Recovery after 3 clean cycles; a rate floor that only the slow-bus test reaches."""
    m = HealthMonitor(
        ROLES, watchdog_units={"a": 5, "b": 5}, fault_after_ns=100 * MS, recover_after=3,
        min_rate_hz=min_rate_hz, rate_window=4,
    )  # fmt: skip
    m.start(0)
    return m


def test_a_lost_read_is_stale_then_a_fault_after_the_fault_time() -> None:
    m = monitor()
    h = m.update(10 * MS, {"a": GOOD}, {"b": "no status packet"})
    assert (h["b"].state, h["b"].reason, h["b"].age_ms) == ("stale", "no status packet", 10.0)
    assert m.any_fault() and h["a"].state == "ok"
    h = m.update(100 * MS, {"a": GOOD}, {"b": "no status packet"})
    assert h["b"].state == "fault" and "within 100 ms" in h["b"].reason
    assert m.silent_faults() == ["b"]
    # one good read ends a stale state at once, but a fault only after recover_after
    h = m.update(110 * MS, {"a": GOOD, "b": GOOD}, {})
    assert h["b"].state == "fault" and h["b"].age_ms == 0.0
    for k in range(2):
        h = m.update((120 + 10 * k) * MS, {"a": GOOD, "b": GOOD}, {})
    assert h["b"].state == "ok" and not m.any_fault()
    assert any("b: recovered" in e for e in m.events)


def test_a_stale_motor_is_ok_again_at_its_next_good_read() -> None:
    m = monitor()
    m.update(10 * MS, {"a": GOOD}, {"b": "corrupt status packet (CRC)"})
    assert m.update(20 * MS, {"a": GOOD, "b": GOOD}, {})["b"].state == "ok"


@pytest.mark.parametrize(
    ("read", "reason", "reboot"),
    [
        (MotorRead(False, ct.HW_OVERLOAD, 5), "shutdown error: overload", True),
        (MotorRead(False, 0, 5), "torque found off", True),
        (MotorRead(True, 0, 0), "restarted", True),
        (MotorRead(True, 0, -1), "watchdog expired", False),
        (MotorRead(True, ct.HW_INPUT_VOLTAGE, 5), "hardware error: input voltage", False),
    ],
)
def test_what_a_read_says(read: MotorRead, reason: str, reboot: bool) -> None:
    """Shutdown errors, torque off and a restarted motor need a reboot; the watchdog's
    expiry and a hardware error outside the Shutdown mask recover by the policy."""
    m = monitor()
    h = m.update(10 * MS, {"a": read, "b": GOOD}, {})["a"]
    assert h.state == "fault" and reason in h.reason and h.needs_reboot == reboot
    for k in range(5):
        h = m.update((20 + 10 * k) * MS, {"a": GOOD, "b": GOOD}, {})["a"]
    assert (h.state == "fault") == reboot  # only a reboot clears those
    if reboot:
        assert m.needing_reboot() == ["a"]
        m.rebooted("a", 100 * MS)
        for k in range(3):
            h = m.update((110 + 10 * k) * MS, {"a": GOOD, "b": GOOD}, {})["a"]
        assert h.state == "ok" and not h.needs_reboot


def test_a_slow_bus_is_a_fault_of_every_motor() -> None:
    m = monitor(min_rate_hz=50.0)
    for k in range(5):  # 25 cycles/s against a floor of 50
        h = m.update(k * 40 * MS, {"a": GOOD, "b": GOOD}, {})
    assert all(
        x.state == "fault" and "bus degraded: 25 cycles/s < 50" in x.reason for x in h.values()
    )
    t = 4 * 40 * MS
    for _ in range(8):  # back at 100/s: the window fills, then recover_after clean cycles
        t += 10 * MS
        h = m.update(t, {"a": GOOD, "b": GOOD}, {})
    assert all(x.state == "ok" for x in h.values())
