"""What a real pinhole camera at any pose sees of a flat picture lying in a plane of the hand.

For the camera calibration's tests and the simulator's calibration runs: the simulator's
own camera (camera.py) sits at the nominal pose by construction, so a camera mounted a
few mm and degrees off is rendered here. Everything drawn lies in one plane of constant
hand Z (a printed target, an object's face), and a plane's picture seen from any pose is
its homography, so this is exact, distortion included: each output pixel is undistorted
with the camera's own OpenCV coefficients (the model perception undistorts with), its ray
is cut with the plane, and the picture is sampled there. Supersampling (each pixel the
mean of s x s rays) stands in for the lens and the pixel area, so edges fall on sub-pixel
positions as in a real image.

Conventions as camera_model: hand X right, Y up, Z toward the camera; camera x right,
y down, z forward; the picture upright as seen from the camera (its rows along hand +X,
its top edge toward hand +Y), turned by `yaw_deg` about +Z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from beltgrip.calibration.camera import Board, Placement, board_image
from beltgrip.schemas.messages import CameraInfo
from beltgrip.sim.camera import BACKGROUND_BGR

# CHOICE: 3 x 3 rays a pixel: edges within ~0.05 px of where a pixel-area integral puts them,
# and a 848x480 frame in about 0.3 s
SUPERSAMPLE = 3


@dataclass(frozen=True)
class Picture:
    """A BGR image lying in the plane Z = `z_mm` of the hand, `px_per_mm` pixels a mm,
    its centre at hand (x_mm, y_mm)."""

    image: np.ndarray
    px_per_mm: float
    x_mm: float
    y_mm: float
    z_mm: float
    yaw_deg: float = 0.0


def target_picture(board: Board, placement: Placement, px_per_mm: float = 24.0) -> Picture:
    """The board printed on a white card (3 mm margin) at `placement` (24 px/mm: 8 texture
    pixels under each of the 3 x 3 rays of a camera pixel at 70 mm)."""
    square_px = round(board.square_mm * px_per_mm)
    ppm = square_px / board.square_mm  # whole pixels a square: the picture's scale is exact
    img = cv2.cvtColor(board_image(board, ppm, margin_mm=3.0), cv2.COLOR_GRAY2BGR)
    return Picture(img, ppm, placement.x_mm, placement.y_mm, placement.z_mm, placement.yaw_deg)


def render_view(
    pictures: list[Picture],
    info: CameraInfo,
    T_hand_camera: np.ndarray | list[float],
    *,
    background_bgr: tuple[int, int, int] = BACKGROUND_BGR,
    supersample: int = SUPERSAMPLE,
) -> np.ndarray:
    """The (info.height, info.width, 3) uint8 frame a camera with `info`'s intrinsics and
    distortion, at `T_hand_camera` (camera -> hand, 4x4 or 16 row-major, the TRUE pose, not
    necessarily info's), sees of `pictures` (later ones cover earlier ones where both
    are) on `background_bgr`."""
    T = np.asarray(T_hand_camera, np.float64).reshape(4, 4)
    R, t = T[:3, :3], T[:3, 3]
    s = int(supersample)
    w, h = info.width, info.height
    # the rays: sub-pixel centres (pixel centres at integers, OpenCV's convention)
    offs = (np.arange(s) + 0.5) / s - 0.5
    u = (np.arange(w)[:, None] + offs[None, :]).reshape(-1)
    v = (np.arange(h)[:, None] + offs[None, :]).reshape(-1)
    uu, vv = np.meshgrid(u, v)
    # built here, not taken from the calibration code it tests
    K = np.array([[info.fx, 0, info.cx], [0, info.fy, info.cy], [0, 0, 1]], np.float64)
    dist = np.asarray(info.distortion, np.float64)
    if np.any(dist != 0):
        pts = np.stack((uu, vv), axis=-1).reshape(-1, 1, 2)
        stop = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        xn = cv2.undistortPoints(pts, K, dist, criteria=stop).reshape(h * s, w * s, 2)
        x, y = xn[..., 0], xn[..., 1]
    else:
        x, y = (uu - info.cx) / info.fx, (vv - info.cy) / info.fy
    # the ray t + k R (x, y, 1) in hand coordinates
    dx = R[0, 0] * x + R[0, 1] * y + R[0, 2]
    dy = R[1, 0] * x + R[1, 1] * y + R[1, 2]
    dz = R[2, 0] * x + R[2, 1] * y + R[2, 2]
    out = np.empty((h * s, w * s, 3), np.uint8)
    out[:] = background_bgr
    for pic in pictures:
        with np.errstate(divide="ignore", invalid="ignore"):
            k = (pic.z_mm - t[2]) / dz
        X, Y = t[0] + k * dx, t[1] + k * dy
        # hand (X, Y) -> picture pixels: turn back by yaw about the centre, rows along X,
        # columns down -Y; pixel centres at integers
        a = math.radians(pic.yaw_deg)
        ex, ey = X - pic.x_mm, Y - pic.y_mm
        px = math.cos(a) * ex + math.sin(a) * ey
        py = -math.sin(a) * ex + math.cos(a) * ey
        ph, pw = pic.image.shape[:2]
        mx = (px * pic.px_per_mm + pw / 2 - 0.5).astype(np.float32)
        my = (-py * pic.px_per_mm + ph / 2 - 0.5).astype(np.float32)
        behind = ~(k > 0)
        mx[behind] = -10.0  # behind the camera: outside the picture
        sampled = cv2.remap(pic.image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        inside = (mx >= -0.5) & (mx <= pw - 0.5) & (my >= -0.5) & (my <= ph - 0.5)
        out[inside] = sampled[inside]
    if s == 1:
        return out
    return cv2.resize(out, (w, h), interpolation=cv2.INTER_AREA)


def degrade(
    frame: np.ndarray, *, noise_sigma: float = 0.0, blur_sigma_px: float = 0.0, seed: int = 0
) -> np.ndarray:
    """A copy of `frame` with Gaussian blur (a lens slightly out of focus) and then Gaussian
    sensor noise of `noise_sigma` grey levels (a new draw for each seed: one frame each)."""
    out = frame.astype(np.float32)
    if blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        out += np.random.default_rng(seed).normal(0.0, noise_sigma, out.shape).astype(np.float32)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def perturbed(
    T_hand_camera: np.ndarray | list[float],
    shift_mm: tuple[float, float, float],
    tilt_deg: tuple[float, float, float],
) -> np.ndarray:
    """A camera mounted off `T_hand_camera`: its centre moved by `shift_mm` (hand axes) and
    its axes turned by the rotation vector `tilt_deg` (about hand X, Y, Z, degrees)."""
    T = np.asarray(T_hand_camera, np.float64).reshape(4, 4).copy()
    dR, _ = cv2.Rodrigues(np.radians(np.asarray(tilt_deg, np.float64)))
    T[:3, :3] = dR @ T[:3, :3]
    T[:3, 3] += np.asarray(shift_mm, np.float64)
    return T
