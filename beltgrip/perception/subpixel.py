"""Sub-pixel position of a near-vertical outline edge, from the image's anti-aliasing.

The object mask is binary, so its contour and the Douglas-Peucker corners are quantised
to whole pixels (~0.16 mm at 70 mm). That is fine for every quantity the controller uses
except one decision: whether two hull vertices at the extreme X are tied (an edge lying
flat on the belt, within `contact_tie_mm` = 0.1 mm), which the corner pixels cannot tell
from an edge 2 deg off the belt (ends 0.26 mm apart on a 7.5 mm edge). A camera's pixels
integrate the scene, so an edge pixel's colour is a blend of the object's and what lies
behind it, in proportion to how much of the pixel the object covers; summing that
fraction along a row locates the edge in the row to a fraction of a pixel, and a line
through the rows gives the edge's slope to a few thousandths.

The blend is measured on chroma (max - min of B, G, R): the scene behind the object
(black belts, grey fingers and background) has none, and a blend of a grey with a colour
has the colour's chroma times the colour's share, linear in the covered fraction. Rows
that cross the marker are left out (its colour is not the object's, and the blend of two
colours is not linear in chroma). Objects with little chroma (< MIN_CHROMA) give no
answer, and the caller falls back to the pixels.
"""

from __future__ import annotations

import numpy as np

MIN_CHROMA = 40.0  # 8-bit levels; below this the blend is buried in noise
MIN_ROWS = 8  # rows needed for a slope
_OUTSIDE_PX = 4  # how far out of the edge each row's window starts
_INSIDE_PX = 5  # ... and how far in it ends (its inner half is the object's own colour)


def edge_line_px(
    bgr: np.ndarray,
    a_px: np.ndarray,
    b_px: np.ndarray,
    outward: float,
    exclude: np.ndarray | None = None,
) -> tuple[float, float] | None:
    """(m, c) of the edge u = m v + c between outline points a and b (image pixels,
    u right, v down), from the rows of the middle 80 % of the edge.

    `outward` is +1 if the scene behind the edge lies toward +u (a right contact), -1 if
    toward -u (a left contact). `exclude` (a full-image boolean mask, e.g. the marker's)
    drops every row whose window touches it. Per row, pixel u spans [u - 0.5, u + 0.5];
    with the covered fractions alpha of a window [u0, u1) that starts outside the object
    and ends inside it, the edge is at u1 - 0.5 - sum(alpha) (object toward +u) or at
    u0 - 0.5 + sum(alpha) (object toward -u). None when fewer than MIN_ROWS rows qualify,
    the edge is not near-vertical, or the object has too little chroma."""
    (ua, va), (ub, vb) = np.asarray(a_px, float), np.asarray(b_px, float)
    if abs(vb - va) < 2 * MIN_ROWS or abs(ub - ua) > 0.2 * abs(vb - va):
        return None
    lo, hi = sorted((va, vb))
    rows = np.arange(int(np.ceil(lo + 0.1 * (hi - lo))), int(np.floor(hi - 0.1 * (hi - lo))) + 1)
    h, w = bgr.shape[:2]
    us_edge = ua + (rows - va) * (ub - ua) / (vb - va)
    n_win = _OUTSIDE_PX + _INSIDE_PX
    if outward < 0:  # object toward +u: the window runs from -u (outside) to +u (inside)
        u0 = np.rint(us_edge).astype(int) - _OUTSIDE_PX
    else:
        u0 = np.rint(us_edge).astype(int) + _OUTSIDE_PX + 1 - n_win
    u1 = u0 + n_win
    ok = (rows >= 0) & (rows < h) & (u0 >= 0) & (u1 <= w)
    rows, u0, u1 = rows[ok], u0[ok], u1[ok]
    if rows.size < MIN_ROWS:
        return None
    cols = u0[:, None] + np.arange(n_win)[None, :]
    if exclude is not None:
        keep = ~exclude[rows[:, None], cols].any(axis=1)
        rows, u0, u1, cols = rows[keep], u0[keep], u1[keep], cols[keep]
        if rows.size < MIN_ROWS:
            return None
    px = bgr[rows[:, None], cols].astype(np.int16)  # (rows, window, 3)
    chroma = (px.max(axis=2) - px.min(axis=2)).astype(np.float64)
    if outward > 0:
        chroma = chroma[:, ::-1]  # outside first, inside last, on both sides
    full = float(np.median(chroma[:, -_INSIDE_PX // 2 :]))
    if full < MIN_CHROMA:
        return None
    covered = np.clip(chroma / full, 0.0, 1.0).sum(axis=1)
    edge_u = (u1 - 0.5 - covered) if outward < 0 else (u0 - 0.5 + covered)
    m, c = np.polyfit(rows.astype(np.float64), edge_u, 1)
    return float(m), float(c)
