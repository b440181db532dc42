"""Drawn test images with known answers, through the same pinhole model as the camera.

Used by the unit tests and the speed benchmark (not by the node). The scene follows the
simulator's description: a uniform saturated object with a blue circular marker, black
belts touching it on both sides, a dark grey backdrop. Edges are anti-aliased by drawing
at `supersample` times the resolution and averaging (INTER_AREA), as a real lens and
sensor blur them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from beltgrip.camera_model import nominal_camera_info
from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import CameraInfo, Header, Image

BACKDROP = (55, 55, 55)
BELT = (15, 15, 15)
OBJECT = (40, 40, 210)  # BGR red
MARKER = (200, 40, 20)  # BGR blue


def square(side: float = 30.0) -> np.ndarray:
    h = side / 2
    return np.array([[-h, -h], [h, -h], [h, h], [-h, h]])


def l_shape() -> np.ndarray:
    """objects.md #8, centred on its centroid."""
    p = np.array([[0, 0], [30, 0], [30, 10], [10, 10], [10, 30], [0, 30]], dtype=np.float64)
    return p - polygon_centroid_exact(p)


def star(r_out: float = 15.0, r_in: float = 6.0) -> np.ndarray:
    a = np.arange(10) * math.pi / 5 + math.pi / 2
    r = np.where(np.arange(10) % 2 == 0, r_out, r_in)
    return np.column_stack((r * np.cos(a), r * np.sin(a)))


def circle(r: float = 15.0, n: int = 720) -> np.ndarray:
    a = np.arange(n) * 2 * math.pi / n
    return np.column_stack((r * np.cos(a), r * np.sin(a)))


def polygon_centroid_exact(p: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon (shoelace), for the known answers."""
    x, y = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cr = x * y1 - x1 * y
    a = cr.sum() / 2
    return np.array([((x + x1) * cr).sum() / (6 * a), ((y + y1) * cr).sum() / (6 * a)])


def place(poly: np.ndarray, x: float, y: float, theta: float) -> np.ndarray:
    """Object-frame outline -> hand frame at pose (x, y, theta), rotation about the origin."""
    c, s = math.cos(theta), math.sin(theta)
    return poly @ np.array([[c, s], [-s, c]]) + np.array([x, y])


@dataclass(frozen=True)
class Drawn:
    image: Image
    info: CameraInfo
    outline_mm: np.ndarray  # the object's outline in the hand frame
    centroid_mm: np.ndarray
    marker_mm: np.ndarray
    theta: float


def draw(
    hand: HandConfig,
    poly: np.ndarray,
    x: float = 0.0,
    y: float | None = None,
    theta: float = 0.0,
    marker: tuple[float, float] = (7.0, 0.0),
    marker_r: float = 2.5,
    noise: float = 0.0,
    seed: int = 0,
    supersample: int = 4,
    belts: bool = True,
    object_bgr: tuple[int, int, int] = OBJECT,
    seq: int = 0,
) -> Drawn:
    """Render `poly` (object frame, origin = its centroid) at pose (x, y, theta)."""
    cam = hand.camera
    y = hand.geometry.belt_mid_y_mm if y is None else y
    info = nominal_camera_info(hand, Header(seq=seq, stamp_ns=seq * 1000))
    s = supersample
    W, H = cam.width * s, cam.height * s
    img = np.empty((H, W, 3), np.uint8)
    img[:] = BACKDROP

    def to_px(pts_mm: np.ndarray) -> np.ndarray:
        u = cam.cx + cam.fx * pts_mm[:, 0] / cam.distance_mm
        v = cam.cy - cam.fy * (pts_mm[:, 1] - cam.axis_y_mm) / cam.distance_mm
        return np.column_stack((u, v)) * s + (s - 1) / 2

    def fill(pts_mm: np.ndarray, colour) -> None:
        q = np.round(to_px(pts_mm) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(img, [q], colour, cv2.LINE_8, 4)

    world = place(poly, x, y, theta)
    if belts:
        g = hand.geometry
        y0, y1 = g.belt_top_y_mm - g.belt_length_mm, g.belt_top_y_mm
        xl, xr = world[:, 0].min(), world[:, 0].max()
        fill(np.array([[xl - 12, y0], [xl, y0], [xl, y1], [xl - 12, y1]]), BELT)
        fill(np.array([[xr, y0], [xr + 12, y0], [xr + 12, y1], [xr, y1]]), BELT)
    fill(world, object_bgr)
    m = place(np.array([marker]), x, y, theta)[0]
    if marker_r > 0:
        fill(place(circle(marker_r, 64) + np.array(marker), x, y, theta), MARKER)
    small = cv2.resize(img, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
    if noise > 0:
        rng = np.random.default_rng(seed)
        small = np.clip(small + rng.normal(0, noise, small.shape), 0, 255).astype(np.uint8)
    image = Image(
        header=info.header,
        width=cam.width,
        height=cam.height,
        encoding="bgr8",
        step=cam.width * 3,
        data=small.tobytes(),
    )
    return Drawn(image, info, world, np.array([x, y]), m, theta)
