"""Stamps and sequence numbers: pure logic, no SDK.

Bus time base: CLOCK_REALTIME in integer nanoseconds (`time.time_ns()`), the clock every
node stamps with, so latency is `now - header.stamp_ns` on any machine whose clock is
synchronised (chrony/PTP, see the README).

How a RealSense frame's timestamp becomes `stamp_ns` depends on its timestamp domain:

- `global_time`: the SDK has already mapped the camera's hardware clock onto the host's
  `std::chrono::system_clock` (CLOCK_REALTIME on Linux), in ms, by its own running fit of
  device-time queries; we only convert ms -> ns.
- `system_time`: host arrival time, already CLOCK_REALTIME ms (no hardware stamp: the
  camera's metadata is off, e.g. no kernel patch). Converted as is; it includes the USB
  transfer latency, which is then invisible.
- `hardware_clock`: the camera's own microsecond counter (reported in ms), unrelated to
  any host clock. `ClockMapper` maps it: see its docstring.

Sequence: `SeqTracker` turns the device frame counter into `Header.seq` and counts gaps.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

HW_CLOCK_WRAP_MS = 2.0**32 / 1000.0
"""The D4xx hardware clock is a 32-bit microsecond counter: it wraps every 71.6 min."""


def ms_to_ns(t_ms: float) -> int:
    """SDK timestamps are double milliseconds; the bus uses integer ns."""
    return int(round(t_ms * 1e6))


def exposure_middle_correction_ns(frame_ts_us: int | None, sensor_ts_us: int | None) -> int:
    """How much earlier than the frame timestamp the middle of the exposure was.

    The SDK's frame timestamp is taken when the readout starts (`frame_timestamp`
    metadata); `sensor_timestamp` metadata is the middle of the exposure, on the same
    device clock. The Header's stamp is the time of capture, so we subtract the difference
    when the camera reports both (0 otherwise, or when the difference is implausible:
    negative or over one second, e.g. counters from two different clocks).
    """
    if frame_ts_us is None or sensor_ts_us is None:
        return 0
    d_us = frame_ts_us - sensor_ts_us
    if not 0 <= d_us < 1_000_000:
        return 0
    return d_us * 1000


@dataclass
class MappedStamp:
    stamp_ns: int
    reset: bool = False  # the estimator restarted (first frame, device reset, clock step)
    clamped: bool = False  # raised to keep stamps strictly increasing


class ClockMapper:
    """Map the camera's hardware clock onto the host's CLOCK_REALTIME.

    Model: host_arrival = device_time + offset + latency, with latency >= 0 (USB transfer,
    driver, SDK) varying frame to frame, and offset drifting slowly (the two crystals differ
    by tens of ppm). The smallest `host_arrival - device_time` over a window is the offset
    plus the *minimum* latency, the best estimate one can get without a round-trip query;
    stamp = device_time + that minimum. Properties (tested): a stamp is never later than its
    frame's arrival; its error is the window's minimum latency (constant-ish, well under a
    frame at USB 3); drift is tracked because the window slides (100 ppm over a 5 s window
    is 0.5 ms).

    Handled events:
    - the device counter wraps (32-bit microseconds): unwrapped;
    - the offset estimate jumps by more than `reset_ms` (device reset or reconnection, host
      clock stepped by chrony): the window is dropped and estimation restarts (`reset`);
    - a new, lower minimum would make a stamp go backwards: it is clamped to 1 ns after the
      previous one (`clamped`), so the controller's dt stays positive.
    """

    def __init__(
        self, window_s: float = 5.0, reset_ms: float = 100.0, wrap_ms: float = HW_CLOCK_WRAP_MS
    ) -> None:
        if window_s <= 0:
            raise ValueError(f"window_s must be > 0, got {window_s}")
        self.window_ns = int(window_s * 1e9)
        self.reset_ns = int(reset_ms * 1e6)
        self.wrap_ns = int(round(wrap_ms * 1e6))
        self._window: collections.deque[tuple[int, int]] = collections.deque()  # (dev, off)
        self._wraps = 0
        self._last_raw_dev: int | None = None
        self._last_stamp: int | None = None

    def reset(self) -> None:
        self._window.clear()
        self._wraps = 0
        self._last_raw_dev = None
        self._last_stamp = None

    def _unwrap(self, dev_ns: int) -> int:
        last = self._last_raw_dev
        if last is not None and dev_ns < last - self.wrap_ns // 2:
            self._wraps += 1
        self._last_raw_dev = dev_ns
        return dev_ns + self._wraps * self.wrap_ns

    def map(self, device_ms: float, host_arrival_ns: int) -> MappedStamp:
        """The bus stamp of a frame stamped `device_ms` by the camera, seen at `host_arrival_ns`."""
        dev = self._unwrap(ms_to_ns(device_ms))
        off = host_arrival_ns - dev
        reset = not self._window
        if self._window:
            current = min(o for _, o in self._window)
            # a jump either way beyond reset_ns is no latency jitter: start over
            if abs(off - current) > self.reset_ns or dev < self._window[-1][0] - self.reset_ns:
                self._window.clear()
                self._wraps = 0
                self._last_raw_dev = dev
                dev = ms_to_ns(device_ms)
                off = host_arrival_ns - dev
                self._last_stamp = None
                reset = True
        self._window.append((dev, off))
        while self._window and self._window[0][0] < dev - self.window_ns:
            self._window.popleft()
        stamp = dev + min(o for _, o in self._window)
        clamped = False
        if self._last_stamp is not None and stamp <= self._last_stamp:
            stamp = self._last_stamp + 1
            clamped = True
        self._last_stamp = stamp
        return MappedStamp(stamp, reset=reset, clamped=clamped)


@dataclass
class SeqStep:
    seq: int
    missing: int = 0  # device frames skipped since the previous one (dropped somewhere)
    restarted: bool = False  # the device counter went backwards (reconnect, new playback)
    duplicate: bool = False  # the same frame number again (not published twice)


class SeqTracker:
    """Header.seq from the device frame counter, strictly increasing across restarts.

    seq = frame_number + base. `base` starts at 0 (seq is the device's frame number, so
    a recording's seq can be traced to the camera's counter) and changes only when the
    counter restarts (device reconnected, playback restarted): then seq continues at
    previous + 1, so downstream pairing by seq never sees a repeat.
    """

    def __init__(self) -> None:
        self._base = 0
        self._last_fn: int | None = None
        self._last_seq: int | None = None

    def step(self, frame_number: int) -> SeqStep:
        if frame_number < 0:
            raise ValueError(f"frame number must be >= 0, got {frame_number}")
        last = self._last_fn
        if last is None:
            self._last_fn, self._last_seq = frame_number, frame_number + self._base
            return SeqStep(self._last_seq)
        assert self._last_seq is not None
        if frame_number == last:
            return SeqStep(self._last_seq, duplicate=True)
        if frame_number < last:
            self._base = self._last_seq + 1 - frame_number
            self._last_fn, self._last_seq = frame_number, frame_number + self._base
            return SeqStep(self._last_seq, restarted=True)
        missing = frame_number - last - 1
        self._last_fn, self._last_seq = frame_number, frame_number + self._base
        return SeqStep(self._last_seq, missing=missing)

    def restart(self) -> None:
        """The next frame number starts a new run (after a reconnect): keep seq increasing."""
        if self._last_seq is not None:
            self._base = self._last_seq + 1
        self._last_fn = None
