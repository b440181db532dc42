"""Closed loop in-process: simulator -> perception -> controller, per object and method.

    python -m beltgrip.bench.closed_loop [--objects square,circle,rectangle] [--methods ...]

For each (object, method) runs one trial of the paper's experiment (VI-A: rotate to 360 deg)
in lock-step: state = sim.hand_state(); color, depth = sim.render();
obs = perception.step(color, sim.camera_info(), depth); cmd = controller.step(obs, state);
stop when the simulator's trial status leaves "running"; else sim.step(cmd). Prints one
JSON list: outcome (the simulator's status, or goal_reached when the controller reached its
goal), final and maximum rotation since the start (ground truth, deg), frames, simulated
seconds, and how often the controller held (phases).
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import time

from beltgrip.control.controller import Controller, ControllerParams
from beltgrip.hand import load_hand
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
        sim.step(cmd)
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
