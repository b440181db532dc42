"""The paper's Fig. 8 as `foxglove.ImageAnnotations` on the camera image.

What the video's overlay draws into the pixels (beltgrip/perception/overlay.py), sent as
shapes that Foxglove's Image panel draws over the JPEG: contour, hull, contacts, next
contacts, beta at each contact, centroid and its line to the marker, rotation centre,
the controller's predicted contour and contacts (eq. (3)), and the overlay's caption. The
colours, the beta geometry and the caption's text are the overlay's own, so the live view
and the video agree. The annotations carry the frame's stamp, which is the image's, so
Foxglove pairs each with its image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from beltgrip.live import foxglove_schemas as fs
from beltgrip.live.primitives import CLEAR, Json, px, rgba, time_of
from beltgrip.perception import overlay as ov
from beltgrip.perception.projection import Projection, ProjectionError
from beltgrip.schemas.messages import ControllerState, ObjectObservation

CAPTION_FONT_PX = 13.0
CAPTION_LINE_PX = 18.0


def _points(ts: Json, kind: int, pts: Sequence[Json], bgr: Sequence[int], thickness: float) -> Json:
    return {
        "timestamp": ts,
        "type": kind,
        "points": list(pts),
        "outline_color": rgba(bgr),
        "outline_colors": [],
        "fill_color": CLEAR,
        "thickness": float(thickness),
        "metadata": [],
    }


def _circle(
    ts: Json,
    p: Sequence[float],
    diameter: float,
    fill: Sequence[int] | None,
    outline: Sequence[int],
    thickness: float = 1.0,
) -> Json:
    return {
        "timestamp": ts,
        "position": px(p),
        "diameter": float(diameter),
        "thickness": float(thickness),
        "fill_color": rgba(fill) if fill is not None else CLEAR,
        "outline_color": rgba(outline),
        "metadata": [],
    }


def _text(ts: Json, x: float, y: float, text: str, bgr: Sequence[int]) -> Json:
    return {
        "timestamp": ts,
        "position": {"x": float(x), "y": float(y)},
        "text": text,
        "font_size": CAPTION_FONT_PX,
        "text_color": rgba(bgr),
        "background_color": rgba(ov.PANEL, 0.85),
        "metadata": [],
    }


def _beta(ts: Json, pc: Sequence[float], pn: Sequence[float], beta: float, s: int) -> list[Json]:
    """Beta at one contact, as the overlay draws it: the arc through beta (a polyline of
    5-degree steps) and the two lines from the contact."""
    geo = ov.beta_arc(pc, pn, beta, s)
    if geo is None:
        return []
    a_line, a_belt, end = geo
    n = max(2, int(abs(a_belt - a_line) / 5) + 2)
    arc = [
        px((pc[0] + ov.BETA_ARC_R * math.cos(a), pc[1] + ov.BETA_ARC_R * math.sin(a)))
        for a in np.radians(np.linspace(a_line, a_belt, n))
    ]
    return [
        _points(ts, fs.LINE_STRIP, arc, ov.ORANGE, 2),
        _points(ts, fs.LINE_LIST, [px(pc), px(end), px(pc), px(pn)], ov.ORANGE, 1),
    ]


def _cross(p: Sequence[float], r: float = 6.0) -> list[Json]:
    x, y = p
    return [px((x - r, y - r)), px((x + r, y + r)), px((x - r, y + r)), px((x + r, y - r))]


def overlay_annotations(
    obs: ObjectObservation,
    ctrl: ControllerState | None,
    proj: Projection | None,
    fig8: ov.Fig8,
) -> Json:
    """Fig. 8 of one frame as a `foxglove.ImageAnnotations` JSON document.

    `fig8` is the run's overlay state (its start orientation, for the caption's "turned"
    and the rotation direction); `ctrl` the newest controller state (its prediction, in
    mm, needs the projection `proj` to reach the image; without one it is left out, as
    in the video). A not-found frame gets the caption alone, its reason in red."""
    fig8.observe(obs)
    ts = time_of(obs.header.stamp_ns)
    points: list[Json] = []
    circles: list[Json] = []
    if obs.found:
        s = 1 if fig8.direction == "ccw" else -1
        contour = [px(p) for p in obs.contour_px]
        if len(contour) >= 2:
            points.append(_points(ts, fs.LINE_LOOP, contour, ov.PALE_BLUE, 2))
        hull = [px(p) for p in obs.hull_px]
        if len(hull) >= 2:
            points.append(_points(ts, fs.LINE_LOOP, hull, ov.GREEN, 1))
        points += _beta(ts, obs.contact_left_px, obs.next_left_px, obs.beta_left_rad, s)
        points += _beta(ts, obs.contact_right_px, obs.next_right_px, obs.beta_right_rad, s)
        circles += [
            _circle(ts, obs.next_left_px, 16, None, ov.BLUE, 2),
            _circle(ts, obs.next_right_px, 16, None, ov.PINK, 2),
            _circle(ts, obs.contact_left_px, 10, ov.BLUE, ov.BLACK),
            _circle(ts, obs.contact_right_px, 10, ov.PINK, ov.BLACK),
            _circle(ts, obs.rot_center_px, 8, ov.BLACK, ov.WHITE),
            _circle(ts, obs.centroid_px, 10, ov.YELLOW, ov.BLACK),
        ]
        if obs.marker_found:
            line = [px(obs.centroid_px), px(obs.marker_px)]
            points.append(_points(ts, fs.LINE_LIST, line, ov.YELLOW, 1))
    if ctrl is not None and proj is not None:
        points += _prediction(ts, ctrl, proj)
    texts = [
        _text(ts, 8.0, CAPTION_LINE_PX * (k + 1), text, colour)
        for k, (text, colour) in enumerate(fig8.lines(obs, ctrl))
    ]
    return {"timestamp": ts, "circles": circles, "points": points, "texts": texts, "metadata": []}


def _prediction(ts: Json, ctrl: ControllerState, proj: Projection) -> list[Json]:
    """The predicted contour (magenta) and the predicted contacts and centroid (magenta
    crosses), projected onto the image; nothing for a prediction behind the camera."""
    out: list[Json] = []
    try:
        if len(ctrl.predicted_contour_mm) >= 2:
            uv = proj.mm_to_px(np.array(ctrl.predicted_contour_mm))
            out.append(_points(ts, fs.LINE_LOOP, [px(p) for p in uv], ov.MAGENTA, 1))
        marks = [
            ctrl.predicted_contact_left_mm,
            ctrl.predicted_contact_right_mm,
            ctrl.predicted_centroid_mm,
        ]
        crosses: list[Any] = []
        for p in proj.mm_to_px(np.array(marks)):
            crosses += _cross(p)
        out.append(_points(ts, fs.LINE_LIST, crosses, ov.MAGENTA, 1))
    except ProjectionError:
        return out
    return out
