"""The overlay: the paper's Fig. 8 drawn on the camera frame, what a person watches to see
what the robot sees (topic perception.overlay, recorded like any other, and the frames of
`beltgrip export --format mp4`: this module is the one drawer of both).

Colours follow Fig. 8: contour pale blue, hull green, centroid yellow, left contact blue,
right contact pink (next contacts dotted in the same colours), rotation centre black,
beta arcs orange, the rotation direction as a white arc arrow. With a ControllerState the
predicted contour (eq. (3)) is drawn in magenta and the predicted contacts and centroid
as magenta crosses. The legend in the frame's lower left corner says the same, drawn with
the same primitives, so a viewer of the video needs no docstring.

Captions are drawn once, in white, on an opaque dark panel. An outline made by drawing the
text twice (thick black, then thin white) relies on both thicknesses advancing alike; from
OpenCV 5 they do not, and the two copies drift apart along the line (issue 19).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np

from beltgrip.perception.pipeline import image_array
from beltgrip.perception.projection import Projection, ProjectionError
from beltgrip.schemas.messages import ControllerState, Image, ObjectObservation

PALE_BLUE = (230, 216, 173)
GREEN = (0, 200, 0)
YELLOW = (0, 255, 255)
BLUE = (255, 64, 0)
PINK = (180, 105, 255)
BLACK = (0, 0, 0)
WHITE = (255, 255, 255)
ORANGE = (0, 165, 255)
MAGENTA = (255, 0, 255)
RED = (0, 0, 255)
_SHIFT = 4  # sub-pixel drawing: coordinates x 16
_S = 1 << _SHIFT


def _i(p: Sequence[float]) -> tuple[int, int]:
    return (int(round(p[0] * _S)), int(round(p[1] * _S)))


def _poly(img: np.ndarray, pts, color, closed: bool = True, thickness: int = 1) -> None:
    if len(pts) < 2:
        return
    a = np.round(np.asarray(pts, dtype=np.float64) * _S).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(img, [a], closed, color, thickness, cv2.LINE_AA, _SHIFT)


def _dot(img: np.ndarray, p, color, r: int = 5, rim=BLACK) -> None:
    cv2.circle(img, _i(p), r * _S, color, -1, cv2.LINE_AA, _SHIFT)
    cv2.circle(img, _i(p), r * _S, rim, 1, cv2.LINE_AA, _SHIFT)


def _dotted_circle(img: np.ndarray, p, color, r: int = 8) -> None:
    c = (int(round(p[0])), int(round(p[1])))
    for a in range(0, 360, 40):
        cv2.ellipse(img, c, (r, r), 0, a, a + 20, color, 2, cv2.LINE_AA)


def _cross(img: np.ndarray, p, color, r: int = 6) -> None:
    x, y = p
    cv2.line(img, _i((x - r, y - r)), _i((x + r, y + r)), color, 1, cv2.LINE_AA, _SHIFT)
    cv2.line(img, _i((x - r, y + r)), _i((x + r, y - r)), color, 1, cv2.LINE_AA, _SHIFT)


BETA_ARC_R = 22  # px: the radius of a contact's beta arc


def beta_arc(
    pc: Sequence[float], pn: Sequence[float], beta_rad: float, s: int, r: float = BETA_ARC_R
) -> tuple[float, float, tuple[float, float]] | None:
    """The geometry of beta at contact p_c: the image angles (degrees, OpenCV's: from +u
    toward +v) of the line p_c -> p_n and of where that edge will lie on the belt, turned
    through beta in the rotation direction `s` (+1 CCW), and the end of the belt line.
    None when p_c = p_n or beta is not finite. The one geometry of the video's arc and of
    the live view's (beltgrip/live/annotations.py)."""
    du, dv = pn[0] - pc[0], pn[1] - pc[1]
    if (du == 0 and dv == 0) or not math.isfinite(beta_rad):
        return None
    a_line = math.degrees(math.atan2(dv, du))
    # CCW seen from the camera is CCW on screen, i.e. a decreasing image angle
    a_belt = a_line - s * math.degrees(beta_rad)
    a = math.radians(a_belt)
    end_belt = (pc[0] + 1.6 * r * math.cos(a), pc[1] + 1.6 * r * math.sin(a))
    return a_line, a_belt, end_belt


def _beta_arc(img: np.ndarray, pc, pn, beta_rad: float, s: int, r: int = BETA_ARC_R) -> None:
    """Orange arc at p_c from the line p_c -> p_n through beta, in the rotation direction
    `s` (+1 CCW), to where that edge will lie on the belt; plus both lines. beta is the
    observation's own (perception/contacts.py, up to 180 deg), so the arc shows the
    angle the text gives: drawn from the nearest vertical it folded angles over 90 deg."""
    geo = beta_arc(pc, pn, beta_rad, s, r)
    if geo is None:
        return
    a_line, a_belt, end_belt = geo
    c = (int(round(pc[0])), int(round(pc[1])))
    cv2.ellipse(img, c, (r, r), 0, min(a_line, a_belt), max(a_line, a_belt), ORANGE, 2, cv2.LINE_AA)
    cv2.line(img, _i(pc), _i(end_belt), ORANGE, 1, cv2.LINE_AA, _SHIFT)
    cv2.line(img, _i(pc), _i(pn), ORANGE, 1, cv2.LINE_AA, _SHIFT)


def _rotation_arrow(img: np.ndarray, center, direction: str, r: int = 30) -> None:
    """White arc arrow around c_rot; counter-clockwise seen from the camera is
    counter-clockwise in the image too (the image flips Y and so does 'seen')."""
    c = (int(round(center[0])), int(round(center[1])))
    # Image angles run clockwise on screen; CCW on screen = decreasing image angle.
    start, end = (200.0, -60.0) if direction == "ccw" else (-20.0, 240.0)
    cv2.ellipse(img, c, (r, r), 0, min(start, end), max(start, end), WHITE, 2, cv2.LINE_AA)
    a = math.radians(end)
    tip = (center[0] + r * math.cos(a), center[1] + r * math.sin(a))
    tangent = -1.0 if direction == "ccw" else 1.0  # sense of travel in image angle
    t = (-math.sin(a) * tangent, math.cos(a) * tangent)
    n = (math.cos(a), math.sin(a))
    for s in (1, -1):
        base = (tip[0] - 8 * t[0] + s * 5 * n[0], tip[1] - 8 * t[1] + s * 5 * n[1])
        cv2.line(img, _i(tip), _i(base), WHITE, 2, cv2.LINE_AA, _SHIFT)


Color = tuple[int, int, int]
FONT = cv2.FONT_HERSHEY_SIMPLEX
PANEL = (40, 40, 40)  # under every caption: white and red read on it over any scene
_PAD = 4


def caption(img: np.ndarray, lines: Sequence[tuple[str, Color]], org: tuple[int, int]) -> None:
    """`lines` (text, colour) on an opaque dark panel whose top left corner is `org`, each
    text drawn once with thickness 1: one rendering of the glyphs, so nothing can drift
    apart whatever OpenCV's text metrics are (the panel, not an outline, gives contrast).
    Clipped to the image; nothing drawn for no lines."""
    if not lines:
        return
    sizes = [cv2.getTextSize(t, FONT, 0.5, 1) for t, _ in lines]
    line_h = max(h + base for (_, h), base in sizes) + _PAD
    x0, y0 = org
    x1 = x0 + max(w for (w, _), _ in sizes) + 2 * _PAD
    y1 = y0 + len(lines) * line_h + _PAD
    img[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = PANEL
    for k, ((text, color), ((_, h), _)) in enumerate(zip(lines, sizes, strict=True)):
        org_k = (x0 + _PAD, y0 + _PAD + k * line_h + h)
        cv2.putText(img, text, org_k, FONT, 0.5, color, 1, cv2.LINE_AA)


_LEGEND_ROWS = (
    "contour",
    "hull",
    "contacts: left, right",
    "next contacts",
    "beta (contact to next)",
    "centroid, to marker",
    "rotation centre",
    "predicted contour (eq. 3)",
)
_SWATCH = 34  # px of the symbol column
_ROW = 16  # px per legend row


@lru_cache(maxsize=1)
def _legend_panel() -> np.ndarray:
    """The legend as a BGR tile, drawn once (the overlay runs at the camera's rate): each
    row's symbol drawn by the same function and colour that draws it in the scene."""
    w = max(cv2.getTextSize(t, FONT, 0.4, 1)[0][0] for t in _LEGEND_ROWS) + _SWATCH + 3 * _PAD
    tile = np.empty((len(_LEGEND_ROWS) * _ROW + 2 * _PAD, w, 3), np.uint8)
    tile[:] = PANEL
    for k, text in enumerate(_LEGEND_ROWS):
        y = _PAD + k * _ROW + _ROW / 2
        a, b, m = (_PAD + 2.0, y), (_PAD + _SWATCH - 2.0, y), (_PAD + _SWATCH / 2, y)
        left, right = (_PAD + 7.0, y), (_PAD + _SWATCH - 7.0, y)
        if k == 0:
            _poly(tile, [a, b], PALE_BLUE, closed=False, thickness=2)
        elif k == 1:
            _poly(tile, [a, b], GREEN, closed=False)
        elif k == 2:
            _dot(tile, left, BLUE, r=4)
            _dot(tile, right, PINK, r=4)
        elif k == 3:
            _dotted_circle(tile, left, BLUE, r=6)
            _dotted_circle(tile, right, PINK, r=6)
        elif k == 4:
            _beta_arc(tile, (a[0], y + 5), (b[0], y + 5), math.radians(35), 1, r=14)
        elif k == 5:
            cv2.line(tile, _i(m), _i(b), YELLOW, 1, cv2.LINE_AA, _SHIFT)
            _dot(tile, m, YELLOW, r=4)
        elif k == 6:
            _dot(tile, m, BLACK, r=4, rim=WHITE)
        else:
            _poly(tile, [a, (m[0], y - 4), b], MAGENTA, closed=False)
            _cross(tile, m, MAGENTA, r=4)
        org = (_PAD * 2 + _SWATCH, int(y + 4))
        cv2.putText(tile, text, org, FONT, 0.4, WHITE, 1, cv2.LINE_AA)
    return tile


def legend(img: np.ndarray) -> None:
    """The legend in the lower left corner (left of the belts in the simulated camera);
    left out of an image too small to hold it."""
    tile = _legend_panel()
    th, tw = tile.shape[:2]
    h, w = img.shape[:2]
    if h < th + 2 * _PAD or w < tw + 2 * _PAD:
        return
    img[h - th - _PAD : h - _PAD, _PAD : _PAD + tw] = tile


class Fig8:
    """Fig. 8 over the frames of one run (make a new one per run).

    It keeps the run's first measured orientation and shows theta as turned since then,
    the way the controller (theta_reference "start"), the demo's summary and its plot
    count it: the raw camera angle (-44.9 to 314.1 deg in one run) read as a different
    number from the summary's 359.1 deg (issue 19)."""

    def __init__(self, direction: str = "ccw") -> None:
        self.direction = direction
        self.theta0_rad: float | None = None

    def observe(self, obs: ObjectObservation) -> None:
        """Take the run's start orientation from the first frame whose marker is seen
        (draw() calls it; so does the live view, which draws no pixels)."""
        if obs.found and obs.marker_found and self.theta0_rad is None:
            self.theta0_rad = obs.theta_rad

    def lines(
        self, obs: ObjectObservation, ctrl: ControllerState | None = None
    ) -> list[tuple[str, Color]]:
        """The caption's lines (text, colour) for one frame."""
        out: list[tuple[str, Color]] = []
        if obs.found:
            turned = (
                "   ---  "
                if self.theta0_rad is None
                else f"{math.degrees(obs.theta_rad - self.theta0_rad):+8.1f}"
            )
            out.append(
                (
                    f"turned {turned} deg from start"
                    f"   beta_l {math.degrees(obs.beta_left_rad):5.1f}"
                    f"  beta_r {math.degrees(obs.beta_right_rad):5.1f} deg",
                    WHITE,
                )
            )
        if obs.reason:
            out.append((obs.reason[:100], WHITE if obs.found else RED))
        if ctrl is not None:
            out.append(
                (
                    f"{ctrl.method} {ctrl.phase}"
                    f"  dtheta^ {math.degrees(ctrl.dtheta_hat_rad):.2f} deg",
                    WHITE,
                )
            )
        return out

    def draw(
        self,
        bgr: np.ndarray,
        obs: ObjectObservation,
        ctrl: ControllerState | None = None,
        proj: Projection | None = None,
    ) -> np.ndarray:
        """A BGR copy of `bgr` (mono is made BGR) with Fig. 8, the caption and the legend.
        Without a projection the prediction, which is in mm, is not drawn."""
        img = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR) if bgr.ndim == 2 else bgr.copy()
        self.observe(obs)
        if obs.found:
            _poly(img, obs.contour_px, PALE_BLUE, thickness=2)
            _poly(img, obs.hull_px, GREEN, thickness=1)
            s = 1 if self.direction == "ccw" else -1
            _beta_arc(img, obs.contact_left_px, obs.next_left_px, obs.beta_left_rad, s)
            _beta_arc(img, obs.contact_right_px, obs.next_right_px, obs.beta_right_rad, s)
            _dotted_circle(img, obs.next_left_px, BLUE)
            _dotted_circle(img, obs.next_right_px, PINK)
            _dot(img, obs.contact_left_px, BLUE)
            _dot(img, obs.contact_right_px, PINK)
            _rotation_arrow(img, obs.rot_center_px, self.direction)
            _dot(img, obs.rot_center_px, BLACK, r=4, rim=WHITE)
            _dot(img, obs.centroid_px, YELLOW)
            if obs.marker_found:
                cv2.line(
                    img, _i(obs.centroid_px), _i(obs.marker_px), YELLOW, 1, cv2.LINE_AA, _SHIFT
                )
        if ctrl is not None and proj is not None:
            try:
                if ctrl.predicted_contour_mm:
                    _poly(img, proj.mm_to_px(np.array(ctrl.predicted_contour_mm)), MAGENTA)
                for p in (
                    ctrl.predicted_contact_left_mm,
                    ctrl.predicted_contact_right_mm,
                    ctrl.predicted_centroid_mm,
                ):
                    _cross(img, proj.mm_to_px(np.array([p]))[0], MAGENTA)
            except ProjectionError:
                pass  # a prediction behind the camera is not drawable; the rest still is
        caption(img, self.lines(obs, ctrl), (_PAD, _PAD))
        legend(img)
        return img

    def image(
        self,
        color: Image,
        obs: ObjectObservation,
        ctrl: ControllerState | None,
        proj: Projection | None,
    ) -> Image:
        """draw() of a camera Image, as a bgr8 Image with the frame's header."""
        img = np.ascontiguousarray(self.draw(image_array(color, "bgr8"), obs, ctrl, proj))
        h, w = img.shape[:2]
        return Image(
            header=color.header, width=w, height=h, encoding="bgr8", step=w * 3, data=img.tobytes()
        )
