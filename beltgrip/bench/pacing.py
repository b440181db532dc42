"""The bench cameras' pacing: phases of frames at set rates, each sent when its time comes.

The e2e bench's camera (e2e_camera.py), the dora graph's (dora_nodes/camera.py, through
e2e_camera.paced_frames) and the raw bus floor's source (bus_floor.py) all send by these
two, so every graph is fed to the same schedule and reports its lateness the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any


def plan(rates_hz: list[float], seconds: float, warmup_s: float) -> list[dict[str, Any]]:
    """The publication phases: a warm-up at the first rate, then each rate for `seconds`;
    seq numbers run on across phases."""
    if not rates_hz or any(r <= 0 for r in rates_hz) or seconds <= 0:
        raise ValueError(f"need positive rates and seconds, got {rates_hz}, {seconds}")
    phases, seq = [], 0
    for name, rate, secs in [("warmup", rates_hz[0], warmup_s)] + [
        (f"{r:g}fps", r, seconds) for r in rates_hz
    ]:
        count = max(1, int(round(rate * secs))) if secs > 0 else 0
        if count:
            phases.append({"name": name, "rate_hz": rate, "first_seq": seq, "count": count})
            seq += count
    return phases


def paced_seqs(
    phases: list[dict[str, Any]],
    report: list[dict[str, Any]],
    stopping: Callable[[], bool] | None = None,
) -> Iterator[int]:
    """Each phase's seqs at its rate, each yielded when its time comes (the caller sends
    it then). Per phase, `report` gets what was sent, how many went out over a period
    behind their time, and the rate achieved; `stopping` ends it early.

    A phase's first frame is due one period of the last phase after its last frame, as a
    camera changing rate sends it: starting the phase "now" sent two frames at once at
    every change, and perception's newest-frame rule dropped the first (the last frame
    of every phase but the last was counted unanswered)."""
    t_start: float | None = None
    for ph in phases:
        period = 1.0 / ph["rate_hz"]
        t_start = time.monotonic() if t_start is None else t_start
        late = sent = 0
        for k in range(ph["count"]):
            if stopping is not None and stopping():
                break
            dt = t_start + k * period - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            elif dt < -period:
                late += 1
            yield ph["first_seq"] + k
            sent += 1
        wall = time.monotonic() - t_start  # from the phase's first frame
        report.append({**ph, "sent": sent, "late": late, "achieved_hz": round(sent / wall, 2)})
        t_start += ph["count"] * period  # the next phase's first frame: a period after
