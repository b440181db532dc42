"""An object's colour range for perception's colour mode, sampled from frames of it.

Why from the automatic mode: the paper gives each object's colour by hand (V-B). Here
the object's pixels are found without any colour (perception's automatic mode: the
object stands out of the background colour model of the workspace's border), and
the HSV range is read off them. The colour mode then segments with that range, which
holds where the automatic mode's background model would not (a busy background behind
the hand, a belt of the object's brightness). The automatic mode stays the default;
`colour` is for the objects it struggles with.

The range: per frame, the object's contour (Perception in "auto" mode) is filled, eroded
by ERODE_PX (the edge pixels mix object and background), and the marker's pixels are
taken out. Over all frames, S and V span their QUANTILE..1-QUANTILE percentiles; the
upper ends are widened by S_MARGIN / V_MARGIN, the lower ends are halved (EDGE_FRACTION):
an edge pixel half covered by the object, against the grey frames or background (S = 0)
or the black belts (V ~ 30), keeps about half the object's S or V, so the range draws
the outline where the object covers half a pixel, as a hand-set range does, instead of
a pixel inside it (measured: the contacts then agree with the hand-set range's within a
pixel, tests/test_calibration_colour.py). Hue is circular (red sits on both sides of
0/180), so it is measured as offsets from its circular mean and spans the same
percentiles, widened by H_MARGIN. A hue spread over MAX_HUE_SPAN is not one colour and is refused.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

from beltgrip.perception.segmentation import HsvRange, hsv_mask

ERODE_PX = 3  # CHOICE: the edge's blur and demosaicing reach ~2 px into the object
QUANTILE = 0.005  # CHOICE: 0.5 % of pixels on either side are specular spots or noise
H_MARGIN = 6  # CHOICE: OpenCV hue units (2 deg each): lighting shifts hue a little
S_MARGIN = 40  # CHOICE: saturation and value move with exposure and shading
V_MARGIN = 50
EDGE_FRACTION = 0.5  # of the lower S and V: a pixel half covered (module docstring)
MAX_HUE_SPAN = 60  # 120 deg of hue: more is not one colour
MIN_PIXELS = 500  # fewer is not an object's face (25 mm^2 is ~1000 px at 70 mm)


class ColourError(ValueError):
    """No range could be read: the message says why."""


def object_pixels(
    bgr: np.ndarray, contour_px: Iterable[tuple[float, float]], marker: list[HsvRange]
) -> np.ndarray:
    """(N, 3) uint8 HSV of the object's inner pixels in one frame (module docstring)."""
    pts = np.round(np.asarray(list(contour_px), dtype=np.float64)).astype(np.int32)
    if len(pts) < 3:
        raise ColourError("the object's contour has fewer than 3 points")
    mask = np.zeros(bgr.shape[:2], np.uint8)
    cv2.fillPoly(mask, [pts.reshape(-1, 1, 2)], 255)
    kernel = np.ones((2 * ERODE_PX + 1, 2 * ERODE_PX + 1), np.uint8)
    mask = cv2.erode(mask, kernel)
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    mask[hsv_mask(hsv, marker) > 0] = 0
    return hsv[mask > 0]


def hsv_range(pixels: np.ndarray) -> HsvRange:
    """The range of (N, 3) HSV pixels (module docstring); lo.h > hi.h wraps through 0."""
    if len(pixels) < MIN_PIXELS:
        raise ColourError(f"{len(pixels)} object pixels, fewer than {MIN_PIXELS}: no object seen")
    h = pixels[:, 0].astype(np.float64)
    ang = h * (2 * math.pi / 180.0)
    centre = math.atan2(float(np.sin(ang).mean()), float(np.cos(ang).mean())) * 180 / (2 * math.pi)
    off = (h - centre + 90.0) % 180.0 - 90.0  # signed hue distance from the centre
    lo_off, hi_off = np.quantile(off, [QUANTILE, 1 - QUANTILE])
    span = hi_off - lo_off + 2 * H_MARGIN
    if span > MAX_HUE_SPAN:
        raise ColourError(
            f"the object's hue spans {span:.0f} of 180 (over {MAX_HUE_SPAN}): not one colour;"
            " keep the automatic mode for it"
        )
    h_lo = int(math.floor(centre + lo_off - H_MARGIN)) % 180
    h_hi = int(math.ceil(centre + hi_off + H_MARGIN)) % 180
    s_lo, s_hi = np.quantile(pixels[:, 1], [QUANTILE, 1 - QUANTILE])
    v_lo, v_hi = np.quantile(pixels[:, 2], [QUANTILE, 1 - QUANTILE])

    def clip(x: float) -> int:
        return int(min(255, max(0, round(x))))

    return HsvRange(
        (h_lo, clip(s_lo * EDGE_FRACTION), clip(v_lo * EDGE_FRACTION)),
        (h_hi, clip(s_hi + S_MARGIN), clip(v_hi + V_MARGIN)),
    )
