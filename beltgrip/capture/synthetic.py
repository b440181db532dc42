"""A software D405: the real SDK's `rs.software_device` fed synthetic frames.

Used by the tests, the benchmark and `python -m beltgrip.capture --write-synthetic`: the
frames go through the SDK's sensor, callback, alignment and recorder machinery exactly as
a camera's do; only the pixels are made here. Like the D405, colour and depth come from
one sensor ("Stereo Module") with the same intrinsics and identity extrinsics (the D405's
colour is the left imager's), and the sensor has the exposure / white balance options the
capture node sets, with the D405's ranges.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from beltgrip.capture.frames import Intrinsics
from beltgrip.capture.realsense import sdk


def _range(rs: Any, lo: float, hi: float, step: float, default: float) -> Any:
    # set by attribute: the positional constructor of rs.option_range in SDK 2.59 stores
    # its third and fourth arguments as default and step, not step and default
    r = rs.option_range()
    r.min, r.max, r.step, r.default = lo, hi, step, default
    return r


class SyntheticD405:
    """A software device with a D405-like sensor; `push()` injects one exposure."""

    def __init__(
        self,
        intr: Intrinsics,
        fps: int,
        *,
        depth_units_m: float = 1e-4,
        serial: str = "SYNTH0001",
        extra_fps: tuple[int, ...] = (),
    ) -> None:
        rs = sdk()
        self.rs = rs
        self.intr = intr
        self.fps = fps
        self.depth_units_m = depth_units_m
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.name, "Synthetic D405")
        self.device.register_info(rs.camera_info.serial_number, serial)
        self.sensor = self.device.add_sensor("Stereo Module")
        ri = rs.intrinsics()
        ri.width, ri.height = intr.width, intr.height
        ri.fx, ri.fy, ri.ppx, ri.ppy = intr.fx, intr.fy, intr.cx, intr.cy
        ri.model = rs.distortion.brown_conrady
        ri.coeffs = list(intr.coeffs)
        self.profiles: dict[tuple[str, int], Any] = {}
        uid = 1
        for rate in (fps, *extra_fps):
            for kind, stream, fmt, bpp in (
                ("depth", rs.stream.depth, rs.format.z16, 2),
                ("color", rs.stream.color, rs.format.bgr8, 3),
            ):
                vs = rs.video_stream()
                vs.type, vs.index, vs.uid = stream, 0, uid
                vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = (
                    intr.width,
                    intr.height,
                    rate,
                    bpp,
                    fmt,
                )
                vs.intrinsics = ri
                self.profiles[(kind, rate)] = self.sensor.add_video_stream(vs, uid == 1)
                uid += 1
        ident = rs.extrinsics()
        ident.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        ident.translation = [0.0, 0.0, 0.0]
        for rate in (fps, *extra_fps):
            self.profiles[("depth", rate)].register_extrinsics_to(
                self.profiles[("color", rate)], ident
            )
        s, o = self.sensor, rs.option
        s.add_read_only_option(o.depth_units, depth_units_m)
        # D4xx-like ranges, NOT checked against a D405 (no camera here): exposure 1..200000
        # us, gain 16..248, white balance 2800..6500 K in steps of 10. The capture code reads
        # the real device's ranges, so only these tests depend on them.
        s.add_option(o.enable_auto_exposure, _range(rs, 0, 1, 1, 1), True)
        s.add_option(o.exposure, _range(rs, 1, 200000, 1, 33000), True)
        s.add_option(o.gain, _range(rs, 16, 248, 1, 16), True)
        s.add_option(o.enable_auto_white_balance, _range(rs, 0, 1, 1, 1), True)
        s.add_option(o.white_balance, _range(rs, 2800, 6500, 10, 4600), True)

    def push(
        self,
        frame_number: int,
        timestamp_ms: float,
        bgr: np.ndarray,
        depth: np.ndarray | None,
        *,
        domain: str = "hardware_clock",
        depth_first: bool = True,
    ) -> None:
        """Inject one exposure: colour (H, W, 3) uint8 and depth (H, W) uint16 raw units."""
        rs = self.rs
        dom = getattr(rs.timestamp_domain, domain)
        frames = [("color", bgr, 3)]
        if depth is not None:
            frames.insert(0 if depth_first else 1, ("depth", depth, 2))
        for kind, arr, bpp in frames:
            f = rs.software_video_frame()
            f.pixels = np.ascontiguousarray(arr)
            f.stride = self.intr.width * bpp
            f.bpp = bpp
            f.timestamp = timestamp_ms
            f.domain = dom
            f.frame_number = frame_number
            f.profile = self.profiles[(kind, self.fps)].as_video_stream_profile()
            if kind == "depth":
                f.depth_units = self.depth_units_m
            self.sensor.on_video_frame(f)


def pattern(frame_number: int, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour and depth that differ per frame and per pixel (so a mix-up is visible)."""
    yy, xx = np.mgrid[0:height, 0:width]
    bgr = np.empty((height, width, 3), np.uint8)
    bgr[..., 0] = (xx + frame_number) % 256
    bgr[..., 1] = (yy + 2 * frame_number) % 256
    bgr[..., 2] = frame_number % 256
    # 16x16 blocks of one depth each: rs.align moves single pixels by rounding (it is not
    # an exact identity even for identical intrinsics), a block's interior survives it
    depth = (700 + (xx // 16 + yy // 16 + frame_number) % 300).astype(np.uint16)  # 70-100 mm
    return bgr, depth
