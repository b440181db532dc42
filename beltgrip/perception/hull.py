"""Convex hull of the approximated polygon (paper V-B, Fig. 8(c) green outline).

The paper uses Quickhull [35]; we use OpenCV's `convexHull`, which is Sklansky's scan
(O(N log N)). A convex hull is unique, so any correct algorithm returns the same vertex
set; only the start vertex and the orientation differ, and we fix the orientation.
"""

from __future__ import annotations

import cv2
import numpy as np


def signed_area(poly: np.ndarray) -> float:
    """Shoelace area of polygon `poly` (N, 2): > 0 when its vertices run counter-clockwise
    in a frame whose Y axis points up (the hand frame)."""
    x, y = poly[:, 0], poly[:, 1]
    # the closing edge apart rather than np.roll's two copies: a fifth of the time on a
    # hull (measured), which perception orients and checks every frame
    closing = x[-1] * y[0] - y[-1] * x[0]
    return 0.5 * float(np.dot(x[:-1], y[1:]) - np.dot(y[:-1], x[1:]) + closing)


def convex_hull_indices(points: np.ndarray) -> np.ndarray:
    """Indices into `points` (N, 2) of its convex hull vertices, in hull order (no
    collinear vertices). Orientation is not fixed here; see `ccw_in_hand`."""
    c = np.ascontiguousarray(points).reshape(-1, 1, 2)
    if c.dtype not in (np.int32, np.float32):
        c = c.astype(np.float32)
    return cv2.convexHull(c, returnPoints=False).reshape(-1)


def ccw_in_hand(hull_idx: np.ndarray, hull_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hull reordered counter-clockwise in the hand frame (Y up): the order every
    later step (next contacts) relies on, whatever the image axes did."""
    if signed_area(hull_mm) < 0:
        return hull_idx[::-1].copy(), hull_mm[::-1].copy()
    return hull_idx, hull_mm
