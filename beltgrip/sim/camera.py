"""The synthetic D405: a pinhole projection of the planar scene drawn with OpenCV.

What the camera sees, 70 mm in front of the object's visible face (hand.toml [camera]):
the object's face in its colour with the blue marker, the two belts (black rubber, drawn
with their deflection), the grey finger units and a light background. Each element is
projected at its own depth (u = cx + fx X / z, v = cy - fy (Y - axis_y) / z), so what lies
in the object's face plane (z = distance_mm) lands exactly where perception's plane
model puts it.

Scene colours (BGR, 8 bit) before any realism effect; perception can set its HSV ranges
from these (OpenCV HSV: H in 0-179):
- object (all 32 samples): BGR (0, 110, 245), orange PLA, H ~ 13, S 255, V 245
  (custom objects may give their own `color_bgr`)
- marker: BGR (200, 70, 10), blue, H ~ 104, S 242, V 200; a disc of radius 2.5 mm
- belts: BGR (30, 30, 30), black rubber (S 0)
- finger units: BGR (150, 150, 150), grey (S 0)
- background: BGR (215, 215, 215), light grey (S 0)

Depth (z16, units of DEPTH_SCALE_M = 0.1 mm, the D405's default depth unit): the object
face at distance_mm, the belts' and fingers' front faces nearer by their extra half-width
along Z, and 0 (no data, as the D405 reports out-of-range) for the background.

Realism (all seeded, none on by default): additive Gaussian sensor noise from a bank of
precomputed frames (fresh per-pixel random numbers would cost more than the physics),
Gaussian blur, slow brightness/colour gain drift, and frame drops (decided by the caller
through `Simulator.frame_dropped()`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from beltgrip.camera_model import D405_DEPTH_SCALE_M, T_hand_camera
from beltgrip.hand import HandConfig
from beltgrip.sim.objects import DEFAULT_COLOR_BGR, MARKER_RADIUS_MM

OBJECT_BGR = DEFAULT_COLOR_BGR
MARKER_BGR = (200, 70, 10)
BELT_BGR = (30, 30, 30)
FINGER_BGR = (150, 150, 150)
BACKGROUND_BGR = (215, 215, 215)
DEPTH_SCALE_M = D405_DEPTH_SCALE_M
FINGER_UNIT_WIDTH_MM = 8.0  # CHOICE: visible width of each finger unit behind its belt
FINGER_FRONT_EXTRA_MM = 2.0  # CHOICE: the finger frames stand 2 mm in front of the belt
_SHIFT = 4  # fixed-point sub-pixel bits for cv2 drawing
_SCALE = 1 << _SHIFT
_NOISE_BANK = 6


class Camera:
    """Renders colour (bgr8) and depth (z16) frames of the planar scene."""

    def __init__(
        self,
        hand: HandConfig,
        seed: int = 0,
        noise_sigma: float = 0.0,
        blur_sigma_px: float = 0.0,
        brightness_drift: float = 0.0,
        color_drift: float = 0.0,
    ) -> None:
        c = hand.camera
        g = hand.geometry
        self.hand = hand
        self.w, self.h = c.width, c.height
        self.fx, self.fy, self.cx, self.cy = c.fx, c.fy, c.cx, c.cy
        self.axis_y = c.axis_y_mm
        self.z_face = c.distance_mm  # object's visible face
        half_extra = (g.belt_width_mm - g.object_thickness_mm) / 2
        self.z_belt = c.distance_mm - half_extra
        self.z_finger = self.z_belt - FINGER_FRONT_EXTRA_MM
        self.blur = blur_sigma_px
        self.brightness_drift = brightness_drift
        self.color_drift = color_drift
        self._bg = np.empty((self.h, self.w, 3), np.uint8)
        self._bg[:] = BACKGROUND_BGR
        self._img = self._bg.copy()
        self._dirty: tuple[int, int, int, int] | None = None  # see render()
        self._band_key: tuple | None = None  # see _scene_polys()
        self._band_v = np.zeros(0, np.int32)
        self._unit_v = (0, 0)
        self._depth = np.zeros((self.h, self.w), np.uint16)
        rng = np.random.default_rng([seed, 0xC0FFEE])
        self._noise: list[tuple[np.ndarray, np.ndarray]] = []
        if noise_sigma > 0:
            for _ in range(_NOISE_BANK):
                n = np.rint(rng.normal(0.0, noise_sigma, (self.h, self.w, 3)))
                n = np.clip(n, -255, 255)
                self._noise.append(
                    (np.maximum(n, 0).astype(np.uint8), np.maximum(-n, 0).astype(np.uint8))
                )
        self._drift_phase = rng.uniform(0, 2 * math.pi, 4)

    # ------------------------------------------------------------ projection
    def project(self, xy_mm: np.ndarray, z_mm: float) -> np.ndarray:
        """Hand-frame (X, Y) points at camera depth z -> pixel (u, v) floats."""
        uv = np.empty_like(xy_mm, dtype=np.float64)
        uv[..., 0] = self.cx + self.fx * xy_mm[..., 0] / z_mm
        uv[..., 1] = self.cy - self.fy * (xy_mm[..., 1] - self.axis_y) / z_mm
        return uv

    def _fix(self, uv: np.ndarray) -> np.ndarray:
        return np.rint(uv * _SCALE).astype(np.int32)

    # ------------------------------------------------------------ drawing
    def _u_fix(self, x_mm: np.ndarray | float, z_mm: float) -> np.ndarray:
        """Fixed-point u of hand X at camera depth z (project(), the u half)."""
        return np.rint((self.cx + self.fx * np.asarray(x_mm) / z_mm) * _SCALE).astype(np.int32)

    def _scene_polys(
        self,
        outline_world_mm: np.ndarray,
        finger_x_mm: tuple[float, float],
        seg_defl_mm: tuple[np.ndarray, np.ndarray],
        seg_y_mm: np.ndarray,
    ) -> tuple[list[tuple[int, int, int, int]], list[np.ndarray], np.ndarray]:
        """Finger units as pixel rectangles (u0, v0, u1, v1: the pixels whose centres lie
        inside, end exclusive), belts and object as fixed-point polygons."""
        g = self.hand.geometry
        top, bot = g.belt_top_y_mm, g.belt_top_y_mm - g.belt_length_mm
        t = g.belt_thickness_mm
        gap = self.hand.belt_rubber.max_deflection_mm
        key = (top, bot, seg_y_mm.tobytes())
        if self._band_key != key:
            # the rows of the band and the finger units do not move: project them once
            ys = np.concatenate(([top], seg_y_mm, [bot]))
            vs = self.cy - self.fy * (np.concatenate((ys, ys[::-1])) - self.axis_y) / self.z_belt
            self._band_v = np.rint(vs * _SCALE).astype(np.int32)
            vf = [self.cy - self.fy * (y - self.axis_y) / self.z_finger for y in (top + 3, bot - 3)]
            self._unit_v = (math.ceil(vf[0]), math.floor(vf[1]) + 1)
            self._band_key = key
        fingers = []
        belts = []
        n = len(seg_y_mm)
        for xf, defl, sgn in (
            (finger_x_mm[0], seg_defl_mm[0], -1.0),
            (finger_x_mm[1], seg_defl_mm[1], 1.0),
        ):
            back = xf + sgn * (t + gap)  # rigid back plate behind the belt
            us = [
                self.cx + self.fx * x / self.z_finger
                for x in (back, back + sgn * FINGER_UNIT_WIDTH_MM)
            ]
            u_lo, u_hi = min(us), max(us)
            fingers.append(
                (math.ceil(u_lo), self._unit_v[0], math.floor(u_hi) + 1, self._unit_v[1])
            )
            # the band: inner edge (finger, deflected segments, finger), outer edge reversed
            inner = np.empty(n + 2)
            inner[0] = inner[-1] = xf
            inner[1:-1] = xf + sgn * np.asarray(defl)
            x = np.concatenate((inner, inner[::-1] + sgn * t))
            band = np.empty((2 * (n + 2), 2), np.int32)
            band[:, 0] = self._u_fix(x, self.z_belt)
            band[:, 1] = self._band_v
            belts.append(band)
        obj = self._fix(self.project(outline_world_mm, self.z_face))
        return fingers, belts, obj

    def _restore_background(self, img: np.ndarray) -> None:
        """Background where the last frame drew (all of it after a full-frame effect)."""
        d = self._dirty
        if d is None:
            np.copyto(img, self._bg)
        else:
            u0, v0, u1, v1 = d
            img[v0:v1, u0:u1] = self._bg[v0:v1, u0:u1]

    def _drawn_rect(
        self,
        fingers: list[tuple[int, int, int, int]],
        polys: list[np.ndarray],
        disc: tuple[float, float, float],
    ) -> tuple[int, int, int, int]:
        """Pixel rectangle (end exclusive) covering everything drawn: the finger units, the
        polygons and the marker disc (u, v, radius in px; a custom object's marker may
        stick out of its outline), with the anti-aliasing's fringe."""
        pts = np.concatenate(polys)
        lo = pts.min(axis=0) // _SCALE - 2
        hi = pts.max(axis=0) // _SCALE + 3
        du, dv, r = disc
        u0 = min(int(lo[0]), int(math.floor(du - r)) - 2, *(f[0] for f in fingers))
        u1 = max(int(hi[0]), int(math.ceil(du + r)) + 3, *(f[2] for f in fingers))
        v0 = min(int(lo[1]), int(math.floor(dv - r)) - 2, *(f[1] for f in fingers))
        v1 = max(int(hi[1]), int(math.ceil(dv + r)) + 3, *(f[3] for f in fingers))
        return max(0, u0), max(0, v0), min(self.w, u1), min(self.h, v1)

    def render(
        self,
        outline_world_mm: np.ndarray,
        marker_world_mm: tuple[float, float],
        finger_x_mm: tuple[float, float],
        seg_defl_mm: tuple[np.ndarray, np.ndarray],
        seg_y_mm: np.ndarray,
        color_bgr: tuple[int, int, int],
        seq: int,
        t_s: float,
        depth: bool,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Draw one frame; returns views of internal buffers (copy before keeping).

        Only the rectangle the last frame drew in is reset to the background (the rest
        of the buffer still is background), unless a full-frame effect (blur, drift,
        noise) touched every pixel."""
        fingers, belts, obj = self._scene_polys(
            outline_world_mm, finger_x_mm, seg_defl_mm, seg_y_mm
        )
        img = self._img
        self._restore_background(img)
        for u0, v0, u1, v1 in fingers:
            cv2.rectangle(img, (u0, v0), (u1 - 1, v1 - 1), FINGER_BGR, cv2.FILLED)
        cv2.fillPoly(img, belts, BELT_BGR, cv2.LINE_AA, _SHIFT)
        cv2.fillPoly(img, [obj], color_bgr, cv2.LINE_AA, _SHIFT)
        muv = self.project(np.asarray(marker_world_mm, float), self.z_face)
        r_px = MARKER_RADIUS_MM * self.fx / self.z_face
        cv2.circle(
            img,
            (int(round(muv[0] * _SCALE)), int(round(muv[1] * _SCALE))),
            int(round(r_px * _SCALE)),
            MARKER_BGR,
            -1,
            cv2.LINE_AA,
            _SHIFT,
        )
        self._dirty = self._drawn_rect(fingers, [*belts, obj], (muv[0], muv[1], r_px))
        if self.blur > 0:
            cv2.GaussianBlur(img, (0, 0), self.blur, dst=img)
            self._dirty = None
        if self.brightness_drift > 0 or self.color_drift > 0:
            ph = self._drift_phase
            # slow drifts (periods of 7-13 s, like auto-exposure and white-balance hunting)
            b = 1 + self.brightness_drift * math.sin(2 * math.pi * t_s / 7.0 + ph[0])
            gains = [
                b * (1 + self.color_drift * math.sin(2 * math.pi * t_s / p + ph[i + 1]))
                for i, p in enumerate((11.0, 13.0, 9.0))
            ]
            cv2.multiply(img, (gains[0], gains[1], gains[2], 0.0), dst=img)
            self._dirty = None
        if self._noise:
            pos, neg = self._noise[seq % len(self._noise)]
            cv2.add(img, pos, dst=img)
            cv2.subtract(img, neg, dst=img)
            self._dirty = None
        dep = None
        if depth:
            dep = self._depth
            dep[:] = 0
            z_finger = int(round(self.z_finger / 1000 / DEPTH_SCALE_M))
            for u0, v0, u1, v1 in fingers:
                cv2.rectangle(dep, (u0, v0), (u1 - 1, v1 - 1), z_finger, cv2.FILLED)
            cv2.fillPoly(
                dep, belts, int(round(self.z_belt / 1000 / DEPTH_SCALE_M)), cv2.LINE_8, _SHIFT
            )
            cv2.fillPoly(
                dep, [obj], int(round(self.z_face / 1000 / DEPTH_SCALE_M)), cv2.LINE_8, _SHIFT
            )
        return img, dep

    def T_hand_camera(self) -> list[float]:
        """Camera -> hand, row-major 4x4 (mm): see beltgrip.camera_model."""
        return T_hand_camera(self.hand)
