"""Did a real-time simulator keep real time? What the sim node (clock "realtime") and the
hil_sim node count, and the one sentence that says it: the node logs it when it ends, and
`beltgrip info` prints it from the node's newest recorded status.

Why it must be said: a simulated world that cannot compute a period's physics within the
period (a face flat on a belt makes ~28 contacts a side, about three times a corner's
cost; 12-26 ms of the 22.9 ms period on the project's 2-core VM) delivers its frames late,
as a camera never does, and every latency measured downstream of it includes that. On the
robot there is no such term. The figures:

- `late_frames`: frames published more than a period after they were due;
- `slips`, `slipped_us`: how often and for how long hil_sim slowed its world rather than
  fall more than `max_lag_frames` behind (nodes/hil_sim.py; the sim node never slows, it
  catches up by stepping back to back);
- the real-time factor: simulated seconds per wall second since frame 0, the figure
  robotics simulators report (Gazebo's "real time factor"): 1.0 kept real time on average.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

# the names in the node's NodeStatus; the frames are its published ground truths (one a frame)
REAL_TIME_FACTOR = "real_time_factor"
LATE_FRAMES = "late_frames"
SLIPS = "slips"
SLIPPED_US = "slipped_us"
FRAMES = "published:sim.truth"


def real_time_factor(sim_s: float, wall_s: float) -> float | None:
    """Simulated seconds per wall second; None before any time has passed on either."""
    if sim_s <= 0 or wall_s <= 0:
        return None
    return sim_s / wall_s


@dataclass(frozen=True)
class WorldTiming:
    """A real-time simulator's timing, as its NodeStatus carries it."""

    frames_published: int  # frame 0 included
    late_frames: int
    slips: int
    slipped_s: float
    real_time_factor: float

    @classmethod
    def of_status(
        cls, counters: Mapping[str, int], gauges: Mapping[str, float]
    ) -> WorldTiming | None:
        """The timing in a node's counters and gauges; None for a node that is not a
        real-time simulator past its first frame (no real-time factor yet: a lock-step
        simulator, or any other node)."""
        rtf = gauges.get(REAL_TIME_FACTOR)
        if rtf is None:
            return None
        return cls(
            frames_published=int(counters.get(FRAMES, 0)),
            late_frames=int(counters.get(LATE_FRAMES, 0)),
            slips=int(counters.get(SLIPS, 0)),
            slipped_s=counters.get(SLIPPED_US, 0) / 1e6,
            real_time_factor=float(rtf),
        )

    @property
    def kept_real_time(self) -> bool:
        return self.late_frames == 0 and self.slips == 0

    def text(self) -> str:
        """One sentence; when the world fell behind, what that means for the figures."""
        n, rtf = self.frames_published, f"real-time factor {self.real_time_factor:.3f}"
        if self.kept_real_time:
            return f"the simulated world kept real time ({n} frames, {rtf})"
        what = []
        if self.late_frames:
            what.append(f"{self.late_frames} of {n} frames more than a period late")
        if self.slips:
            what.append(f"slowed {self.slipped_s:.2f} s in {self.slips} slips")
        return (
            f"the simulated world fell behind real time: {', '.join(what)} ({rtf}): its "
            "physics took longer than a period at times on this machine, and the run's "
            "latencies include that lateness"
        )

    def to_dict(self) -> dict[str, float | int | bool]:
        return {**asdict(self), "kept_real_time": self.kept_real_time}


def timings_dict(worlds: Mapping[str, WorldTiming]) -> dict[str, dict[str, float | int | bool]]:
    """Node -> its timing as JSON, by node name: what `beltgrip info --json` and the demo's
    summary.json carry (`simulated_world`; empty when no world ran on the wall clock)."""
    return {node: worlds[node].to_dict() for node in sorted(worlds)}
