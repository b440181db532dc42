"""The belt's discretisation: does a result move with the segment count? (issue 17)

    python -m beltgrip.bench.belt_convergence [--segments 24,48] [--squeeze 1.25,3,4.5,5.7]
        [--step fixed|scaled|both] [--reference 24,0.0005]

Open-loop tipping test. The large rectangle stands at 92 deg (its 30 mm sides on the
belts, just past its hard orientation), each finger pressed `squeeze` mm past contact
and then held; the belts run a counter-clockwise pair at 10 mm/s. Friction decides
whether the belts' couple tips it over its corners (section VI-D; the statics bound for
rigid belts is mu > L / W = 1.5). For each segment count and squeeze the critical
friction coefficient is found by bisection on the object's friction: the lowest mu at
which the rectangle turns past 100 deg within `--seconds`. Also printed: the belt's
largest deflection at the grasp (mm) and the grasp force (N).

The segment count is varied two ways: at the default physics step (the segment's
numerical mass grows with the count, model.py: belt_segment_mass_kg) and with the step
scaled as 1 / count from `--reference` (default: the simulator's own, 24 segments at
0.5 ms, 1.4 kg/m: 48 at 0.25 ms), which keeps the belt's line density, so that only the
geometry's resolution changes (`--reference 12,0.002`: the earlier default's 5.7 kg/m,
results/belt-convergence/README.md's other tables). Prints JSON lines on stdout, a table on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from beltgrip.hand import load_hand
from beltgrip.schemas.messages import LR, HandCommand, Header
from beltgrip.sim.model import object_friction
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator

START_DEG = 92.0
TIPPED_DEG = 100.0
BELT_MM_S = 10.0


def tips(
    n_seg: int, dt: float, squeeze_mm: float, mu: float, seconds: float
) -> tuple[bool, float, float]:
    """(tipped past TIPPED_DEG, max belt deflection at the grasp mm, grasp force N)."""
    hand = load_hand()
    obj = sample("rectangle")
    params = SimParams(
        belt_segments=n_seg,
        physics_dt_s=dt,
        init_angle_deg=START_DEG,
        init_squeeze_mm=squeeze_mm,
        friction_scale=mu / object_friction(hand, obj),
        stall_s=1e6,
        timeout_s=1e6,
    )
    sim = Simulator(hand, obj, params, seed=0)
    dl, dr = sim.belt_deflection_mm()
    deflection = float(max(dl.max(), dr.max()))
    force = 0.5 * (sim.grasp_force_n()[0] - sim.grasp_force_n()[1])
    th0 = sim.object_pose_mm()[2]
    for _ in range(round(seconds / params.control_period_s)):
        if sim.status != "running":
            break
        sim.step(
            HandCommand(
                Header(sim.seq, sim.stamp_ns),
                LR(0.0, 0.0),
                LR(-BELT_MM_S, BELT_MM_S),
                sim.stamp_ns + 10**9,
            )
        )
        turned = math.degrees(sim.object_pose_mm()[2] - th0)
        if START_DEG + turned >= TIPPED_DEG:
            return True, deflection, force
    return False, deflection, force


def critical_mu(
    n_seg: int, dt: float, squeeze_mm: float, seconds: float, lo: float, hi: float, tol: float
) -> tuple[float, float, float]:
    """The lowest friction that tips it, to `tol` (hi if none up to hi does)."""
    ok_hi, d, f = tips(n_seg, dt, squeeze_mm, hi, seconds)
    if not ok_hi:
        return math.inf, d, f
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if tips(n_seg, dt, squeeze_mm, mid, seconds)[0]:
            hi = mid
        else:
            lo = mid
    return hi, d, f


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", default="24,48", help="segment counts per belt")
    ap.add_argument("--squeeze", default="1.25,3,4.5,5.7", help="mm per finger past contact")
    ap.add_argument("--seconds", type=float, default=3.0, help="time allowed to tip")
    ap.add_argument("--mu-max", type=float, default=2.0, help="bisection's upper bound")
    ap.add_argument("--tol", type=float, default=0.02, help="bisection's tolerance on mu")
    ap.add_argument(
        "--step", choices=("fixed", "scaled", "both"), default="both",
        help="physics step: the default, scaled with 1 / count (--reference's line "
        "density), or both",
    )  # fmt: skip
    ap.add_argument(
        "--reference", default="",
        help="N,DT: the belt whose line density --step scaled keeps (default: SimParams')",
    )  # fmt: skip
    a = ap.parse_args(argv)
    segs = [int(v) for v in a.segments.split(",")]
    squeezes = [float(v) for v in a.squeeze.split(",")]
    defaults = SimParams()
    # one belt line density for every count (model.py, belt_segment_mass_kg)
    if a.reference:
        n_ref, dt_ref = a.reference.split(",")
        dt_per_segment = float(dt_ref) * int(n_ref)
    else:
        dt_per_segment = defaults.physics_dt_s * defaults.belt_segments
    modes = ("fixed", "scaled") if a.step == "both" else (a.step,)
    rows = []
    for mode in modes:
        for n in segs:
            dt = defaults.physics_dt_s if mode == "fixed" else dt_per_segment / n
            for sq in squeezes:
                mu, d, f = critical_mu(n, dt, sq, a.seconds, 0.3, a.mu_max, a.tol)
                row = {
                    "step": mode, "segments": n, "physics_dt_ms": round(dt * 1e3, 4),
                    "squeeze_mm": sq, "critical_mu": None if math.isinf(mu) else round(mu, 3),
                    "deflection_mm": round(d, 3), "grasp_force_n": round(f, 2),
                }  # fmt: skip
                rows.append(row)
                print(json.dumps(row), flush=True)
    print("step    seg  dt ms  squeeze  deflection  force N  critical mu", file=sys.stderr)
    for r in rows:
        mu = f"{r['critical_mu']:.2f}" if r["critical_mu"] is not None else f"> {a.mu_max}"
        print(
            f"{r['step']:7} {r['segments']:4} {r['physics_dt_ms']:6.3f} {r['squeeze_mm']:7.2f}"
            f" {r['deflection_mm']:10.2f} {r['grasp_force_n']:8.2f}  {mu}",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
