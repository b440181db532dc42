"""`beltgrip eval`'s trials per minute at --jobs 1 and 2 (the bench's `eval` section).

python -m beltgrip.bench.eval_rate [--trials 4]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

# The evaluation's trial-rate figure: short trials (to `EVAL_GOAL_DEG`) of two samples.
EVAL_GOAL_DEG = 20.0
EVAL_OBJECTS = ("square", "rectangle")
FULL_TRIAL_DEG = 360.0
# A trial whose controller stops within its goal tolerance short of the goal runs on until
# the simulator's timeout (120 simulated s in sim.toml): one such trial would be most of
# this section's time. The bench's copy of sim.toml ends trials after this many simulated
# seconds instead; outcomes are reported, so a timed-out trial is visible.
EVAL_TIMEOUT_S = 8.0


def eval_rate(trials_per_object: int, jobs_list: tuple[int, ...] = (1, 2)) -> dict[str, Any]:
    """Trials per minute of `run_grid` (the `beltgrip eval` engine) at each --jobs.

    Short trials (goal EVAL_GOAL_DEG) keep this section to seconds; they are not the
    paper's 360-degree trials. What is measured: wall time of the grid, trials and frames.
    The full-trial figure is an EXTRAPOLATION, labelled as such: measured frames per wall
    second (all trials, worker start-up included) divided by 360 times the frames per
    degree of the successful trials. A short trial's frames include the ramp-up from rest,
    which a full trial has once, so frames per degree are overstated and the extrapolated
    rate errs low."""
    import tomllib

    from beltgrip.eval.experiment import grid, run_grid
    from beltgrip.eval.report import split_errors
    from beltgrip.pipeline import PIPELINES_DIR

    doc = tomllib.loads((PIPELINES_DIR / "sim.toml").read_text())
    doc["hand"] = str((PIPELINES_DIR / doc.get("hand", "hand.toml")).resolve())
    doc["nodes"]["sim"]["params"].setdefault("sim", {})["timeout_s"] = EVAL_TIMEOUT_S
    out: dict[str, Any] = {
        "goal_deg": EVAL_GOAL_DEG,
        "objects": list(EVAL_OBJECTS),
        "trials_per_object": trials_per_object,
        "trial_timeout_sim_s": EVAL_TIMEOUT_S,
        "jobs": {},
    }
    for jobs in jobs_list:
        specs = grid(["proposed"], list(EVAL_OBJECTS), ["large"], trials_per_object, 0)
        with tempfile.TemporaryDirectory(prefix="beltgrip-bench-eval-") as d:
            pipeline = Path(d) / "sim.json"
            pipeline.write_text(json.dumps(doc))
            t0 = time.monotonic()
            recs = run_grid(specs, Path(d), str(pipeline), jobs=jobs, goal_deg=EVAL_GOAL_DEG)
            wall = time.monotonic() - t0
        recs, errored = split_errors(recs)
        if errored:  # an errored trial has no frames or angle: never a figure
            msg = errored[0].get("error", "")
            raise RuntimeError(f"{len(errored)} of the benchmark's trials errored: {msg}")
        frames = sum(r["frames"] for r in recs)
        sim_s = sum(r["duration_s"] for r in recs)
        ok = [r for r in recs if r["outcome"] == "success"]
        turned = sum(abs(r["final_angle_deg"]) for r in ok)
        fps = frames / wall
        frames_per_deg = sum(r["frames"] for r in ok) / turned if turned > 0 else math.nan
        out["jobs"][str(jobs)] = {
            "trials": len(recs),
            "outcomes": [r["outcome"] for r in recs],
            "wall_s": round(wall, 2),
            "trials_per_min_short": round(len(recs) / wall * 60, 1),
            "frames": frames,
            "frames_per_wall_s": round(fps, 1),
            "sim_s_per_wall_s": round(sim_s / wall, 2),
            "extrapolated_360deg_trials_per_min": round(
                fps / (frames_per_deg * FULL_TRIAL_DEG) * 60, 2
            )
            if turned > 0
            else None,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4, help="trials per object")
    a = ap.parse_args(argv)
    if a.trials < 1:
        ap.error("--trials must be >= 1")
    print(json.dumps(eval_rate(a.trials), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
