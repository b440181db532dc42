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


def face_distance_mm(hand: HandConfig, T: list[float]) -> float:
    """Depth along the optical axis of camera pose `T` (camera -> hand, row-major 4x4) at
    which the axis meets the object's face plane (hand Z = face_z_mm): CameraInfo's
    plane_distance_mm. For the nominal pose, hand.camera.distance_mm."""
    z_axis_hand_z, cam_z = T[10], T[11]  # hand Z of the camera's z axis, and of its centre
    if abs(z_axis_hand_z) < 1e-3:
        raise ValueError("the camera's optical axis is parallel to the object's face plane")
    d = (hand.geometry.face_z_mm - cam_z) / z_axis_hand_z
    if not d > 0:
        raise ValueError(f"the object's face plane is behind the camera (at {d:.1f} mm)")
    return d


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
    T_calibrated: list[float] | None = None,
) -> CameraInfo:
    """CameraInfo of the hand's camera with the given intrinsics.

    The one place a CameraInfo is assembled: whoever supplies the intrinsics (the hand
    file's nominal ones here, a device's own in capture), the pose and the face's distance
    come from the hand file, so the simulator and the real camera cannot disagree on them.
    `T_calibrated` (camera -> hand, row-major, from `beltgrip calibrate camera`) replaces
    the nominal pose; the face's distance is then where its optical axis meets the face
    plane, so perception's plane stays the hand's face plane.
    """
    if T_calibrated is None:
        T, d = T_hand_camera(hand), hand.camera.distance_mm
    else:
        T = [float(x) for x in T_calibrated]
        d = face_distance_mm(hand, T)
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
        T_hand_camera=T,
        plane_distance_mm=d,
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
