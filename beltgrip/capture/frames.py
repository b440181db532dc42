"""Bus messages from captured pixels: pure logic, no SDK.

`Intrinsics` is the SDK-free copy of a stream's pinhole model. `camera_info()` builds the
CameraInfo from it (through `camera_model.hand_camera_info`, which adds the camera's pose
in the hand frame), `images()` the colour and depth Image messages, and `FramePairer`
matches colour and depth frames of one exposure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

from beltgrip.camera_model import hand_camera_info
from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import CameraInfo, Header, Image


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    model: str = "none"  # the SDK's distortion model name (e.g. "brown_conrady")
    coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)


def camera_info(
    header: Header,
    intr: Intrinsics,
    depth_scale_m: float,
    hand: HandConfig,
    T_calibrated: list[float] | None = None,
) -> CameraInfo:
    """CameraInfo of the colour stream (depth is aligned to it, so it shares these), at the
    calibrated camera pose when one is given (else the hand file's nominal one)."""
    if not depth_scale_m >= 0:
        raise ValueError(f"depth scale must be >= 0 m per unit, got {depth_scale_m}")
    return hand_camera_info(
        hand,
        header,
        width=intr.width,
        height=intr.height,
        fx=intr.fx,
        fy=intr.fy,
        cx=intr.cx,
        cy=intr.cy,
        distortion=[float(c) for c in intr.coeffs],
        depth_scale_m=float(depth_scale_m),
        T_calibrated=T_calibrated,
    )


def color_image(header: Header, bgr: np.ndarray) -> Image:
    """A bgr8 Image from an (H, W, 3) uint8 array (any strides; copied once)."""
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ValueError(f"colour must be (H, W, 3) uint8, got {bgr.shape} {bgr.dtype}")
    h, w, _ = bgr.shape
    return Image(
        header=header, width=w, height=h, encoding="bgr8", step=w * 3,
        data=np.ascontiguousarray(bgr).tobytes(),
    )  # fmt: skip


def depth_image(header: Header, z16: np.ndarray) -> Image:
    """A z16 Image (little-endian uint16 raw units, see CameraInfo.depth_scale_m)."""
    if z16.ndim != 2 or z16.dtype.kind != "u" or z16.dtype.itemsize != 2:
        raise ValueError(f"depth must be (H, W) uint16, got {z16.shape} {z16.dtype}")
    h, w = z16.shape
    return Image(
        header=header, width=w, height=h, encoding="z16", step=w * 2,
        data=np.ascontiguousarray(z16, dtype="<u2").tobytes(),
    )  # fmt: skip


T = TypeVar("T")


@dataclass
class _Pending(Generic[T]):
    t_ms: float
    item: T


@dataclass
class FramePairer(Generic[T]):
    """Pair colour and depth frames of the same exposure by device timestamp.

    The D405 makes colour and depth from one stereo module and one exposure, so a pair has
    equal (or near-equal) device stamps; they arrive in either order. A pair matches when
    the stamps differ by at most `tolerance_ms` (half a frame period: anything closer to
    this frame than to the next). Colour is the primary stream (perception needs it):

    - `add_color` returns the pair if the depth frame is already there; otherwise colour
      waits for at most one more colour frame: when the next colour frame arrives first, the
      waiting one is returned alone (its depth was lost; counted by the caller);
    - `add_depth` returns the waiting colour frame with this depth if they match.
    Depth frames that match no colour frame are dropped (`unmatched_depth` counts them).
    """

    tolerance_ms: float
    want_depth: bool = True
    unmatched_depth: int = 0
    _color: _Pending[T] | None = field(default=None, repr=False)
    _depth: list[_Pending[T]] = field(default_factory=list, repr=False)

    def add_color(self, t_ms: float, item: T) -> list[tuple[T, T | None]]:
        if not self.want_depth:
            return [(item, None)]
        out: list[tuple[T, T | None]] = []
        if self._color is not None:
            out.append((self._color.item, None))
            self._color = None
        d = self._take_depth(t_ms)
        if d is not None:
            out.append((item, d))
        else:
            self._color = _Pending(t_ms, item)
        return out

    def add_depth(self, t_ms: float, item: T) -> list[tuple[T, T | None]]:
        if not self.want_depth:
            return []
        c = self._color
        if c is not None and abs(c.t_ms - t_ms) <= self.tolerance_ms:
            self._color = None
            return [(c.item, item)]
        self._depth.append(_Pending(t_ms, item))
        # keep only depth frames that a future colour frame could still match
        if len(self._depth) > 2:
            self._depth.pop(0)
            self.unmatched_depth += 1
        return []

    def _take_depth(self, t_ms: float) -> T | None:
        for i, d in enumerate(self._depth):
            if abs(d.t_ms - t_ms) <= self.tolerance_ms:
                older = self._depth[:i]
                self.unmatched_depth += len(older)
                self._depth = self._depth[i + 1 :]
                return d.item
        return None

    def flush(self) -> list[tuple[T, T | None]]:
        """At end of stream: the waiting colour frame, alone."""
        out: list[tuple[T, T | None]] = []
        if self._color is not None:
            out.append((self._color.item, None))
            self._color = None
        self.unmatched_depth += len(self._depth)
        self._depth.clear()
        return out
