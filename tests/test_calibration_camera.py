"""`beltgrip calibrate camera`'s logic on simulated renders of the printed target.

A camera mounted a few mm and degrees off its nominal pose is rendered exactly (the target
is flat: beltgrip/sim/target.py), with the D405-like distortion, blur and sensor noise;
the estimate must recover that true pose within the issue's 0.5 mm and 0.5 deg. The bad
inputs must be refused with what is wrong.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from beltgrip.calibration.camera import (
    Board,
    Placement,
    TargetError,
    belts_placement,
    board_image,
    calibrate,
    checked_transform,
    detect,
    difference,
    face_placement,
)
from beltgrip.camera_model import T_hand_camera, face_distance_mm, hand_camera_info
from beltgrip.hand import load_hand
from beltgrip.schemas.messages import CameraInfo, Header
from beltgrip.sim.target import degrade, perturbed, render_view, target_picture

HAND = load_hand()
BOARD = Board()
NOMINAL = np.asarray(T_hand_camera(HAND)).reshape(4, 4)
# the tolerance
TOL_MM, TOL_DEG = 0.5, 0.5
# D405-like: intrinsics unlike hand.toml's and a Brown-Conrady distortion (as
# tests/test_capture_sdk.py's software device)
DIST = (0.01, -0.02, 0.0005, -0.0003, 0.003)
FX, FY, CX, CY = 421.25, 420.75, 431.5, 243.25

# (shift of the camera centre in hand mm, tilt about hand X, Y, Z in deg): mounts of 2-3 mm
# and 1-2 deg off, each axis both ways
MOUNTS = [
    ((2.5, -1.5, 2.0), (1.5, -1.0, 0.8)),
    ((-3.0, 2.0, -2.5), (-1.2, 1.8, -2.0)),
    ((1.0, 3.0, 1.5), (2.0, 0.5, 1.2)),
]


def camera_info(distortion: tuple[float, ...] = DIST) -> CameraInfo:
    """The CameraInfo a calibration run gets: the device's intrinsics, the nominal pose."""
    c = HAND.camera
    return hand_camera_info(
        HAND, Header(seq=0, stamp_ns=0), width=c.width, height=c.height, fx=FX, fy=FY,
        cx=CX, cy=CY, distortion=list(distortion), depth_scale_m=1e-4,
    )  # fmt: skip


@functools.cache
def _clean(mount: tuple, placement: Placement, distortion: tuple[float, ...] = DIST) -> np.ndarray:
    T_true = perturbed(NOMINAL, *mount)
    pic = target_picture(BOARD, placement)
    return render_view([pic], camera_info(distortion), T_true)


def target_frames(
    mount: tuple, placement: Placement, n: int = 5, distortion: tuple[float, ...] = DIST
) -> list[np.ndarray]:
    """n frames of the target at `placement` seen from the camera at `mount`: one render,
    each frame its own sensor noise (3 grey levels) after a slight defocus (0.8 px)."""
    clean = _clean(mount, placement, distortion)
    return [degrade(clean, noise_sigma=3.0, blur_sigma_px=0.8, seed=i) for i in range(n)]


@pytest.mark.parametrize("mount", MOUNTS)
def test_a_mis_mounted_camera_is_recovered_within_half_a_mm_and_degree(mount) -> None:
    place = face_placement(HAND)
    T_true = perturbed(NOMINAL, *mount)
    est = calibrate(target_frames(mount, place), camera_info(), BOARD, place)
    dt, deg = difference(est.T_hand_camera, T_true)
    print(f"mount {mount}: error {np.abs(dt).round(4)} mm, {deg:.4f} deg, {est.rms_px:.3f} px")
    assert np.linalg.norm(dt) < TOL_MM and deg < TOL_DEG
    # the test means something: the nominal pose is well outside the tolerance
    dt_nom, deg_nom = difference(NOMINAL, T_true)
    assert np.linalg.norm(dt_nom) > 2.0 and deg_nom > 1.0
    assert est.views == 5 and est.corners == 5 * BOARD.corners and not est.skipped
    assert est.rms_px < 0.5 and est.spread_mm < TOL_MM and est.spread_deg < TOL_DEG


def test_other_placements_and_a_turned_board_are_taken_at_their_word() -> None:
    """Laid on the belts (Z = 15 mm), and off-centre and turned by 12 deg: the placement
    is where the transform's origin comes from, so a wrong one is found as a camera off by
    as much (here: the same frames read as if on the face, 5 mm nearer the camera)."""
    mount = MOUNTS[0]
    T_true = perturbed(NOMINAL, *mount)
    for place in (belts_placement(HAND), Placement(3.0, -38.0, 12.0, yaw_deg=12.0)):
        est = calibrate(target_frames(mount, place, n=3), camera_info(), BOARD, place)
        dt, deg = difference(est.T_hand_camera, T_true)
        assert np.linalg.norm(dt) < TOL_MM and deg < TOL_DEG, place
    frames = target_frames(mount, belts_placement(HAND), n=3)
    wrong = calibrate(frames, camera_info(), BOARD, face_placement(HAND))
    dt, _ = difference(wrong.T_hand_camera, T_true)
    assert dt[2] == pytest.approx(-5.0, abs=TOL_MM)


def test_a_print_of_another_scale_is_a_camera_at_another_distance() -> None:
    """Why the docs say to measure the printed squares: a board printed 2 % small, taken
    for the nominal size, puts the camera 2 % of its 70 mm too far."""
    mount, place = MOUNTS[0], face_placement(HAND)
    frames = target_frames(mount, place, n=3)
    big = Board(square_mm=BOARD.square_mm * 1.02, marker_mm=BOARD.marker_mm * 1.02)
    est = calibrate(frames, camera_info(), big, place)
    dt, _ = difference(est.T_hand_camera, perturbed(NOMINAL, *mount))
    assert np.linalg.norm(dt) > 1.0


def test_distortion_is_the_camera_infos() -> None:
    """The same scene solved without the distortion it was seen through is worse (so the
    coefficients are used, and as OpenCV's, the model perception undistorts with)."""
    mount, place = MOUNTS[1], face_placement(HAND)
    strong = (0.08, -0.15, 0.0, 0.0, 0.05)
    frames = target_frames(mount, place, n=3, distortion=strong)
    T_true = perturbed(NOMINAL, *mount)
    good = calibrate(frames, camera_info(strong), BOARD, place)
    blind = calibrate(frames, camera_info((0.0,) * 5), BOARD, place)
    assert np.linalg.norm(difference(good.T_hand_camera, T_true)[0]) < TOL_MM
    assert blind.rms_px > 3 * good.rms_px


def test_the_calibrated_pose_keeps_perceptions_plane_on_the_face() -> None:
    """CameraInfo.plane_distance_mm is where the calibrated optical axis meets the face
    plane (hand Z = face_z), not the nominal 70 mm of a camera that has moved."""
    T_true = perturbed(NOMINAL, *MOUNTS[0])
    d = face_distance_mm(HAND, T_true.reshape(-1).tolist())
    # the point at depth d on the optical axis lies on the face plane
    assert (T_true[:3, 3] + d * T_true[:3, 2])[2] == pytest.approx(HAND.geometry.face_z_mm)
    assert abs(d - HAND.camera.distance_mm) > 1.0
    assert face_distance_mm(HAND, T_hand_camera(HAND)) == HAND.camera.distance_mm


def test_frames_without_the_target_are_refused_with_the_reason() -> None:
    place = face_placement(HAND)
    blank = np.full((480, 848, 3), 215, np.uint8)
    with pytest.raises(TargetError, match="no ArUco marker of DICT_4X4_50"):
        detect(BOARD, blank)
    with pytest.raises(TargetError, match="found in 0 of 2 frames .*no ArUco marker"):
        calibrate([blank, blank], camera_info(), BOARD, place)
    with pytest.raises(TargetError, match="no frame"):
        calibrate([], camera_info(), BOARD, place)
    good = target_frames(MOUNTS[0], place, n=2)
    est = calibrate([good[0], blank, good[1]], camera_info(), BOARD, place)
    assert est.views == 2 and len(est.skipped) == 1 and "frame 1" in est.skipped[0]
    with pytest.raises(TargetError, match="found in 2 of 3 frames"):
        calibrate([good[0], blank, good[1]], camera_info(), BOARD, place, min_views=3)
    # most of the board covered (a hand in front of it): too few corners for a pose
    covered = good[0].copy()
    covered[:, :500] = 215
    with pytest.raises(TargetError, match=r"only \d+ of the board's 48 corners"):
        detect(BOARD, covered)
    # a print of another dictionary
    with pytest.raises(TargetError, match="no ArUco marker of DICT_5X5_50"):
        detect(Board(dictionary="DICT_5X5_50"), good[0])
    with pytest.raises(TargetError, match="uint8"):
        detect(BOARD, good[0].astype(np.float32))


def test_impossible_targets_and_transforms_are_refused() -> None:
    with pytest.raises(TargetError, match="smaller than the square"):
        Board(square_mm=5.0, marker_mm=5.0)
    with pytest.raises(TargetError, match="unknown ArUco dictionary"):
        Board(dictionary="DICT_9X9_1")
    with pytest.raises(TargetError, match="needs 60 markers, DICT_4X4_50 has 50"):
        Board(11, 11)
    with pytest.raises(TargetError, match="px_per_mm"):
        board_image(BOARD, 0.0)
    assert checked_transform(T_hand_camera(HAND)).shape == (4, 4)
    skewed = list(T_hand_camera(HAND))
    skewed[0] = 1.1
    with pytest.raises(TargetError, match="not a rotation"):
        checked_transform(skewed)
    with pytest.raises(TargetError, match="16 finite"):
        checked_transform([float("nan")] * 16)


def test_the_printable_board_has_its_size_at_the_resolution() -> None:
    """600 dpi: the chessboard plus 3 mm margins each side, to the pixel."""
    ppm = 600 / 25.4
    img = board_image(BOARD, ppm)
    w, h = BOARD.size_mm
    assert img.shape == (round(h * ppm) + 2 * round(3 * ppm), round(w * ppm) + 2 * round(3 * ppm))
    assert img.dtype == np.uint8 and set(np.unique(img)) == {0, 255}
