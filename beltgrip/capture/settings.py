"""The capture node's parameters (`[nodes.<name>.params]` of a pipeline file).

Defaults for size and rate come from hand.toml's [camera] (0 means "take the hand's").
Exposure and white balance are manual by default: perception segments the object by
colour (paper V-B), and auto exposure / auto white balance change an object's colour
while it turns, so the thresholds would chase the camera's control loops.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import msgspec

from beltgrip.hand import HandConfig


class CaptureSettings(msgspec.Struct, forbid_unknown_fields=True):
    """What to capture and how; every field has a default (see the module docstring)."""

    width: int = 0  # 0: hand.toml [camera].width
    height: int = 0  # 0: hand.toml [camera].height
    fps: int = 0  # 0: hand.toml [camera].fps; the D405 does 5/15/30/60/90 at 848x480
    depth: bool = True  # also publish z16 depth aligned to colour on camera.depth
    serial: str = ""  # pick this camera; "" takes the only (or first) one connected
    # Manual exposure. 5 ms: below the 11.1 ms frame period at 90 fps, so exposure never
    # limits the frame rate, and short enough that the fastest belt surface (64 mm/s,
    # hand.toml) smears the contour by 0.32 mm (about 2 px at 70 mm) per frame.
    auto_exposure: bool = False
    exposure_us: float = 5000.0
    gain: float | None = None  # None: leave the device's gain as it is
    # Manual white balance in kelvin: set it to the lighting (4600 K: neutral-white LEDs).
    auto_white_balance: bool = False
    white_balance_k: float = 4600.0
    # Ask the SDK for "global time" stamps (hardware clock mapped to host time by the SDK).
    global_time: bool = True
    # Playback of a RealSense recording (.bag from Intel's tools, .db3 from SDK >= 2.57);
    # relative paths are relative to the pipeline file's folder.
    bag: str = ""
    real_time: bool = True  # False: as fast as the consumers take frames, none dropped
    # "recorded": stamps as recorded (epoch time for global/system-time recordings);
    # "replay": shifted so that the first frame is stamped at the start of playback.
    bag_stamps: Literal["recorded", "replay"] = "recorded"
    frame_id: str = "camera"
    queue_frames: int = 4  # frames buffered between the SDK's thread and the node
    frame_timeout_s: float = 1.0  # no frame for this long: check the camera is still there
    retry_s: float = 1.0  # after a disconnect, try to reopen the camera this often
    clock_window_s: float = 5.0  # window of the device-to-host offset estimate (timing.py)
    start_delay_s: float = 0.0  # wait before streaming (lets subscribers' declarations land)

    def __post_init__(self) -> None:
        for name in ("width", "height", "fps"):
            if getattr(self, name) < 0:
                raise ValueError(
                    f"{name} must be >= 0 (0: from hand.toml), got {getattr(self, name)}"
                )
        if self.exposure_us <= 0:
            raise ValueError(f"exposure_us must be > 0, got {self.exposure_us}")
        if self.white_balance_k <= 0:
            raise ValueError(f"white_balance_k must be > 0, got {self.white_balance_k}")
        if self.queue_frames < 1:
            raise ValueError(f"queue_frames must be >= 1, got {self.queue_frames}")
        if self.start_delay_s < 0:
            raise ValueError(f"start_delay_s must be >= 0, got {self.start_delay_s}")
        for name in ("frame_timeout_s", "retry_s", "clock_window_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class Mode:
    """The stream mode actually requested from the device."""

    width: int
    height: int
    fps: int


def resolve_mode(settings: CaptureSettings, hand: HandConfig) -> Mode:
    """Fill zeros from hand.toml's [camera] (the one place the camera's mode is written)."""
    cam = hand.camera
    return Mode(
        width=settings.width or cam.width,
        height=settings.height or cam.height,
        fps=settings.fps or cam.fps,
    )
