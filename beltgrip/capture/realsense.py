"""The pyrealsense2 layer: open a camera or a recording, stream, hand frames to the pure code.

One path for every source: a `rs.device` (a live D405, a `rs.playback` of a .bag/.db3, or
a `rs.software_device` fed synthetic frames) -> its sensors opened with the requested
colour (bgr8) and depth (z16) profiles -> one Python callback -> a bounded queue ->
`RealSenseCapture.read()` on the node's thread: pair colour and depth (`FramePairer`), align
depth to colour (`rs.align`), stamp (`timing`), build the messages (`frames`).

Why sensors and not `rs.pipeline`: a pipeline only streams devices the context enumerates
(a software device added to a context is not found by it in SDK 2.59), and the SDK's
syncer does not pair a software device's frames; opening the sensors directly works the
same for all three sources, so the tests exercise exactly the code a camera runs.

pyrealsense2 is imported lazily (`sdk()`), so the rest of the project, and this module's
import, work on machines without libusb-1.0.
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from beltgrip.capture.frames import (
    FramePairer,
    Intrinsics,
    camera_info,
    color_image,
    depth_image,
)
from beltgrip.capture.settings import CaptureSettings, Mode, resolve_mode
from beltgrip.capture.timing import (
    ClockMapper,
    SeqTracker,
    exposure_middle_correction_ns,
    ms_to_ns,
)
from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import CameraInfo, Header, Image


class CaptureError(RuntimeError):
    """The camera or recording cannot be used; the message says what and what to do."""


class NoCameraError(CaptureError):
    pass


class UnsupportedModeError(CaptureError):
    pass


class CameraDisconnected(CaptureError):
    pass


def sdk() -> Any:
    """pyrealsense2, imported on first use, with a clear error when it cannot load."""
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise CaptureError(
            f"cannot import pyrealsense2 ({exc}): install the PyPI package `pyrealsense2` and "
            "the system library libusb-1.0 (Debian/Ubuntu: apt-get install libusb-1.0-0)"
        ) from None
    return rs


@dataclass
class CapturedFrame:
    """One exposure, ready to publish: colour, aligned depth (or None), intrinsics."""

    color: Image
    depth: Image | None
    info: CameraInfo
    frame_number: int
    device_ts_ms: float
    domain: str
    arrival_ns: int


@dataclass
class StreamState:
    """What survives a reconnect: seq keeps increasing, the clock estimate restarts."""

    seq: SeqTracker = field(default_factory=SeqTracker)
    clock: ClockMapper = field(default_factory=ClockMapper)

    def restart(self) -> None:
        self.seq.restart()
        self.clock.reset()


def _domain_name(domain: Any) -> str:
    return str(domain).rsplit(".", 1)[-1]


def _intrinsics(profile: Any) -> Intrinsics:
    i = profile.as_video_stream_profile().get_intrinsics()
    return Intrinsics(
        width=i.width, height=i.height, fx=i.fx, fy=i.fy, cx=i.ppx, cy=i.ppy,
        model=_domain_name(i.model), coeffs=tuple(float(c) for c in i.coeffs),
    )  # fmt: skip


def list_devices() -> list[dict[str, str]]:
    """The connected RealSense cameras (name, serial, firmware, USB type)."""
    rs = sdk()
    out = []
    for d in rs.context().query_devices():
        row = {}
        for key, info in (
            ("name", rs.camera_info.name),
            ("serial", rs.camera_info.serial_number),
            ("firmware", rs.camera_info.firmware_version),
            ("usb", rs.camera_info.usb_type_descriptor),
        ):
            row[key] = d.get_info(info) if d.supports(info) else ""
        out.append(row)
    return out


def stream_modes(device: Any) -> list[str]:
    """Every (stream, format, size, fps) the device offers, for error messages and --list."""
    modes = set()
    for s in device.query_sensors():
        for p in s.get_stream_profiles():
            if p.is_video_stream_profile():
                v = p.as_video_stream_profile()
                modes.add(
                    f"{_domain_name(p.stream_type())} {_domain_name(p.format())} "
                    f"{v.width()}x{v.height()}@{p.fps()}"
                )
    return sorted(modes)


def find_live_device(serial: str = "") -> Any:
    """The connected camera with `serial` (or the first one), or NoCameraError."""
    rs = sdk()
    devices = list(rs.context().query_devices())
    if not devices:
        raise NoCameraError(
            "no RealSense camera connected: check the USB 3 cable and port, that the udev "
            "rules are installed (non-root access), and that no other program holds it"
        )
    if not serial:
        return devices[0]
    for d in devices:
        if d.get_info(rs.camera_info.serial_number) == serial:
            return d
    found = ", ".join(d.get_info(rs.camera_info.serial_number) for d in devices)
    raise NoCameraError(f"no RealSense camera with serial {serial!r} connected (found: {found})")


def open_recording(path: str | Path, real_time: bool) -> Any:
    """A playback device for a .bag (ROS1, Intel's tools) or .db3 (SDK >= 2.57) recording."""
    rs = sdk()
    p = Path(path)
    if not p.is_file():
        raise CaptureError(f"recording {p}: no such file")
    try:
        dev = rs.context().load_device(str(p))
    except RuntimeError as exc:
        raise CaptureError(f"recording {p}: the SDK cannot read it ({exc})") from None
    pb = dev.as_playback()
    pb.set_real_time(real_time)
    return dev


class _Composer:
    """Builds a frameset from a colour and a depth frame (rs.align needs one)."""

    def __init__(self, rs: Any) -> None:
        self._pair: list[Any] = []
        self._out = rs.frame_queue(1, keep_frames=True)
        self._blk = rs.processing_block(self._make)
        self._blk.start(self._out)

    def _make(self, _frame: Any, src: Any) -> None:
        src.frame_ready(src.allocate_composite_frame(self._pair))

    def compose(self, color: Any, depth: Any) -> Any:
        self._pair = [color, depth]
        try:
            self._blk.invoke(color)
            ok, fs = self._out.try_wait_for_frame(1000)
        finally:
            self._pair = []
        if not ok:
            raise CaptureError("the SDK did not combine a colour and a depth frame")
        return fs.as_frameset()


class RealSenseCapture:
    """Streams one device and turns its frames into CapturedFrame (see the module docstring).

    `device`: a live `rs.device`, a playback device (`open_recording`) or a software device.
    `count(name, n)` receives the counters (frames, gaps, drops; the node forwards them to
    NodeStatus); `log(text)` the notes; `T_calibrated` the camera pose every CameraInfo
    carries (row-major camera -> hand; None: the hand file's nominal pose). Use: `start()`,
    then `read()` until `finished` (recordings) or forever (cameras), then `stop()`.
    """

    def __init__(
        self,
        device: Any,
        settings: CaptureSettings,
        hand: HandConfig,
        *,
        state: StreamState | None = None,
        count: Callable[[str, int], None] | None = None,
        log: Callable[[str], None] | None = None,
        now_ns: Callable[[], int] = time.time_ns,
        live: bool | None = None,
        T_calibrated: list[float] | None = None,
    ) -> None:
        self.rs = sdk()
        # the camera -> hand transform of `beltgrip calibrate camera` (None: the nominal)
        self.T_calibrated = T_calibrated
        self.device = device
        self.settings = settings
        self.hand = hand
        self.mode: Mode = resolve_mode(settings, hand)
        self.state = state or StreamState(clock=ClockMapper(settings.clock_window_s))
        self.counters: collections.Counter[str] = collections.Counter()
        self._count_cb = count
        self._log = log or (lambda _t: None)
        self._now_ns = now_ns
        self.playback = device.as_playback() if device.is_playback() else None
        # live: enumerable by serial (disconnect checks); software devices are not
        self.live = (self.playback is None) if live is None else live
        self.serial = (
            device.get_info(self.rs.camera_info.serial_number)
            if device.supports(self.rs.camera_info.serial_number)
            else ""
        )
        self._blocking = self.playback is not None and not settings.real_time
        self._q: queue.Queue[tuple[int, Any]] = queue.Queue(maxsize=settings.queue_frames)
        self._ready: collections.deque[tuple[tuple[int, Any], tuple[int, Any] | None]] = (
            collections.deque()
        )
        self._pairer: FramePairer[tuple[int, Any]] = FramePairer(
            tolerance_ms=500.0 / self.mode.fps, want_depth=settings.depth
        )
        self._sensors: list[Any] = []
        self._stop = threading.Event()
        self._started = False
        self._playback_started = False
        self._align = self.rs.align(self.rs.stream.color) if settings.depth else None
        self._composer = _Composer(self.rs) if settings.depth else None
        self._intr: Intrinsics | None = None
        self._depth_scale = 0.0
        self._rebase_ns: int | None = None
        self._last_stamp: int | None = None
        self._last_frame_ns = 0
        self.finished = False

    # -- bookkeeping -------------------------------------------------------------------------
    def count(self, name: str, n: int = 1) -> None:
        if n:
            self.counters[name] += n
            if self._count_cb is not None:
                self._count_cb(name, n)

    # -- set-up ------------------------------------------------------------------------------
    def _select_profiles(self) -> dict[Any, list[Any]]:
        rs, m = self.rs, self.mode
        wanted = [(rs.stream.color, rs.format.bgr8)]
        if self.settings.depth:
            wanted.append((rs.stream.depth, rs.format.z16))
        chosen: dict[Any, list[Any]] = {}
        for stream, fmt in wanted:
            hit = None
            for s in self.device.query_sensors():
                for p in s.get_stream_profiles():
                    if p.stream_type() != stream or p.format() != fmt or p.fps() != m.fps:
                        continue
                    v = p.as_video_stream_profile()
                    if (v.width(), v.height()) == (m.width, m.height):
                        hit = (s, p)
                        break
                if hit:
                    break
            if hit is None:
                offered = [
                    x for x in stream_modes(self.device) if x.startswith(_domain_name(stream))
                ]
                raise UnsupportedModeError(
                    f"{_domain_name(stream)} {_domain_name(fmt)} {m.width}x{m.height}@{m.fps} "
                    f"is not offered by this device; it offers: {', '.join(offered) or 'none'}"
                )
            s, p = hit
            for known in chosen:
                if known.name == s.name:
                    s = known
            chosen.setdefault(s, []).append(p)
            if stream == rs.stream.color:
                self._intr = _intrinsics(p)
            if stream == rs.stream.depth and s.is_depth_sensor():
                self._depth_scale = float(s.as_depth_sensor().get_depth_scale())
        return chosen

    def _set(self, sensor: Any, option: Any, value: float, what: str) -> None:
        """Set one option after checking the device's range (snapped to its step)."""
        if not sensor.supports(option):
            raise CaptureError(f"{what}: the camera's {sensor.name!r} has no such option")
        r = sensor.get_option_range(option)
        if not r.min <= value <= r.max:
            raise CaptureError(
                f"{what}={value:g} is outside the camera's range [{r.min:g}, {r.max:g}]"
            )
        if r.step > 0:
            value = r.min + round((value - r.min) / r.step) * r.step
        sensor.set_option(option, value)

    def _apply_options(self, sensor: Any) -> None:
        rs, st = self.rs, self.settings
        if self.playback is not None:
            return  # a recording's options are what was recorded, read-only
        o = rs.option
        if sensor.supports(o.global_time_enabled):
            sensor.set_option(o.global_time_enabled, 1.0 if st.global_time else 0.0)
        self._auto_or_manual(
            sensor, o.enable_auto_exposure, st.auto_exposure, "auto_exposure",
            o.exposure, st.exposure_us, "exposure_us",
        )  # fmt: skip
        if st.gain is not None:
            self._set(sensor, o.gain, st.gain, "gain")
        self._auto_or_manual(
            sensor, o.enable_auto_white_balance, st.auto_white_balance, "auto_white_balance",
            o.white_balance, st.white_balance_k, "white_balance_k",
        )  # fmt: skip

    def _auto_or_manual(
        self,
        sensor: Any,
        auto_option: Any,
        auto: bool,
        auto_name: str,
        manual_option: Any,
        value: float,
        manual_name: str,
    ) -> None:
        """One setting the camera makes itself (`auto`) or takes as `value`: switch the
        sensor's automatic mode on or off, and in manual mode set the value in range. Auto
        asked of a sensor without it is an error naming the setting."""
        if sensor.supports(auto_option):
            sensor.set_option(auto_option, 1.0 if auto else 0.0)
        elif auto:
            raise CaptureError(f"{auto_name}: the camera's {sensor.name!r} has no {auto_name}")
        if not auto:
            self._set(sensor, manual_option, value, manual_name)

    def start(self) -> None:
        """Open the sensors in the requested mode, set exposure and white balance, stream."""
        chosen = self._select_profiles()
        color_sensor = next(s for s, ps in chosen.items() if any(
            p.stream_type() == self.rs.stream.color for p in ps))  # fmt: skip
        self._apply_options(color_sensor)
        if self.playback is not None:
            self.playback.set_status_changed_callback(self._on_status)
        for s, profiles in chosen.items():
            s.open(profiles)
            self._sensors.append(s)
        for s in self._sensors:
            s.start(self._on_frame)
        self._started = True
        self._last_frame_ns = time.monotonic_ns()
        source = (
            f"recording {self.playback.file_name()}" if self.playback else self.serial or "device"
        )
        self._log(
            f"streaming {self.mode.width}x{self.mode.height}@{self.mode.fps} "
            f"colour{' + depth' if self.settings.depth else ''} from {source}"
        )

    def _on_status(self, status: Any) -> None:
        if status == self.rs.playback_status.playing:
            self._playback_started = True

    # -- the SDK's thread ----------------------------------------------------------------------
    def _on_frame(self, frame: Any) -> None:
        item = (self._now_ns(), frame)
        if self._blocking:
            # non-real-time playback: hold the SDK's reader until the node takes the frame,
            # so nothing is dropped and playback runs at the consumer's pace
            while not self._stop.is_set():
                try:
                    self._q.put(item, timeout=0.1)
                    return
                except queue.Full:
                    continue
            return
        try:
            self._q.put_nowait(item)
        except queue.Full:
            # a slow consumer must not stall the camera: drop the oldest, keep the newest
            try:
                self._q.get_nowait()
            except queue.Empty:
                pass
            self._q.put_nowait(item)
            self.count("dropped_queue_full")

    # -- the node's thread ---------------------------------------------------------------------
    def _playback_done(self) -> bool:
        pb = self.playback
        return (
            pb is not None
            and self._playback_started
            and pb.current_status() == self.rs.playback_status.stopped
            and self._q.empty()
        )

    def read(self, timeout_s: float = 0.1) -> CapturedFrame | None:
        """The next frame, or None when none came within `timeout_s` (or the stream ended:
        then `finished` is True). Raises CameraDisconnected when a live camera vanished."""
        deadline = time.monotonic() + timeout_s
        while not self._ready:
            if self.finished:
                return None
            left = deadline - time.monotonic()
            try:
                arrival, f = self._q.get(timeout=max(0.0, min(left, 0.05)))
            except queue.Empty:
                if self._playback_done():
                    self._ready.extend(self._pairer.flush())
                    self.count("depth_unmatched", self._pairer.unmatched_depth)
                    self._pairer.unmatched_depth = 0
                    if not self._ready:
                        self.finished = True
                        return None
                    continue
                self._check_alive()
                if left <= 0:
                    return None
                continue
            self._last_frame_ns = time.monotonic_ns()
            st = f.get_profile().stream_type()
            t_ms = f.get_timestamp()
            if st == self.rs.stream.color:
                pairs = self._pairer.add_color(t_ms, (arrival, f))
            elif st == self.rs.stream.depth:
                pairs = self._pairer.add_depth(t_ms, (arrival, f))
            else:
                continue
            self._ready.extend(pairs)
            self.count("depth_unmatched", self._pairer.unmatched_depth)
            self._pairer.unmatched_depth = 0
        color, depth = self._ready.popleft()
        return self._build(color, depth)

    def _check_alive(self) -> None:
        if not self.live:
            return
        silent_s = (time.monotonic_ns() - self._last_frame_ns) / 1e9
        if silent_s < self.settings.frame_timeout_s:
            return
        present = False
        try:
            for d in self.rs.context().query_devices():
                if not self.serial or d.get_info(self.rs.camera_info.serial_number) == self.serial:
                    present = True
        except RuntimeError:
            present = False
        if not present:
            raise CameraDisconnected(
                f"camera {self.serial or ''} disconnected (no frame for {silent_s:.1f} s and it "
                "is no longer on the USB bus)"
            )
        self.count("frame_timeouts")
        self._last_frame_ns = time.monotonic_ns()
        self._log(f"no frame for {silent_s:.1f} s, camera still connected: waiting")

    def _stamp(self, f: Any, arrival_ns: int) -> int:
        rs = self.rs
        t_ms = f.get_timestamp()
        domain = f.get_frame_timestamp_domain()
        md = rs.frame_metadata_value
        fts = (
            f.get_frame_metadata(md.frame_timestamp)
            if f.supports_frame_metadata(md.frame_timestamp)
            else None
        )
        sts = (
            f.get_frame_metadata(md.sensor_timestamp)
            if f.supports_frame_metadata(md.sensor_timestamp)
            else None
        )
        corr = exposure_middle_correction_ns(fts, sts)
        if self.playback is not None and (
            self.settings.bag_stamps == "replay" or domain == rs.timestamp_domain.hardware_clock
        ):
            # a recording's device clock has no epoch: the first frame is stamped at the
            # start of playback, later ones keep their recorded spacing
            dev = ms_to_ns(t_ms)
            if self._rebase_ns is None:
                self._rebase_ns = arrival_ns - dev
            stamp = dev + self._rebase_ns
        elif domain == rs.timestamp_domain.hardware_clock:
            m = self.state.clock.map(t_ms, arrival_ns)
            if m.reset and self._last_stamp is not None:  # not the first frame
                self.count("clock_resets")
            if m.clamped:
                self.count("stamps_clamped")
            stamp = m.stamp_ns
        else:  # global_time / system_time: already CLOCK_REALTIME ms
            stamp = ms_to_ns(t_ms)
        stamp -= corr
        if self._last_stamp is not None and stamp <= self._last_stamp:
            stamp = self._last_stamp + 1
            self.count("stamps_clamped")
        self._last_stamp = stamp
        return stamp

    def _build(self, color: tuple[int, Any], depth: tuple[int, Any] | None) -> CapturedFrame | None:
        import numpy as np

        arrival, cf = color
        fn = int(cf.get_frame_number())
        step = self.state.seq.step(fn)
        if step.duplicate:
            self.count("duplicate_frames")
            return self.read(0.0) if self._ready else None
        if step.missing:
            self.count("frame_gaps")
            self.count("frames_missing", step.missing)
        if step.restarted:
            self.count("seq_restarts")
        header = Header(
            seq=step.seq, stamp_ns=self._stamp(cf, arrival), frame_id=self.settings.frame_id
        )
        depth_msg = None
        depth_scale = self._depth_scale
        vcf = cf.as_video_frame()
        if depth is not None and self._align is not None and self._composer is not None:
            fs = self._align.process(self._composer.compose(cf, depth[1]))
            df = fs.get_depth_frame()
            vcf = fs.get_color_frame() or vcf
            depth_scale = float(df.get_units()) or depth_scale
            depth_msg = depth_image(header, np.asanyarray(df.get_data()))
        elif self.settings.depth:
            self.count("color_without_depth")
        color_msg = color_image(header, np.asanyarray(vcf.get_data()))
        assert self._intr is not None
        info = camera_info(header, self._intr, depth_scale, self.hand, self.T_calibrated)
        self.count("frames")
        return CapturedFrame(
            color=color_msg, depth=depth_msg, info=info, frame_number=fn,
            device_ts_ms=float(cf.get_timestamp()),
            domain=_domain_name(cf.get_frame_timestamp_domain()), arrival_ns=arrival,
        )  # fmt: skip

    def stop(self) -> None:
        """Stop streaming and close the sensors (safe to call twice, or after a disconnect)."""
        self._stop.set()
        for s in self._sensors:
            try:
                s.stop()
            except RuntimeError:
                pass
        for s in self._sensors:
            try:
                s.close()
            except RuntimeError:
                pass
        self._sensors.clear()
        self._started = False

    def __enter__(self) -> RealSenseCapture:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()


def open_capture(
    settings: CaptureSettings,
    hand: HandConfig,
    *,
    base_dir: Path | None = None,
    state: StreamState | None = None,
    count: Callable[[str, int], None] | None = None,
    log: Callable[[str], None] | None = None,
    T_calibrated: list[float] | None = None,
) -> RealSenseCapture:
    """A started capture of the camera (or of `settings.bag`, relative to `base_dir`),
    its CameraInfo at `T_calibrated` (None: the nominal camera pose)."""
    if settings.bag:
        p = Path(settings.bag)
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        device = open_recording(p, settings.real_time)
    else:
        device = find_live_device(settings.serial)
    cap = RealSenseCapture(
        device, settings, hand, state=state, count=count, log=log, T_calibrated=T_calibrated
    )
    try:
        cap.start()
    except RuntimeError as exc:
        cap.stop()
        if isinstance(exc, CaptureError):
            raise
        raise CaptureError(f"cannot start the camera: {exc}") from None
    return cap
