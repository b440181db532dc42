"""One trial through the real processes: `beltgrip launch` of the trial's pipeline.

Used by `beltgrip demo` and `beltgrip eval --bus`. The pipeline gets a free loopback
port (two runs never share a bus), the recorder writes `<run_dir>/recording.mcap`, the
node logs go to `<run_dir>/nodes.log`, and a client session of our own follows
`sim.truth` and `control.state` for live progress and the result.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import msgspec
import zenoh

from beltgrip.bus.loopback import free_port
from beltgrip.bus.runtime import BusConfig, zenoh_config
from beltgrip.eval.trial import TrialResult, TrialSpec, node_of_type
from beltgrip.launch import Launcher
from beltgrip.pipeline import Pipeline, parse_pipeline
from beltgrip.schemas import topics
from beltgrip.schemas.codec import MessageError, decode
from beltgrip.schemas.messages import ControllerState, SimTruth


def localize(p: Pipeline, run_dir: Path, realtime: bool = False) -> Pipeline:
    """`p` on a fresh loopback port, recording into run_dir, optionally in real time."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    raw = msgspec.to_builtins(p.spec)
    for name, node in raw["nodes"].items():
        node["params"] = msgspec.to_builtins(p.params[name])
        if node["type"] == "router":
            node["params"]["listen"] = [ep]
        if node["type"] == "recorder":
            node["params"]["output"] = str(run_dir / "recording.mcap")
            node["params"]["pipeline_file"] = str(run_dir / "pipeline.json")
            node["params"]["progress_every_s"] = 0.0
        if node["type"] == "sim" and realtime:
            node["params"]["clock"] = "realtime"
    raw["bus"]["connect"] = [ep]
    raw["hand"] = str(p.hand_path())
    path = run_dir / "pipeline.json"
    out = parse_pipeline(raw, path)
    path.write_bytes(out.to_json())
    return out


@dataclass
class Progress:
    """What the run looks like now (for a live progress line)."""

    frames: int = 0
    theta_deg: float = 0.0
    max_deg: float = -math.inf
    status: str = "starting"
    phase: str = ""
    fps: float = 0.0
    wall_s: float = 0.0  # since the first frame's truth
    sim_time_s: float = 0.0
    detail: str = ""


def run_over_bus(
    p: Pipeline,
    spec: TrialSpec,
    run_dir: Path,
    realtime: bool = False,
    on_progress: Callable[[Progress], None] | None = None,
) -> TrialResult:
    """Launch the trial's pipeline, follow it until the simulator ends the trial."""
    run_dir.mkdir(parents=True, exist_ok=True)
    p = localize(p, run_dir, realtime)
    ns = p.spec.namespace
    prog = Progress()
    first_wall: list[float] = []
    theta0: list[float] = []  # the start orientation: angles are rotations since frame 0
    lock = threading.Lock()

    def on_truth(sample: zenoh.Sample) -> None:
        try:
            t = decode(SimTruth, sample.payload.to_bytes(), where=str(sample.key_expr))
        except MessageError:
            return
        now = time.monotonic()
        with lock:
            if not first_wall:
                first_wall.append(now)
                theta0.append(t.theta_rad)
            prog.frames = t.header.seq
            prog.theta_deg = math.degrees(t.theta_rad - theta0[0])
            prog.max_deg = max(prog.max_deg, prog.theta_deg)
            prog.status, prog.detail, prog.sim_time_s = t.status, t.detail, t.sim_time_s
            prog.wall_s = el = now - first_wall[0]
            prog.fps = prog.frames / el if el > 0 else 0.0
        if on_progress:
            on_progress(prog)

    def on_state(sample: zenoh.Sample) -> None:
        try:
            s = decode(ControllerState, sample.payload.to_bytes())
        except MessageError:
            return
        prog.phase = s.phase

    log = (run_dir / "nodes.log").open("w")
    launcher = Launcher(p, p.path, out=log)
    done = threading.Event()
    code: list[int] = []

    def supervise() -> None:
        try:
            code.append(launcher.run(until=None))
        except Exception as exc:
            log.write(f"[launch] failed: {exc}\n")
            code.append(1)
        finally:
            done.set()

    thread = threading.Thread(target=supervise, daemon=True)
    session = None
    try:
        thread.start()
        connect = tuple(p.spec.bus.connect)
        bus = BusConfig(mode="client", connect=connect, zenoh_config={"connect/timeout_ms": 15000})
        session = zenoh.open(zenoh_config(bus))
        session.declare_subscriber(topics.key("sim.truth", ns), on_truth)
        session.declare_subscriber(topics.key("control.state", ns), on_state)
        while not done.wait(0.1):
            pass
    except KeyboardInterrupt:
        launcher.request_stop()
        done.wait(10)
        raise
    finally:
        if session is not None:
            session.close()
        log.close()
    sim_name = node_of_type(p, "sim")
    if launcher.exit_codes.get(sim_name) not in (0,) or prog.status in ("starting", "running"):
        tail = (run_dir / "nodes.log").read_text().splitlines()[-15:]
        raise RuntimeError(
            f"the pipeline did not finish the trial (sim exit {launcher.exit_codes.get(sim_name)},"
            f" last status {prog.status}); see {run_dir / 'nodes.log'}:\n" + "\n".join(tail)
        )
    return TrialResult.of(
        spec, prog.status, prog.theta_deg, prog.max_deg, prog.sim_time_s, prog.frames,
        prog.wall_s, prog.detail,
    )  # fmt: skip
