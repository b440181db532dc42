"""The hand's fixed camera, as the hand file describes it: its pose and nominal intrinsics.

One definition used by the simulator's renderer, the capture node (which replaces the
intrinsics with the device's own), the perception tests' drawn scenes and the benches.
"""

from __future__ import annotations

from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import CameraInfo, Header

# The D405's default depth unit (z16 values are multiples of 0.1 mm).
D405_DEPTH_SCALE_M = 1e-4


def T_hand_camera(hand: HandConfig) -> list[float]:
    """The 4x4 row-major camera -> hand transform (mm).

    Camera axes (x right, y down, z forward) in hand axes (X right, Y up, Z toward the
    camera): x = +X, y = -Y, z = -Z, since the camera looks along -Z. Its centre is on the
    optical axis at hand (X, Y) = (0, axis_y_mm), `distance_mm` in front of the object's
    visible face (hand Z = face_z_mm), so a point of the face projects to
    u = cx + fx X / d, v = cy - fy (Y - axis_y) / d with d = distance_mm.
    """
    cam = hand.camera
    z_cam = hand.geometry.face_z_mm + cam.distance_mm
    return [
        1.0, 0.0, 0.0, 0.0,
        0.0, -1.0, 0.0, cam.axis_y_mm,
        0.0, 0.0, -1.0, z_cam,
        0.0, 0.0, 0.0, 1.0,
    ]  # fmt: skip


def hand_camera_info(
    hand: HandConfig,
    header: Header,
    *,
    width: int,
    height: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    distortion: list[float],
    depth_scale_m: float,
) -> CameraInfo:
    """CameraInfo of the hand's camera with the given intrinsics.

    The one place a CameraInfo is assembled: whoever supplies the intrinsics (the hand
    file's nominal ones here, a device's own in capture), the pose and the face's distance
    come from the hand file, so the simulator and the real camera cannot disagree on them.
    """
    return CameraInfo(
        header=header,
        width=width,
        height=height,
        fx=fx,
        fy=fy,
        cx=cx,
        cy=cy,
        distortion=distortion,
        depth_scale_m=depth_scale_m,
        T_hand_camera=T_hand_camera(hand),
        plane_distance_mm=hand.camera.distance_mm,
    )


def nominal_camera_info(
    hand: HandConfig, header: Header | None = None, depth_scale_m: float = D405_DEPTH_SCALE_M
) -> CameraInfo:
    """CameraInfo of the hand file's camera: its intrinsics, no distortion."""
    c = hand.camera
    return hand_camera_info(
        hand,
        header or Header(seq=0, stamp_ns=0),
        width=c.width,
        height=c.height,
        fx=c.fx,
        fy=c.fy,
        cx=c.cx,
        cy=c.cy,
        distortion=[0.0] * 5,
        depth_scale_m=depth_scale_m,
    )
