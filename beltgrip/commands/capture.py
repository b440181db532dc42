"""Check a RealSense camera or play a .bag/.db3 recording through the capture code.

`--list` shows the cameras and their modes; `--frames N` captures N frames and prints a
JSON summary (rate, gaps, latency, intrinsics). Exit status 2 when no camera is found.
"""

from beltgrip.capture.command import add_arguments, main

__all__ = ["add_arguments", "main"]
