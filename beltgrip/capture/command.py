"""Check a RealSense camera or play a .bag/.db3 recording through the capture code.

The `beltgrip capture` verb (for beltgrip/commands/capture.py to re-export): no bus, the
same code path as the capture node. `--list` lists cameras and their modes; otherwise it
streams N frames (from the camera, or `--bag FILE`) and prints a JSON summary: frames,
gaps, measured rate, stamp-to-arrival latency, intrinsics, counters. Exit 2 with a clear
message when there is no camera, the mode is not offered, or the file is unreadable.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--list", action="store_true", help="list connected cameras and modes")
    parser.add_argument("--bag", metavar="FILE", help="play this recording (.bag or .db3)")
    parser.add_argument(
        "--no-real-time",
        action="store_true",
        help="with --bag: play as fast as frames are handled, dropping none",
    )
    parser.add_argument("--frames", type=int, default=90, help="stop after N frames (default 90)")
    parser.add_argument("--fps", type=int, default=0, help="30/60/90 (default: hand.toml)")
    parser.add_argument("--serial", default="", help="camera serial (default: the first one)")
    parser.add_argument("--no-depth", action="store_true", help="colour only")
    parser.add_argument("--exposure-us", type=float, default=5000.0, help="manual exposure")
    parser.add_argument("--white-balance-k", type=float, default=4600.0, help="manual WB")
    parser.add_argument("--hand", default=None, help="hand file (default pipelines/hand.toml)")


def main(args: argparse.Namespace) -> int:
    from beltgrip.capture.realsense import (
        CaptureError,
        find_live_device,
        list_devices,
        open_capture,
        stream_modes,
    )
    from beltgrip.capture.settings import CaptureSettings
    from beltgrip.hand import load_hand

    try:
        if args.list:
            devices = list_devices()
            for d in devices:
                d["modes"] = stream_modes(find_live_device(d["serial"]))  # type: ignore[assignment]
            print(json.dumps(devices, indent=2))
            return 0 if devices else 2
        settings = CaptureSettings(
            fps=args.fps, serial=args.serial, depth=not args.no_depth,
            exposure_us=args.exposure_us, white_balance_k=args.white_balance_k,
            bag=args.bag or "", real_time=not args.no_real_time,
        )  # fmt: skip
        cap = open_capture(settings, load_hand(args.hand), log=lambda t: print(t, file=sys.stderr))
    except (CaptureError, ValueError) as exc:
        print(f"capture: {exc}", file=sys.stderr)
        return 2
    frames = []
    t0 = time.monotonic()
    try:
        while len(frames) < args.frames and not cap.finished:
            f = cap.read(timeout_s=1.0)
            if f is not None:
                frames.append(f)
    except CaptureError as exc:
        print(f"capture: {exc}", file=sys.stderr)
        return 2
    finally:
        cap.stop()
    wall = time.monotonic() - t0
    out: dict = {"frames": len(frames), "wall_s": wall, "counters": dict(cap.counters)}
    if frames:
        st = np.array([f.color.header.stamp_ns for f in frames], dtype=np.int64)
        lat = np.array([f.arrival_ns - f.color.header.stamp_ns for f in frames]) / 1e6
        out["rate_from_stamps_hz"] = float((len(st) - 1) / ((st[-1] - st[0]) / 1e9)) if len(
            st) > 1 else None  # fmt: skip
        out["arrival_minus_stamp_ms"] = {"p50": float(np.median(lat)), "max": float(lat.max())}
        out["domain"] = frames[0].domain
        i = frames[0].info
        out["intrinsics"] = {
            "fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy,
            "distortion": i.distortion, "depth_scale_m": i.depth_scale_m,
        }  # fmt: skip
        out["first_seq"], out["last_seq"] = frames[0].color.header.seq, frames[-1].color.header.seq
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="python -m beltgrip.capture.command", description=__doc__)
    add_arguments(p)
    sys.exit(main(p.parse_args()))
