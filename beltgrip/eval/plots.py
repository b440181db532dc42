"""The plot of one run: orientation, finger width and belt velocities against time,
read back from the run's MCAP recording (the recording is the record of a run)."""

from __future__ import annotations

import math
from pathlib import Path

from beltgrip.recording.reader import TopicFilter, open_recording
from beltgrip.recording.tools import decode_recorded
from beltgrip.schemas.codec import MessageError
from beltgrip.schemas.messages import HandCommand, HandState, ObjectObservation, SimTruth


def run_series(mcap: Path) -> dict[str, list[float]]:
    """Time series (s from the first frame) of a recorded run."""
    s: dict[str, list[float]] = {
        k: []
        for k in (
            "truth_t",
            "truth_deg",
            "obs_t",
            "obs_deg",
            "state_t",
            "width_mm",
            "belt_l",
            "belt_r",
            "cmd_t",
            "cmd_belt_l",
            "cmd_belt_r",
        )
    }
    t0: int | None = None
    theta0: float | None = None
    keep = TopicFilter(["sim.truth", "perception.object", "hand.state", "control.command"])
    with open_recording(mcap) as f:
        for m in f.messages(keep):
            try:
                msg = decode_recorded(m)
            except MessageError:
                continue
            stamp = msg.header.stamp_ns
            t0 = stamp if t0 is None else t0
            t = (stamp - t0) / 1e9
            if isinstance(msg, SimTruth):
                theta0 = msg.theta_rad if theta0 is None else theta0
                s["truth_t"].append(t)
                s["truth_deg"].append(math.degrees(msg.theta_rad - theta0))
            elif isinstance(msg, ObjectObservation) and msg.found and theta0 is not None:
                s["obs_t"].append(t)
                s["obs_deg"].append(math.degrees(msg.theta_rad - theta0))
            elif isinstance(msg, HandState):
                s["state_t"].append(t)
                s["width_mm"].append(msg.finger_pos_mm.right - msg.finger_pos_mm.left)
                s["belt_l"].append(msg.belt_vel_mm_s.left)
                s["belt_r"].append(msg.belt_vel_mm_s.right)
            elif isinstance(msg, HandCommand):
                s["cmd_t"].append(t)
                s["cmd_belt_l"].append(msg.belt_vel_mm_s.left)
                s["cmd_belt_r"].append(msg.belt_vel_mm_s.right)
    return s


def plot_run(mcap: Path, png: Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = run_series(mcap)
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(s["truth_t"], s["truth_deg"], label="true (simulator)")
    ax[0].plot(s["obs_t"], s["obs_deg"], ".", ms=2, label="observed (perception)")
    ax[0].set_ylabel("rotation (deg)")
    ax[0].legend(fontsize=8)
    ax[1].plot(s["state_t"], s["width_mm"])
    ax[1].set_ylabel("finger width (mm)")
    ax[2].plot(s["state_t"], s["belt_l"], label="left belt")
    ax[2].plot(s["state_t"], s["belt_r"], label="right belt")
    ax[2].plot(s["cmd_t"], s["cmd_belt_l"], ":", lw=0.8, label="left command")
    ax[2].plot(s["cmd_t"], s["cmd_belt_r"], ":", lw=0.8, label="right command")
    ax[2].set_ylabel("belt velocity (mm/s)")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(fontsize=8, ncol=2)
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
