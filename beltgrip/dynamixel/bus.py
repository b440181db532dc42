"""The motor bus: a small interface over dynamixel_sdk, with one retry helper.

`MotorBus` is what the bridge logic needs from a bus (ping, read, write, one sync read of
all motors, one bulk write of all goals, reboot, close). `SdkBus` implements it with the
real `dynamixel_sdk` (PortHandler + Protocol 2.0 PacketHandler + GroupBulkWrite), so the
same code drives real motors and the pty emulator.

Failure handling lives in one place, `with_retries`: an operation on a set of motors is
attempted, the motors it failed for are attempted again, up to `tries` times; what still
fails comes back as {motor id: fault text}. Only transient faults are retried (no reply,
corrupt reply, the motor reporting a CRC error on our packet); a motor that answers with
an access, range or limit error would answer the same again, so that is not retried.

Why the sync read is done at packet level rather than with GroupSyncRead: the SDK's
GroupSyncRead drops each motor's error byte (so the hardware alert bit is lost), and its
readRx loop discards status packets of other IDs while waiting for one, so one absent
motor makes every motor after it unreadable. `sync_read` sends the same Sync Read
instruction (`syncReadTx`) and collects the status packets with the SDK's own `rxPacket`
(CRC check, unstuffing) by ID; the check `GroupSyncRead.isAvailable` makes (the reply
holds the requested bytes) is done per motor.
"""

from __future__ import annotations

import termios
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

from beltgrip.dynamixel import control_table as ct
from beltgrip.dynamixel import protocol as p
from beltgrip.dynamixel.units import to_signed, to_unsigned


class BusError(RuntimeError):
    """An operation that failed for one or more motors after its retries."""

    def __init__(self, what: str, faults: dict[int, str]) -> None:
        self.what = what
        self.faults = faults
        detail = "; ".join(f"motor {i}: {f}" for i, f in sorted(faults.items()))
        super().__init__(f"{what} failed: {detail}")


@dataclass(frozen=True)
class Reply:
    """One motor's status packet: its error byte and its data bytes."""

    error: int
    data: bytes

    @property
    def alert(self) -> bool:
        return bool(self.error & p.ERR_ALERT)

    def value(self, start: int, it: ct.Item) -> int:
        """Item `it` out of data read from address `start`, sign-converted."""
        off = it.address - start
        raw = int.from_bytes(self.data[off : off + it.size], "little")
        return to_signed(raw, it.size) if it.signed else raw


class MotorBus(Protocol):
    """What the bridge needs from a bus. Every method raises BusError naming the motor."""

    def ping(self, dxl_id: int) -> int: ...  # model number

    def read(self, dxl_id: int, name: str) -> int: ...

    def write(self, dxl_id: int, name: str, value: int) -> None: ...

    def sync_read(
        self, ids: Iterable[int], address: int, length: int, tries: int | None = None
    ) -> tuple[dict[int, Reply], dict[int, str]]: ...

    def bulk_write(self, writes: list[tuple[int, int, bytes]]) -> None: ...

    def reboot(self, dxl_id: int) -> None: ...

    def close(self) -> None: ...


Attempt = Callable[[set[int]], dict[int, str]]


def with_retries(ids: Iterable[int], attempt: Attempt, tries: int) -> dict[int, str]:
    """Run `attempt(pending)` until it reports no failures or `tries` runs were made.

    `attempt` returns {id: fault} for the motors it failed for; a fault text starting
    with "!" is permanent (not retried). Returns the faults that remain (permanent ones
    without the "!").
    """
    if tries < 1:
        raise ValueError("tries must be >= 1")
    pending = set(ids)
    final: dict[int, str] = {}
    for _ in range(tries):
        faults = attempt(pending)
        for i, f in list(faults.items()):
            if f.startswith("!"):
                final[i] = f[1:]
                del faults[i]
        pending = set(faults)
        if not pending:
            break
    for i in pending:
        final[i] = faults[i]
    return final


# What the serial port itself raises when the adapter is unplugged or the emulator's pty
# closes under an open port (pyserial's SerialException is an OSError; tcflush on a
# hung-up pty raises termios.error). Reported as a fault of the operation, not a crash.
PORT_ERRORS = (OSError, termios.error)


def _port_fault(exc: BaseException) -> str:
    return f"serial port error: {type(exc).__name__}: {exc}"


def _error_fault(error: int) -> str | None:
    """Fault text for a status error byte; None when the instruction was processed (the
    alert bit alone means it was, with a hardware error to look at)."""
    number = error & 0x7F
    if not number:
        return None
    text = f"status error: {p.describe_error(error)}"
    return text if number == p.ERR_CRC else "!" + text


class SdkBus:
    """MotorBus over dynamixel_sdk on a serial port (or the emulator's pty)."""

    def __init__(
        self, port: str, baud: int, tries: int = 3, rx_timeout_ms: float | None = None
    ) -> None:
        """`rx_timeout_ms`: how long the sync read waits for status packets; None keeps
        the SDK's own (2 x its assumed 16 ms USB latency timer + 2 ms, about 34 ms). A
        shorter one only makes sense with the adapter's latency timer lowered (FTDI:
        /sys/bus/usb-serial/devices/ttyUSB0/latency_timer = 1) or on the emulator."""
        import dynamixel_sdk as sdk  # imported here so the pure modules do not need it

        self.sdk = sdk
        self.tries = tries
        self.rx_timeout_ms = rx_timeout_ms
        self.port = sdk.PortHandler(port)
        self.ph = sdk.PacketHandler(2.0)
        try:
            opened = self.port.openPort()
        except Exception as exc:  # pyserial raises SerialException / OSError
            raise BusError(f"open {port}", {0: f"{type(exc).__name__}: {exc}"}) from None
        if not opened or not self.port.setBaudRate(baud):
            raise BusError(f"open {port}", {0: f"baud rate {baud} not supported"})

    def _comm_fault(self, result: int) -> str | None:
        return None if result == self.sdk.COMM_SUCCESS else self.ph.getTxRxResult(result)

    def _unicast(self, what: str, dxl_id: int, op: Callable[[], tuple[int, int]]) -> None:
        """Run a single-motor `op` -> (comm result, error byte) under the retry policy."""

        def attempt(_ids: set[int]) -> dict[int, str]:
            try:
                result, error = op()
            except PORT_ERRORS as exc:
                self.port.is_using = False
                return {dxl_id: _port_fault(exc)}
            fault = self._comm_fault(result) or _error_fault(error)
            return {dxl_id: fault} if fault else {}

        faults = with_retries([dxl_id], attempt, self.tries)
        if faults:
            raise BusError(what, faults)

    def ping(self, dxl_id: int) -> int:
        out = {}

        def op() -> tuple[int, int]:
            model, result, error = self.ph.ping(self.port, dxl_id)
            out["model"] = model
            return result, error

        self._unicast(f"ping motor {dxl_id}", dxl_id, op)
        return out["model"]

    def read(self, dxl_id: int, name: str) -> int:
        """One item of one motor. The status packet must be this read's: after a retry
        the reply to the earlier, timed-out instruction can still arrive, and the SDK's
        readNByteTxRx takes any status of the ID, so a late write status (no data) read
        its CRC byte as the value. Here a reply whose length is not this read's is a
        stale one and skipped (as sync_read skips replies of other IDs)."""
        it = ct.item(name)
        out = {}
        sdk = self.sdk

        def op() -> tuple[int, int]:
            result = self.ph.readTx(self.port, dxl_id, it.address, it.size)
            if result != sdk.COMM_SUCCESS:
                return result, 0
            for _ in range(4):  # bounded: each pass consumes one status packet
                pkt, result = self.ph.rxPacket(self.port, False)
                if result != sdk.COMM_SUCCESS:
                    return result, 0
                length = pkt[5] | (pkt[6] << 8)  # instruction + error + data + CRC
                if pkt[4] == dxl_id and length == it.size + 4:
                    out["v"] = int.from_bytes(bytes(pkt[9 : 9 + it.size]), "little")
                    return result, pkt[8]
            return sdk.COMM_RX_CORRUPT, 0

        self._unicast(f"read {name} of motor {dxl_id}", dxl_id, op)
        return to_signed(out["v"], it.size) if it.signed else out["v"]

    def write(self, dxl_id: int, name: str, value: int) -> None:
        it = ct.item(name)
        raw = to_unsigned(value, it.size) if it.signed else value
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}
        self._unicast(
            f"write {name}={value} to motor {dxl_id}",
            dxl_id,
            lambda: fn[it.size](self.port, dxl_id, it.address, raw),
        )

    def reboot(self, dxl_id: int) -> None:
        self._unicast(f"reboot motor {dxl_id}", dxl_id, lambda: self.ph.reboot(self.port, dxl_id))

    def sync_read(
        self, ids: Iterable[int], address: int, length: int, tries: int | None = None
    ) -> tuple[dict[int, Reply], dict[int, str]]:
        """One Sync Read of `length` bytes at `address` from every motor in `ids` (motors
        that failed are asked again, up to `tries`, default the bus's retry count).
        Returns (replies, faults)."""
        replies: dict[int, Reply] = {}
        sdk = self.sdk

        def attempt(pending: set[int]) -> dict[int, str]:
            try:
                return _attempt(pending)
            except PORT_ERRORS as exc:
                self.port.is_using = False
                return {i: _port_fault(exc) for i in pending}

        def _attempt(pending: set[int]) -> dict[int, str]:
            order = sorted(pending)
            result = self.ph.syncReadTx(self.port, address, length, order, len(order), False)
            if result != sdk.COMM_SUCCESS:
                self.port.is_using = False
                return {i: self._comm_fault(result) or "" for i in order}
            if self.rx_timeout_ms is not None:
                self.port.setPacketTimeoutMillis(self.rx_timeout_ms)
            waiting = list(order)
            faults: dict[int, str] = {}
            for _ in range(2 * len(order) + 2):  # bounded: each pass consumes a packet
                if not waiting:
                    break
                pkt, result = self.ph.rxPacket(self.port, False)
                if result == sdk.COMM_RX_CORRUPT:
                    # The packet's ID cannot be trusted: replies come in ID order, so the
                    # first motor still awaited is the likely sender (both are retried).
                    faults[waiting.pop(0)] = "corrupt status packet (CRC)"
                    continue
                if result != sdk.COMM_SUCCESS:
                    break
                dxl_id, error = pkt[4], pkt[8]
                if dxl_id not in waiting:
                    continue  # a late reply to an earlier instruction
                waiting.remove(dxl_id)
                data = bytes(pkt[9 : 9 + length])
                fault = _error_fault(error)
                if fault:
                    faults[dxl_id] = fault
                elif len(data) != length:  # what GroupSyncRead.isAvailable checks
                    faults[dxl_id] = f"reply holds {len(data)} bytes, {length} asked"
                else:
                    replies[dxl_id] = Reply(error, data)
            for i in waiting:
                faults[i] = "no status packet (rx timeout)"
            return faults

        faults = with_retries(ids, attempt, tries or self.tries)
        return replies, faults

    def bulk_write(self, writes: list[tuple[int, int, bytes]]) -> None:
        """One Bulk Write of (id, address, data) per motor (broadcast: no reply to check,
        so only the transmission is retried)."""
        group = self.sdk.GroupBulkWrite(self.port, self.ph)
        for dxl_id, address, data in writes:
            if not group.addParam(dxl_id, address, len(data), list(data)):
                raise BusError("bulk write", {dxl_id: "motor listed twice"})
        ids = [w[0] for w in writes]

        def attempt(pending: set[int]) -> dict[int, str]:
            try:
                fault = self._comm_fault(group.txPacket())
            except PORT_ERRORS as exc:
                self.port.is_using = False
                fault = _port_fault(exc)
            return {i: fault for i in ids} if fault else {}

        faults = with_retries(ids, attempt, self.tries)
        if faults:
            raise BusError("bulk write", faults)

    # -- bring-up (beltgrip setup-motors, doctor): not part of the bridge's MotorBus ------
    def set_baud(self, baud: int) -> None:
        """Talk at another speed from now on (a motor just moved to it, or a scan)."""
        if not self.port.setBaudRate(baud):
            raise BusError(f"baud {baud}", {0: f"baud rate {baud} not supported by the port"})

    def broadcast_ping(self) -> dict[int, tuple[int, int]]:
        """{ID: (model number, firmware version)} of every motor that answers at the
        current speed. Takes the SDK's full wait (status packets of up to 252 IDs: about
        0.8 s at 4 Mbps, 4.5 s at 9,600 bps), since a motor answers after a delay that
        grows with its ID. No reply at all is an empty dict, not an error."""
        try:
            found, result = self.ph.broadcastPing(self.port)
        except PORT_ERRORS as exc:
            self.port.is_using = False
            raise BusError("broadcast ping", {0: _port_fault(exc)}) from None
        if result not in (self.sdk.COMM_SUCCESS, self.sdk.COMM_RX_TIMEOUT):
            raise BusError("broadcast ping", {0: self.ph.getTxRxResult(result)})
        return {i: (int(v[0]), int(v[1])) for i, v in found.items()}

    def close(self) -> None:
        if self.port.is_open:
            try:
                self.port.closePort()
            except PORT_ERRORS:
                pass  # the port is gone already
