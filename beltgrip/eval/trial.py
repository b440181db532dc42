"""One trial of the experiment: a sample, a method, a seed -> outcome and angles.

A trial is defined by a pipeline (pipelines/sim.toml: the simulator's, perception's and
controller's parameters) with the trial's object, method, goal and seeded perturbations
applied (`trial_pipeline`). The same pipeline then runs either in-process
(`run_in_process`: the nodes' per-frame logic, beltgrip.lockstep, called directly, no
bus) or as processes over Zenoh (beltgrip.eval.bus_trial), so both paths use one set of
parameters and one set of pairing rules by construction.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from beltgrip.hand import ConfigError, HandConfig
from beltgrip.lockstep import Answer, Lockstep
from beltgrip.pipeline import Pipeline, parse_pipeline
from beltgrip.schemas.messages import HandCommand
from beltgrip.sim.simulator import simulator_for

# The paper's trial-to-trial variation, as the evaluation issue sets it: the placement
# of a sample by hand varies by a few degrees and about half a millimetre, friction
# between prints by about 10 %.
JITTER_DEG = 3.0
JITTER_MM = 0.5
FRICTION_SPREAD = 0.10
# ... and the image noise differs per trial (the simulator's noise is seeded by the trial's
# seed): a D405 at 848x480 in lab light shows about 2 grey levels of sensor noise.
IMAGE_NOISE_SIGMA = 2.0


@dataclass(frozen=True)
class TrialSpec:
    method: str
    object: str
    size: str
    trial: int
    seed: int
    shapes_file: str = ""

    @property
    def key(self) -> str:
        return record_key(vars(self))


def record_key(rec: dict[str, Any]) -> str:
    """method/object/size/trial: a trial's identity, the same for a spec and its record."""
    return f"{rec['method']}/{rec['object']}/{rec['size']}/{rec['trial']}"


def trial_seed(base_seed: int, obj: str, size: str, trial: int) -> int:
    """The same seed for every method, so the methods meet the same perturbations."""
    return zlib.crc32(f"{base_seed}/{obj}/{size}/{trial}".encode()) & 0x7FFFFFFF


def node_of_type(p: Pipeline, node_type: str) -> str:
    names = [n for n, s in p.spec.nodes.items() if s.type == node_type]
    if len(names) != 1:
        raise ConfigError(f"{p.path}: needs exactly one {node_type!r} node, has {len(names)}")
    return names[0]


def perturbation(seed: int) -> dict[str, Any]:
    """The seeded start-pose and friction perturbation of a trial."""
    rng = np.random.default_rng(seed)
    return {
        "angle_deg": float(rng.uniform(-JITTER_DEG, JITTER_DEG)),
        "offset_mm": (
            float(rng.uniform(-JITTER_MM, JITTER_MM)),
            float(rng.uniform(-JITTER_MM, JITTER_MM)),
        ),
        "friction_scale": float(1.0 + rng.uniform(-FRICTION_SPREAD, FRICTION_SPREAD)),
    }


def trial_pipeline(
    base: Pipeline,
    spec: TrialSpec,
    goal_deg: float | None = None,
    perturb: bool = True,
    extra: dict[str, dict[str, Any]] | None = None,
) -> Pipeline:
    """`base` with the trial's object, method, goal and perturbations applied.

    `extra` merges further parameters into nodes by name ({"sim": {"clock": ...}})."""
    raw = msgspec.to_builtins(base.spec)
    for name, node in raw["nodes"].items():
        node["params"] = msgspec.to_builtins(base.params[name])
    sim_n = node_of_type(base, "sim")
    ctl_n = node_of_type(base, "controller")
    sim = raw["nodes"][sim_n]["params"]
    sim.update(object=spec.object, size=spec.size, seed=spec.seed)
    sim["shapes_file"] = str(Path(spec.shapes_file).resolve()) if spec.shapes_file else ""
    ctl = raw["nodes"][ctl_n]["params"]
    ctl["method"] = spec.method
    if goal_deg is not None:
        sim["sim"]["goal_deg"] = goal_deg
        ctl["theta_goal_deg"] = goal_deg
    if perturb:
        pert = perturbation(spec.seed)
        sim["sim"]["init_angle_deg"] = sim["sim"].get("init_angle_deg", 0.0) + pert["angle_deg"]
        sim["sim"]["init_offset_mm"] = list(pert["offset_mm"])
        # the trial's spread around the pipeline's own friction (1 unless a sensitivity
        # study sets it, e.g. pipelines/sensitivity-friction.toml)
        sim["sim"]["friction_scale"] = (
            sim["sim"].get("friction_scale", 1.0) * pert["friction_scale"]
        )
        sim["sim"]["noise_sigma"] = max(sim["sim"].get("noise_sigma", 0.0), IMAGE_NOISE_SIGMA)
    for name, params in (extra or {}).items():
        raw["nodes"][name]["params"].update(params)
    raw["hand"] = str(base.hand_path())
    return parse_pipeline(raw, base.path)


@dataclass
class TrialResult:
    method: str
    object: str
    size: str
    trial: int
    seed: int
    outcome: str
    final_angle_deg: float
    max_angle_deg: float
    duration_s: float
    frames: int
    loop_fps: float
    detail: str = ""
    series: dict[str, list[float]] = field(default_factory=dict)

    def record(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("series")
        return d

    @classmethod
    def of(
        cls,
        spec: TrialSpec,
        outcome: str,
        final_deg: float,
        max_deg: float,
        duration_s: float,
        frames: int,
        wall_s: float,
        detail: str,
        series: dict[str, list[float]] | None = None,
    ) -> TrialResult:
        """A trial's result as the results file holds it, whichever loop ran it (in-process
        here, over the bus in eval/bus_trial.py): the spec's fields, the figures rounded
        the one way, the loop's rate from its wall time."""
        return cls(
            method=spec.method,
            object=spec.object,
            size=spec.size,
            trial=spec.trial,
            seed=spec.seed,
            outcome=outcome,
            final_angle_deg=round(final_deg, 3),
            max_angle_deg=round(max_deg, 3),
            duration_s=round(duration_s, 3),
            frames=frames,
            loop_fps=round(frames / wall_s, 1) if wall_s > 0 else 0.0,
            detail=detail,
            series=series or {},
        )


SERIES = (
    "t_s",
    "theta_true_deg",
    "theta_obs_deg",
    "width_mm",
    "finger_l_mm_s",
    "finger_r_mm_s",
    "belt_l_mm_s",
    "belt_r_mm_s",
)


def lockstep_for(p: Pipeline, hand: HandConfig) -> Lockstep:
    """The pipeline's perception and controller nodes as one in-process loop."""
    ctl = p.params[node_of_type(p, "controller")]
    return Lockstep(p.params[node_of_type(p, "perception")], ctl, hand, ctl.state_history)


def run_in_process(
    p: Pipeline,
    spec: TrialSpec,
    keep_series: bool = False,
    on_answer: Callable[[Answer], None] | None = None,
) -> TrialResult:
    """Run the trial with the nodes' logic called directly, in lock-step.

    The same order of events as the simulator node's lock-step clock: frame k's hand
    state, then its image (unless dropped), perception, the controller's answer (each
    passed to `on_answer`, for a caller comparing them with the nodes'), the ground
    truth; a dropped frame is answered by the previous command. The camera info is the
    simulator's, the same for every frame (the node gets it with each frame)."""
    hand = p.hand()
    sim = simulator_for(hand, p.params[node_of_type(p, "sim")], p.dir)
    loop = lockstep_for(p, hand)
    info = sim.camera_info()
    series: dict[str, list[float]] = {k: [] for k in SERIES} if keep_series else {}
    last: HandCommand | None = None
    max_deg = -math.inf
    theta0: float | None = None  # angles are rotations since frame 0 (Table 6's angle)
    frames = 0
    t0 = time.perf_counter()
    while True:
        state = sim.hand_state()
        loop.add_state(state)
        cmd: HandCommand | None = None
        obs_theta = math.nan
        if not sim.frame_dropped():
            color, depth = sim.render()
            ans = loop.frame(color, info, depth)
            if on_answer is not None:
                on_answer(ans)
            cmd = ans.cmd
            obs_theta = ans.obs.theta_rad if ans.obs.found else math.nan
        truth = sim.truth()
        if theta0 is None:
            theta0 = truth.theta_rad
        turned_deg = math.degrees(truth.theta_rad - theta0)
        max_deg = max(max_deg, turned_deg)
        if keep_series:
            applied = cmd or last
            for k, v in (
                ("t_s", truth.sim_time_s),
                ("theta_true_deg", turned_deg),
                ("theta_obs_deg", math.degrees(obs_theta)),
                ("width_mm", state.finger_pos_mm.right - state.finger_pos_mm.left),
                ("finger_l_mm_s", applied.finger_vel_mm_s.left if applied else 0.0),
                ("finger_r_mm_s", applied.finger_vel_mm_s.right if applied else 0.0),
                ("belt_l_mm_s", state.belt_vel_mm_s.left),
                ("belt_r_mm_s", state.belt_vel_mm_s.right),
            ):
                series[k].append(v)
        if truth.status != "running":
            break
        if cmd is None:
            cmd = last
        last = cmd
        sim.step(cmd)
        frames += 1
    wall = time.perf_counter() - t0
    return TrialResult.of(
        spec, truth.status, turned_deg, max_deg, truth.sim_time_s, frames, wall,
        truth.detail, series,
    )  # fmt: skip
