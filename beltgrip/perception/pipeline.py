"""One frame of perception (paper V-B, Fig. 8): `Perception.step(color, info, depth)`.

The chain, each step a pure function of its own module:
segmentation -> outer contour -> centroid -> Douglas-Peucker -> convex hull -> marker
orientation (unwrapped) -> present contacts -> rotation centre -> next contacts -> beta
-> pixels to hand mm. The contacts come after the orientation because their tie
hysteresis carries last frame's contacts in the object's frame (contacts.py). Everything
the controller uses is in hand mm, and it uses the contacts and betas as they are;
pixels are kept for the overlay.

Speed: the search is cropped to a region of interest in hand mm (the workspace between
and around the belts, from the hand file), and, once the object is found, to the last
object's box plus a margin (tracking window). If the object touches the tracking
window's border the frame is re-done on the whole workspace, so tracking can never cut
the object off. No per-pixel Python: OpenCV on the crop, numpy on the contour.
"""

from __future__ import annotations

import math
import time
from typing import Literal

import cv2
import msgspec
import numpy as np

from beltgrip.hand import HandConfig, load_hand
from beltgrip.perception import contacts as ct
from beltgrip.perception import orientation as ori
from beltgrip.perception import subpixel
from beltgrip.perception.centroid import polygon_centroid
from beltgrip.perception.hull import ccw_in_hand, convex_hull_indices
from beltgrip.perception.polygon import douglas_peucker
from beltgrip.perception.projection import (
    Projection,
    ProjectionError,
    plane_distance_from_depth,
    projection_from_info,
)
from beltgrip.perception.segmentation import (
    AutoThresholds,
    Blob,
    HsvRange,
    SegmentationError,
    auto_mask,
    blob_centroid,
    chroma_value,
    half_coverage_contour,
    hsv_mask,
    object_contour,
    ring_thresholds,
)
from beltgrip.schemas.messages import (
    CameraInfo,
    Header,
    Image,
    ObjectObservation,
)

Window = tuple[int, int, int, int]  # x0, y0, x1, y1 (pixels, x1/y1 exclusive)


def _default_object_hsv() -> list[HsvRange]:
    # Any saturated, not-too-dark colour except the marker's blue (hue 95..135): the
    # simulated samples are one uniform saturated colour each. A real object's pipeline
    # file narrows this to the object's own colour, as the paper did by hand.
    return [HsvRange((0, 90, 60), (94, 255, 255)), HsvRange((136, 90, 60), (179, 255, 255))]


def _default_marker_hsv() -> list[HsvRange]:
    return [HsvRange((100, 120, 60), (130, 255, 255))]


class PerceptionParams(msgspec.Struct, forbid_unknown_fields=True):
    """`[nodes.<perception>.params]`; every field defaulted for the simulated samples."""

    # "color": the paper's per-object HSV ranges. "auto": no per-object colour (background
    # colour model from the workspace's border, see segmentation.auto_mask).
    mode: Literal["color", "auto"] = "color"
    object_hsv: list[HsvRange] = msgspec.field(default_factory=_default_object_hsv)
    # The marker is the same for every sample (paper VI-A-3), so both modes use this.
    marker_hsv: list[HsvRange] = msgspec.field(default_factory=_default_marker_hsv)
    # Region of interest in hand mm: (x_min, x_max, y_min, y_max). Empty = the workspace
    # from the hand file: the belts' span in Y and the maximum finger width in X, each
    # widened by roi_margin_mm.
    roi_mm: list[float] = []
    roi_margin_mm: float = 8.0
    # Douglas-Peucker tolerance, mm on the object's face. Above the pixel staircase of a
    # straight edge (1 px ~ 0.16 mm at 70 mm) so that a straight side gives one edge,
    # small enough to keep every corner of the samples.
    epsilon_mm: float = 0.3
    direction: Literal["ccw", "cw"] = "ccw"
    # Outline points within this of the extreme X touch the belt (the rubber deflects
    # by millimetres); hull vertices within it are tied, and the tie goes to the vertex
    # the rotation makes extreme (contacts.py). Judged on the sub-pixel edge between two
    # corners where it can be measured (perception.subpixel, to ~0.1 px = 0.016 mm).
    contact_tie_mm: float = 0.1
    # A tie is left only when the vertex stands out by this many tie tolerances
    # (contacts.py, hysteresis): where the sub-pixel edge cannot be read the tie is
    # decided on the vertices' own X, a hull vertex jitters by about a pixel from frame
    # to frame there, so the difference of two, which decides a tie, by up to two; a
    # band of three pixels (0.48 mm, the controller's before the analysis moved here)
    # keeps noise from flipping a flat edge's contact: 5 x 0.1 mm. 1 turns the
    # hysteresis off. CHOICE.
    contact_keep_factor: float = 5.0
    # The contour runs through the centres of the outermost object pixels: half a pixel
    # inside the edge if the threshold sits at 50 % pixel coverage, less when it accepts
    # partly covered pixels (a saturation threshold does). The contacts are pushed out
    # along X by this much; 0 unless a camera's edge profile is measured.
    edge_offset_px: float = 0.0
    # Hull vertices turning by less than this are on a curve, not a corner (contacts.py,
    # CORNER_TURN_DEG: where it was measured).
    corner_turn_deg: float = ct.CORNER_TURN_DEG
    min_area_mm2: float = 25.0  # smaller blobs are noise
    ambiguity_ratio: float = 0.3  # second blob >= this x the largest: refuse the frame
    marker_min_area_mm2: float = 1.0
    track: bool = True
    track_margin_mm: float = 4.0
    # The contour in the message is simplified with this tolerance (shape kept to
    # 0.5 px), so a message carries ~100 points instead of every boundary pixel.
    contour_epsilon_px: float = 0.5
    # auto mode: object = chroma or brightness above the workspace border's
    # auto_quantile + auto_margin (segmentation.auto_mask, ring_thresholds).
    auto_quantile: float = 0.99
    auto_margin: float = 30.0
    use_depth: bool = True  # a depth image sets the face distance (median under the mask)

    def __post_init__(self) -> None:
        if self.roi_mm and len(self.roi_mm) != 4:
            raise ValueError(f"roi_mm needs (x_min, x_max, y_min, y_max), got {self.roi_mm}")
        if self.roi_mm and not (
            self.roi_mm[0] < self.roi_mm[1] and self.roi_mm[2] < self.roi_mm[3]
        ):
            raise ValueError(f"roi_mm needs x_min < x_max and y_min < y_max, got {self.roi_mm}")
        if not self.object_hsv and self.mode == "color":
            raise ValueError("mode 'color' needs at least one object_hsv range")
        for name in ("epsilon_mm", "min_area_mm2", "track_margin_mm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.ambiguity_ratio <= 1:
            raise ValueError(f"ambiguity_ratio must be in (0, 1], got {self.ambiguity_ratio}")
        if not self.contact_tie_mm >= 0:
            raise ValueError(f"contact_tie_mm must be >= 0, got {self.contact_tie_mm}")
        if not (math.isfinite(self.contact_keep_factor) and self.contact_keep_factor >= 1):
            raise ValueError(
                f"contact_keep_factor must be finite and >= 1, got {self.contact_keep_factor}"
            )


class _EdgeGaps:
    """The contact analysis's `edge_gap` for one frame (contacts.tied_indices): how much
    further out hull vertex i lies than j (toward its belt), mm, on the sub-pixel edge
    between them (perception.subpixel). The edge's line is found in the image; its ends,
    at the rows of the two vertices, are mapped onto the face plane and compared in hand
    X, so a camera rolled against the hand (an edge flat on the belt slanted in the
    image) reads right.

    Only for an edge between two corners (a straight side): between the vertices of a
    curve the contact is refined on the outline anyway (contacts.refine_contact). Rows
    near the marker (its mask grown by 1 px for its anti-aliased rim) are left out.
    Each edge is measured once a frame: the tie and the hysteresis's wider band ask for
    the same edges."""

    def __init__(
        self,
        crop: np.ndarray,
        marker_mask: np.ndarray,
        offset: tuple[int, int],
        hull_mm: np.ndarray,
        hull_px: np.ndarray,
        proj: Projection,
        corner_rad: float,
    ) -> None:
        self.crop, self.marker_mask, self.offset = crop, marker_mask, np.asarray(offset, float)
        self.hull_mm, self.hull_px, self.proj = hull_mm, hull_px, proj
        self.corner_rad = corner_rad
        # the sign of du/dX (R's first row is the hand X axis in camera coordinates): which
        # way in the image is outward from each contact, for a camera not rolled by 90 deg
        self.u_per_x = 1.0 if proj.R[0, 0] >= 0 else -1.0
        self._exclude: np.ndarray | None = None
        self._memo: dict[tuple[ct.Side, int, int], float | None] = {}

    def gap_mm(self, side: ct.Side, i: int, j: int) -> float | None:
        key = (side, i, j)
        if key not in self._memo:
            self._memo[key] = self._measure(i, j, 1.0 if side == "right" else -1.0)
        return self._memo[key]

    def _measure(self, i: int, j: int, side_x: float) -> float | None:
        """`side_x`: +1 for the right contact (greatest X), -1 for the left."""
        outward_u = side_x * self.u_per_x  # the image direction away from the object
        h = self.hull_mm
        if min(ct.turning_angle(h, i), ct.turning_angle(h, j)) < self.corner_rad:
            return None
        if self._exclude is None:
            grown = cv2.dilate(self.marker_mask, np.ones((3, 3), np.uint8))
            self._exclude = grown.astype(bool)
        a = self.hull_px[i] - self.offset
        b = self.hull_px[j] - self.offset
        line = subpixel.edge_line_px(self.crop, a, b, outward_u, self._exclude)
        if line is None:
            return None
        m, c = line
        ends = np.array([[m * a[1] + c, a[1]], [m * b[1] + c, b[1]]]) + self.offset
        xa, xb = self.proj.px_to_mm(ends)[:, 0]
        return float(side_x * (xa - xb))


class InputError(ValueError):
    """An input that cannot be processed; the text becomes `reason`."""


def image_array(img: Image, encoding: str) -> np.ndarray:
    """A zero-copy numpy view of `img` (H, W, C) or (H, W), checking the encoding."""
    if img.encoding != encoding:
        raise InputError(f"expected a {encoding} image, got {img.encoding}")
    dtype, ch = {"bgr8": (np.uint8, 3), "mono8": (np.uint8, 1), "z16": (np.dtype("<u2"), 1)}[
        encoding
    ]
    item = np.dtype(dtype).itemsize
    if img.step % item:
        raise InputError(f"row step {img.step} is not a multiple of the pixel size {item}")
    rows = np.frombuffer(img.data, dtype=dtype).reshape(img.height, img.step // item)
    a = rows[:, : img.width * ch]
    return a.reshape(img.height, img.width, ch) if ch > 1 else a


def _pts(a: np.ndarray) -> list[tuple[float, float]]:
    # zip builds the tuples in C: 0.4-0.7x the time of map(tuple, rows) on a contour
    return list(zip(*np.asarray(a, dtype=np.float64).T.tolist(), strict=True))


def _pt(a) -> tuple[float, float]:
    return (float(a[0]), float(a[1]))


def not_found(header: Header, reason: str, theta: float = 0.0) -> ObjectObservation:
    """The observation of a frame without a usable object: found=False and why."""
    return ObjectObservation(header=header, found=False, reason=reason, theta_rad=theta)


class Perception:
    """The stateful part of perception: unwrapping history, the tracking window, the
    contacts' tie hysteresis (contacts.ContactTracker) and the projection cache.
    Everything else is the pure functions it calls."""

    def __init__(self, params: PerceptionParams | None = None, hand: HandConfig | None = None):
        self.params = params or PerceptionParams()
        self.hand = hand or load_hand()
        self._proj_key: CameraInfo | None = None
        self._proj: Projection | None = None
        self._roi: Window | None = None  # the workspace in pixels, with the projection
        self.last_projection: Projection | None = None  # of the last step (the overlay's)
        p = self.params
        self._contacts = ct.ContactTracker(
            p.direction, p.contact_tie_mm, math.radians(p.corner_turn_deg), p.contact_keep_factor
        )
        self.reset()

    def reset(self) -> None:
        """Forget the unwrapping history, the tracking window and last frame's contacts
        (a new trial)."""
        self._theta: float | None = None
        self._window: Window | None = None
        self._contacts.reset()

    # -- helpers -----------------------------------------------------------------------------
    def _nominal_projection(self, info: CameraInfo) -> Projection:
        if self._proj is None or self._proj_key != info:
            self._proj = projection_from_info(info)
            self._proj_key = info
            self._roi = self._roi_window(self._proj, info.width, info.height)
        return self._proj

    def _roi_window(self, proj: Projection, w: int, h: int) -> Window:
        p = self.params
        if p.roi_mm:
            x0, x1, y0, y1 = p.roi_mm
        else:
            g, m = self.hand.geometry, p.roi_margin_mm
            x0, x1 = -g.max_width_mm / 2 - m, g.max_width_mm / 2 + m
            y0, y1 = g.belt_top_y_mm - g.belt_length_mm - m, g.belt_top_y_mm + m
        corners = proj.mm_to_px(np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]]))
        u0, v0 = np.floor(corners.min(axis=0)).astype(int)
        u1, v1 = np.ceil(corners.max(axis=0)).astype(int) + 1
        win = (max(0, u0), max(0, v0), min(w, u1), min(h, v1))
        if win[2] - win[0] < 8 or win[3] - win[1] < 8:
            raise InputError(
                f"region of interest {p.roi_mm or 'from the hand'} is outside the image"
            )
        return win

    @property
    def search_window(self) -> Window | None:
        """Where the next frame is segmented: the tracking window, or the whole workspace
        (None before the first frame's camera info). The perception bench times the
        segmentation of this window alone, the part of a frame that scales with pixels."""
        if self.params.track and self._window is not None:
            return self._window
        return self._roi

    def segment(
        self, bgr: np.ndarray, win: Window
    ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, AutoThresholds] | None, Blob]:
        """(object mask, marker mask, automatic mode's (chroma, thresholds) or None, the
        object's outer contour) of the window `win` of the BGR frame `bgr`: the part of a
        frame that scales with the window's pixels, which the perception bench also times
        alone. Automatic mode learns the background on the workspace's border ring, not
        the window's (segmentation.ring_thresholds), so a tracking window gives the mask
        the whole workspace would. Needs the projection of a first step (the minimum area
        is in mm, the workspace in pixels); raises SegmentationError."""
        if self._proj is None or self._roi is None:
            raise RuntimeError("segment() needs a first step's camera info (the projection)")
        (x0, y0, x1, y1), (rx0, ry0, rx1, ry1) = win, self._roi
        obj, marker, auto = self._masks(bgr[y0:y1, x0:x1], bgr[ry0:ry1, rx0:rx1])
        min_area_px = self.params.min_area_mm2 / self._proj.mm_per_px**2
        return obj, marker, auto, object_contour(obj, min_area_px, self.params.ambiguity_ratio)

    def _masks(
        self, crop: np.ndarray, workspace: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, AutoThresholds] | None]:
        """(object mask, marker mask, automatic mode's (chroma, thresholds) or None) of a
        BGR crop of the frame, whose `workspace` (BGR) the automatic mode learns on."""
        p = self.params
        hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
        marker = hsv_mask(hsv, p.marker_hsv)
        if p.mode == "color":
            return cv2.bitwise_or(hsv_mask(hsv, p.object_hsv), marker), marker, None
        th = ring_thresholds(workspace, quantile=p.auto_quantile, margin=p.auto_margin)
        cv = chroma_value(hsv)
        obj, th = auto_mask(crop, hsv, cv=cv, th=th)
        return obj, marker, (cv[0], th)

    # -- the frame -----------------------------------------------------------------------------
    def step(
        self, color: Image, info: CameraInfo | None, depth: Image | None = None
    ) -> ObjectObservation:
        """The observation of one colour frame; never raises on bad input (found=False)."""
        t0 = time.perf_counter()
        try:
            obs = self._step(color, info, depth)
        except (InputError, SegmentationError, ProjectionError, ct.ContactError) as exc:
            obs = self._lost(color.header, str(exc))
        except Exception as exc:  # a bug must not kill the node: report it in the message
            obs = self._lost(color.header, f"internal error: {type(exc).__name__}: {exc}")
        obs.processing_ms = (time.perf_counter() - t0) * 1e3
        return obs

    def _lost(self, header: Header, reason: str) -> ObjectObservation:
        """Not found: the next frame searches the whole workspace, and no contact is kept
        across the gap (the object may have moved any way meanwhile)."""
        self._window = None
        self._contacts.reset()
        return not_found(header, reason, self._theta or 0.0)

    def _step(
        self, color: Image, info: CameraInfo | None, depth: Image | None
    ) -> ObjectObservation:
        p = self.params
        if info is None:
            raise InputError("no camera info received yet")
        if (color.width, color.height) != (info.width, info.height):
            raise InputError(
                f"image is {color.width}x{color.height}, "
                f"camera info says {info.width}x{info.height}"
            )
        bgr = image_array(color, "bgr8")
        proj = self._nominal_projection(info)
        px2 = proj.mm_per_px**2

        win = self.search_window
        while True:
            x0, y0, x1, y1 = win
            try:
                obj_mask, marker_mask, auto, blob = self.segment(bgr, win)
                if blob.touches_border:
                    raise SegmentationError("object touches the border of the region of interest")
                break
            except SegmentationError:
                if win == self._roi:
                    raise
                win = self._roi  # the tracking window lost or cut the object: whole workspace

        offset = np.array([x0, y0], dtype=np.int32)
        contour_px = blob.contour + offset  # (N, 2) int32, full-image pixels

        if depth is not None and p.use_depth:
            proj = self._depth_projection(info, depth, obj_mask, win, proj)
        self.last_projection = proj
        mm_px = proj.mm_per_px

        # Centroid c_pos of the region enclosed by the contour, in hand mm (moments of the
        # contour mapped to mm, exact for a tilted camera too).
        contour_mm = proj.px_to_mm(contour_px)
        c_mm, _ = polygon_centroid(contour_mm)
        c_px, _ = polygon_centroid(contour_px)
        if auto is not None:
            # automatic mode: the centroid of the half-covered region (segmentation.
            # half_coverage_contour), in the object's box plus 2 px
            chroma_win, th = auto
            bx, by, bw, bh = cv2.boundingRect(blob.contour)
            ox, oy = max(0, bx - 2), max(0, by - 2)
            box = np.s_[oy : by + bh + 2, ox : bx + bw + 2]
            c_half = half_coverage_contour(
                chroma_win[box], obj_mask[box], marker_mask[box], th, p.auto_margin, blob.area_px
            )
            if c_half is not None:
                c_half = c_half + offset + np.array([ox, oy], dtype=np.int32)
                c_mm, _ = polygon_centroid(proj.px_to_mm(c_half))
                c_px, _ = polygon_centroid(c_half)

        # Douglas-Peucker in pixels (integer contour, fast), tolerance from mm; hull.
        poly_px = douglas_peucker(contour_px, p.epsilon_mm / mm_px)
        h_idx = convex_hull_indices(poly_px)
        if h_idx.size < 3:
            raise SegmentationError(f"degenerate object outline ({h_idx.size} hull vertices)")
        hull_px = poly_px[h_idx].astype(np.float64)
        hull_mm = proj.px_to_mm(hull_px)
        order = np.arange(len(hull_mm))
        order, hull_mm = ccw_in_hand(order, hull_mm)
        hull_px = hull_px[order]

        # Orientation from the marker, inside the object's box.
        bx, by, bw, bh = cv2.boundingRect(blob.contour)
        mk = blob_centroid(
            np.ascontiguousarray(marker_mask[by : by + bh, bx : bx + bw]),
            p.marker_min_area_mm2 / px2,
        )
        reason = ""
        marker_found = False
        marker_px = (0.0, 0.0)
        if mk is not None:
            m_px = (mk[0] + bx + x0, mk[1] + by + y0)
            if cv2.pointPolygonTest(contour_px.reshape(-1, 1, 2), m_px, False) >= 0:
                m_mm = proj.px_to_mm(np.array([m_px]))[0]
                raw = ori.marker_angle(c_mm, (float(m_mm[0]), float(m_mm[1])))
                self._theta = ori.unwrap_angle(self._theta, raw)
                marker_found, marker_px = True, _pt(m_px)
        if not marker_found:
            reason = "marker not found: orientation held at its last value"

        # Contacts: hull vertices at the extreme X, ties decided on the sub-pixel edge and
        # held by the hysteresis (carried in the object's frame: after the orientation),
        # refined onto the touching outline, pushed out to the true edge; then next
        # contacts and beta (contacts.py).
        corner_rad = math.radians(p.corner_turn_deg)
        gaps = _EdgeGaps(
            bgr[y0:y1, x0:x1], marker_mask, (x0, y0), hull_mm, hull_px, proj, corner_rad
        )
        left, right = self._contacts.step(
            hull_mm,
            contour_mm,
            c_mm,
            self._theta if self._theta is not None else 0.0,
            edge_gap=gaps.gap_mm,
            slack_mm=2 * mm_px,  # the two corner pixels' quantisation
            edge_offset_mm=p.edge_offset_px * mm_px,
        )
        contacts = ct.Contacts.of_sides(left, right)
        pcl_px, pcr_px, c_rot_px = proj.mm_to_px(
            np.array([contacts.left, contacts.right, contacts.rot_center])
        )

        # Track: next frame searches the object's box plus a margin.
        mg = int(math.ceil(p.track_margin_mm / mm_px))
        X, Y = bx + x0, by + y0
        rx0, ry0, rx1, ry1 = self._roi
        self._window = (
            max(rx0, X - mg),
            max(ry0, Y - mg),
            min(rx1, X + bw + mg),
            min(ry1, Y + bh + mg),
        )

        simple_px = douglas_peucker(contour_px, p.contour_epsilon_px)
        simple_mm = proj.px_to_mm(simple_px)
        return ObjectObservation(
            header=color.header,
            found=True,
            reason=reason,
            marker_found=marker_found,
            contour_px=_pts(simple_px),
            contour_mm=_pts(simple_mm),
            hull_px=_pts(hull_px),
            hull_mm=_pts(hull_mm),
            centroid_px=_pt(c_px),
            centroid_mm=_pt(c_mm),
            contact_left_px=_pt(pcl_px),
            contact_right_px=_pt(pcr_px),
            next_left_px=_pt(hull_px[left.next_index]),
            next_right_px=_pt(hull_px[right.next_index]),
            rot_center_px=_pt(c_rot_px),
            marker_px=marker_px,
            **contacts.observation_fields(),
            theta_rad=self._theta if self._theta is not None else 0.0,
        )

    def _depth_projection(
        self, info: CameraInfo, depth: Image, mask: np.ndarray, win: Window, nominal: Projection
    ) -> Projection:
        """The projection with the face distance measured in the depth image (median depth
        under the object's mask); the nominal one if the depth image is unusable."""
        if (depth.width, depth.height) != (info.width, info.height) or depth.encoding != "z16":
            return nominal
        x0, y0, x1, y1 = win
        d = image_array(depth, "z16")[y0:y1, x0:x1]
        # Erode: the outline's depth mixes face and background.
        inner = cv2.erode(mask, np.ones((3, 3), np.uint8))
        dist = plane_distance_from_depth(d.astype(np.float32) * (info.depth_scale_m * 1e3), inner)
        if dist is None:
            return nominal
        return projection_from_info(info, dist)
