"""Benchmark of the capture path: software D405 frames -> CapturedFrame, with/without depth.

Prints JSON: per-frame time of `RealSenseCapture.read()` (pairing, rs.align, stamping,
message building) and the encoded message sizes. Run:
    /work/main/.venv/bin/python -m beltgrip.bench.capture
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np

from beltgrip.capture.frames import Intrinsics
from beltgrip.capture.realsense import RealSenseCapture
from beltgrip.capture.settings import CaptureSettings
from beltgrip.capture.synthetic import SyntheticD405, pattern
from beltgrip.hand import load_hand
from beltgrip.schemas.codec import encode


def _run(depth: bool, n: int) -> dict:
    hand = load_hand()
    c = hand.camera
    syn = SyntheticD405(Intrinsics(c.width, c.height, c.fx, c.fy, c.cx, c.cy), c.fps)
    cap = RealSenseCapture(
        syn.device, CaptureSettings(depth=depth, queue_frames=2 * n + 8), hand, live=False
    )
    cap.start()
    frames = [pattern(i, c.width, c.height) for i in range(4)]

    def feed() -> None:
        for i in range(1, n + 1):
            b, d = frames[i % 4]
            syn.push(i, 1000.0 + i * 1000 / c.fps, b, d if depth else None)

    t = threading.Thread(target=feed)
    t.start()
    t.join()  # every frame queued first: read() timings then exclude the producer
    times, sizes = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        f = cap.read(2.0)
        times.append(time.perf_counter() - t0)
        if f is None:
            break
        sizes.append(len(encode(f.color)) + (len(encode(f.depth)) if f.depth else 0))
    cap.stop()
    ms = np.array(times[: len(sizes)]) * 1e3
    return {
        "frames": len(sizes),
        "read_ms_p50": float(np.median(ms)),
        "read_ms_p99": float(np.percentile(ms, 99)),
        "max_fps_single_core": float(1000 / np.median(ms)),
        "bytes_per_frame": int(np.median(sizes)),
        "counters": dict(cap.counters),
    }


def main() -> None:
    out = {"colour_only": _run(False, 200), "colour_and_aligned_depth": _run(True, 200)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
