"""Pure capture logic: clock mapping, seq tracking, colour/depth pairing, messages."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrip.camera_model import T_hand_camera
from beltgrip.capture.frames import FramePairer, Intrinsics, camera_info
from beltgrip.capture.settings import CaptureSettings, resolve_mode
from beltgrip.capture.timing import (
    HW_CLOCK_WRAP_MS,
    ClockMapper,
    SeqTracker,
    exposure_middle_correction_ns,
)
from beltgrip.hand import load_hand
from beltgrip.schemas.messages import Header

HAND = load_hand()
EPOCH = 1_800_000_000 * 10**9


@settings(max_examples=50, deadline=None)
@given(
    latencies=st.lists(st.integers(1_000_000, 8_000_000), min_size=20, max_size=200),
    drift_ppm=st.floats(-100, 100),
)
def test_mapped_stamps_never_exceed_arrival_and_err_by_the_min_latency(latencies, drift_ppm):
    m = ClockMapper(window_s=5.0)
    period_ns = 11_111_111
    stamps = []
    for i, lat in enumerate(latencies):
        true_ns = EPOCH + i * period_ns  # exposure on the host clock
        dev_ms = 1000.0 + i * period_ns * (1 + drift_ppm * 1e-6) / 1e6  # camera's crystal
        arrival = true_ns + lat
        s = m.map(dev_ms, arrival)
        assert s.stamp_ns <= arrival
        stamps.append(s.stamp_ns - true_ns)
        assert s.reset == (i == 0)
    # each stamp errs by at most the smallest latency seen so far (the whole run fits in the
    # window) plus the crystal drift over the run (100 ppm x 2.2 s < 0.3 ms), never early
    # by more than that drift
    for i, err in enumerate(stamps):
        assert -300_000 <= err <= min(latencies[: i + 1]) + 300_000


def test_counter_wrap_is_unwrapped_and_a_jump_resets():
    m = ClockMapper()
    host = EPOCH
    a = m.map(HW_CLOCK_WRAP_MS - 5.0, host)
    b = m.map(5.0, host + 10_000_000)  # wrapped: 10 ms later
    assert b.stamp_ns - a.stamp_ns == 10_000_000 and not b.reset
    c = m.map(20_000.0, host + 20_000_000)  # device restarted: 20 s jump on the camera
    assert c.reset and c.stamp_ns > b.stamp_ns


def test_stamps_strictly_increase_when_the_offset_estimate_drops():
    m = ClockMapper()
    m.map(0.0, EPOCH + 5_000_000)
    later = m.map(1.0, EPOCH + 1_000_000 + 100)  # arrives faster: offset falls by 4 ms
    assert later.clamped and later.stamp_ns == EPOCH + 5_000_001


def test_exposure_middle_correction():
    assert exposure_middle_correction_ns(10_000, 6_000) == 4_000_000
    assert exposure_middle_correction_ns(None, 6_000) == 0
    assert exposure_middle_correction_ns(6_000, 10_000) == 0  # implausible: not applied


def test_seq_counts_gaps_and_keeps_increasing_over_restarts():
    t = SeqTracker()
    assert t.step(10).seq == 10
    s = t.step(13)
    assert (s.seq, s.missing) == (13, 2)
    assert t.step(13).duplicate
    r = t.step(2)  # counter restarted
    assert r.restarted and r.seq == 14
    t.restart()  # reconnect: the next number starts anew
    assert t.step(0).seq == 15 and t.step(1).seq == 16
    with pytest.raises(ValueError, match="frame number"):
        t.step(-1)


def test_pairer_pairs_either_order_and_releases_orphans():
    p: FramePairer[str] = FramePairer(tolerance_ms=5.0)
    assert p.add_depth(0.0, "d0") == []
    assert p.add_color(0.0, "c0") == [("c0", "d0")]
    assert p.add_color(11.1, "c1") == []  # depth not there yet
    assert p.add_depth(11.1, "d1") == [("c1", "d1")]
    assert p.add_color(22.2, "c2") == []
    assert p.add_color(33.3, "c3") == [("c2", None)]  # d2 never came
    assert p.add_depth(50.0, "dx") == []  # matches nothing yet
    assert p.flush() == [("c3", None)] and p.unmatched_depth == 1
    assert FramePairer(5.0, want_depth=False).add_color(0.0, "c") == [("c", None)]


def test_camera_pose_and_info_follow_the_hand_file():
    T = np.array(T_hand_camera(HAND)).reshape(4, 4)
    cam = HAND.camera
    face_z = HAND.geometry.object_thickness_mm / 2
    # a point on the optical axis at the face, d in front of the camera, is at (0, axis_y)
    p = T @ np.array([0.0, 0.0, cam.distance_mm, 1.0])
    assert p[:3] == pytest.approx([0.0, cam.axis_y_mm, face_z])
    # image right is +X, image down is -Y
    assert (T[:3, :3] @ [1, 0, 0]).tolist() == [1, 0, 0]
    assert (T[:3, :3] @ [0, 1, 0]).tolist() == [0, -1, 0]
    intr = Intrinsics(848, 480, 420.0, 421.0, 430.0, 241.0, "brown_conrady", (0.1,) * 5)
    info = camera_info(Header(3, 7), intr, 1e-4, HAND)
    assert (info.fx, info.fy, info.cx, info.cy, info.depth_scale_m) == (420, 421, 430, 241, 1e-4)
    assert info.plane_distance_mm == cam.distance_mm and info.header == Header(3, 7)


def test_settings_take_the_mode_from_the_hand_and_reject_nonsense():
    assert resolve_mode(CaptureSettings(), HAND).fps == HAND.camera.fps
    assert resolve_mode(CaptureSettings(fps=30), HAND).fps == 30
    with pytest.raises(ValueError, match="exposure_us"):
        CaptureSettings(exposure_us=0)
    with pytest.raises(ValueError, match="fps"):
        CaptureSettings(fps=-1)
