"""Speed of the simulator in lock-step without the bus: physics and rendering per frame.

    python -m beltgrip.bench.sim [--frames N] [--objects circle,square,...]

Prints JSON: per object, milliseconds per control period for physics (Simulator.step),
rendering (Simulator.render: colour image message, optional depth) and both, and the
real-time factor (control period / both), the issue's "physics plus rendering"; the
physics with the hand holding still from the start pose (`held_physics_cpu_ms`, the
slowest state: a face flat on a belt) and both states' contact counts. Also the
hand state and ground truth the sim node builds every frame besides (`state_cpu_ms`, not
in the factor) and the CPU's model: figures per core compare only on one CPU.

One thread (OpenCV limited to 1 thread; MuJoCo is single-threaded). Belts turn the object
as a controller would (-10 / +10 mm/s with the fingers squeezing slightly), so contacts
are active as in a trial. Wall-clock (perf_counter) and CPU figures are both given: on a
shared machine the CPU figure is the fairer one. The CPU figure is the simulating thread's
own (thread_time): the process also holds idle OpenBLAS worker threads, whose
spin-waiting process_time would add although they do none of this work. The process is
pinned to one core, as the perception benchmark is.
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from beltgrip.bench import cpu_model, pin_to_one_core
from beltgrip.hand import load_hand
from beltgrip.schemas.messages import LR, HandCommand, Header
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator


def bench_one(name: str, frames: int, params: SimParams) -> dict[str, float]:
    sim = Simulator(load_hand(), sample(name), params, seed=0)
    t_phys = c_phys = t_rend = c_rend = c_state = 0.0
    contacts = []
    for _ in range(frames):
        if sim.status != "running":
            sim.reset()
        cmd = HandCommand(
            Header(sim.seq, sim.stamp_ns), LR(0.2, -0.2), LR(-10.0, 10.0), sim.stamp_ns + 10**9
        )
        w0, c0 = time.perf_counter(), time.thread_time()
        sim.step(cmd)
        w1, c1 = time.perf_counter(), time.thread_time()
        contacts.append(sim.data.ncon)
        sim.render()
        w2, c2 = time.perf_counter(), time.thread_time()
        sim.hand_state()
        sim.truth()
        c_state += time.thread_time() - c2
        t_phys += w1 - w0
        c_phys += c1 - c0
        t_rend += w2 - w1
        c_rend += c2 - c1
    period = params.control_period_s
    both_w = (t_phys + t_rend) / frames
    both_c = (c_phys + c_rend) / frames
    return {
        "physics_ms": round(t_phys / frames * 1e3, 4),
        "render_ms": round(t_rend / frames * 1e3, 4),
        "total_ms": round(both_w * 1e3, 4),
        "realtime_factor": round(period / both_w, 1),
        "physics_cpu_ms": round(c_phys / frames * 1e3, 4),
        "render_cpu_ms": round(c_rend / frames * 1e3, 4),
        "realtime_factor_cpu": round(period / both_c, 1),
        "state_cpu_ms": round(c_state / frames * 1e3, 4),
        "contacts_median": float(np.median(contacts)),
        **held(name, min(frames, 100), params),
    }


def held(name: str, frames: int, params: SimParams) -> dict[str, float]:
    """Physics per frame with the hand holding still from the start pose (belts 0, fingers
    0: the bridge's hold, and every trial's first frames), and the contacts' count beside
    the turning figure's. A face flat on a belt touches it at many points (the square's
    start pose: 28 a side); a corner at a few. The solver's cost follows the contacts, so
    this is the simulator's slowest state: what a real-time run (the hardware-in-the-loop
    pipeline, nodes/hil_sim.py) must keep up with."""
    sim = Simulator(load_hand(), sample(name), params, seed=0)
    cpu, contacts = 0.0, []
    for _ in range(frames):
        cmd = HandCommand(
            Header(sim.seq, sim.stamp_ns), LR(0.0, 0.0), LR(0.0, 0.0), sim.stamp_ns + 10**9
        )
        c0 = time.thread_time()
        sim.step(cmd)
        cpu += time.thread_time() - c0
        contacts.append(sim.data.ncon)
    return {
        "held_physics_cpu_ms": round(cpu / frames * 1e3, 4),
        "held_contacts_median": float(np.median(contacts)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--objects", default="circle,square,l_angle,star,pear")
    ap.add_argument("--depth", action="store_true", help="also render depth")
    ap.add_argument("--noise", type=float, default=0.0, help="noise sigma (8-bit levels)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    pinned = pin_to_one_core()
    params = SimParams(depth=args.depth, noise_sigma=args.noise)
    out = {
        "control_period_ms": round(params.control_period_s * 1e3, 3),
        "physics_dt_ms": params.physics_dt_s * 1e3,
        "belt_segments": params.belt_segments,
        "frames": args.frames,
        "pinned_to_one_core": pinned,
        "cpu": cpu_model(),
        "depth": args.depth,
        "noise_sigma": args.noise,
        "objects": {n: bench_one(n, args.frames, params) for n in args.objects.split(",")},
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
