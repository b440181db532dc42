"""Segmentation (paper V-B step 1): the object's region and its outer contour.

Two ways to find the object's pixels:

- `hsv_mask`: the paper's way, colour information given per object (HSV ranges in the
  pipeline file). OpenCV's HSV: H in [0, 180), S and V in [0, 256).
- `auto_mask`: no per-object colour (beyond the paper). The background of the hand
  workspace (dark backdrop, black belts) is learned from the frame itself: the pixels on
  the border ring of the workspace (the region of interest between and around the belts)
  are background by construction, and a pixel is object where its chroma (max - min of
  B, G, R) or brightness (max of B, G, R) stands out of the ring's distribution (above
  its 99th percentile plus a margin). Whichever window is searched, the ring is the
  workspace's (`ring_thresholds`): a tracking window's own ring, 4 mm from the object,
  learned another background (another quantile of the noise), so tracking changed the
  mask and, through it, the contacts (up to 0.9 mm on the long ellipse at noise 3).
  This is a background *colour* model, not a per-pixel one, so belts that move with the
  fingers do not show up as foreground. It works for any object that is
  more colourful or brighter than the hand's backdrop, which is what the 32 samples are.

`object_contour` then keeps the object's outer contour: the biggest external blob,
refusing frames where that choice would be a guess (nothing big enough, or two blobs of
similar size).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import msgspec
import numpy as np


class HsvRange(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """An inclusive OpenCV HSV box; hue wraps, so red needs two ranges (or lo.h > hi.h)."""

    lo: tuple[int, int, int]
    hi: tuple[int, int, int]

    def __post_init__(self) -> None:
        for name, v in (("lo", self.lo), ("hi", self.hi)):
            if not (0 <= v[0] <= 179 and 0 <= v[1] <= 255 and 0 <= v[2] <= 255):
                raise ValueError(f"HSV {name}={v} out of range (H 0..179, S and V 0..255)")


def hsv_mask(hsv: np.ndarray, ranges: list[HsvRange]) -> np.ndarray:
    """uint8 mask (255 = inside) of HSV pixels inside any of `ranges`; a range with
    lo.h > hi.h wraps around hue 180 (red).

    The first box's inRange is the mask itself, not OR-ed into a zeroed one: one pass over
    the pixels fewer for the usual single range (perception runs this twice a frame)."""
    boxes: list[tuple[tuple[int, int, int], tuple[int, int, int]]] = []
    for r in ranges:
        if r.lo[0] <= r.hi[0]:
            boxes.append((r.lo, r.hi))
        else:
            boxes += [(r.lo, (179, r.hi[1], r.hi[2])), ((0, r.lo[1], r.lo[2]), r.hi)]
    if not boxes:
        return np.zeros(hsv.shape[:2], np.uint8)
    mask = cv2.inRange(hsv, *boxes[0])
    for lo, hi in boxes[1:]:
        cv2.bitwise_or(mask, cv2.inRange(hsv, lo, hi), dst=mask)
    return mask


def _ring(a: np.ndarray, w: int) -> np.ndarray:
    """The values on the border ring of width `w` of an image: (N,) of a 2-D one, (N, C)
    pixels of an (H, W, C) one; the same order for both."""
    if a.shape[0] <= 2 * w or a.shape[1] <= 2 * w:
        raise ValueError(f"window {a.shape[1]}x{a.shape[0]} too small for the border ring")
    strips = (a[:w], a[-w:], a[w:-w, :w], a[w:-w, -w:])
    return np.concatenate([s.reshape(-1, *a.shape[2:]) for s in strips])


@dataclass(frozen=True)
class AutoThresholds:
    """What `auto_mask` decided from the background ring (kept for diagnostics)."""

    chroma: float
    value: float


def auto_thresholds(
    chroma: np.ndarray, value: np.ndarray, ring_px: int, quantile: float, margin: float
) -> AutoThresholds:
    """Background statistics from the window's border ring -> foreground thresholds.

    Threshold = the ring's `quantile` + `margin`. A high quantile, not the median: the ring
    mixes several background colours (black belt, grey backdrop), and everything the
    background can look like must stay below the threshold. The ring is background by
    construction; if the object pokes into it, the threshold rises above the object and
    the frame is refused, never answered with a cut outline (and an object that reaches
    the workspace's border fails the pipeline's border test as well).
    """
    return _thresholds(_ring(chroma, ring_px), _ring(value, ring_px), quantile, margin)


def _thresholds(
    chroma_ring: np.ndarray, value_ring: np.ndarray, quantile: float, margin: float
) -> AutoThresholds:
    return AutoThresholds(
        *(quantile_linear(a, quantile) + margin for a in (chroma_ring, value_ring))
    )


def quantile_linear(a: np.ndarray, q: float) -> float:
    """`np.quantile(a, q)` (its default "linear" method, Hyndman and Fan's 7th) of a 1-D
    array, to the bit: the two order statistics around the virtual index (n - 1) q by one
    partition, and numpy's own interpolation between them (its `_lerp`: from the upper
    one for a weight of a half or more). np.quantile itself costs ~30 us a call on a
    ring of ~2000 pixels, mostly the generality around it; this ~3 us."""
    n = a.size
    if n == 0:
        raise ValueError("quantile of an empty array")
    vi = (n - 1) * q
    lo = math.floor(vi)
    g = vi - lo
    hi = min(lo + 1, n - 1)
    part = np.partition(a, (lo, hi))
    below, above = float(part[lo]), float(part[hi])
    d = above - below
    return above - d * (1 - g) if g >= 0.5 else below + d * g


def ring_thresholds(
    bgr: np.ndarray, ring_px: int = 2, quantile: float = 0.99, margin: float = 30.0
) -> AutoThresholds:
    """`auto_mask`'s thresholds from the border ring of the BGR window `bgr` alone: the
    ring's pixels converted on their own (HSV is per pixel, so the same values, to the
    bit, as converting the whole window), without converting the window inside it. What
    perception takes from the workspace while it segments a smaller tracking window."""
    # one row of pixels: OpenCV converts row by row; a column of 1-pixel rows took 14x
    # as long (81 against 5.6 us for a 400x550 workspace's ring)
    ring = _ring(bgr, ring_px).reshape(1, -1, 3)
    chroma, v = chroma_value(cv2.cvtColor(ring, cv2.COLOR_BGR2HSV))
    return _thresholds(chroma.ravel(), v.ravel(), quantile, margin)


def auto_mask(
    bgr: np.ndarray,
    hsv: np.ndarray | None = None,
    ring_px: int = 2,
    quantile: float = 0.99,
    margin: float = 30.0,
    cv: tuple[np.ndarray, np.ndarray] | None = None,
    th: AutoThresholds | None = None,
) -> tuple[np.ndarray, AutoThresholds]:
    """Object mask without per-object colour (see the module docstring).

    chroma = max(B,G,R) - min(B,G,R) = S * V / 255 and value = V, from the HSV image when
    given (already computed for the marker), else from `bgr`. Chroma rather than
    saturation: on near-black pixels noise gives a high saturation but a small chroma.
    The thresholds come from `bgr`'s own border ring (`ring_px`, `quantile`, `margin`)
    unless given (`th`: the workspace's, `ring_thresholds`, when `bgr` is a tracking window
    inside it; the three are then not used).
    """
    if cv is None:
        chroma, v = chroma_value(cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV) if hsv is None else hsv)
    else:
        chroma, v = cv
    if th is None:
        th = auto_thresholds(chroma, v, ring_px, quantile, margin)
    _, m1 = cv2.threshold(chroma, th.chroma, 255, cv2.THRESH_BINARY)
    _, m2 = cv2.threshold(v, th.value, 255, cv2.THRESH_BINARY)
    return cv2.bitwise_or(m1, m2), th


def chroma_value(hsv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(chroma, value) 8-bit images of an HSV image: chroma = S * V / 255 (= max - min of
    B, G, R), value = V."""
    _, s, v = cv2.split(hsv)
    return cv2.multiply(s, v, scale=1.0 / 255.0), v


def half_coverage_contour(
    chroma: np.ndarray,
    object_mask: np.ndarray,
    marker_mask: np.ndarray,
    th: AutoThresholds,
    margin: float,
    area_px: float,
) -> np.ndarray | None:
    """The object's outer contour cut at half coverage, in a crop around the object
    (chroma, auto_mask's mask and the marker's mask of that crop; `area_px` the area of
    the object's contour on auto_mask's mask), or None.

    auto_mask's own threshold sits just above the background, so its mask takes pixels
    the object covers to ~12 %: that suits the contacts (the outermost trace of the object
    is where it touches) but grows the region by an amount that depends on each edge's
    slant to the pixel grid, which moves the centroid of thin-tipped shapes (0.05 mm on
    the small star: over 1 deg of orientation with its marker 3.75 mm out). A pixel is
    half covered where its chroma is half way between the background's and the object's
    own (the mean over the mask without the marker); the region above that keeps the
    outline's area edge by edge.

    None where that cannot be trusted: an object that does not stand out by chroma (the
    half-way level is not above auto_mask's threshold: a white object found by its
    brightness), or a half-covered region whose area differs from the mask's by more than
    20 % (then it is not the same object)."""
    body = cv2.bitwise_and(object_mask, cv2.bitwise_not(marker_mask))
    if not cv2.countNonZero(body):
        return None
    half = 0.5 * (th.chroma - margin + cv2.mean(chroma, mask=body)[0])
    if half <= th.chroma:
        return None
    _, m = cv2.threshold(chroma, half, 255, cv2.THRESH_BINARY)  # chroma > half
    m = cv2.bitwise_or(m, cv2.bitwise_and(marker_mask, object_mask))  # the marker is object
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    best = max(contours, key=cv2.contourArea)
    if area_px <= 0 or abs(cv2.contourArea(best) - area_px) > 0.2 * area_px:
        return None
    return best.reshape(-1, 2)


@dataclass(frozen=True)
class Blob:
    """The chosen outer contour (N, 2) int32 pixels of the window, and why it was chosen."""

    contour: np.ndarray
    area_px: float
    n_blobs: int  # blobs of at least the minimum area
    touches_border: bool


class SegmentationError(ValueError):
    """No object contour can be chosen; the message is the observation's `reason`."""


def object_contour(mask: np.ndarray, min_area_px: float, ambiguity_ratio: float) -> Blob:
    """The object's outer contour: the largest external blob of `mask`.

    Blobs under `min_area_px` (noise specks) are ignored. If the second largest blob is
    at least `ambiguity_ratio` times the largest, which one is the object is a guess, so
    the frame is refused (SegmentationError) rather than answered wrongly.
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise SegmentationError("no object pixels in the region of interest")
    areas = np.array([cv2.contourArea(c) for c in contours])
    big = np.flatnonzero(areas >= min_area_px)
    if big.size == 0:
        raise SegmentationError(
            f"no blob of at least {min_area_px:.0f} px (largest {areas.max():.0f} px)"
        )
    order = big[np.argsort(areas[big])[::-1]]
    if order.size > 1 and areas[order[1]] >= ambiguity_ratio * areas[order[0]]:
        raise SegmentationError(
            f"{order.size} blobs of similar size ({areas[order[0]]:.0f} and "
            f"{areas[order[1]]:.0f} px): which one is the object is ambiguous"
        )
    c = contours[order[0]].reshape(-1, 2)
    h, w = mask.shape
    x, y, bw, bh = cv2.boundingRect(c)
    touches = x <= 0 or y <= 0 or x + bw >= w or y + bh >= h
    return Blob(c, float(areas[order[0]]), int(order.size), touches)


def blob_centroid(mask: np.ndarray, min_area_px: float) -> tuple[float, float] | None:
    """Centroid of the largest external blob of `mask` (moments of its outline), if it has
    at least `min_area_px`; None otherwise."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    best, best_m = 0.0, None
    for c in contours:
        m = cv2.moments(c)
        if m["m00"] > best:
            best, best_m = m["m00"], m
    if best_m is None or best < min_area_px:
        return None
    return best_m["m10"] / best_m["m00"], best_m["m01"] / best_m["m00"]
