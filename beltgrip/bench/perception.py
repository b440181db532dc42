"""Speed of perception per 848x480 frame on one core, side by side with a plain
full-frame OpenCV implementation of the same steps.

Frames: a sample turning through a revolution, rendered by the simulator's camera
(beltgrip.sim.camera) with sensor noise. OpenCV is limited to one thread
(cv2.setNumThreads(1)) and, where the OS allows, the process is pinned to one CPU.
"baseline" runs the same steps without a region of interest or tracking window: HSV of
the whole frame, object and marker masks, external contours, moments, Douglas-Peucker,
convex hull, extreme vertices, marker centroid, conversion to mm.
Beside them, `window_segmentation`: the masks and outer contour alone on each frame's
search window (the one the step used), the share of a frame that scales with pixels; the
rest of the step is the outline's analysis (contacts, sub-pixel edges, projection).
Prints JSON: p50/p99/mean ms of each and the ratio of the medians.
Usage: python -m beltgrip.bench.perception [--frames 300] [--sample square] [--mode color]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import cv2
import numpy as np

from beltgrip.bench import cpu_model, pin_to_one_core
from beltgrip.bench.perception_accuracy import camera_info
from beltgrip.hand import load_hand
from beltgrip.perception.pipeline import Perception, PerceptionParams, image_array
from beltgrip.perception.segmentation import hsv_mask
from beltgrip.schemas.messages import Header, Image
from beltgrip.sim.camera import Camera
from beltgrip.sim.objects import sample


def baseline(color: Image, params: PerceptionParams, mm_per_px: float) -> tuple:
    """The straightforward full-frame implementation of the same steps."""
    bgr = image_array(color, "bgr8")
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    marker = hsv_mask(hsv, params.marker_hsv)
    mask = cv2.bitwise_or(hsv_mask(hsv, params.object_hsv), marker)
    cs, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(cs, key=cv2.contourArea)
    m = cv2.moments(c)
    cen = (m["m10"] / m["m00"], m["m01"] / m["m00"])
    poly = cv2.approxPolyDP(c, params.epsilon_mm / mm_per_px, True)
    hull = cv2.convexHull(poly).reshape(-1, 2)
    left, right = hull[np.argmin(hull[:, 0])], hull[np.argmax(hull[:, 0])]
    mm = cv2.moments(marker, binaryImage=True)
    mk = (mm["m10"] / mm["m00"], mm["m01"] / mm["m00"])
    theta = math.atan2(-(mk[1] - cen[1]), mk[0] - cen[0])
    return cen, left, right, theta


def _segment_window(p: Perception, color: Image, win: tuple[int, int, int, int]) -> float:
    """Seconds to segment `color` in `win` as Perception.step does (Perception.segment)."""
    bgr = image_array(color, "bgr8")
    t0 = time.perf_counter()
    p.segment(bgr, win)
    return time.perf_counter() - t0


def _stats(ts: list[float]) -> dict:
    a = np.array(ts) * 1e3
    return {
        "p50_ms": round(float(np.median(a)), 4),
        "p99_ms": round(float(np.percentile(a, 99)), 4),
        "mean_ms": round(float(a.mean()), 4),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--sample", default="square")
    ap.add_argument("--size", default="large")
    ap.add_argument("--mode", default="color", choices=["color", "auto"])
    ap.add_argument("--noise", type=float, default=3.0)
    a = ap.parse_args(argv)
    cv2.setNumThreads(1)
    pinned = pin_to_one_core()
    hand = load_hand()
    obj = sample(a.sample, a.size, hand.geometry.max_width_mm)
    cam = Camera(hand, seed=1, noise_sigma=a.noise)
    g = hand.geometry
    seg_y = g.belt_top_y_mm - g.belt_length_mm / 12 * (np.arange(12) + 0.5)
    zeros = (np.zeros(12), np.zeros(12))
    outline, marker = np.asarray(obj.outline_mm), np.asarray(obj.marker_mm)
    frames = []
    for k in range(a.frames):
        th = 2 * math.pi * k / a.frames
        R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        world = outline @ R.T + (0.0, g.belt_mid_y_mm)
        mk = R @ marker + (0.0, g.belt_mid_y_mm)
        ex = (float(world[:, 0].min()), float(world[:, 0].max()))
        img, _ = cam.render(world, tuple(mk), ex, zeros, seg_y, obj.color_bgr, k, 0.0, False)
        w, h = img.shape[1], img.shape[0]
        frames.append(Image(Header(seq=k, stamp_ns=k), w, h, "bgr8", w * 3, img.tobytes()))
    info = camera_info(hand, 0)
    params = PerceptionParams(mode=a.mode)
    p = Perception(params, hand)
    mm_px = hand.camera.distance_mm / hand.camera.fx
    for f in frames[:10]:  # warm up caches and the allocator
        p.step(f, info)
        baseline(f, params, mm_px)
    p.reset()
    t_ours, t_base, found, windows = [], [], 0, []
    for f in frames:
        windows.append(p.search_window)  # after the warm-up: the ROI, then tracked
        t0 = time.perf_counter()
        o = p.step(f, info)
        t1 = time.perf_counter()
        baseline(f, params, mm_px)
        t2 = time.perf_counter()
        t_ours.append(t1 - t0)
        t_base.append(t2 - t1)
        found += o.found
    ours, base = _stats(t_ours), _stats(t_base)
    pairs = list(zip(frames, windows, strict=True))
    win = _stats([_segment_window(p, f, w) for f, w in pairs])
    area = [(w[2] - w[0]) * (w[3] - w[1]) / (f.width * f.height) for f, w in pairs]
    out = {
        "frames": a.frames,
        "found": found,
        "sample": f"{a.sample}/{a.size}",
        "mode": a.mode,
        "noise_sigma": a.noise,
        "opencv_threads": cv2.getNumThreads(),
        "pinned_to_one_cpu": pinned,
        "cpu": cpu_model(),
        "perception": ours,
        "baseline_full_frame": base,
        "speedup_p50": round(base["p50_ms"] / ours["p50_ms"], 2),
        # the segmentation alone (HSV, masks, outer contour) of each frame's search window:
        # what perception's pixels cost, whatever is done with the outline afterwards
        "window_segmentation": win,
        "window_area_of_frame_p50": round(float(np.median(area)), 3),
        "window_segmentation_vs_baseline_p50": round(win["p50_ms"] / base["p50_ms"], 3),
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
