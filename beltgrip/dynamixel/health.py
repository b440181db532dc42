"""Each motor's health, from what the bridge read, as a pure state machine.

The bridge hands `HealthMonitor.update` one cycle's reads (per motor: the registers read,
or the fault text of a read that failed) and the cycle's stamp; it gets back a
`MotorHealth` per motor for HandState, and `any_fault()` says whether the hand must be in
its safe hold (belts 0, fingers holding). Nothing here touches the bus, so the rules are
tested without one and the bridge cannot apply them differently from the tests.

The states (schemas.messages.MotorHealth):
- ok: read this cycle, torque on, no hardware error, bus watchdog armed as set;
- stale: the last read failed, but the last good one is younger than `fault_after_ns`
  (one lost reply is retried next cycle; the hand already holds);
- fault: anything else, with the reason. Two kinds:
  - transient (no reply for longer than `fault_after_ns`, corrupt replies, a hardware
    error bit outside the Shutdown mask, the bus watchdog expired, the bus too slow):
    recovered by policy after `recover_after` clean cycles in a row;
  - needs a reboot (a Shutdown error, torque found off, the watchdog reading 0 when the
    bridge armed it, i.e. the motor restarted and lost its RAM settings): only the
    bridge's `reboot()` clears it (an operator's request, see nodes/motor_bridge.py),
    because the motor itself keeps torque off until rebooted and a restarted motor has
    lost its profile, current and watchdog settings.

A degraded bus (the cycle rate over the last `rate_window` cycles below `min_rate_hz`) is
a transient fault of every motor: belts that are written 29 times a second with the
watchdog holding in between stutter, and the controller must know.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

from beltgrip.dynamixel import control_table as ct
from beltgrip.schemas.messages import MotorHealth

_SHUTDOWN_MASK = ct.item("shutdown").default


def describe_hw_error(bits: int) -> str:
    names = [n for b, n in ct.HW_ERROR_NAMES.items() if bits & b]
    return ", ".join(names) or f"0x{bits:02x}"


@dataclass(frozen=True)
class MotorRead:
    """The registers of one motor that health depends on, as read this cycle."""

    torque_on: bool
    hw_error: int
    bus_watchdog: int  # -1: expired; 0: off; 1-127: armed


@dataclass
class _Motor:
    state: str = "ok"
    reason: str = ""
    last_good_ns: int = 0
    clean_streak: int = 0
    needs_reboot: bool = False
    torque_on: bool = True
    silent: bool = False  # its last read failed


class HealthMonitor:
    """Health per motor role (see the module docstring)."""

    def __init__(
        self,
        roles: list[str],
        watchdog_units: dict[str, int],
        fault_after_ns: int,
        recover_after: int,
        min_rate_hz: float,
        rate_window: int = 10,
    ) -> None:
        self.roles = list(roles)
        self.watchdog_units = dict(watchdog_units)  # per role; 0: not armed
        self.fault_after_ns = fault_after_ns
        self.recover_after = recover_after
        self.min_rate_hz = min_rate_hz
        self._m = {r: _Motor() for r in roles}
        self._stamps: collections.deque[int] = collections.deque(maxlen=rate_window + 1)
        self.events: list[str] = []  # what changed in the last update, for the log

    def start(self, now_ns: int) -> None:
        """After a clean start-up: every motor ok as of `now_ns`."""
        self._m = {r: _Motor(last_good_ns=now_ns) for r in self.roles}
        self._stamps.clear()

    # -- the rules --------------------------------------------------------------------------
    def _read_problem(self, role: str, r: MotorRead) -> tuple[str, bool] | None:
        """(reason, needs a reboot) for a motor that answered, or None when it is fine."""
        if r.hw_error & _SHUTDOWN_MASK:
            bits = describe_hw_error(r.hw_error)
            return f"shutdown error: {bits} (torque off until a reboot)", True
        if not r.torque_on:
            return "torque found off", True
        if r.bus_watchdog == 0 and self.watchdog_units.get(role, 0) > 0:
            return "bus watchdog reads 0: the motor restarted and lost its settings", True
        if r.bus_watchdog == -1:
            return "bus watchdog expired (no packet within its time)", False
        if r.hw_error:
            return f"hardware error: {describe_hw_error(r.hw_error)}", False
        return None

    def bus_rate_hz(self) -> float | None:
        """Cycles per second over the window, None until the window is full."""
        if len(self._stamps) < self._stamps.maxlen:  # type: ignore[operator]
            return None
        span = self._stamps[-1] - self._stamps[0]
        return (len(self._stamps) - 1) / (span / 1e9) if span > 0 else None

    def update(
        self, now_ns: int, reads: dict[str, MotorRead], failures: dict[str, str]
    ) -> dict[str, MotorHealth]:
        """One cycle: `reads` for motors that answered, `failures` for those that did not
        (a role in neither was not asked: it keeps its state; age_ms grows)."""
        self.events = []
        self._stamps.append(now_ns)
        rate = self.bus_rate_hz()
        degraded = (
            f"bus degraded: {rate:.0f} cycles/s < {self.min_rate_hz:.0f}"
            if rate is not None and rate < self.min_rate_hz
            else ""
        )
        for role in self.roles:
            m = self._m[role]
            before = (m.state, m.reason)
            if role in reads:
                r = reads[role]
                m.silent = False
                m.torque_on = r.torque_on
                m.last_good_ns = now_ns
                problem = self._read_problem(role, r)
                if problem:
                    m.state, m.reason = "fault", problem[0]
                    m.needs_reboot = m.needs_reboot or problem[1]
                    m.clean_streak = 0
                elif degraded:
                    m.state, m.reason, m.clean_streak = "fault", degraded, 0
                elif m.state == "fault" and m.needs_reboot:
                    pass  # only reboot() clears it
                elif m.state == "fault":
                    m.clean_streak += 1
                    if m.clean_streak >= self.recover_after:
                        m.state, m.reason = "ok", ""
                else:
                    m.state, m.reason = "ok", ""
            else:
                if role not in failures:
                    continue  # not asked this cycle (a silent motor between probes)
                fault = failures[role]
                m.silent = True
                m.clean_streak = 0
                no_read = f"no good read within {self.fault_after_ns / 1e6:.0f} ms: {fault}"
                timed_out = now_ns - m.last_good_ns >= self.fault_after_ns
                if m.state == "fault":
                    if not m.needs_reboot:
                        m.reason = no_read if timed_out else fault
                elif timed_out:
                    m.state, m.reason = "fault", no_read
                else:
                    m.state, m.reason = "stale", fault
            if (m.state, m.reason) != before:
                self.events.append(self._describe(role, before[0], m))
        return self.health(now_ns)

    def _describe(self, role: str, before: str, m: _Motor) -> str:
        if m.state == "ok":
            return f"{role}: recovered (was {before})"
        return f"{role}: {m.state}: {m.reason}"

    def rebooted(self, role: str, now_ns: int) -> None:
        """The bridge rebooted and re-configured `role`: it must now earn `ok` like any
        recovering motor (recover_after clean cycles)."""
        m = self._m[role]
        m.needs_reboot, m.state, m.reason = False, "fault", "recovering after reboot"
        m.clean_streak, m.last_good_ns = 0, now_ns

    # -- queries ----------------------------------------------------------------------------
    def health(self, now_ns: int) -> dict[str, MotorHealth]:
        return {
            role: MotorHealth(
                state=m.state,  # type: ignore[arg-type]
                reason=m.reason,
                age_ms=max(0.0, (now_ns - m.last_good_ns) / 1e6),
                torque_on=m.torque_on,
                needs_reboot=m.needs_reboot,
            )
            for role, m in self._m.items()
        }

    def any_fault(self) -> bool:
        """Whether the hand must hold: any motor not ok (stale included)."""
        return any(m.state != "ok" for m in self._m.values())

    def silent_faults(self) -> list[str]:
        """Motors in fault that did not answer their last read: the bridge asks them only
        every so often (bridge.PROBE_EVERY), so one dead motor's timeouts do not slow the
        cycle that reports it."""
        return [r for r, m in self._m.items() if m.state == "fault" and m.silent]

    def needing_reboot(self) -> list[str]:
        return [r for r, m in self._m.items() if m.needs_reboot]

    def watchdog_expired(self, reads: dict[str, MotorRead]) -> list[str]:
        """Roles whose watchdog reads -1 this cycle (the bridge clears and re-arms them)."""
        return [r for r, rd in reads.items() if rd.bus_watchdog == -1]
