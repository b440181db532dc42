"""Perception.step on bad input, the overlay, and accuracy against the simulator's truth."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from beltgrip.bench.perception_accuracy import run_sample
from beltgrip.hand import load_hand
from beltgrip.perception import synthetic as syn
from beltgrip.perception.overlay import BLUE, GREEN, MAGENTA, ORANGE, PINK, YELLOW, Fig8
from beltgrip.perception.pipeline import Perception, PerceptionParams
from beltgrip.schemas.messages import ControllerState, Header, Image
from beltgrip.sim.objects import sample

HAND = load_hand()


def _img(a: np.ndarray, seq: int = 0) -> Image:
    h, w = a.shape[:2]
    return Image(Header(seq=seq, stamp_ns=seq), w, h, "bgr8", w * 3, a.tobytes())


def test_bad_frames_give_found_false_with_the_reason() -> None:
    d = syn.draw(HAND, syn.square())
    p = Perception(PerceptionParams(), HAND)
    black = _img(np.zeros((480, 848, 3), np.uint8))
    assert "no object" in p.step(black, d.info).reason
    noise = np.random.default_rng(0).integers(0, 256, (480, 848, 3), dtype=np.uint8)
    o = p.step(_img(noise), d.info)
    assert not o.found and o.reason
    assert "camera info" in p.step(d.image, None).reason
    small = _img(np.zeros((10, 20, 3), np.uint8))
    assert "camera info says 848x480" in p.step(small, d.info).reason
    mono = Image(Header(seq=0, stamp_ns=0), 848, 480, "mono8", 848, bytes(848 * 480))
    assert "bgr8" in p.step(mono, d.info).reason
    bad_T = msgspec.structs.replace(d.info, T_hand_camera=[float("nan")] * 16)
    assert "T_hand_camera" in Perception(PerceptionParams(), HAND).step(d.image, bad_T).reason


def test_two_objects_are_refused_and_a_lost_marker_holds_theta() -> None:
    p = Perception(PerceptionParams(), HAND)
    a = syn.draw(HAND, syn.square(12), x=-14, belts=False)
    b = syn.draw(HAND, syn.square(12), x=14, belts=False)
    ia = np.frombuffer(a.image.data, np.uint8).reshape(480, 848, 3)
    ib = np.frombuffer(b.image.data, np.uint8).reshape(480, 848, 3)
    both = np.where(np.any(ib != syn.BACKDROP, axis=2, keepdims=True), ib, ia)
    o = p.step(_img(both), a.info)
    assert not o.found and "ambiguous" in o.reason
    first = p.step(syn.draw(HAND, syn.square(), theta=0.5).image, a.info)
    lost = p.step(syn.draw(HAND, syn.square(), theta=0.7, marker_r=0).image, a.info)
    assert first.marker_found and lost.found and not lost.marker_found
    assert lost.theta_rad == first.theta_rad and "marker" in lost.reason


@pytest.mark.parametrize(
    "bgr",
    # green, yellow, violet; white and light grey stand out by brightness alone (their
    # only chroma is the marker's, which must not be taken for the object)
    [(40, 200, 40), (30, 220, 230), (200, 40, 160), (230, 230, 230), (180, 180, 180)],
)
def test_auto_mode_needs_no_object_colour(bgr: tuple[int, int, int]) -> None:
    d = syn.draw(HAND, syn.l_shape(), theta=0.4, object_bgr=bgr, marker=(-6, -6), noise=2.0)
    o = Perception(PerceptionParams(mode="auto"), HAND).step(d.image, d.info)
    assert o.found and o.marker_found, o.reason
    assert np.hypot(*(np.array(o.centroid_mm) - d.centroid_mm)) < 0.3
    assert math.degrees(o.theta_rad) == pytest.approx(
        math.degrees(0.4 + math.atan2(-6, -6)) % 360 - 360, abs=1.0
    )


def _near(img: np.ndarray, pt, color, r: int = 1) -> int:
    """The smallest L1 distance to `color` of the pixels within r of pt: 0 where it is
    drawn solid, tens where anti-aliasing blends a 1 px line, hundreds where it is not."""
    u, v = int(round(pt[0])), int(round(pt[1]))
    win = img[v - r : v + r + 1, u - r : u + r + 1].astype(int)
    return int(np.abs(win - np.array(color)).sum(axis=2).min())


def _along(poly) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(a, b, point) at 30, 50 and 70 % along each edge a-b of a closed polygon."""
    a = np.asarray(poly, float)
    return [
        (p, q, p + t * (q - p))
        for p, q in zip(a, np.roll(a, -1, 0), strict=True)
        for t in (0.3, 0.5, 0.7)
    ]


def test_overlay_draws_fig8_and_the_prediction() -> None:
    """The hull in green along its edges (orange on each contact's beta edge, the segment
    to the next contact), the contacts as blue and pink dots, the centroid yellow; the
    prediction's contour and crosses magenta where the projection puts them, and only
    when there is a prediction."""
    d = syn.draw(HAND, syn.square(), theta=0.3)
    p = Perception(PerceptionParams(), HAND)
    o = p.step(d.image, d.info)

    def shift(q: tuple[float, float]) -> tuple[float, float]:
        return (q[0] + 5.0, q[1])

    pred = [shift(q) for q in o.hull_mm]
    ctrl = ControllerState(
        header=d.image.header,
        method="proposed",
        phase="rotating",
        predicted_contour_mm=pred,
        predicted_contact_left_mm=shift(o.contact_left_mm),
        predicted_contact_right_mm=shift(o.contact_right_mm),
        predicted_centroid_mm=shift(o.centroid_mm),
    )
    fig8 = Fig8(p.params.direction)
    proj = p.last_projection
    assert proj is not None
    plain = fig8.image(d.image, o, None, proj)
    with_pred = fig8.image(d.image, o, ctrl, proj)
    plain = np.frombuffer(plain.data, np.uint8).reshape(480, 848, 3)
    with_pred = np.frombuffer(with_pred.data, np.uint8).reshape(480, 848, 3)
    src = np.frombuffer(d.image.data, np.uint8).reshape(480, 848, 3)
    line = 60  # an anti-aliased 1 px line's centre, within a pixel of the true edge

    beta_edges = {
        frozenset({tuple(o.contact_left_px), tuple(o.next_left_px)}),
        frozenset({tuple(o.contact_right_px), tuple(o.next_right_px)}),
    }
    for a, b, pt in _along(o.hull_px):
        color = ORANGE if frozenset({tuple(a), tuple(b)}) in beta_edges else GREEN
        assert _near(src, pt, color) > 3 * line  # not already in the scene
        assert _near(plain, pt, color) < line, (a, b, color)
    assert _near(plain, o.contact_left_px, BLUE, r=0) == 0
    assert _near(plain, o.contact_right_px, PINK, r=0) == 0
    assert _near(plain, o.centroid_px, YELLOW, r=0) == 0

    pred_px = proj.mm_to_px(np.array(pred))
    for _, _, pt in _along(pred_px):
        assert _near(with_pred, pt, MAGENTA) < line
        assert _near(plain, pt, MAGENTA) > 3 * line  # no prediction, none drawn
    for q in (ctrl.predicted_contact_left_mm, ctrl.predicted_contact_right_mm):
        c = proj.mm_to_px(np.array([q]))[0]
        assert _near(with_pred, c, MAGENTA) < line  # the cross's centre
    lost_obs = p.step(_img(np.zeros((480, 848, 3), np.uint8)), d.info)
    lost = fig8.image(d.image, lost_obs, None, p.last_projection)
    assert lost.header == d.image.header and lost.width == 848


@pytest.mark.parametrize(
    "name,size,step_deg",
    [
        ("square", "large", 10.0),
        ("l_angle", "large", 10.0),
        ("circle", "small", 10.0),
        ("pear", "large", 10.0),
        # short edges 2 deg off the belt (0.26 mm in X over the 0.1 mm tie): the corner
        # pixels alone took the wrong corner in automatic mode, 4.7 mm off
        ("long_rectangle", "small", 2.0),
        ("low_l_angle", "large", 2.0),
        # Douglas-Peucker vertices of its curve turning by up to 42.5 deg: read as corners
        # at a 40 deg threshold, 0.75 mm off
        ("pear", "small", 2.0),
        # marker 3.75 mm from the centroid: 1 deg is 0.065 mm of centroid; the automatic
        # mode's 12 %-coverage mask moved the centroid of its thin tips by 0.05 mm
        ("star", "small", 2.0),
    ],
)
def test_accuracy_against_the_simulators_truth_over_a_revolution(
    name: str, size: str, step_deg: float
) -> None:
    obj = sample(name, size, HAND.geometry.max_width_mm)
    r = run_sample(HAND, obj, ["color", "auto"], step_deg, 0.0, 0.0, 0, False)
    for mode in ("color", "auto"):
        e = r[mode]
        assert e["lost"] == 0
        assert e["centroid"]["max"] <= 0.3, (mode, e)
        assert e["theta"]["max"] <= 1.0, (mode, e)
        assert e["contact"]["max"] <= 0.5, (mode, e)


def _sim_frame(cam, obj, k: int, theta_rad: float = 0.0, x_mm: float = 0.0) -> Image:
    """Frame `k` of sample `obj` turned by `theta_rad` and moved by `x_mm`, rendered by the
    simulator's camera with the fingers at its extremes (as the accuracy bench does)."""
    g = HAND.geometry
    seg_y = g.belt_top_y_mm - g.belt_length_mm / 12 * (np.arange(12) + 0.5)
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    R = np.array([[c, -s], [s, c]])
    at = (x_mm, g.belt_mid_y_mm)
    world = np.asarray(obj.outline_mm) @ R.T + at
    mk = R @ np.asarray(obj.marker_mm) + at
    ex = (float(world[:, 0].min()), float(world[:, 0].max()))
    zeros = (np.zeros(12), np.zeros(12))
    img, _ = cam.render(world, tuple(mk), ex, zeros, seg_y, obj.color_bgr, k, 0.0, False)
    return _img(img, k)


def _assert_tracked_as_whole(tracked: Perception, whole: Perception, frame: Image) -> None:
    """The two perceptions' observations of `frame` are the same, but for the marker's
    pixel, which the tracked one adds up in another order (the box's offset in two
    parts), so it and theta may differ in the last bit."""
    from beltgrip.bench.perception_accuracy import camera_info

    info = camera_info(HAND, frame.header.seq)
    a, b = (p.step(frame, info) for p in (tracked, whole))
    k = frame.header.seq
    assert a.found and b.found, (k, a.reason, b.reason)
    assert math.isclose(a.theta_rad, b.theta_rad, abs_tol=1e-12), k
    assert math.dist(a.marker_px, b.marker_px) < 1e-9, k
    same = {"processing_ms": 0.0, "theta_rad": 0.0, "marker_px": (0.0, 0.0)}
    a, b = (msgspec.structs.replace(o, **same) for o in (a, b))
    assert a == b, k


@pytest.mark.parametrize("mode", ["color", "auto"])
def test_the_tracking_window_answers_as_the_whole_workspace_frame_by_frame(mode: str) -> None:
    """Tracking is a saving, not a change of answer (issue 20): each noisy frame of a
    turning sample gives the observation the whole workspace gives, in both modes. The
    automatic mode learns its background on the workspace's border, not the window's; on
    the window's, the long ellipse's contacts moved by up to 0.9 mm."""
    from beltgrip.sim.camera import Camera

    for name in ("long_ellipse", "square"):
        obj = sample(name, "large", HAND.geometry.max_width_mm)
        cam = Camera(HAND, seed=1, noise_sigma=3.0)
        tracked = Perception(PerceptionParams(mode=mode), HAND)
        whole = Perception(PerceptionParams(mode=mode, track=False), HAND)
        windows = set()
        for k in range(36):
            windows.add(tracked.search_window)
            frame = _sim_frame(cam, obj, k, theta_rad=math.radians(5.0 * k))
            _assert_tracked_as_whole(tracked, whole, frame)
        # the window followed the object (tracking was on), the reference searched it all
        roi = whole.search_window

        def area(w: tuple[int, int, int, int]) -> int:
            return (w[2] - w[0]) * (w[3] - w[1])

        tracked_windows = windows - {None, roi}
        assert len(tracked_windows) >= 5
        assert all(area(w) < 0.6 * area(roi) for w in tracked_windows)


def test_perception_accuracy_gives_the_same_figures_on_the_full_frame() -> None:
    """`python -m beltgrip.bench.perception_accuracy --full-frame`: the figures of the
    tracked window and of the whole workspace are the same (issue 20's check), noise
    included."""
    import json
    import subprocess
    import sys

    def run(*extra: str) -> dict:
        cmd = [sys.executable, "-m", "beltgrip.bench.perception_accuracy"]
        cmd += ["--samples", "long_ellipse/large", "--step-deg", "10", "--noise", "3", *extra]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr[-2000:]
        return json.loads(p.stdout)

    tracked, full = run(), run("--full-frame")
    assert (tracked["args"]["full_frame"], full["args"]["full_frame"]) == (False, True)
    assert tracked["samples"] == full["samples"] and tracked["worst"] == full["worst"]
    assert tracked["worst"]["auto"]["lost"] == 0


@pytest.mark.parametrize("mode", ["color", "auto"])
def test_an_object_that_jumps_out_of_the_tracking_window_is_found_as_on_the_whole_workspace(
    mode: str,
) -> None:
    """The retry: an object that moved further than the tracking window's margin touches
    the window's border, and the frame is searched again on the whole workspace; the
    answer is the whole workspace's, in both modes (the automatic mode's thresholds come
    from the same border ring either way)."""
    from beltgrip.sim.camera import Camera

    obj = sample("square", "small", HAND.geometry.max_width_mm)
    cam = Camera(HAND, seed=2, noise_sigma=3.0)
    tracked = Perception(PerceptionParams(mode=mode), HAND)
    whole = Perception(PerceptionParams(mode=mode, track=False), HAND)
    jumped = False
    for k, x in enumerate((0.0, 0.0, 0.0, 12.0, 12.0, -10.0, -10.0)):
        win = tracked.search_window
        if win is not None and win != whole.search_window:
            # the object's new place is not inside the window the tracker will search
            at = np.asarray(obj.outline_mm) + (x, HAND.geometry.belt_mid_y_mm)
            px = tracked.last_projection.mm_to_px(at)  # type: ignore[union-attr]
            jumped |= bool(px[:, 0].min() < win[0] or px[:, 0].max() >= win[2])
        _assert_tracked_as_whole(tracked, whole, _sim_frame(cam, obj, k, x_mm=x))
    assert jumped  # the retry was exercised, not only the tracked path
