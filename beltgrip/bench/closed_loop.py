"""Closed loop in-process: simulator -> perception -> controller, per object and method.

    python -m beltgrip.bench.closed_loop [--objects square,circle,rectangle] [--methods ...]

For each (object, method) runs one trial of the paper's experiment (VI-A: rotate to 360 deg)
in lock-step: state = sim.hand_state(); color, depth = sim.render();
obs = perception.step(color, sim.camera_info(), depth); cmd = controller.step(obs, state);
stop when the simulator's trial status leaves "running"; else sim.step(cmd). Prints one
JSON list: outcome (the simulator's status, or goal_reached when the controller reached its
goal), final and maximum rotation since the start (ground truth, deg), frames, simulated
seconds, how often the controller held (phases), and the physics' own CPU per frame
(`physics_cpu_ms`: sim.step's thread time, p50 / p95 / max, and how many frames took
longer than a control period): what a real-time simulator must compute within a period,
beside whatever else shares its core (the hardware-in-the-loop run's world).
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import time

from beltgrip.control.controller import Controller, ControllerParams
from beltgrip.hand import load_hand
from beltgrip.percentile import nearest_rank
from beltgrip.perception.pipeline import Perception
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator


def trial(name: str, size: str, method: str, timeout_s: float, seed: int = 0) -> dict:
    hand = load_hand()
    sim = Simulator(hand, sample(name, size), SimParams(timeout_s=timeout_s), seed=seed)
    perception = Perception(hand=hand)
    controller = Controller(ControllerParams(method=method), hand)
    phases: collections.Counter[str] = collections.Counter()
    theta0 = sim.truth().theta_rad
    max_deg = 0.0
    frames = 0
    physics_ms: list[float] = []
    t0 = time.perf_counter()
    while True:
        state = sim.hand_state()
        color, depth = sim.render()
        obs = perception.step(color, sim.camera_info(), depth)
        cmd, _ = controller.step(obs, state)
        phases[cmd.phase] += 1
        truth = sim.truth()
        max_deg = max(max_deg, math.degrees(truth.theta_rad - theta0))
        if truth.status != "running" or cmd.phase == "goal_reached":
            break
        c0 = time.thread_time()
        sim.step(cmd)
        physics_ms.append((time.thread_time() - c0) * 1e3)
        frames += 1
    return {
        "object": f"{name}/{size}",
        "method": method,
        # the simulator's verdict; "goal_reached" when the controller ended the trial by
        # holding at its goal (as the paper's experiment ends) while the true angle was
        # still short of the simulator's success band (an estimate error)
        "outcome": truth.status if truth.status != "running" else "goal_reached",
        "detail": truth.detail,
        "final_deg": round(math.degrees(truth.theta_rad - theta0), 2),
        "max_deg": round(max_deg, 2),
        "frames": frames,
        "sim_s": round(truth.sim_time_s, 2),
        "wall_s": round(time.perf_counter() - t0, 1),
        "phases": dict(phases),
        "physics_cpu_ms": {
            "p50": nearest_rank(physics_ms, 0.5, 2),
            "p95": nearest_rank(physics_ms, 0.95, 2),
            "max": round(max(physics_ms), 2) if physics_ms else None,
            "frames_over_a_period": sum(x > sim.params.control_period_s * 1e3 for x in physics_ms),
        },
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="square,circle,rectangle")
    ap.add_argument("--size", default="large", choices=["large", "small"])
    ap.add_argument("--methods", default="proposed,A,B")
    ap.add_argument("--timeout-s", type=float, default=120.0, help="simulated seconds")
    args = ap.parse_args(argv)
    results = [
        trial(o, args.size, m, args.timeout_s)
        for o in args.objects.split(",")
        for m in args.methods.split(",")
    ]
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
