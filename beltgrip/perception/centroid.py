"""Centroid c_pos(t) of the region enclosed by the contour (paper V-B, Fig. 8(c)).

Image moments of the contour polygon (Green's theorem), so holes in the mask (the marker
in colour mode, specular spots) do not move it: the paper's "region enclosed by the
contour".
"""

from __future__ import annotations

import cv2
import numpy as np


def polygon_centroid(points: np.ndarray) -> tuple[tuple[float, float], float]:
    """c_pos = (m10 / m00, m01 / m00) of the closed polygon `points` (N, 2), and |m00|.

    Works in any units (pixels or hand mm). Raises ValueError for a polygon of zero area.
    """
    pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 1, 2)
    m = cv2.moments(pts)
    if abs(m["m00"]) < 1e-9:
        raise ValueError("contour encloses no area")
    return (m["m10"] / m["m00"], m["m01"] / m["m00"]), abs(m["m00"])
