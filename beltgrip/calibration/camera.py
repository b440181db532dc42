"""The camera -> hand transform from a printed ChArUco target at a known place: pure logic.

Why a target at a known place and not hand-eye calibration: the camera is fixed to the
hand and looks at a plane the hand defines (the object's visible face), so one view of a
target lying in that plane at a known position gives the whole transform; there is no arm
to move. The result is only as good as the placement: a board put 0.3 mm off is a camera
found 0.3 mm off.

Conventions (as camera_model.T_hand_camera):
- hand frame: X right, Y up, Z toward the camera, mm;
- camera frame: x right, y down, z forward (OpenCV's), mm;
- board frame (OpenCV's ChArUco): origin at the outer corner of the board's top-left
  square as printed, x along the top row, y down the left column, z into the board (away
  from whoever looks at the print). A board seen upright by the camera (the print's top
  edge toward hand +Y) thus has board x = hand +X, y = hand -Y, z = hand -Z.

The target: a ChArUco board, 9 x 7 squares of 5.5 mm (49.5 x 38.5 mm, 48 inner corners),
ArUco markers of 4.125 mm from DICT_4X4_50. CHOICE: with 3 mm margins it is a card of
55.5 x 44.5 mm, which sits between the open fingers (60 mm) and within the belts' 57 mm
length; at the camera's 70 mm a square is 34 px and a marker bit (4 x 4 bits and a black
border: 6 cells a side) 4.2 px, enough to read the markers with some blur. An odd number
of rows, because OpenCV 4.6 changed the pattern of even-row boards (a print from another
generator would then be detected with no corners).

Steps: `detect()` one BGR frame (markers, then the chessboard corners they locate, to
sub-pixel), `solve_pose()` the board in the camera by PnP with the CameraInfo's
intrinsics and distortion (OpenCV's coefficients, as perception uses them) over every view
at once (the camera and the board do not move between frames, so the joint solution is the
average that weighs every corner alike), and `calibrate()` the camera -> hand transform from
that pose and the board's known placement, with the RMS reprojection error in px.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from beltgrip.hand import HandConfig
from beltgrip.schemas.messages import CameraInfo


class TargetError(ValueError):
    """A frame, a set of frames or a setting that gives no camera pose; says what is wrong."""


@dataclass(frozen=True)
class Board:
    """A ChArUco board: squares_x columns by squares_y rows, the top-left square black."""

    squares_x: int = 9
    squares_y: int = 7
    square_mm: float = 5.5
    marker_mm: float = 4.125
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise TargetError(f"a board needs at least 3 x 3 squares, got {self.size_text}")
        if not (0 < self.marker_mm < self.square_mm):
            raise TargetError(
                f"the marker ({self.marker_mm:g} mm) must be smaller than the square "
                f"({self.square_mm:g} mm)"
            )
        d = getattr(cv2.aruco, self.dictionary, None)
        if not self.dictionary.startswith("DICT_") or not isinstance(d, int):
            raise TargetError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50)")
        need = self.squares_x * self.squares_y // 2
        have = _dictionary(self.dictionary).bytesList.shape[0]
        if need > have:
            raise TargetError(
                f"{self.size_text} needs {need} markers, {self.dictionary} has {have}"
            )

    @property
    def size_text(self) -> str:
        return f"{self.squares_x}x{self.squares_y}"

    @property
    def size_mm(self) -> tuple[float, float]:
        """The chessboard's width (along its rows) and height, mm."""
        return self.squares_x * self.square_mm, self.squares_y * self.square_mm

    @property
    def corners(self) -> int:
        """The inner (ChArUco) corners: what the pose is computed from."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    def describe(self) -> str:
        """For CameraCalibration.target and the messages."""
        return (
            f"ChArUco {self.size_text}, {self.square_mm:g} mm squares, "
            f"{self.marker_mm:g} mm markers, {self.dictionary}"
        )

    def cv(self) -> cv2.aruco.CharucoBoard:
        return _cv_board(self)


@functools.cache
def _dictionary(name: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


@functools.cache
def _cv_board(board: Board) -> cv2.aruco.CharucoBoard:
    return cv2.aruco.CharucoBoard(
        (board.squares_x, board.squares_y),
        board.square_mm,
        board.marker_mm,
        _dictionary(board.dictionary),
    )


def board_image(board: Board, px_per_mm: float, margin_mm: float = 3.0) -> np.ndarray:
    """The printable board (grey, uint8) at `px_per_mm` (dpi / 25.4), with a white margin.

    The margin is the quiet zone around the outer squares and what a finger or glue may
    cover. Each square edge lands on the nearest pixel, so the print's scale is exact to
    half a pixel at any resolution (measure the printed squares anyway: printers scale).
    """
    if not px_per_mm > 0 or not margin_mm >= 0:
        raise TargetError(f"px_per_mm must be > 0 and margin_mm >= 0, got {px_per_mm}, {margin_mm}")
    w_mm, h_mm = board.size_mm
    m = round(margin_mm * px_per_mm)
    size = (round(w_mm * px_per_mm) + 2 * m, round(h_mm * px_per_mm) + 2 * m)
    return board.cv().generateImage(size, marginSize=m, borderBits=1)


@dataclass(frozen=True)
class Placement:
    """Where the board lies in the hand frame: its centre (the chessboard's, not the card's)
    at hand (x_mm, y_mm, z_mm), its plane parallel to the face plane (constant hand Z), the
    print upright as the camera sees it, turned by `yaw_deg` about hand +Z (counter-clockwise
    seen from the camera)."""

    x_mm: float
    y_mm: float
    z_mm: float
    yaw_deg: float = 0.0

    def T_hand_board(self, board: Board) -> np.ndarray:
        """4x4 board -> hand (mm): the board frame's axes and origin in hand coordinates."""
        a = math.radians(self.yaw_deg)
        yaw = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        R = yaw @ np.diag([1.0, -1.0, -1.0])  # board x = +X, y = -Y, z = -Z
        w, h = board.size_mm
        origin = np.array([self.x_mm, self.y_mm, self.z_mm]) + yaw @ np.array([-w / 2, h / 2, 0])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, origin
        return T

    def describe(self) -> str:
        yaw = f", turned {self.yaw_deg:g} deg" if self.yaw_deg else ""
        return f"centre at hand ({self.x_mm:g}, {self.y_mm:g}, {self.z_mm:g}) mm{yaw}"


def face_placement(hand: HandConfig) -> Placement:
    """The default: on the visible face of a block gripped like an object (hand Z =
    face_z_mm), centred between the fingers (X = 0) and on the belts' mid-height."""
    g = hand.geometry
    return Placement(0.0, g.belt_mid_y_mm, g.face_z_mm)


def belts_placement(hand: HandConfig) -> Placement:
    """A card laid across both belts' front edges (hand Z = belt_width_mm / 2), centred as
    face_placement."""
    g = hand.geometry
    return Placement(0.0, g.belt_mid_y_mm, g.belt_width_mm / 2)


@dataclass(frozen=True)
class View:
    """The board's corners found in one frame: board-frame points (N, 3) and pixels (N, 2)."""

    object_mm: np.ndarray
    image_px: np.ndarray
    ids: np.ndarray
    markers: int


def _gray(bgr: np.ndarray) -> np.ndarray:
    if bgr.dtype != np.uint8 or bgr.ndim not in (2, 3):
        raise TargetError(f"a frame must be a uint8 image, got {bgr.shape} {bgr.dtype}")
    return bgr if bgr.ndim == 2 else cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def detect(board: Board, bgr: np.ndarray, min_corners: int = 12) -> View:
    """The board's inner corners in one frame (sub-pixel), or TargetError saying why not.

    `min_corners`: fewer is refused, since a pose from a few corners of one corner of the
    board is poorly constrained in tilt (CHOICE: 12 of the 48, a quarter of the board)."""
    det = _detector(board)
    corners, ids, marker_corners, marker_ids = det.detectBoard(_gray(bgr))
    n_markers = 0 if marker_ids is None else len(marker_ids)
    if n_markers == 0:
        raise TargetError(
            f"no ArUco marker of {board.dictionary} in the frame: is the target "
            f"({board.describe()}) in view, lit, in focus and printed from this dictionary?"
        )
    n = 0 if ids is None else len(ids)
    if n < min_corners:
        raise TargetError(
            f"{n_markers} markers but only {n} of the board's {board.corners} corners found "
            f"(need {min_corners}): is the target {board.size_text} squares, printed with "
            "OpenCV >= 4.6's pattern, and wholly in view?"
        )
    obj, img = board.cv().matchImagePoints(corners, ids)
    obj = obj.reshape(-1, 3).astype(np.float64)
    spread = np.linalg.svd(obj[:, :2] - obj[:, :2].mean(axis=0), compute_uv=False)
    if spread[1] < 0.5 * board.square_mm:
        raise TargetError(f"the {n} corners found lie on one line: no pose from them")
    return View(obj, img.reshape(-1, 2).astype(np.float64), ids.reshape(-1), n_markers)


@functools.cache
def _detector(board: Board) -> cv2.aruco.CharucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    cp = cv2.aruco.CharucoParameters()
    cp.tryRefineMarkers = True
    return cv2.aruco.CharucoDetector(board.cv(), cp, params)


def camera_matrix(info: CameraInfo) -> tuple[np.ndarray, np.ndarray]:
    """(K, distortion) of a CameraInfo, as OpenCV takes them."""
    K = np.array([[info.fx, 0, info.cx], [0, info.fy, info.cy], [0, 0, 1]], np.float64)
    return K, np.asarray(info.distortion, np.float64).reshape(-1)


@dataclass(frozen=True)
class BoardPose:
    """The board in the camera: board -> camera (R, t in mm), and how well it reprojects."""

    R: np.ndarray
    t: np.ndarray
    rms_px: float
    max_px: float

    def T_camera_board(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R, self.t
        return T


def solve_pose(views: Sequence[View], info: CameraInfo) -> BoardPose:
    """One board pose from the corners of every view (the board and camera fixed).

    Started from IPPE on the view with the most corners (the planar solver, which returns
    both of a plane's mirror solutions; the one that reprojects better is kept), refined by
    Levenberg-Marquardt over all corners."""
    if not views:
        raise TargetError("no view of the target to solve")
    K, dist = camera_matrix(info)
    best = max(views, key=lambda v: len(v.ids))
    n, rvecs, tvecs, _err = cv2.solvePnPGeneric(
        best.object_mm, best.image_px, K, dist, flags=cv2.SOLVEPNP_IPPE
    )
    if n == 0:
        raise TargetError("PnP found no pose of the board")
    obj = np.concatenate([v.object_mm for v in views])
    img = np.concatenate([v.image_px for v in views])
    candidates = []
    for rv, tv in zip(rvecs, tvecs, strict=True):
        rv, tv = cv2.solvePnPRefineLM(obj, img, K, dist, rv.copy(), tv.copy())
        res = _residuals(obj, img, K, dist, rv, tv)
        candidates.append((float(np.sqrt(np.mean(res**2))), rv, tv, res))
    rms, rv, tv, res = min(candidates, key=lambda c: c[0])
    R, _ = cv2.Rodrigues(rv)
    t = tv.reshape(3)
    if t[2] <= 0:
        raise TargetError("the board's pose is behind the camera")
    return BoardPose(R, t, rms, float(res.max()))


def _residuals(obj, img, K, dist, rv, tv) -> np.ndarray:
    proj, _ = cv2.projectPoints(obj, rv, tv, K, dist)
    return np.linalg.norm(proj.reshape(-1, 2) - img, axis=1)


@dataclass(frozen=True)
class CameraEstimate:
    """The calibrated camera -> hand transform and what it rests on."""

    T_hand_camera: np.ndarray  # 4x4, mm
    rms_px: float  # RMS reprojection error over every corner of every view
    max_px: float
    views: int
    corners: int  # corners used, all views together
    spread_mm: float  # largest distance of one view's camera position from the joint one
    spread_deg: float  # largest angle between one view's camera rotation and the joint one
    skipped: tuple[str, ...]  # the frames not used, with why

    def as_list(self) -> list[float]:
        """Row-major, as CameraInfo.T_hand_camera and the calibration file store it."""
        return [float(x) for x in self.T_hand_camera.reshape(-1)]


def calibrate(
    frames: Sequence[np.ndarray],
    info: CameraInfo,
    board: Board,
    placement: Placement,
    *,
    min_views: int = 1,
    min_corners: int = 12,
) -> CameraEstimate:
    """The camera -> hand transform from frames of the board at `placement`.

    Frames where the board is not found are skipped (listed in `skipped`, e.g. a hand
    passing in front); fewer than `min_views` usable frames is a TargetError with the
    reasons. The transform is T_hand_board times the inverse of the board's pose in the
    camera."""
    if not frames:
        raise TargetError("no frame to calibrate from")
    views: list[View] = []
    skipped: list[str] = []
    for i, f in enumerate(frames):
        try:
            views.append(detect(board, f, min_corners))
        except TargetError as exc:
            skipped.append(f"frame {i}: {exc}")
    if len(views) < max(1, min_views):
        why = Counter(s.split(": ", 1)[1] for s in skipped).most_common(2)
        reasons = "; ".join(f"{n} x {text}" for text, n in why)
        raise TargetError(
            f"the target was found in {len(views)} of {len(frames)} frames (need "
            f"{max(1, min_views)}): {reasons}"
        )
    pose = solve_pose(views, info)
    T_hb = placement.T_hand_board(board)
    T = T_hb @ np.linalg.inv(pose.T_camera_board())
    spread_mm = spread_deg = 0.0
    if len(views) > 1:
        for v in views:
            Tv = T_hb @ np.linalg.inv(solve_pose([v], info).T_camera_board())
            dt, da = difference(Tv, T)
            spread_mm, spread_deg = max(spread_mm, float(np.linalg.norm(dt))), max(spread_deg, da)
    return CameraEstimate(
        T_hand_camera=T,
        rms_px=pose.rms_px,
        max_px=pose.max_px,
        views=len(views),
        corners=sum(len(v.ids) for v in views),
        spread_mm=spread_mm,
        spread_deg=spread_deg,
        skipped=tuple(skipped),
    )


def difference(T: np.ndarray, T_ref: np.ndarray) -> tuple[np.ndarray, float]:
    """How camera pose T (camera -> hand, 4x4) differs from T_ref: the camera centre's
    displacement in hand mm (3,) and the angle of the rotation between them, degrees."""
    T, T_ref = np.asarray(T, float).reshape(4, 4), np.asarray(T_ref, float).reshape(4, 4)
    return T[:3, 3] - T_ref[:3, 3], math.degrees(float(np.linalg.norm(rotation_vector(T, T_ref))))


def rotation_vector(T: np.ndarray, T_ref: np.ndarray) -> np.ndarray:
    """The rotation taking T_ref's camera axes onto T's, as a rotation vector in hand
    coordinates (radians; for small angles, the tilts about hand X, Y and Z)."""
    T, T_ref = np.asarray(T, float).reshape(4, 4), np.asarray(T_ref, float).reshape(4, 4)
    rv, _ = cv2.Rodrigues(T[:3, :3] @ T_ref[:3, :3].T)
    return rv.reshape(3)


def checked_transform(T: Sequence[float]) -> np.ndarray:
    """A stored camera -> hand transform (16 row-major numbers) as a 4x4, or TargetError
    when it is not a rigid transform (a hand-edited or damaged calibration file)."""
    a = np.asarray(T, np.float64)
    if a.size != 16 or not np.all(np.isfinite(a)):
        raise TargetError("T_hand_camera must be 16 finite numbers (a row-major 4x4)")
    a = a.reshape(4, 4)
    R = a[:3, :3]
    if (
        not np.allclose(R @ R.T, np.eye(3), atol=1e-6)
        or abs(np.linalg.det(R) - 1) > 1e-6
        or not np.allclose(a[3], [0, 0, 0, 1])
    ):
        raise TargetError("T_hand_camera is not a rotation and a translation")
    return a


def pose_summary(T: np.ndarray | Sequence[float], T_nominal: Sequence[float]) -> str:
    """One line on how far camera pose T is from the nominal: the centre's shift (hand mm)
    and the rotation (degrees, with its components about hand X, Y, Z)."""
    dt, deg = difference(np.asarray(T), np.asarray(T_nominal))
    rx, ry, rz = np.degrees(rotation_vector(np.asarray(T), np.asarray(T_nominal)))
    return (
        f"{float(np.linalg.norm(dt)):.2f} mm (X {dt[0]:+.2f}, Y {dt[1]:+.2f}, Z {dt[2]:+.2f}) "
        f"and {deg:.2f} deg (about X {rx:+.2f}, Y {ry:+.2f}, Z {rz:+.2f}) from nominal"
    )
