"""Success rate over the 32 samples under faults, against the clean run (issue 10).

    python -m beltgrip.bench.faults [--goal-deg 360] [--timeout-s 120] [--objects a,b]
                                    [--sizes large,small] [--workers 2] [--out runs/faults]
                                    [--latency-ms 20] [--jitter-ms 20] [--latency-only]

Each sample runs twice with the same seed (beltgrip.eval.trial: the pipelines/sim.toml
parameters, the trial's seeded placement and friction perturbation):
- clean: sim.toml as it is (lock-step, no latency, the file's image noise);
- faults: 10 % of frames dropped (`drop_prob` 0.1), the command of each frame applied after
  a latency of 20 +- 20 ms (uniform, seeded; `--latency-ms`, `--jitter-ms`), and three
  times the file's image noise; with `--latency-only`, the latency alone (what the robot's
  loop always has: the camera's transfer, perception, the controller, the bridge's cycle).

Latency model (why not the in-process lock-step loop as it is): lock-step applies frame k's
command at step k, zero latency. Here frame k's command arrives at k T + d_k and is applied
from the first step at or after that time; until then the previous command stays in force
(the simulator itself drops a command past its deadline, as the motor bridge does). d_k in
[0, 40] ms is 20 ms of pipeline latency +- the issue's 20 ms of jitter; with T = 22.9 ms a
command is applied one or two frames late, sometimes overtaken by the next one (the newest
arrived command wins, as the simulator node's real-time clock does).
Image noise x3: the file's sigma is a D405 in lab light; three times that is the same camera
at high gain in dim light (an assumption, not a measurement).

Prints one JSON object: per condition, successes / trials and the outcome counts, and the
samples whose outcome differs between the conditions. A trial's outcome is the
simulator's verdict (success, drop, stall, timeout) from ground truth.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from beltgrip.eval.trial import TrialSpec, lockstep_for, node_of_type, trial_pipeline, trial_seed
from beltgrip.pipeline import Pipeline, load_pipeline
from beltgrip.schemas.messages import HandCommand
from beltgrip.sim.objects import SAMPLE_NAMES
from beltgrip.sim.simulator import SimParams, simulator_for

DROP_PROB = 0.1
LATENCY_S = 0.020
JITTER_S = 0.020
NOISE_FACTOR = 3.0


def run_trial(
    p: Pipeline, sim_params: SimParams, latency: tuple[float, float] | None, seed: int
) -> dict[str, Any]:
    """One trial in-process with `sim_params`; `latency` (base_s, jitter_s) delays each
    command (see the module docstring), None applies it at once (run_in_process's loop)."""
    hand = p.hand()
    sim = simulator_for(hand, p.params[node_of_type(p, "sim")], p.dir, sim_params)
    loop = lockstep_for(p, hand)
    info = sim.camera_info()
    rng = np.random.default_rng(seed + 7919)  # separate from the sim's own draws
    T = sim.params.control_period_s
    pending: list[tuple[float, int, HandCommand]] = []  # (arrival time, seq, command)
    in_force: HandCommand | None = None
    frames = 0
    theta0 = sim.truth().theta_rad  # the marker's angle at the start, not 0
    while True:
        loop.add_state(sim.hand_state())
        t_k = sim.seq * T
        if not sim.frame_dropped():
            color, depth = sim.render()
            cmd = loop.frame(color, info, depth).cmd
            d = 0.0
            if latency is not None:
                d = max(0.0, latency[0] + rng.uniform(-latency[1], latency[1]))
            pending.append((t_k + d, cmd.header.seq, cmd))
        truth = sim.truth()
        if truth.status != "running":
            break
        arrived = [c for c in pending if c[0] <= t_k + 1e-12]
        if arrived:
            newest = max(arrived, key=lambda c: c[1])
            if in_force is None or newest[1] >= in_force.header.seq:
                in_force = newest[2]
            pending = [c for c in pending if c[0] > t_k + 1e-12]
        sim.step(in_force)
        frames += 1
    return {
        "outcome": truth.status,
        "final_deg": round(math.degrees(truth.theta_rad - theta0), 1),  # turned since start
        "sim_s": round(truth.sim_time_s, 1),
        "frames": frames,
        "detail": truth.detail,
    }


def _job(
    args: tuple[str, str, str, bool, float | None, float | None, tuple[float, float], bool],
) -> dict[str, Any]:
    pipeline_file, obj, size, faulty, goal_deg, timeout_s, latency, latency_only = args
    base = load_pipeline(pipeline_file)
    seed = trial_seed(0, obj, size, 0)
    p = trial_pipeline(base, TrialSpec("proposed", obj, size, 0, seed), goal_deg=goal_deg)
    sim = p.params[node_of_type(p, "sim")].sim  # the trial's, perturbation applied
    over: dict[str, Any] = {}
    if timeout_s is not None:
        over["timeout_s"] = timeout_s
    if faulty and not latency_only:
        over.update(drop_prob=DROP_PROB, noise_sigma=NOISE_FACTOR * sim.noise_sigma)
    t0 = time.perf_counter()
    res = run_trial(p, msgspec.structs.replace(sim, **over), latency if faulty else None, seed)
    res.update(sample=f"{obj}/{size}", condition="faults" if faulty else "clean")
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    return res


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pipeline", default="sim.toml")
    ap.add_argument("--objects", default=",".join(SAMPLE_NAMES))
    ap.add_argument("--sizes", default="large,small")
    ap.add_argument("--goal-deg", type=float, default=None, help="default: the file's (360)")
    ap.add_argument("--timeout-s", type=float, default=None, help="simulated; default: file's")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="", help="also append each trial to OUT/trials.jsonl")
    ap.add_argument("--latency-ms", type=float, default=LATENCY_S * 1e3, help="command latency")
    ap.add_argument("--jitter-ms", type=float, default=JITTER_S * 1e3, help="+- uniform")
    ap.add_argument(
        "--latency-only", action="store_true", help="the faulty run: latency, no drops or noise"
    )
    args = ap.parse_args(argv)
    if not (args.latency_ms >= 0 and args.jitter_ms >= 0):
        ap.error("--latency-ms and --jitter-ms must be >= 0")
    latency = (args.latency_ms * 1e-3, args.jitter_ms * 1e-3)
    jobs = [
        (args.pipeline, o, s, faulty, args.goal_deg, args.timeout_s, latency, args.latency_only)
        for o in args.objects.split(",")
        for s in args.sizes.split(",")
        for faulty in (False, True)
    ]
    out = Path(args.out) / "trials.jsonl" if args.out else None
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
    results = []
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for r in pool.imap_unordered(_job, jobs):
            results.append(r)
            if out:
                with out.open("a") as f:
                    f.write(json.dumps(r) + "\n")
    by = collections.defaultdict(dict)
    for r in results:
        by[r["sample"]][r["condition"]] = r
    summary: dict[str, Any] = {
        "goal_deg": args.goal_deg,
        "drop_prob": 0.0 if args.latency_only else DROP_PROB,
        "latency_ms": f"{args.latency_ms:g} +- {args.jitter_ms:g}",
        "noise_factor": 1.0 if args.latency_only else NOISE_FACTOR,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    for cond in ("clean", "faults"):
        rs = [r for r in results if r["condition"] == cond]
        summary[cond] = {
            "success": sum(r["outcome"] == "success" for r in rs),
            "trials": len(rs),
            "outcomes": dict(collections.Counter(r["outcome"] for r in rs)),
        }
    summary["differ"] = {
        s: {c: (v[c]["outcome"], v[c]["final_deg"]) for c in v}
        for s, v in sorted(by.items())
        if len({x["outcome"] for x in v.values()}) > 1
    }
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
