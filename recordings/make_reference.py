"""Regenerate the reference sessions in recordings/ (issue 7), all with one command:

    .venv/bin/python recordings/make_reference.py            # all sessions
    .venv/bin/python recordings/make_reference.py drop       # only the named ones

Each session is a real run of the simulated hand over the bus: `pipelines/sim.toml` with
a trial's object, method, seed and perturbation applied (beltgrip.eval.trial), the bus and
router moved to a free loopback port (other runs on this machine keep theirs), the
recorder writing `recordings/<name>.mcap`, started with `beltgrip launch` and ended by the
simulator (its `on_exit = "stop_all"`). Afterwards the file is checked with
`beltgrip info` (complete, no losses) and with `beltgrip regress` (the code that made it
reproduces it).

Size (the folder must stay under 20 MB): the simulator's plain render (noise_sigma = 0:
flat colours compress ~250:1), no depth, short trials (a few seconds), zstd level 9
(4.7 kB per 848x480 frame at 2 ms, against 6.6 kB at level 1; level 19 saves another 20 %
but at 15 ms a frame the recorder cannot drain its queue within the launcher's stop
grace), and neither the overlay images (a drawing of the observation, which regress does
not compare) nor node heartbeats. camera.info goes with every frame (`info_every = 1`,
~0.3 kB): published only every 100 frames it carries the frame's seq, which the recorder
counts as seq gaps (losses); published once, a pipeline whose perception subscribed after
frame 0 never gets it (seen: the controller's start-up watchdog hold, which carries hand
state 0's seq, answers the simulator's frame-0 handshake, so frame 0 is not repeated).

Re-run this after any intended change of the perception, the controller or the simulator:
the sessions then record the new behaviour, and `beltgrip regress recordings/` passes
again. Outcomes are those of the code at the time; the README lists what each one was.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from beltgrip.bus.loopback import free_port
from beltgrip.eval.trial import TrialSpec, node_of_type, trial_pipeline
from beltgrip.pipeline import load_pipeline, parse_pipeline
from beltgrip.recording.tools import info

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Session:
    name: str
    object: str
    method: str
    seed: int
    why: str
    size: str = "large"
    goal_deg: float | None = None  # the controller's theta goal (None: the pipeline's)
    sim: dict[str, Any] = field(default_factory=dict)  # SimParams overrides


SESSIONS: tuple[Session, ...] = (
    Session(
        "success",
        "circle",
        "A",
        seed=1,
        # A full revolution (the pipeline's 360 deg goal); the controller and the simulator
        # share one goal tolerance (beltgrip.control.controller.GOAL_TOLERANCE_DEG).
        sim={"timeout_s": 40.0},
        why="one revolution reached (success)",
    ),
    Session(
        "drop",
        "long_ellipse",
        "B",
        seed=1,
        sim={"timeout_s": 6.0},
        why="the object falls out of the belts (drop)",
    ),
    Session(
        "perception_loss",
        "hexagon",
        "B",
        seed=3,
        # Auto-exposure hunting: the brightness gain swings by +-95 % over the simulator's
        # 7 s drift period; with this seed's phase the image is too dark to segment from
        # ~2.6 s to ~4 s (frames ~116-178), so perception answers found=False and the
        # controller holds (phase lost_object), then the light returns and it goes on.
        sim={"brightness_drift": 0.95, "timeout_s": 5.0},
        why="perception loses the object for ~1.4 s in the middle (dark frames), then finds it",
    ),
    Session(
        "proposed_flat_edge",
        "l_angle",
        "proposed",
        # the seed of `beltgrip eval`'s trial 0 of the small L (trial_seed(0, ...))
        seed=1078739065,
        size="small",
        # The proposed method (eqs. (4)-(5), (9)-(10)) through the L's half turn, where an
        # edge lies flat on the left belt: the contact tie and its hysteresis
        # (beltgrip.perception.contacts); with the controller's own pixel ties and no
        # hysteresis the same run timed out at 178 deg, the contact flipping between the
        # flat edge's two ends.
        goal_deg=200.0,
        sim={"timeout_s": 15.0},
        why="the proposed method turns the small L past the flat edge at 180 deg",
    ),
)


def session_pipeline(s: Session, out: Path, port: int, pipeline_file: Path) -> dict[str, Any]:
    """The pipeline document (JSON-able) that records session `s` into `out`; it will be
    written to `pipeline_file`, which the recorder stores (text and path) in the file."""
    base = load_pipeline("sim.toml")
    spec = TrialSpec(method=s.method, object=s.object, size=s.size, trial=0, seed=s.seed)
    p = trial_pipeline(base, spec, goal_deg=s.goal_deg)
    raw = msgspec.json.decode(p.to_json())
    sim_n = node_of_type(p, "sim")
    sim = raw["nodes"][sim_n]["params"]["sim"]
    sim.update(noise_sigma=0.0, depth=False, **s.sim)
    raw["nodes"][sim_n]["params"]["info_every"] = 1
    ep = f"tcp/127.0.0.1:{port}"
    raw["bus"]["connect"] = [ep]
    raw["nodes"][node_of_type(p, "router")]["params"]["listen"] = [ep]
    raw["nodes"][node_of_type(p, "recorder")]["params"].update(
        output=str(out),
        exclude=["perception.overlay", "node.status"],
        compression="zstd",
        compression_level=9,
        zstd_hash_log=0,  # the level's own search: offline, the ratio is worth the CPU
        # the recorder stores its own pipeline file anyway; named here so that a session
        # says which file regress rebuilds the parameters from, whoever launches it
        pipeline_file=str(pipeline_file),
    )
    parse_pipeline(raw, out)  # validate here: a bad session definition fails before launch
    return raw


def make(s: Session, folder: Path) -> dict[str, Any]:
    out = folder / f"{s.name}.mcap"
    out.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"ref-{s.name}-") as tmp:
        pipe = Path(tmp) / f"{s.name}.json"
        pipe.write_text(json.dumps(session_pipeline(s, out, free_port(), pipe), indent=2))
        run = subprocess.run(
            [sys.executable, "-m", "beltgrip.cli", "launch", str(pipe)],
            capture_output=True,
            text=True,
            timeout=900,
        )
    if run.returncode != 0 or not out.exists():
        raise SystemExit(f"{s.name}: launch failed ({run.returncode}):\n{run.stdout[-4000:]}")
    rep = info(out)
    if rep.damaged or rep.losses:
        raise SystemExit(f"{s.name}: {out} is damaged or has losses:\n{rep.text()}")
    # The code that made it must reproduce it. It does not when the recorder subscribed
    # after the pipeline had answered frame 0 (seen once on a loaded machine: perception
    # and controller then carry state from a frame the file lacks; info sees no gap).
    reg = subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "regress", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if reg.returncode != 0:
        raise SystemExit(
            f"{s.name}: beltgrip regress does not reproduce {out} (a session that lacks its "
            "first frames cannot be; the cause is in regress's output below); make it "
            f"again:\n{reg.stdout[-3000:]}"
        )
    ended = [ln for ln in run.stdout.splitlines() if "trial ended" in ln]
    return {
        "session": s.name,
        "file": str(out.relative_to(folder.parent)),
        "bytes": out.stat().st_size,
        "ended": ended[-1].split("|", 1)[-1].strip() if ended else "?",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"sessions to make (default all: "
                    f"{', '.join(s.name for s in SESSIONS)})")  # fmt: skip
    ap.add_argument("--out", type=Path, default=HERE, help="folder (default recordings/)")
    args = ap.parse_args(argv)
    chosen = [s for s in SESSIONS if not args.names or s.name in args.names]
    unknown = set(args.names) - {s.name for s in SESSIONS}
    if unknown:
        ap.error(f"unknown session(s) {', '.join(sorted(unknown))}")
    args.out.mkdir(parents=True, exist_ok=True)
    for s in chosen:
        print(json.dumps(make(s, args.out)), flush=True)
    total = sum(p.stat().st_size for p in args.out.glob("*.mcap"))
    print(json.dumps({"folder_mcap_bytes": total}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
