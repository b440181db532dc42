"""Frames for a calibration, taken from a running pipeline's bus.

`beltgrip calibrate camera` and `beltgrip calibrate colour` both need N colour frames with
the CameraInfo each was taken with, from whatever publishes the camera (the capture node
on the robot, the simulator, a replayed recording). One collector for both: the newest
frame only (a calibration wants views, not every frame, and must not queue 90 frames a
second while it works), paired with its own CameraInfo by seq, each offered to an
`accept` function that says why a frame cannot be used (the target not in it, the object
not found), and a deadline so a silent bus is an error naming the topic, never a hang.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from beltgrip.bus.runtime import BusConfig, zenoh_config
from beltgrip.schemas import topics
from beltgrip.schemas.messages import CameraInfo, Image

# accept(bgr, info) -> None when the frame is used, else why not (counted, the commonest
# reasons reported if too few frames are used)
Accept = Callable[[np.ndarray, CameraInfo], str | None]


class FramesError(RuntimeError):
    """Too few usable frames before the deadline; the message says what arrived and why."""


@dataclass
class _Latest:
    """The newest colour frame and the recent camera infos, from the bus's threads."""

    infos: dict[int, CameraInfo] = field(default_factory=dict)
    latest_info: CameraInfo | None = None
    color: Image | None = None
    frames_seen: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)
    arrived: threading.Event = field(default_factory=threading.Event)

    def on_info(self, info: CameraInfo) -> None:
        with self.lock:
            self.latest_info = info
            self.infos[info.header.seq] = info
            while len(self.infos) > 64:
                self.infos.pop(next(iter(self.infos)))

    def on_color(self, img: Image) -> None:
        with self.lock:
            self.color = img
            self.frames_seen += 1
        self.arrived.set()

    def take(self) -> tuple[Image, CameraInfo | None] | None:
        with self.lock:
            img, self.color = self.color, None
            self.arrived.clear()
            if img is None:
                return None
            return img, self.infos.get(img.header.seq, self.latest_info)


def _intrinsics(info: CameraInfo) -> tuple[object, ...]:
    return (info.width, info.height, info.fx, info.fy, info.cx, info.cy, tuple(info.distortion))


def collect_frames(
    bus: BusConfig, namespace: str, n: int, timeout_s: float, accept: Accept
) -> tuple[list[np.ndarray], CameraInfo]:
    """`n` accepted BGR frames and the CameraInfo they share; FramesError otherwise."""
    import zenoh

    from beltgrip.perception.pipeline import InputError, image_array
    from beltgrip.schemas.codec import MessageError, decode

    latest = _Latest()

    def handler(kind: type, sink: Callable) -> Callable[[zenoh.Sample], None]:
        def on(sample: zenoh.Sample) -> None:
            try:
                sink(decode(kind, sample.payload.to_bytes()))
            except MessageError:
                pass  # not ours to judge: the frame is simply not there

        return on

    try:
        session = zenoh.open(zenoh_config(bus))
    except Exception as exc:
        raise FramesError(f"cannot open the bus: {exc}") from None
    frames: list[np.ndarray] = []
    info: CameraInfo | None = None
    misses: Counter[str] = Counter()
    try:
        subs = [
            session.declare_subscriber(
                topics.key("camera.info", namespace), handler(CameraInfo, latest.on_info)
            ),
            session.declare_subscriber(
                topics.key("camera.color", namespace), handler(Image, latest.on_color)
            ),
        ]
        deadline = time.monotonic() + timeout_s
        while len(frames) < n and time.monotonic() < deadline:
            latest.arrived.wait(min(0.1, max(0.0, deadline - time.monotonic())))
            got = latest.take()
            if got is None:
                continue
            img, frame_info = got
            if frame_info is None:
                misses["a frame before any camera.info"] += 1
                continue
            if (img.width, img.height) != (frame_info.width, frame_info.height):
                misses["a frame of another size than camera.info's"] += 1
                continue
            try:
                bgr = np.array(image_array(img, "bgr8"))
            except InputError as exc:
                misses[str(exc)] += 1
                continue
            why = accept(bgr, frame_info)
            if why:
                misses[why] += 1
                continue
            if info is not None and _intrinsics(frame_info) != _intrinsics(info):
                raise FramesError("the camera's intrinsics changed while collecting frames")
            frames.append(bgr)
            info = frame_info
        for s in subs:
            s.undeclare()
    finally:
        session.close()
    if len(frames) < n:
        where = f"{topics.key('camera.color', namespace)} (namespace {namespace!r})"
        if latest.frames_seen == 0:
            raise FramesError(
                f"no camera frame on {where} within {timeout_s:g} s: is the capture node "
                "(or the simulator) running on this bus?"
            )
        why = "; ".join(f"{k} x {text}" for text, k in misses.most_common(2))
        raise FramesError(
            f"{len(frames)} of {latest.frames_seen} frames could be used within "
            f"{timeout_s:g} s (need {n}): {why or 'no frame could be used'}"
        )
    assert info is not None
    return frames, info
