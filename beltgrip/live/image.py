"""Camera images as `foxglove.CompressedImage` JSON (JPEG, base64): the one encoder of the
live view and of `beltgrip export --format foxglove`."""

from __future__ import annotations

import base64
from typing import Any

import msgspec

from beltgrip.live.primitives import time_of
from beltgrip.schemas.messages import Image


def image_to_bgr(img: Image) -> Any:
    """A displayable 8-bit BGR (or mono) array of a project image. Depth (`z16`) becomes
    a colour map over its 1st-99th percentile of non-zero values (0 = no depth stays black),
    since a 16-bit PNG shows as nearly black in most viewers."""
    import cv2
    import numpy as np

    if img.encoding == "bgr8":
        a = np.frombuffer(img.data, np.uint8).reshape(img.height, img.step)
        return a[:, : img.width * 3].reshape(img.height, img.width, 3)
    if img.encoding == "mono8":
        a = np.frombuffer(img.data, np.uint8).reshape(img.height, img.step)
        return a[:, : img.width]
    d = np.frombuffer(img.data, "<u2").reshape(img.height, img.step // 2)[:, : img.width]
    valid = d[d > 0]
    if valid.size == 0:
        return np.zeros((img.height, img.width, 3), np.uint8)
    lo, hi = np.percentile(valid, [1, 99])
    scaled = np.clip((d.astype(np.float32) - lo) / max(hi - lo, 1.0) * 255, 0, 255)
    out = cv2.applyColorMap(scaled.astype(np.uint8), cv2.COLORMAP_TURBO)
    out[d == 0] = 0
    return out


def compressed_image(img: Image, jpeg_quality: int = 80) -> bytes | None:
    """The JSON payload of a `foxglove.CompressedImage` of `img` (JPEG at `jpeg_quality`,
    stamped with the frame's own stamp, which its annotations carry too), or None when
    OpenCV cannot encode it."""
    import cv2

    ok, jpg = cv2.imencode(".jpg", image_to_bgr(img), [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    if not ok:
        return None
    return msgspec.json.encode(
        {
            "timestamp": time_of(img.header.stamp_ns),
            "frame_id": img.header.frame_id or "camera",
            "data": base64.b64encode(jpg.tobytes()).decode("ascii"),
            "format": "jpeg",
        }
    )
