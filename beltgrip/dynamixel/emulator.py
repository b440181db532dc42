"""A Dynamixel Protocol 2.0 bus of emulated XL330-M288-T motors on a pseudo-terminal.

The real `dynamixel_sdk.PortHandler` opens the pty's slave side as a serial port (pyserial
accepts a pty and its baud setting, which a pty ignores), so the bridge runs its real SDK
code path against this emulator. The emulator answers in a thread (`Emulator.start()`) or
in the foreground (`beltgrip emulator`, see beltgrip/commands/emulator.py).

What is emulated:
- framing, CRC-16, byte stuffing (beltgrip.dynamixel.protocol);
- ping, read, write, reg write / action, factory reset, reboot, sync read / write, bulk
  read / write; status packets carry the error byte, with the alert bit (0x80) while
  Hardware Error Status is non-zero; Status Return Level and Return Delay Time are obeyed;
- the control table (beltgrip.dynamixel.control_table): read-only items, EEPROM items
  refused while torque is on (access error), value ranges (data range error), Goal
  Velocity / Goal Current / Goal Position bounded by their limit items (data limit error);
- changing Operating Mode resets Profile Velocity/Acceleration and the gains, as the
  manual says; enabling torque sets Goal Position to Present Position (so a motor never
  jumps to a stale goal);
- the baud rate: a motor hears only what is sent at its Baud Rate (address 8). The pty
  carries no bits, but the speed the client set on it (pyserial's termios call) is read
  back from the pty, so a client at the wrong speed gets silence, as on the wire. A
  write of Baud Rate takes effect after its reply, as on the motor. Motors start at the
  factory's 57,600 bps unless `baud=` says otherwise;
- a write of ID renames the motor on the bus. Two motors given the same ID (which on a
  real bus garbles both replies) is not emulated: such a write is refused (result fail);
- motion (`physics=True`): velocity mode ramps Present Velocity toward Goal Velocity at
  Profile Acceleration; the position modes follow a velocity-based trapezoidal profile
  toward Goal Position (Profile Velocity, Profile Acceleration; 0 = unlimited, capped by
  Velocity Limit). Present Current stays 0 unless a coupling (the hardware-in-the-loop
  mode) sets it or the motor pushes against an end stop: the emulator has no load model
  of its own;
- end stops (`Motor.stops`, pulses): a joint that cannot go further, such as a finger
  carriage at the end of its screw or against a gauge block. The motor stops there and,
  while it pushes into the stop, Present Current reads the current it is allowed (Goal
  Current in current-based position mode, else Current Limit), signed as the push: the
  stall a homing routine looks for. Not modelled: the overload error a long stall at a
  high current trips on the real motor;
- a hardware error bit that is in the Shutdown mask turns the torque off and keeps it off
  until a reboot, as on the motor (clearing the injected bits does not turn it back on);
- the Bus Watchdog (98): with torque on and a value of 1-127, a motor that hears no
  instruction packet for value x 20 ms stops and reads -1; while it reads -1 the goal
  items (Goal PWM, Current, Velocity, Position) refuse writes (access error) until 0 is
  written. Expiry is evaluated when the next packet arrives and on each idle tick of
  `serve` (TICK_S), so an outside tool reading the motor sees the stop.
  How a motor "stops" (the e-manual says only that it stops) is our reading of it,
  from ROBOTIS's DynamixelSDK issue #584 (the goal position becomes the present one) and
  rt-net's crane_x7 notes (position/velocity modes brake, current mode goes free):
  velocity mode sets Goal Velocity to 0 and ramps down at Profile Acceleration; the
  position modes set Goal Position to Present Position (the motor holds where it is);
  current and PWM modes set their goal to 0.

Fault injection, per motor (`Emulator.faults[id]`): `absent` (never answers), `drop_next`
(the next n replies are not sent), `corrupt_next` (the next n replies carry a bad CRC),
`delay_s` (each reply is sent this late), and `set_hardware_error(id, bits)`.

Faults can also be changed while it runs, from another thread or (`beltgrip emulator`)
from stdin: `Emulator.command(line)` takes `delay ID MS`, `drop ID N`, `corrupt ID N`,
`absent ID 0|1`, `hw-error ID BITS` and `clear ID`.

Not emulated: fast sync/bulk read (0x8A/0x9A, answered by silence), the indirect-address
area, temperature and voltage dynamics, wire time (a pty moves bytes
as fast as the kernel does, so the emulator is faster than a 4 Mbps bus).
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import termios
import threading
import time
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import protocol as p
from beltgrip.dynamixel import units
from beltgrip.hand import HandConfig

_VEL_UNIT_PULSES_S = 0.229 * 4096 / 60.0  # one Goal Velocity unit (0.229 rpm) in pulses/s
_ACC_UNIT_PULSES_S2 = 214.577 * 4096 / 3600.0  # one Profile Acceleration unit in pulses/s^2
_MAX_STEP_S = 0.001  # integration step of the motion model
TICK_S = 0.010  # how often an idle `serve` advances the motors (watchdog expiry)
_GOALS = ("goal_pwm", "goal_current", "goal_velocity", "goal_position")
# termios speed constant -> bits per second, for the speeds an XL330 has
_SPEEDS = {getattr(termios, f"B{b}"): b for b in ct.BAUD_RATES.values()}


@dataclass
class Faults:
    """Injected faults for one motor (see the module docstring)."""

    absent: bool = False
    drop_next: int = 0
    corrupt_next: int = 0
    delay_s: float = 0.0


class Motor:
    """One emulated XL330-M288-T: its control-table memory and its motion state."""

    def __init__(
        self,
        dxl_id: int,
        now: float,
        position_pulses: float = 0.0,
        baud: int | None = None,
        stops: tuple[float, float] | None = None,
    ) -> None:
        self.mem = bytearray(ct.TABLE_SIZE)
        self._init_defaults(eeprom=True)
        self.set("id", dxl_id)
        if baud is not None:
            self.set("baud_rate", ct.baud_code(baud))
        # (low, high) positions (pulses, before Homing Offset) it cannot pass; None: free
        self.stops = stops
        self.pos = float(position_pulses)  # pulses, before Homing Offset
        self.vel = 0.0  # pulses/s
        self.current = 0.0  # control-table units
        self.physics = True
        self.t = now
        self.t0 = now
        self.pending: tuple[int, bytes] | None = None
        self.last_heard = now  # the last instruction packet this motor received
        self.watchdog_trips: list[float] = []  # when its bus watchdog expired (clock s)
        self._publish_present()

    # -- memory ----------------------------------------------------------------------------
    def _init_defaults(self, eeprom: bool) -> None:
        for it in ct.XL330_M288_T:
            if it.area == "RAM" or eeprom:
                self.mem[it.address : it.end] = p.le(it.default, it.size)

    @property
    def id(self) -> int:
        return self.get("id")

    def get(self, name: str) -> int:
        it = ct.item(name)
        return p.from_le(self.mem[it.address : it.end], it.signed)

    def set(self, name: str, value: int) -> None:
        """Set an item directly (no checks): for the emulator's own bookkeeping."""
        it = ct.item(name)
        self.mem[it.address : it.end] = p.le(int(value), it.size)

    def error_byte(self, number: int = 0) -> int:
        return number | (p.ERR_ALERT if self.get("hardware_error_status") else 0)

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """(error number, data) for a read; undefined addresses read 0, as on the motor."""
        if length < 1 or address < 0 or address + length > ct.TABLE_SIZE:
            return p.ERR_ACCESS, b""
        return 0, bytes(self.mem[address : address + length])

    def check_write(self, address: int, data: bytes) -> int:
        """The error number a write of `data` at `address` would get (0: accepted)."""
        items = ct.items_in(address, len(data))
        if not items or address + len(data) > ct.TABLE_SIZE:
            return p.ERR_ACCESS
        torque_on = self.get("torque_enable") == 1
        watchdog_tripped = self.get("bus_watchdog") == -1
        for it in items:
            if it.access == "R" or (it.area == "EEPROM" and torque_on):
                return p.ERR_ACCESS
            if watchdog_tripped and it.name in _GOALS:
                return p.ERR_ACCESS  # read-only until Bus Watchdog is written 0
        if items[0].address < address or items[-1].end > address + len(data):
            return p.ERR_DATA_LENGTH  # an item partly covered
        values = {}
        for it in items:
            off = it.address - address
            v = p.from_le(data[off : off + it.size], it.signed)
            if not it.minimum <= v <= it.maximum:
                return p.ERR_DATA_RANGE
            values[it.name] = v
        if "operating_mode" in values and values["operating_mode"] not in ct.OPERATING_MODES:
            return p.ERR_DATA_RANGE

        def limit(name: str) -> int:
            return values.get(name, self.get(name))

        if "goal_velocity" in values and abs(values["goal_velocity"]) > limit("velocity_limit"):
            return p.ERR_DATA_LIMIT
        if "goal_current" in values and abs(values["goal_current"]) > limit("current_limit"):
            return p.ERR_DATA_LIMIT
        if "goal_position" in values and limit("operating_mode") == ct.MODE_POSITION:
            if (
                not limit("min_position_limit")
                <= values["goal_position"]
                <= limit("max_position_limit")
            ):
                return p.ERR_DATA_LIMIT
        if values.get("torque_enable") == 1 and self._shutdown_active():
            return p.ERR_RESULT_FAIL
        return 0

    def write(self, address: int, data: bytes) -> int:
        """Validate and apply a write; returns the error number (0: applied)."""
        err = self.check_write(address, data)
        if err:
            return err
        old_mode = self.get("operating_mode")
        old_torque = self.get("torque_enable")
        self.mem[address : address + len(data)] = data
        if self.get("operating_mode") != old_mode:
            for name in (
                "profile_velocity",
                "profile_acceleration",
                "velocity_i_gain",
                "velocity_p_gain",
                "position_d_gain",
                "position_i_gain",
                "position_p_gain",
                "feedforward_2nd_gain",
                "feedforward_1st_gain",
            ):
                self.set(name, ct.item(name).default)
        if old_torque == 0 and self.get("torque_enable") == 1:
            self.set("goal_position", round(self.pos) + self.get("homing_offset"))
            self.vel = 0.0
        return 0

    def _shutdown_active(self) -> bool:
        return bool(self.get("hardware_error_status") & self.get("shutdown"))

    def set_hardware_error(self, bits: int) -> None:
        self.set("hardware_error_status", bits)
        if self._shutdown_active():
            self.set("torque_enable", 0)

    def reboot(self, now: float) -> None:
        """RAM back to defaults (torque off, errors cleared, watchdog 0). The turn count is
        lost, as on the motor: Present Position restarts within one turn (0-4095)."""
        self.advance(now)
        self.pos = float(round(self.pos) % 4096)
        self._init_defaults(eeprom=False)
        self.vel = 0.0
        self.pending = None
        self._publish_present()

    def factory_reset(self, option: int, now: float) -> None:
        keep_id, keep_baud = self.id, self.get("baud_rate")
        self._init_defaults(eeprom=True)
        self.reboot(now)
        if option in (0x01, 0x02):
            self.set("id", keep_id)
        if option == 0x02:
            self.set("baud_rate", keep_baud)

    # -- the bus watchdog --------------------------------------------------------------------
    def heard(self, now: float) -> None:
        """An instruction packet reached this motor (addressed to it, or broadcast)."""
        self.last_heard = now

    def _watchdog_expiry(self) -> float | None:
        wd = self.get("bus_watchdog")
        if wd <= 0 or self.get("torque_enable") != 1:
            return None
        return self.last_heard + wd * ct.WATCHDOG_UNIT_S

    def _trip_watchdog(self) -> None:
        """Stop as the module docstring says, and read -1."""
        mode = self.get("operating_mode")
        if mode == ct.MODE_VELOCITY:
            self.set("goal_velocity", 0)
        elif mode in (ct.MODE_POSITION, ct.MODE_EXTENDED_POSITION, ct.MODE_CURRENT_BASED_POSITION):
            self.set("goal_position", round(self.pos) + self.get("homing_offset"))
        else:
            self.set("goal_current", 0)
            self.set("goal_pwm", 0)
        self.set("bus_watchdog", -1)

    # -- motion ----------------------------------------------------------------------------
    def advance(self, now: float) -> None:
        """Integrate the motion model up to `now` (seconds, the emulator's clock), tripping
        the bus watchdog on the way if it expires before `now`."""
        expiry = self._watchdog_expiry()
        if expiry is not None and expiry <= now:
            self._integrate(max(self.t, expiry))
            self._trip_watchdog()
            self.watchdog_trips.append(expiry)
        self._integrate(now)

    def _integrate(self, now: float) -> None:
        dt_total = now - self.t
        if dt_total <= 0:
            return
        if self.physics:
            steps = max(1, math.ceil(dt_total / _MAX_STEP_S))
            dt = dt_total / steps
            for _ in range(steps):
                self._step(dt)
        self.t = now
        self._publish_present()

    def _step(self, dt: float) -> None:
        if self.get("torque_enable") == 0:
            self.vel = 0.0  # no load model: an unpowered motor stays where it is
            return
        vlim = self.get("velocity_limit") * _VEL_UNIT_PULSES_S
        acc_units = self.get("profile_acceleration")
        acc = acc_units * _ACC_UNIT_PULSES_S2 if acc_units else math.inf
        mode = self.get("operating_mode")
        if mode == ct.MODE_VELOCITY:
            target = max(-vlim, min(vlim, self.get("goal_velocity") * _VEL_UNIT_PULSES_S))
        elif mode in (ct.MODE_POSITION, ct.MODE_EXTENDED_POSITION, ct.MODE_CURRENT_BASED_POSITION):
            goal = self.get("goal_position") - self.get("homing_offset")
            pv = self.get("profile_velocity") * _VEL_UNIT_PULSES_S
            vmax = min(pv, vlim) if pv > 0 else vlim
            err = goal - self.pos
            if abs(err) <= max(abs(self.vel) * dt, 0.5) and abs(self.vel) <= acc * dt + 1e-9:
                self.pos, self.vel = float(goal), 0.0
                return
            reach = math.sqrt(2.0 * acc * abs(err)) if math.isfinite(acc) else math.inf
            target = math.copysign(min(vmax, reach), err)
        else:
            target = 0.0  # current and PWM modes: no load model, so no motion
        dv = target - self.vel
        step = acc * dt
        self.vel = target if abs(dv) <= step else self.vel + math.copysign(step, dv)
        self.pos += self.vel * dt
        self._at_stops(target, mode)

    def _at_stops(self, target: float, mode: int) -> None:
        """Hold the joint inside its stops; pressing into one draws the allowed current."""
        if self.stops is None:
            return
        lo, hi = self.stops
        side = -1 if self.pos <= lo and target < 0 else 1 if self.pos >= hi and target > 0 else 0
        self.pos = min(max(self.pos, lo), hi)
        if self.pos in (lo, hi):
            self.vel = 0.0
        if side:
            cap = self.get("current_limit")
            if mode == ct.MODE_CURRENT_BASED_POSITION:
                cap = min(cap, abs(self.get("goal_current")))
            self.current = side * cap
        else:
            self.current = 0.0

    def _publish_present(self) -> None:
        self.set("present_position", round(self.pos) + self.get("homing_offset"))
        self.set("present_velocity", round(self.vel / _VEL_UNIT_PULSES_S))
        self.set("present_current", round(self.current))
        self.set("moving", 1 if abs(self.vel) > 0.5 * _VEL_UNIT_PULSES_S else 0)
        self.set("realtime_tick", int((self.t - self.t0) * 1000) % 32768)

    def goals(self) -> dict[str, int]:
        """The goal items a coupling (hardware-in-the-loop) reads."""
        return {
            n: self.get(n)
            for n in (
                "operating_mode",
                "torque_enable",
                "goal_position",
                "goal_velocity",
                "goal_current",
                "profile_velocity",
                "profile_acceleration",
                "homing_offset",
            )
        }

    def set_present(self, pos_pulses: float, vel_pulses_s: float, current_units: float) -> None:
        """Set the motion state from outside (a simulator) instead of the motion model."""
        self.pos, self.vel, self.current = pos_pulses, vel_pulses_s, current_units
        self._publish_present()


@dataclass
class Stats:
    packets: int = 0
    replies: int = 0
    crc_errors: int = 0
    dropped: int = 0
    by_instruction: dict[int, int] = field(default_factory=dict)


class Emulator:
    """Emulated motors on one bus (a pty). Thread-safe: faults and motors may be changed
    from other threads while it runs (one lock around each packet's handling)."""

    def __init__(
        self,
        ids: Iterable[int],
        positions: dict[int, float] | None = None,
        clock: Callable[[], float] = time.monotonic,
        link: str | Path | None = None,
        baud: int | None = None,
        stops: dict[int, tuple[float, float]] | None = None,
    ) -> None:
        """`baud`: the speed every motor is set to (None: the factory's 57,600 bps);
        `stops`: end stops by motor ID (Motor.stops)."""
        self.clock = clock
        now = clock()
        positions = positions or {}
        stops = stops or {}
        self.motors: dict[int, Motor] = {
            i: Motor(i, now, positions.get(i, 0.0), baud, stops.get(i)) for i in ids
        }
        self.faults: dict[int, Faults] = {i: Faults() for i in self.motors}
        self.stats = Stats()
        self.lock = threading.RLock()
        self.before_packet: Callable[[float], None] | None = None  # coupling hook
        self._parser = p.Parser()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.link = Path(link) if link else None
        if self.link:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
            self.link.symlink_to(self.port)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._baud_now: int | None = None  # the port's speed while a packet is handled

    def port_baud(self) -> int | None:
        """The speed the client set on the pty (None if it is not one an XL330 has)."""
        try:
            speed = termios.tcgetattr(self._slave)[4]
        except (termios.error, OSError):
            return None
        return _SPEEDS.get(speed)

    @classmethod
    def of_motors(
        cls, motors: Iterable[Motor], clock: Callable[[], float] = time.monotonic
    ) -> Emulator:
        """A bus of motors that exist already (taken from other emulators: motors set up
        one at a time, then connected together), their memories kept."""
        emu = cls([], clock=clock)
        for m in motors:
            emu.motors[m.id] = m
            emu.faults[m.id] = Faults()
        return emu

    # -- running ---------------------------------------------------------------------------
    def start(self) -> Emulator:
        self._thread = threading.Thread(target=self.serve, name="dxl-emulator", daemon=True)
        self._thread.start()
        return self

    def serve(self) -> None:
        """Answer packets until `close()`.

        A packet is heard when it reached the pty, not when this thread got round to it:
        a thread that did not run for longer than a tick (a loaded machine, or a reply
        delay of its own) counts the bytes waiting as having arrived when it stopped, so
        its own lateness never trips a watchdog that the real motor, listening all along,
        would not have tripped."""
        awake = time.monotonic()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], TICK_S)
            except (OSError, ValueError):
                return
            woke = time.monotonic()
            missed_s = max(0.0, woke - awake - TICK_S)  # time this thread was not watching
            awake = woke
            if not ready:
                self.tick()
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            baud = self.port_baud()
            for pkt in self._parser.feed(data):
                for delay, reply in self.handle(pkt, missed_s, baud=baud or -1):
                    if delay > 0:
                        time.sleep(delay)
                    with contextlib.suppress(OSError):
                        os.write(self._master, reply)
            awake = time.monotonic()  # replies sent: watching again from here

    def close(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self.link:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def tick(self) -> None:
        """Advance every motor to now with no packet (the bus watchdog runs on its own)."""
        with self.lock:
            now = self.clock()
            if self.before_packet:
                self.before_packet(now)
            for m in self.motors.values():
                m.advance(now)

    # -- fault injection -------------------------------------------------------------------
    def set_hardware_error(self, dxl_id: int, bits: int) -> None:
        with self.lock:
            self.motors[dxl_id].set_hardware_error(bits)

    def command(self, line: str) -> str:
        """Change a fault while running (module docstring); returns what was done, or
        raises ValueError naming what was wrong with `line`."""
        words = line.split()
        if not words:
            return ""
        verb, args = words[0], words[1:]
        arity = {"delay": 2, "drop": 2, "corrupt": 2, "absent": 2, "hw-error": 2, "clear": 1}
        if verb not in arity:
            raise ValueError(f"unknown command {verb!r}; known: {', '.join(arity)}")
        if len(args) != arity[verb]:
            raise ValueError(f"{verb} takes {arity[verb]} number(s), got {len(args)}: {line!r}")
        try:
            dxl_id, *rest = (float(a) for a in args)
        except ValueError:
            raise ValueError(f"{verb}: arguments must be numbers, got {line!r}") from None
        i = int(dxl_id)
        if i not in self.motors:
            raise ValueError(f"no motor with ID {i} (IDs: {sorted(self.motors)})")
        with self.lock:
            f = self.faults[i]
            if verb == "delay":
                f.delay_s = rest[0] / 1000.0
            elif verb == "drop":
                f.drop_next = int(rest[0])
            elif verb == "corrupt":
                f.corrupt_next = int(rest[0])
            elif verb == "absent":
                f.absent = bool(rest[0])
            elif verb == "hw-error":
                self.motors[i].set_hardware_error(int(rest[0]))
            else:  # clear: the injected faults, not what they did to the motor
                self.faults[i] = Faults()
                self.motors[i].set("hardware_error_status", 0)
        return f"motor {i}: {line.strip()}"

    # -- packet handling (pure apart from the motors' state) -------------------------------
    def handle(
        self, pkt: p.Packet, waited_s: float = 0.0, baud: int | None = None
    ) -> list[tuple[float, bytes]]:
        """Replies to one instruction packet, each as (delay before sending, bytes).
        `waited_s`: how long before now the packet may have arrived (serve's docstring);
        `baud`: the speed it was sent at (only motors at that speed hear it; None: every
        motor hears it, for callers that hand packets over directly)."""
        with self.lock:
            self._baud_now = baud
            try:
                return self._handle(pkt, waited_s)
            finally:
                self._baud_now = None
                self._rekey()

    def _hears(self, m: Motor) -> bool:
        return self._baud_now is None or ct.BAUD_RATES.get(m.get("baud_rate")) == self._baud_now

    def _rekey(self) -> None:
        """After a write of ID: the motor answers to its new ID."""
        if all(m.id == i for i, m in self.motors.items()):
            return
        moved = {i: m for i, m in self.motors.items() if m.id != i}
        for old, m in moved.items():
            self.motors[m.id] = self.motors.pop(old)
            self.faults[m.id] = self.faults.pop(old)

    def _write(self, m: Motor, address: int, data: bytes) -> int:
        """Motor.write, refusing an ID another motor of this bus has (module docstring)."""
        id_item = ct.item("id")
        if address <= id_item.address < address + len(data):
            new = data[id_item.address - address]
            if new != m.id and new in self.motors:
                return p.ERR_RESULT_FAIL
        return m.write(address, data)  # a new Baud Rate is heard from the next packet on

    def _handle(self, pkt: p.Packet, waited_s: float) -> list[tuple[float, bytes]]:
        now = self.clock()
        arrived = now - waited_s
        if self.before_packet:
            self.before_packet(now)
        for m in self.motors.values():
            if waited_s > 0:  # silence judged up to the packet's arrival, then heard
                m.advance(arrived)
                if pkt.crc_ok and m in self._targets(pkt.id):
                    m.heard(arrived)
            m.advance(now)
        self.stats.packets += 1
        self.stats.by_instruction[pkt.instruction] = (
            self.stats.by_instruction.get(pkt.instruction, 0) + 1
        )
        out: list[tuple[int, bytes]] = []  # (id, status packet)
        if not pkt.crc_ok:
            self.stats.crc_errors += 1
            m = self._present(pkt.id)
            if m is not None:
                out.append((m.id, p.status(m.id, m.error_byte(p.ERR_CRC))))
        else:
            for m in self._targets(pkt.id):
                m.heard(now)
            self._dispatch(pkt, now, out)
        return [r for r in (self._deliver(i, b) for i, b in out) if r is not None]

    def _present(self, dxl_id: int) -> Motor | None:
        m = self.motors.get(dxl_id)
        return None if m is None or self.faults[dxl_id].absent or not self._hears(m) else m

    def _deliver(self, dxl_id: int, reply: bytes) -> tuple[float, bytes] | None:
        f = self.faults[dxl_id]
        if f.drop_next > 0:
            f.drop_next -= 1
            self.stats.dropped += 1
            return None
        if f.corrupt_next > 0:
            f.corrupt_next -= 1
            reply = reply[:-2] + bytes([reply[-2] ^ 0xFF, reply[-1] ^ 0x5A])
        self.stats.replies += 1
        delay = 2e-6 * self.motors[dxl_id].get("return_delay_time") + f.delay_s
        return delay, reply

    def _reply(
        self,
        m: Motor,
        out: list,
        error: int,
        params: bytes = b"",
        kind: int = 2,
        dxl_id: int | None = None,
    ) -> None:
        """Queue a status packet if Status Return Level allows (`kind`: 0 ping, 1 read,
        2 everything else). `dxl_id`: the ID it answers from, when a write just changed
        it (the motor answers that write under the ID it was sent to)."""
        i = m.id if dxl_id is None else dxl_id
        if kind == 0 or m.get("status_return_level") >= kind:
            out.append((i, p.status(i, m.error_byte(error), params)))

    def _targets(self, dxl_id: int) -> list[Motor]:
        if dxl_id == p.BROADCAST_ID:
            return [
                m
                for i, m in sorted(self.motors.items())
                if not self.faults[i].absent and self._hears(m)
            ]
        m = self._present(dxl_id)
        return [m] if m else []

    def _dispatch(self, pkt: p.Packet, now: float, out: list) -> None:
        inst, prm, bcast = pkt.instruction, pkt.params, pkt.id == p.BROADCAST_ID
        if inst == p.INST_PING:
            for m in self._targets(pkt.id):
                info = p.le(m.get("model_number"), 2) + bytes([m.get("firmware_version")])
                self._reply(m, out, 0, info, kind=0)
        elif inst in (p.INST_READ, p.INST_WRITE, p.INST_REG_WRITE) and not bcast:
            m = self._present(pkt.id)
            if m is None:
                return
            if inst == p.INST_READ:
                if len(prm) != 4:
                    return self._reply(m, out, p.ERR_DATA_LENGTH, kind=1)
                err, data = m.read(p.from_le(prm[0:2]), p.from_le(prm[2:4]))
                return self._reply(m, out, err, data, kind=1)
            if len(prm) < 3:
                return self._reply(m, out, p.ERR_DATA_LENGTH)
            addr, data = p.from_le(prm[0:2]), bytes(prm[2:])
            if inst == p.INST_WRITE:
                err = self._write(m, addr, data)
                return self._reply(m, out, err, dxl_id=pkt.id)
            else:
                err = m.check_write(addr, data)
                if not err:
                    m.pending = (addr, data)
                    m.set("registered_instruction", 1)
            self._reply(m, out, err)
        elif inst in (p.INST_WRITE, p.INST_REG_WRITE):  # broadcast write: apply, no reply
            if len(prm) >= 3:
                for m in self._targets(pkt.id):
                    self._write(m, p.from_le(prm[0:2]), bytes(prm[2:]))
        elif inst == p.INST_ACTION:
            for m in self._targets(pkt.id):
                err = p.ERR_INSTRUCTION if m.pending is None else self._write(m, *m.pending)
                m.pending = None
                m.set("registered_instruction", 0)
                if not bcast:
                    self._reply(m, out, err)
        elif inst == p.INST_REBOOT:
            for m in self._targets(pkt.id):
                if not bcast:
                    self._reply(m, out, 0)
                m.reboot(now)
        elif inst == p.INST_FACTORY_RESET:
            for m in self._targets(pkt.id):
                if not bcast:
                    self._reply(m, out, 0)
                m.factory_reset(prm[0] if prm else 0xFF, now)
        elif inst == p.INST_SYNC_READ and bcast and len(prm) >= 4:
            addr, length = p.from_le(prm[0:2]), p.from_le(prm[2:4])
            for dxl_id in prm[4:]:
                m = self._present(dxl_id)
                if m is not None:
                    err, data = m.read(addr, length)
                    self._reply(m, out, err, data, kind=1)
        elif inst == p.INST_SYNC_WRITE and bcast and len(prm) >= 4:
            addr, length = p.from_le(prm[0:2]), p.from_le(prm[2:4])
            body = prm[4:]
            for k in range(0, len(body) - length, length + 1):
                m = self._present(body[k])
                if m is not None:
                    self._write(m, addr, bytes(body[k + 1 : k + 1 + length]))
        elif inst == p.INST_BULK_READ and bcast:
            for k in range(0, len(prm) - 4, 5):
                m = self._present(prm[k])
                if m is not None:
                    err, data = m.read(p.from_le(prm[k + 1 : k + 3]), p.from_le(prm[k + 3 : k + 5]))
                    self._reply(m, out, err, data, kind=1)
        elif inst == p.INST_BULK_WRITE and bcast:
            k = 0
            while k + 5 <= len(prm):
                length = p.from_le(prm[k + 3 : k + 5])
                m = self._present(prm[k])
                if m is not None:
                    data = bytes(prm[k + 5 : k + 5 + length])
                    self._write(m, p.from_le(prm[k + 1 : k + 3]), data)
                k += 5 + length
        elif not bcast:
            m = self._present(pkt.id)
            if m is not None:
                self._reply(m, out, p.ERR_INSTRUCTION)


def finger_stops(
    hand: HandConfig, gauge_mm: float, finger_zero_pulses: dict[str, int] | None = None
) -> dict[int, tuple[float, float]]:
    """End stops (Motor.stops) of the hand's two fingers: each open stop (X = -+max_width/2)
    and a gauge block of `gauge_mm` centred between them (0: the fingers meet), in each
    motor's pulses; `finger_zero_pulses`: where each encoder reads at its open stop."""
    js = units.joints(hand, finger_zero_pulses)
    half = hand.geometry.max_width_mm / 2
    out = {}
    for role, sign in (("finger_left", -1), ("finger_right", 1)):
        j = js[role]
        a, b = j.mm_to_pulses(sign * half), j.mm_to_pulses(sign * gauge_mm / 2)
        out[j.dxl_id] = (float(min(a, b)), float(max(a, b)))
    return out
