"""Pixels <-> hand millimetres through `CameraInfo` (the issue's step 8).

The object's visible face is a plane of constant hand Z (the samples are prisms held
between parallel belts, face toward the camera). A pixel is mapped to the hand frame by
intersecting its viewing ray with that plane, so a camera that is not exactly square to
the face (any `T_hand_camera`) is handled without approximation; with the nominal
transform (camera x = hand X, camera y = -hand Y) this reduces to the issue's pinhole
formulas X = (u - cx) d / fx, Y = axis_y - (v - cy) d / fy.

The plane is fixed by one distance along the optical axis: `CameraInfo.plane_distance_mm`,
or (when a depth image is at hand) the median depth of the object's pixels, see
`plane_distance_from_depth`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from beltgrip.schemas.messages import CameraInfo


class ProjectionError(ValueError):
    """A CameraInfo or distance that gives no usable pixel <-> plane mapping."""


@dataclass(frozen=True)
class Projection:
    """The mapping between image pixels and points on the face plane Z = `plane_z_mm`."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: np.ndarray | None  # OpenCV (k1, k2, p1, p2[, k3...]) or None when all zero
    R: np.ndarray  # 3x3 rotation camera -> hand
    t: np.ndarray  # camera origin in the hand frame, mm
    plane_z_mm: float
    distance_mm: float  # depth of the plane along the optical axis

    @property
    def mm_per_px(self) -> float:
        """Size of one pixel on the plane near the optical axis (for pixel tolerances)."""
        return self.distance_mm / (0.5 * (self.fx + self.fy))

    def normalized(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted normalised image coordinates (x/z, y/z) of pixels `uv` (N, 2)."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        if self.distortion is None:
            return np.column_stack(((uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy))
        k = np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)
        return cv2.undistortPoints(uv.reshape(-1, 1, 2), k, self.distortion).reshape(-1, 2)

    def px_to_mm(self, uv: np.ndarray) -> np.ndarray:
        """Hand (X, Y) in mm of pixels `uv` (N, 2), on the face plane."""
        return pixels_to_plane(self.normalized(uv), self.R, self.t, self.plane_z_mm)

    def mm_to_px(self, xy: np.ndarray) -> np.ndarray:
        """Pixels (u, v) of hand points (X, Y) (N, 2) lying on the face plane."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        p_h = np.column_stack((xy, np.full(len(xy), self.plane_z_mm)))
        p_c = (p_h - self.t) @ self.R  # R^T (p - t) for each row
        if np.any(p_c[:, 2] <= 0):
            raise ProjectionError("point behind the camera")
        if self.distortion is None:
            return np.column_stack(
                (
                    self.cx + self.fx * p_c[:, 0] / p_c[:, 2],
                    self.cy + self.fy * p_c[:, 1] / p_c[:, 2],
                )
            )
        k = np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)
        uv, _ = cv2.projectPoints(
            p_c.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, self.distortion
        )
        return uv.reshape(-1, 2)


def transform_of(info: CameraInfo) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of `CameraInfo.T_hand_camera` (row-major 4x4, camera -> hand), validated."""
    T = np.asarray(info.T_hand_camera, dtype=np.float64).reshape(4, 4)
    if not np.all(np.isfinite(T)):
        raise ProjectionError("T_hand_camera has non-finite values")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or abs(np.linalg.det(R) - 1) > 1e-6:
        raise ProjectionError("T_hand_camera's rotation is not a proper rotation matrix")
    return R.copy(), T[:3, 3].copy()


def face_plane_z(R: np.ndarray, t: np.ndarray, distance_mm: float) -> float:
    """Hand Z of the face plane through the optical-axis point `distance_mm` from the camera."""
    return float(t[2] + R[2, 2] * distance_mm)


def pixels_to_plane(xn: np.ndarray, R: np.ndarray, t: np.ndarray, plane_z: float) -> np.ndarray:
    """Intersect the rays of normalised image points `xn` (N, 2) with the plane Z = plane_z.

    Ray in camera coordinates: s * (x, y, 1); in hand coordinates: t + s * R (x, y, 1).
    """
    d = np.column_stack((xn, np.ones(len(xn)))) @ R.T
    if np.any(np.abs(d[:, 2]) < 1e-12):
        raise ProjectionError("viewing ray parallel to the face plane")
    s = (plane_z - t[2]) / d[:, 2]
    return t[:2] + s[:, None] * d[:, :2]


def projection_from_info(info: CameraInfo, distance_mm: float | None = None) -> Projection:
    """The pixel <-> plane mapping of `info`, with the plane at `distance_mm` along the
    optical axis (default `info.plane_distance_mm`)."""
    d = info.plane_distance_mm if distance_mm is None else distance_mm
    if not (np.isfinite(d) and d > 0):
        raise ProjectionError(f"plane distance must be a positive number of mm, got {d}")
    R, t = transform_of(info)
    if abs(R[2, 2]) < 1e-3:
        raise ProjectionError("optical axis parallel to the object's face plane")
    dist = np.asarray(info.distortion, dtype=np.float64)
    if not np.all(np.isfinite(dist)):
        raise ProjectionError("distortion has non-finite values")
    use = dist if dist.size and np.any(dist != 0) else None
    if use is not None and use.size not in (4, 5, 8, 12, 14):
        raise ProjectionError(
            f"distortion needs 4, 5, 8, 12 or 14 OpenCV coefficients, got {use.size}"
        )
    return Projection(
        info.fx, info.fy, info.cx, info.cy, use, R, t, face_plane_z(R, t, d), float(d)
    )


def plane_distance_from_depth(
    depth_mm: np.ndarray, mask: np.ndarray, min_valid: int = 20
) -> float | None:
    """Depth of the object's face: the median of valid (non-zero) depths under `mask`.

    The median, not the mean, because the depth at the outline mixes face and background
    (flying pixels); None when fewer than `min_valid` pixels have a depth.
    """
    vals = depth_mm[mask > 0]
    vals = vals[vals > 0]
    if vals.size < min_valid:
        return None
    return float(np.median(vals))
