"""Polygon approximation of the contour by Douglas-Peucker (paper V-B, ref. [34])."""

from __future__ import annotations

import cv2
import numpy as np


def douglas_peucker(contour: np.ndarray, epsilon: float) -> np.ndarray:
    """Closed-polygon Douglas-Peucker approximation of `contour` (N, 2) with tolerance
    `epsilon` (same units): every contour point lies within `epsilon` of the result, whose
    vertices are a subset of the contour's points (OpenCV's `approxPolyDP`).
    """
    if epsilon < 0:
        raise ValueError(f"epsilon must be >= 0, got {epsilon}")
    c = np.ascontiguousarray(contour).reshape(-1, 1, 2)
    if c.dtype not in (np.int32, np.float32):
        c = c.astype(np.float32)
    return cv2.approxPolyDP(c, float(epsilon), True).reshape(-1, 2)
