"""The synthetic D405: projection, colours, depth, intrinsics, seeded realism."""

from __future__ import annotations

import math

import numpy as np

from beltgrip.hand import load_hand
from beltgrip.sim import camera as cam
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator

HAND = load_hand()


def _uv(x: float, y: float, z: float | None = None) -> tuple[int, int]:
    c = HAND.camera
    z = z or c.distance_mm
    return round(c.cx + c.fx * x / z), round(c.cy - c.fy * (y - c.axis_y_mm) / z)


def test_colour_frame_shows_object_marker_belts_where_the_pinhole_puts_them() -> None:
    sim = Simulator(HAND, sample("square"), SimParams(depth=True), seed=0)
    color, depth = sim.render()
    c = HAND.camera
    assert (color.width, color.height, color.encoding) == (c.width, c.height, "bgr8")
    assert color.header.seq == 0 and color.header.stamp_ns == 0
    img = np.frombuffer(color.data, np.uint8).reshape(c.height, c.width, 3)
    x, y, th = sim.object_pose_mm()
    # centroid pixel: object colour; 14 mm out (inside the 15 mm half side): still object
    u, v = _uv(x, y)
    assert tuple(img[v, u]) == cam.OBJECT_BGR
    # the marker where the object frame puts it
    mx, my = sim.obj.marker_mm
    mu, mv = _uv(
        x + mx * math.cos(th) - my * math.sin(th), y + mx * math.sin(th) + my * math.cos(th)
    )
    assert tuple(img[mv, mu]) == cam.MARKER_BGR
    # the object's left edge in the face plane, to the pixel
    row = img[v]
    obj_cols = np.flatnonzero((row == cam.OBJECT_BGR).all(axis=1))
    left_px = c.cx + c.fx * (x - 15.0) / c.distance_mm
    assert abs(obj_cols.min() - left_px) <= 1.5
    # belt just outside the object, background far away
    fl = sim.finger_pos_mm()[0]
    k = int(np.argmin(abs(sim.seg_y_mm - y)))
    surface = fl - sim.belt_deflection_mm()[0][k]  # the deflected belt's contact surface
    u_belt, _ = _uv(surface - HAND.geometry.belt_thickness_mm / 2, y, cam.Camera(HAND).z_belt)
    assert tuple(img[v, u_belt]) == cam.BELT_BGR
    assert tuple(img[5, 5]) == cam.BACKGROUND_BGR
    # depth: face at the plane distance, background no data
    d = np.frombuffer(depth.data, np.uint16).reshape(c.height, c.width)
    assert d[v, u] * cam.DEPTH_SCALE_M * 1000 == c.distance_mm
    assert d[5, 5] == 0


def test_camera_info_matches_hand_file_and_transform() -> None:
    sim = Simulator(HAND, sample("circle"), SimParams(), seed=0)
    info = sim.camera_info()
    c = HAND.camera
    assert (info.fx, info.fy, info.cx, info.cy) == (c.fx, c.fy, c.cx, c.cy)
    T = np.array(info.T_hand_camera).reshape(4, 4)
    # a point on the optical axis at the plane distance is the centre of the object face
    p = T @ np.array([0.0, 0.0, info.plane_distance_mm, 1.0])
    assert np.allclose(p[:3], [0.0, c.axis_y_mm, HAND.geometry.object_thickness_mm / 2])
    # camera x right = hand X, camera y down = hand -Y
    assert np.allclose(T[:3, 0], [1, 0, 0]) and np.allclose(T[:3, 1], [0, -1, 0])


def test_realism_is_seeded_and_changes_the_image() -> None:
    clean = Simulator(HAND, sample("hexagon"), SimParams(), seed=1).render()[0].data
    p = SimParams(noise_sigma=4.0, blur_sigma_px=1.0, brightness_drift=0.1, color_drift=0.05)
    a = Simulator(HAND, sample("hexagon"), p, seed=1).render()[0].data
    b = Simulator(HAND, sample("hexagon"), p, seed=1).render()[0].data
    other = Simulator(HAND, sample("hexagon"), p, seed=2).render()[0].data
    assert a == b and a != clean and a != other
    diff = np.frombuffer(a, np.uint8).astype(int) - np.frombuffer(clean, np.uint8)
    assert 2.0 < diff.std() < 30.0


def test_frame_drops_follow_the_probability_and_the_seed() -> None:
    sim = Simulator(HAND, sample("circle"), SimParams(drop_prob=0.25), seed=5)
    drops = []
    for _ in range(400):
        drops.append(sim.frame_dropped())
        sim.seq += 1  # the decision depends on (seed, seq) only
    assert 0.18 < np.mean(drops) < 0.32
    assert not Simulator(HAND, sample("circle"), SimParams(), seed=5).frame_dropped()


def test_a_frame_drawn_after_others_equals_a_fresh_cameras() -> None:
    """Only the rectangle the last frame drew is reset to the background: whatever moved
    (object, fingers, a marker sticking out of its outline), no pixel of an earlier frame
    may survive. Each frame of a sequence equals the same frame from a fresh camera."""
    g = HAND.geometry
    seg_y = g.belt_top_y_mm - g.belt_length_mm / 12 * (np.arange(12) + 0.5)
    outline = np.array([[-6.0, -4.0], [6.0, -4.0], [6.0, 4.0], [-6.0, 4.0]])
    reused = cam.Camera(HAND)
    poses = [(0.0, g.belt_top_y_mm + 6.0, 0.0), (3.0, g.belt_mid_y_mm, 0.4), (-8.0, -20.0, 1.0)]
    for k, (x, y, th) in enumerate(poses):
        c, s = math.cos(th), math.sin(th)
        world = outline @ np.array([[c, s], [-s, c]]) + (x, y)
        marker = (x - 4.0 * s, y + 4.0 * c)  # on the top edge: the disc sticks out of it
        fingers = (world[:, 0].min() - k, world[:, 0].max() + k)
        defl = (np.linspace(0, 1, 12) * k, np.zeros(12))
        args = (world, marker, fingers, defl, seg_y, (0, 110, 245), k, 0.0, True)
        img, dep = reused.render(*args)
        fresh_img, fresh_dep = cam.Camera(HAND).render(*args)
        assert np.array_equal(img, fresh_img), k
        assert np.array_equal(dep, fresh_dep), k
