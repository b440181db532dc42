"""The capture code with the real SDK and no camera: a software D405 and a recording of it."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyrealsense2")

from beltgrip.camera_model import T_hand_camera  # noqa: E402
from beltgrip.capture.frames import Intrinsics  # noqa: E402
from beltgrip.capture.realsense import (  # noqa: E402
    CaptureError,
    RealSenseCapture,
    UnsupportedModeError,
    open_capture,
    sdk,
)
from beltgrip.capture.settings import CaptureSettings  # noqa: E402
from beltgrip.capture.synthetic import SyntheticD405, pattern  # noqa: E402
from beltgrip.hand import load_hand  # noqa: E402

HAND = load_hand()
CAM = HAND.camera
W, H = CAM.width, CAM.height
# intrinsics unlike hand.toml's, so the test sees the device's numbers are the ones published
INTR = Intrinsics(W, H, 421.25, 420.75, 431.5, 243.25, coeffs=(0.01, -0.02, 0.0, 0.0, 0.003))


def _interior_matches(got: np.ndarray, want: np.ndarray) -> bool:
    """Depth blocks' interiors survive rs.align: where it filled a pixel (it leaves some
    rounding holes, 0), the value is this frame's (see synthetic.pattern)."""
    yy, xx = np.mgrid[0:H, 0:W]
    inner = (xx % 16 >= 3) & (xx % 16 <= 12) & (yy % 16 >= 3) & (yy % 16 <= 12)
    g, w = got[inner], want[inner]
    filled = g != 0
    return bool(filled.mean() > 0.8 and np.array_equal(g[filled], w[filled]))


def _drain(cap: RealSenseCapture, n: int, timeout_s: float = 20.0) -> list:
    out = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline and not cap.finished:
        f = cap.read(0.1)
        if f is not None:
            out.append(f)
    return out


def _feed(syn: SyntheticD405, numbers: list[int], t0_ms: float, period_ms: float, domain: str):
    sent = {}

    def run() -> None:
        for i in numbers:
            bgr, depth = pattern(i, W, H)
            sent[i] = (bgr, depth)
            syn.push(i, t0_ms + i * period_ms, bgr, depth, domain=domain, depth_first=i % 2 == 0)
            time.sleep(0.02)  # paced: the live queue keeps only the newest frames

    t = threading.Thread(target=run)
    t.start()
    return t, sent


def test_software_device_frames_come_out_as_messages_with_gaps_counted() -> None:
    syn = SyntheticD405(INTR, 90)
    cap = RealSenseCapture(syn.device, CaptureSettings(exposure_us=3000, white_balance_k=5000),
                           HAND, live=False)  # fmt: skip
    cap.start()
    rs = sdk()
    # manual exposure and white balance reached the sensor
    assert syn.sensor.get_option(rs.option.enable_auto_exposure) == 0
    assert syn.sensor.get_option(rs.option.exposure) == 3000
    assert syn.sensor.get_option(rs.option.enable_auto_white_balance) == 0
    assert syn.sensor.get_option(rs.option.white_balance) == 5000
    numbers = [1, 2, 3, 4, 6, 7, 8, 11, 12]  # 5, 9 and 10 lost on the way
    now_ms = time.time_ns() / 1e6
    feeder, sent = _feed(syn, numbers, now_ms, 1000 / 90, "global_time")
    frames = _drain(cap, len(numbers))
    feeder.join()
    cap.stop()
    assert [f.frame_number for f in frames] == numbers
    assert [f.color.header.seq for f in frames] == numbers
    assert cap.counters["frame_gaps"] == 2 and cap.counters["frames_missing"] == 3
    for f in frames:
        bgr, depth = sent[f.frame_number]
        assert f.color.encoding == "bgr8" and (f.color.width, f.color.height) == (W, H)
        assert np.array_equal(np.frombuffer(f.color.data, np.uint8).reshape(H, W, 3), bgr)
        assert f.depth is not None and f.depth.encoding == "z16"
        assert _interior_matches(np.frombuffer(f.depth.data, "<u2").reshape(H, W), depth)
        assert f.depth.header == f.color.header == f.info.header
        # global_time is CLOCK_REALTIME ms: the stamp is the device's, to the ns
        assert f.color.header.stamp_ns == round((now_ms + f.frame_number * 1000 / 90) * 1e6)
        assert (f.info.fx, f.info.fy, f.info.cx, f.info.cy) == (
            INTR.fx, INTR.fy, INTR.cx, INTR.cy)  # fmt: skip
        assert f.info.distortion == pytest.approx(list(INTR.coeffs))
        assert f.info.depth_scale_m == pytest.approx(1e-4)
        assert f.info.T_hand_camera == T_hand_camera(HAND)


def test_hardware_clock_stamps_are_mapped_onto_the_host_clock() -> None:
    syn = SyntheticD405(INTR, 90)
    cap = RealSenseCapture(syn.device, CaptureSettings(depth=False), HAND, live=False)
    cap.start()
    numbers = list(range(1, 9))
    feeder, _ = _feed(syn, numbers, 5_000.0, 20.0, "hardware_clock")  # device clock near 0
    t_start = time.time_ns()
    frames = _drain(cap, len(numbers))
    feeder.join()
    cap.stop()
    assert [f.frame_number for f in frames] == numbers
    stamps = [f.color.header.stamp_ns for f in frames]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    for f in frames:
        assert f.depth is None and f.domain == "hardware_clock"
        assert t_start - 1_000_000_000 < f.color.header.stamp_ns <= f.arrival_ns


def test_unsupported_mode_names_what_the_device_offers() -> None:
    syn = SyntheticD405(INTR, 90, extra_fps=(30,))
    cap = RealSenseCapture(syn.device, CaptureSettings(fps=60), HAND, live=False)
    with pytest.raises(UnsupportedModeError) as err:
        cap.start()
    assert "848x480@60" in str(err.value) and "color bgr8 848x480@30" in str(err.value)


def test_out_of_range_exposure_is_refused_with_the_range() -> None:
    syn = SyntheticD405(INTR, 90)
    cap = RealSenseCapture(syn.device, CaptureSettings(exposure_us=500_000), HAND, live=False)
    with pytest.raises(CaptureError, match=r"exposure_us=500000 .*\[1, 200000\]"):
        cap.start()


def test_missing_recording_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(CaptureError, match="no such file"):
        open_capture(CaptureSettings(bag=str(tmp_path / "none.bag")), HAND)


def record_synthetic(path: Path, numbers: list[int], t0_ms: float, period_ms: float,
                     domain: str = "global_time") -> dict:  # fmt: skip
    """Record a software D405 with rs.recorder while streaming it through the capture code."""
    rs = sdk()
    syn = SyntheticD405(INTR, 90)
    rec = rs.recorder(str(path), syn.device)
    cap = RealSenseCapture(rec, CaptureSettings(), HAND, live=False)
    cap.start()
    feeder, sent = _feed(syn, numbers, t0_ms, period_ms, domain)
    frames = _drain(cap, len(numbers))
    feeder.join()
    cap.stop()
    del cap, rec  # the recorder writes the file when released
    assert [f.frame_number for f in frames] == numbers
    return sent


def test_a_recording_plays_back_through_the_same_path(tmp_path: Path) -> None:
    path = tmp_path / "synthetic.db3"  # SDK >= 2.57 records ROS2 bags (.db3)
    numbers = list(range(1, 13))
    t0_ms = 1_700_000_000_000.0  # a recorded global_time stamp (2023-11-14)
    sent = record_synthetic(path, numbers, t0_ms, 1000 / 90)
    cap = open_capture(CaptureSettings(bag=str(path), real_time=False), HAND)
    frames = _drain(cap, 100)
    cap.stop()
    assert cap.finished
    assert [f.frame_number for f in frames] == numbers
    for f in frames:
        bgr, depth = sent[f.frame_number]
        assert np.array_equal(np.frombuffer(f.color.data, np.uint8).reshape(H, W, 3), bgr)
        assert f.depth is not None
        assert _interior_matches(np.frombuffer(f.depth.data, "<u2").reshape(H, W), depth)
        assert f.color.header.stamp_ns == round((t0_ms + f.frame_number * 1000 / 90) * 1e6)
        assert (f.info.fx, f.info.cx, f.info.cy) == (INTR.fx, INTR.cx, INTR.cy)
