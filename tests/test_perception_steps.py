"""Each perception step (paper V-B) on drawn images and polygons with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beltgrip.hand import load_hand
from beltgrip.perception import synthetic as syn
from beltgrip.perception.beta import beta_angle
from beltgrip.perception.centroid import polygon_centroid
from beltgrip.perception.contacts import (
    pick_contact,
    refine_contact,
    rotation_center,
    tied_indices,
)
from beltgrip.perception.hull import ccw_in_hand, convex_hull_indices, signed_area
from beltgrip.perception.orientation import marker_angle, unwrap_angle, wrap_pi
from beltgrip.perception.pipeline import Perception, PerceptionParams
from beltgrip.perception.polygon import douglas_peucker
from beltgrip.perception.projection import projection_from_info
from beltgrip.perception.segmentation import (
    HsvRange,
    auto_mask,
    hsv_mask,
    object_contour,
    quantile_linear,
)
from beltgrip.perception.subpixel import edge_line_px

HAND = load_hand()
DEG = math.pi / 180


def _perceive(poly, theta=0.0, mode="color", **kw):
    d = syn.draw(HAND, poly, theta=theta, **kw)
    return d, Perception(PerceptionParams(mode=mode), HAND).step(d.image, d.info)


# ---------------------------------------------------------------- px <-> mm
def test_projection_matches_the_hand_files_pinhole_and_round_trips() -> None:
    info = syn.nominal_camera_info(HAND)
    proj = projection_from_info(info)
    c = HAND.camera
    xy = np.array([[0.0, c.axis_y_mm], [10.0, -30.0], [-20.0, -60.0]])
    uv = proj.mm_to_px(xy)
    # the formulas: u = cx + fx X / d, v = cy - fy (Y - axis_y) / d (v down, Y up)
    assert np.allclose(uv[:, 0], c.cx + c.fx * xy[:, 0] / c.distance_mm)
    assert np.allclose(uv[:, 1], c.cy - c.fy * (xy[:, 1] - c.axis_y_mm) / c.distance_mm)
    assert np.allclose(proj.px_to_mm(uv), xy)


def test_projection_handles_a_tilted_camera_and_a_nearer_plane() -> None:
    info = syn.nominal_camera_info(HAND)
    a = 5 * DEG  # camera rolled 5 deg about its optical axis
    T = np.array(info.T_hand_camera).reshape(4, 4)
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    T[:3, :3] = T[:3, :3] @ Rz
    import msgspec

    tilted = msgspec.structs.replace(info, T_hand_camera=T.ravel().tolist())
    proj = projection_from_info(tilted, distance_mm=60.0)
    xy = np.array([[3.0, -40.0], [-12.0, -50.0]])
    assert np.allclose(proj.px_to_mm(proj.mm_to_px(xy)), xy)
    assert proj.plane_z_mm == pytest.approx(T[2, 3] - 60.0)


# ---------------------------------------------------------------- segmentation
def test_hsv_mask_and_auto_mask_find_the_object_and_not_the_backdrop() -> None:
    d = syn.draw(HAND, syn.square(), noise=3.0)
    img = np.frombuffer(d.image.data, np.uint8).reshape(480, 848, 3)
    import cv2

    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    red = hsv_mask(hsv, [HsvRange((170, 90, 60), (10, 255, 255))])  # wraps around hue 0
    auto, th = auto_mask(img[100:400, 250:620], hsv[100:400, 250:620])
    side_px = 30 * HAND.camera.fx / HAND.camera.distance_mm
    for m in (red[100:400, 250:620], auto):
        blob = object_contour(m, 100, 0.3)
        assert blob.n_blobs == 1 and not blob.touches_border
        assert blob.area_px == pytest.approx(side_px**2, rel=0.04)
    assert th.chroma > 10


def test_hsv_mask_is_the_union_of_its_boxes_wrapping_hue_included() -> None:
    hsv = np.random.default_rng(3).integers(0, 256, (40, 50, 3)).astype(np.uint8)
    hsv[..., 0] %= 180
    h, s, v = (hsv[..., k].astype(int) for k in range(3))

    def box(lo, hi):
        return (
            (h >= lo[0]) & (h <= hi[0]) & (s >= lo[1]) & (s <= hi[1]) & (v >= lo[2]) & (v <= hi[2])
        )

    blue, red = HsvRange((100, 120, 60), (130, 255, 255)), HsvRange((170, 90, 60), (10, 255, 255))
    want_blue = box(blue.lo, blue.hi)
    want_red = box(red.lo, (179, 255, 255)) | box((0, 90, 60), red.hi)
    assert want_blue.any() and want_red.any()
    assert np.array_equal(hsv_mask(hsv, [blue]) > 0, want_blue)
    assert np.array_equal(hsv_mask(hsv, [red]) > 0, want_red)
    assert np.array_equal(hsv_mask(hsv, [blue, red]) > 0, want_blue | want_red)
    assert not hsv_mask(hsv, []).any() and hsv_mask(hsv, []).shape == (40, 50)


def test_quantile_linear_is_numpys_quantile_to_the_bit() -> None:
    rng = np.random.default_rng(4)
    for k in range(2000):
        n = int(rng.integers(1, 3000))
        a = rng.integers(0, 256, n).astype(np.uint8) if k % 2 else rng.normal(size=n)
        q = float(rng.choice([0.0, 0.5, 0.99, 1.0, rng.random()]))
        assert quantile_linear(a, q) == float(np.quantile(a, q)), (n, q)
    with pytest.raises(ValueError, match="empty"):
        quantile_linear(np.array([], np.uint8), 0.5)


def test_two_similar_blobs_are_refused_and_specks_ignored() -> None:
    m = np.zeros((200, 300), np.uint8)
    m[50:100, 20:70] = 255
    m[50:100, 200:245] = 255
    with pytest.raises(ValueError, match="ambiguous"):
        object_contour(m, 50, 0.3)
    m[50:100, 200:245] = 0
    m[10, 10] = m[150, 150] = 255  # specks
    assert object_contour(m, 50, 0.3).n_blobs == 1


# ---------------------------------------------------------------- centroid, DP, hull
def test_centroid_of_an_l_shape_is_its_area_centroid() -> None:
    p = np.array([[0, 0], [30, 0], [30, 10], [10, 10], [10, 30], [0, 30]], float)
    (cx, cy), area = polygon_centroid(p)
    assert area == pytest.approx(500.0)
    assert (cx, cy) == pytest.approx((11.0, 11.0))  # (250*15 + ... ) / 500: both 11


def test_douglas_peucker_keeps_corners_and_drops_the_pixel_staircase() -> None:
    d, obs = _perceive(syn.l_shape(), theta=20 * DEG, noise=2.0, marker=(-6.0, -6.0))
    assert obs.found, obs.reason
    # 6 outline corners, hull of 5 (the concave corner of the L is not on the hull)
    d_hull = np.array(obs.hull_mm)
    assert len(d_hull) == 5
    truth = d.outline_mm
    concave = truth[3]  # (10, 10) of the L, placed
    assert np.min(np.hypot(*(d_hull - concave).T)) > 5.0
    for v in np.delete(truth, 3, axis=0):  # every convex corner is a hull vertex
        assert np.min(np.hypot(*(d_hull - v).T)) < 0.4
    poly = douglas_peucker(np.array(obs.contour_px), 0.4 / 0.164)
    assert len(poly) == 6


def test_star_hull_is_its_five_tips() -> None:
    d, obs = _perceive(syn.star(), theta=7 * DEG, marker=(2.5, 0.0), marker_r=1.5)
    assert obs.found, obs.reason
    hull = np.array(obs.hull_mm)
    tips = d.outline_mm[::2]
    assert len(hull) == 5
    for t in tips:
        assert np.min(np.hypot(*(hull - t).T)) < 0.4
    assert np.hypot(*(np.array(obs.centroid_mm) - d.centroid_mm)) < 0.1


def test_hull_orientation_is_counter_clockwise_in_the_hand_frame() -> None:
    pts = np.array([[0, 0], [0, 10], [10, 10], [10, 0], [5, 5]], float)  # clockwise + inside
    idx = convex_hull_indices(pts)
    idx, h = ccw_in_hand(idx, pts[idx])
    assert len(idx) == 4 and signed_area(h) > 0


# ---------------------------------------------------------------- contacts and beta
@pytest.mark.parametrize("alpha_deg", [3.0, 17.0, 45.0, 70.0, 87.0])
def test_square_contacts_next_contacts_and_beta_at_known_angles(alpha_deg: float) -> None:
    d, obs = _perceive(syn.square(), theta=alpha_deg * DEG, noise=2.0, x=1.0)
    assert obs.found, obs.reason
    w = d.outline_mm
    il, ir = np.argmin(w[:, 0]), np.argmax(w[:, 0])
    assert np.hypot(*(np.array(obs.contact_left_mm) - w[il])) < 0.3
    assert np.hypot(*(np.array(obs.contact_right_mm) - w[ir])) < 0.3
    # CCW: the next contact on the left is the vertex above, on the right the one below;
    # rotating a square CCW by alpha leaves 90 - alpha until the next switch, both sides.
    nl, nr = np.array(obs.next_left_mm), np.array(obs.next_right_mm)
    assert nl[1] > obs.contact_left_mm[1] and nr[1] < obs.contact_right_mm[1]
    assert np.hypot(*(nl - w[(il - 1) % 4])) < 0.4  # CCW outline: the vertex above is -1
    assert math.degrees(obs.beta_left_rad) == pytest.approx(90 - alpha_deg, abs=1.0)
    assert math.degrees(obs.beta_right_rad) == pytest.approx(90 - alpha_deg, abs=1.0)
    assert np.allclose(
        obs.rot_center_mm, (np.array(obs.contact_left_mm) + obs.contact_right_mm) / 2
    )


def test_beta_goes_to_zero_toward_the_switch_and_jumps_at_the_tie() -> None:
    betas = []
    for a in (84.0, 88.0, 90.0, 92.0, 96.0):  # the square's left edge is vertical at 90
        _, obs = _perceive(syn.square(), theta=a * DEG, noise=1.0)
        betas.append(math.degrees(obs.beta_left_rad))
    assert betas[0] == pytest.approx(6, abs=1) and betas[1] == pytest.approx(2, abs=1)
    # at the switch both corners touch: the tie goes to the corner the rotation makes
    # extreme, so beta is the next edge's (not ~0, which would stall eq. (2))
    assert betas[2] == pytest.approx(90, abs=1)
    assert betas[3] == pytest.approx(88, abs=1) and betas[4] == pytest.approx(84, abs=1)


def test_clockwise_direction_takes_the_other_neighbours() -> None:
    d = syn.draw(HAND, syn.square(), theta=30 * DEG)
    obs = Perception(PerceptionParams(direction="cw"), HAND).step(d.image, d.info)
    assert obs.next_left_mm[1] < obs.contact_left_mm[1]
    assert math.degrees(obs.beta_left_rad) == pytest.approx(30, abs=1.0)


def test_circle_contact_is_the_tangent_point() -> None:
    d, obs = _perceive(syn.circle(), theta=0.3, noise=2.0, x=-2.0)
    assert obs.found, obs.reason
    cx, cy = d.centroid_mm
    assert obs.contact_left_mm == pytest.approx((cx - 15.0, cy), abs=0.3)
    assert obs.contact_right_mm == pytest.approx((cx + 15.0, cy), abs=0.3)
    assert obs.rot_center_mm == pytest.approx((cx, cy), abs=0.2)
    assert 0 < obs.beta_left_rad < 20 * DEG  # a round hull: the next vertex is close


def test_contact_pure_functions() -> None:
    hull = np.array([[0, 0], [10, -1], [10, 9], [0, 10]], float)  # CCW, left edge vertical
    # tie on the left: the vertex ahead (CCW: upper) is the present contact, the next
    # one the first vertex beyond the tie in the rotation direction
    assert pick_contact(hull, "left", "ccw", tie_mm=0.1) == (3, 2)
    assert pick_contact(hull, "left", "cw", tie_mm=0.1) == (0, 1)
    assert pick_contact(hull, "left", "ccw", tie_mm=0.0) == (3, 2)  # equal X is a tie
    assert pick_contact(hull, "right", "ccw", tie_mm=0.1) == (1, 0)  # no tie: the extreme
    o = np.array([0.0, 0.0])
    assert beta_angle(hull[0], hull[3], 1.0, 1.0) == 0.0  # the edge on the belt: switch
    assert beta_angle(o, np.array([1, 1]), 1.0, 1.0) == pytest.approx(math.pi / 4)
    assert beta_angle(o, np.array([-1, -1]), -1.0, 1.0) == pytest.approx(math.pi / 4)  # right
    assert beta_angle(o, np.array([1, 1]), -1.0, -1.0) == pytest.approx(3 * math.pi / 4)
    # an edge the pixels put a little past the belt reads as the small angle it is
    assert beta_angle(o, np.array([-0.01, 1]), 1.0, 1.0) == pytest.approx(0.01, abs=1e-4)
    assert rotation_center(hull[0], hull[1]) == pytest.approx((5, -0.5))
    # a sharp corner is kept; on a curve the touching set's middle is taken
    contour = syn.circle(10.0, 360)
    hull_c = contour[::30]
    i = int(np.argmin(hull_c[:, 0]))
    p = refine_contact(hull_c, i + 1, contour, "left", 0.05, math.radians(40))
    assert p == pytest.approx((-10.0, 0.0), abs=0.05)


# ---------------------------------------------------------------- orientation
def test_marker_angle_and_unwrapping_across_180() -> None:
    assert marker_angle((0, 0), (0, 1)) == pytest.approx(math.pi / 2)
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    a = unwrap_angle(None, math.radians(179))
    b = unwrap_angle(a, math.radians(-179))
    assert math.degrees(b) == pytest.approx(181)
    assert math.degrees(unwrap_angle(b, math.radians(170))) == pytest.approx(170)


def test_a_full_revolution_reads_360_degrees_across_the_wrap() -> None:
    p = Perception(PerceptionParams(), HAND)
    seen = []
    for k, a in enumerate(np.arange(0, 361, 15)):
        d = syn.draw(HAND, syn.square(), theta=a * DEG, noise=2.0, seed=k, supersample=2)
        obs = p.step(d.image, d.info)
        assert obs.found and obs.marker_found, obs.reason
        seen.append(math.degrees(obs.theta_rad))
    assert np.all(np.diff(seen) > 10)  # monotone through +-180
    assert seen[-1] - seen[0] == pytest.approx(360, abs=0.5)
    p.reset()
    d = syn.draw(HAND, syn.square(), theta=200 * DEG)
    assert math.degrees(p.step(d.image, d.info).theta_rad) == pytest.approx(-160, abs=0.5)


# ---------------------------------------------------------------- sub-pixel ties
def _edge_px(d, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    proj = projection_from_info(d.info)
    uv = proj.mm_to_px(d.outline_mm[[i, j]])
    return uv[0], uv[1]


@pytest.mark.parametrize("tilt_deg", [0.0, 0.7, 2.0, 4.0])
def test_subpixel_edge_slope_from_the_antialiasing(tilt_deg: float) -> None:
    """The slope of a near-vertical edge, read from the area-sampled image (synthetic.draw
    supersamples 4x4), to a few thousandths; the binary mask's corners cannot."""
    rect = np.array([[-11.25, -3.75], [11.25, -3.75], [11.25, 3.75], [-11.25, 3.75]])
    d = syn.draw(HAND, rect, theta=math.pi / 2 + tilt_deg * DEG, marker=(0.0, 0.0), noise=1.0)
    bgr = np.frombuffer(d.image.data, np.uint8).reshape(d.image.height, d.image.width, 3)
    xs = d.outline_mm[:, 0]
    for outward, pair in ((-1.0, np.argsort(xs)[:2]), (1.0, np.argsort(-xs)[:2])):
        a, b = _edge_px(d, *pair)
        m, c = edge_line_px(bgr, a, b, outward)
        true = (b[0] - a[0]) / (b[1] - a[1])
        assert m == pytest.approx(true, abs=0.003), (outward, m, true)
        # the line's ends at the two corners' rows: the corners' X gap to ~0.1 px
        gap = outward * ((m * a[1] + c) - (m * b[1] + c))
        assert gap == pytest.approx(outward * (a[0] - b[0]), abs=0.15)


def test_subpixel_edge_needs_chroma_and_a_steep_edge() -> None:
    rect = np.array([[-11.25, -3.75], [11.25, -3.75], [11.25, 3.75], [-11.25, 3.75]])
    grey = syn.draw(HAND, rect, theta=math.pi / 2, object_bgr=(120, 120, 120), marker_r=0.0)
    bgr = np.frombuffer(grey.image.data, np.uint8).reshape(grey.image.height, grey.image.width, 3)
    a, b = _edge_px(grey, *np.argsort(grey.outline_mm[:, 0])[:2])
    assert edge_line_px(bgr, a, b, -1.0) is None  # no chroma: no answer, not a wrong one
    flat = syn.draw(HAND, rect, theta=0.0)
    bgr = np.frombuffer(flat.image.data, np.uint8).reshape(flat.image.height, flat.image.width, 3)
    assert edge_line_px(bgr, np.array([300.0, 200.0]), np.array([340.0, 210.0]), -1.0) is None


def test_ties_follow_the_finer_edge_measure() -> None:
    # by its vertices, the left edge's top end (vertex 3) is 0.15 mm further out: no tie
    hull = np.array([[0.0, 0.0], [10.0, -1.0], [10.0, 9.0], [-0.15, 10.0]])
    assert tied_indices(hull, "left", tie_mm=0.1).tolist() == [3]
    # the sub-pixel edge says 0.05 mm: a tie, as on a flat edge
    gap = {(3, 0): 0.05, (0, 3): -0.05}
    tied = tied_indices(hull, "left", 0.1, edge_gap=lambda i, j: gap.get((i, j)), slack_mm=0.35)
    assert tied.tolist() == [0, 3]
    # the vertices say vertex 3; the edge says vertex 0 is 0.26 mm further out: it is
    # the contact, and the next one the vertex ahead of it
    gap = {(3, 0): -0.26}
    edge = {"edge_gap": lambda i, j: gap.get((i, j)), "slack_mm": 0.35}
    assert tied_indices(hull, "left", 0.1, **edge).tolist() == [0]
    assert pick_contact(hull, "left", "ccw", 0.1, **edge) == (0, 3)
    # no finer answer: the same as without edge_gap (the vertices' own X)
    for h in (hull, np.array([[0.0, 0.0], [10.0, -1.0], [10.0, 9.0], [0.05, 10.0]])):
        tied = tied_indices(h, "left", 0.1, edge_gap=lambda i, j: None, slack_mm=0.35)
        assert tied.tolist() == tied_indices(h, "left", 0.1).tolist()


@pytest.mark.parametrize("roll_deg", [-1.5, 1.0])
def test_ties_are_decided_in_hand_x_under_a_rolled_camera(roll_deg: float) -> None:
    """A camera rolled against the hand sees an edge lying flat on the belt slanted in
    the image (0.13 mm over 7.5 mm per degree, over the 0.1 mm tie): the tie is judged on
    the edge's ends mapped onto the face plane, so it is still a tie, and the contacts
    are the ones the unrolled camera gives."""
    import msgspec

    rect = np.array([[-11.25, -3.75], [11.25, -3.75], [11.25, 3.75], [-11.25, 3.75]])
    a = roll_deg * DEG
    ay, y0 = HAND.camera.axis_y_mm, HAND.geometry.belt_mid_y_mm
    results = {}
    for roll in (0.0, a):
        # the scene drawn as the rolled camera sees a rectangle flat in the hand frame
        d = syn.draw(
            HAND,
            rect,
            x=-math.sin(roll) * (y0 - ay),
            y=math.cos(roll) * (y0 - ay) + ay,
            theta=roll,
            marker=(6.0, 0.0),
        )
        T = np.array(d.info.T_hand_camera).reshape(4, 4)
        Rz = np.array(
            [[math.cos(roll), -math.sin(roll), 0], [math.sin(roll), math.cos(roll), 0], [0, 0, 1]]
        )
        T[:3, :3] = T[:3, :3] @ Rz
        info = msgspec.structs.replace(d.info, T_hand_camera=T.ravel().tolist())
        for mode in ("color", "auto"):
            o = Perception(PerceptionParams(mode=mode), HAND).step(d.image, info)
            assert o.found, o.reason
            assert abs(o.theta_rad) < 0.2 * DEG  # flat in the hand frame
            results[(roll, mode)] = (o.contact_left_mm, o.contact_right_mm)
    for mode in ("color", "auto"):
        for got, want in zip(results[(a, mode)], results[(0.0, mode)], strict=True):
            assert math.dist(got, want) < 0.3, (mode, got, want)


def test_perception_holds_a_flat_edges_contact_and_forgets_it_when_lost() -> None:
    """The tie hysteresis in the pipeline: the square flat on the belts (a tie: the upper
    left corner), then turned 0.6 deg back, its lower left corner 0.31 mm further out
    (past the 0.1 mm tie, inside the 0.5 mm band): the upper corner, carried with the
    object's measured centroid and theta, stays the contact; a fresh Perception, or one
    that lost the object in between, takes the lower corner; past the band (1.5 deg,
    0.79 mm) so does this one."""
    p = Perception(PerceptionParams(), HAND)
    flat = syn.draw(HAND, syn.square(), noise=1.0)
    tilted = syn.draw(HAND, syn.square(), theta=-0.6 * DEG, noise=1.0, seed=1)
    upper, lower = tilted.outline_mm[3], tilted.outline_mm[0]
    p.step(flat.image, flat.info)
    held = p.step(tilted.image, tilted.info)
    assert np.hypot(*(np.array(held.contact_left_mm) - upper)) < 0.3
    fresh = Perception(PerceptionParams(), HAND).step(tilted.image, tilted.info)
    assert np.hypot(*(np.array(fresh.contact_left_mm) - lower)) < 0.3
    p.step(flat.image, flat.info)
    assert not p.step(tilted.image, None).found  # no camera info: lost
    after_loss = p.step(tilted.image, tilted.info)
    assert after_loss.contact_left_mm == fresh.contact_left_mm
    p.reset()
    p.step(flat.image, flat.info)
    past = syn.draw(HAND, syn.square(), theta=-1.5 * DEG, noise=1.0, seed=2)
    left = np.array(p.step(past.image, past.info).contact_left_mm)
    assert np.hypot(*(left - past.outline_mm[0])) < 0.3
