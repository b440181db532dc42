"""The camera: found, its serial and firmware, on USB 3, offering the modes the pipeline asks.

`check_device` takes an SDK device, so it runs against a connected D405 and against the
SDK's software device (tests/test_doctor.py)."""

from __future__ import annotations

from typing import Any

from beltgrip.capture.realsense import NoCameraError, find_live_device, sdk, stream_modes
from beltgrip.capture.settings import CaptureSettings
from beltgrip.doctor.check import Check
from beltgrip.hand import HandConfig


def wanted_modes(settings: CaptureSettings, hand: HandConfig) -> list[str]:
    """The stream modes (as realsense.stream_modes spells them) capture will ask for."""
    w = settings.width or hand.camera.width
    h = settings.height or hand.camera.height
    fps = settings.fps or hand.camera.fps
    modes = [f"color bgr8 {w}x{h}@{fps}"]
    if settings.depth:
        modes.append(f"depth z16 {w}x{h}@{fps}")
    return modes


def check_device(device: Any, settings: CaptureSettings, hand: HandConfig) -> list[Check]:
    rs = sdk()

    def info(key: Any) -> str:
        return device.get_info(key) if device.supports(key) else ""

    name, serial = info(rs.camera_info.name), info(rs.camera_info.serial_number)
    firmware, usb = info(rs.camera_info.firmware_version), info(rs.camera_info.usb_type_descriptor)
    out = [
        Check("camera", True, f"{name or 'a RealSense camera'}, serial {serial or 'unknown'}"),
        Check(
            "camera: firmware",
            bool(firmware),
            firmware or "not reported",
            "update it with Intel's rs-fw-update",
        ),
    ]
    usb3 = usb.startswith("3")
    out.append(
        Check(
            "camera: USB",
            usb3,
            f"USB {usb}" if usb else "USB type not reported",
            "use a USB 3 port and cable: 848x480 at 90 fps does not fit USB 2",
        )
    )
    offered = set(stream_modes(device))
    missing = [m for m in wanted_modes(settings, hand) if m not in offered]
    out.append(
        Check(
            "camera: modes",
            not missing,
            f"missing {', '.join(missing)}" if missing else ", ".join(wanted_modes(settings, hand)),
            "lower fps or size in the capture node's params (realsense modes: beltgrip"
            " capture --list)",
        )
    )
    return out


def check_camera(settings: CaptureSettings, hand: HandConfig) -> tuple[list[Check], str]:
    """The checks of the connected camera, and its serial ("" when none)."""
    try:
        device = find_live_device(settings.serial)
    except NoCameraError as exc:
        return [
            Check("camera", False, str(exc), "rs-enumerate-devices lists what the SDK sees")
        ], ""
    except RuntimeError as exc:  # no SDK, no libusb
        return [Check("camera", False, str(exc), "install the extras: ./setup.sh env")], ""
    rs = sdk()
    key = rs.camera_info.serial_number
    serial = device.get_info(key) if device.supports(key) else ""
    return check_device(device, settings, hand), serial
