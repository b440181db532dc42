"""The e2e bench's graph on dora-rs: frame publication -> command at the motor side.

    python -m beltgrip.bench.dora [--rates 30,60,90] [--seconds 8] [--warmup 2] [--pool 90]

Optional: it runs where `import dora` works (dora-rs 1.1 and its CLI:
`pip install dora-rs==1.1.0 dora-rs-cli==1.1.0`, not a dependency of the project) and
otherwise prints `{"skipped": "<why>"}`, never a figure. Issue 20 asks for our bus to be
faster than dora at p50 and at p99 on the same graph; `beltgrip bench --only e2e,dora`
measures both in one run, and report.py's two targets compare them (against the e2e
section, and against this section's own baseline below).

The graph (beltgrip/bench/dora_nodes/, one process per node, started by `dora run`):

- camera: the e2e bench camera's pool of pre-rendered simulator frames (848x480 bgr8,
  the same `render_pool`, the same seed and noise), the same phases (a warm-up at the
  first rate, then each rate) and pacing, each frame restamped just before it is sent
  and followed by its hand state;
- perception: `Perception.step` with sim.toml's parameters, newest frame only (the
  colour input's queue is one, as our node's keep="latest");
- controller: `ControlStep` with sim.toml's parameters and our node's answering rule
  (wait up to state_wait_s for a hand state as new as the observation);
- motor_side: takes each command's arrival first thing; latency = arrival - stamp;
- recorder: our Recorder with sim.toml's recorder parameters, in the idle scheduling
  class, taking every output (as the e2e section's recorder takes every topic), so the
  figures in `phases` are the e2e section's graph on dora, recorder included.

Before it, by default, the same pair without a recorder (`--no-baseline` leaves it out):
our graph over Zenoh (`e2e.measure` with `recorder=False`, in `ours_without_recorder`),
then dora's (`without_recorder`).

Every message crosses as the MessagePack bytes our bus carries (a pyarrow uint8 array
whose bytes msgspec decodes in place). The figures have the e2e section's key names
(`phases.<rate>fps.frame_to_command`, `lost_at_perception`, `lost_at_controller`,
`slow_runs`, `stages`).

What is not the same, and in whose favour (see docs/benchmarks.md): our nodes send
heartbeats and count every message through the runtime, and our recorder records the
heartbeats too (a little, dora's favour); our subscriber copies each payload out of
Zenoh before decoding, the dora nodes decode from dora's shared memory in place (a copy
of the 1.2 MB frame less, dora's favour; the recorders both copy it); no watchdog holds
(answer no frame in either).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import json
import math
import os
import pickle
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import msgspec

from beltgrip.bench import cpu_model, e2e, stages
from beltgrip.bench.dora_nodes import RECORDED, RECORDING, RunParams, input_id
from beltgrip.bench.e2e_camera import render_pool
from beltgrip.bench.pacing import plan
from beltgrip.eval.trial import IMAGE_NOISE_SIGMA
from beltgrip.schemas import topics

INSTALL = "pip install dora-rs==1.1.0 dora-rs-cli==1.1.0"
NOT_INSTALLED = f"dora-rs not installed: {INSTALL}"
NO_CLI = f"dora-rs-cli not installed (no `dora` command next to {sys.executable}): {INSTALL}"

# The stages of a frame's path (stages.STAGES's form and names) less the hand-offs from
# Zenoh's thread to the node's loop: dora's Python API has no such thread (`node.next()`
# returns the event in the node's loop, so that wait is inside the `to_*` before it), and
# the node's own work starts where the message is decoded.
_STARTS = {
    "perception": ("perception", "camera.color", "decoded"),
    "controller": ("controller", "perception.object", "decoded"),
}
STAGES: tuple[stages.Stage, ...] = tuple(
    (name, _STARTS.get(name, a), b) for name, a, b in stages.STAGES if not name.endswith("_handoff")
)


def unavailable(module: str = "dora") -> str | None:
    """Why the section cannot run here, or None: `module` must import (the tests point
    it at a missing one) and the dora CLI must be installed beside this Python."""
    try:
        importlib.import_module(module)
    except ImportError as exc:
        return NOT_INSTALLED if exc.name == module else f"{NOT_INSTALLED} ({exc})"
    return None if dora_cli() else NO_CLI


def dora_cli() -> str | None:
    """The `dora` command of this Python's environment (dora-rs-cli), else the PATH's."""
    here = Path(sys.executable).parent / "dora"
    return str(here) if here.exists() else shutil.which("dora")


def versions() -> dict[str, str | None]:
    """The installed dora-rs packages (the issue's reference figures are dora-rs 1.1)."""
    out: dict[str, str | None] = {}
    for dist in ("dora-rs", "dora-rs-cli"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


def source(node_id: str, output: str) -> str:
    """A dora input's source, `node/output`: dora's naming of a node's output, not a key
    of our bus (those are schemas/topics.py's alone)."""
    return f"{node_id}/{output}"


def dataflow(params_file: Path, recorder: bool = True) -> dict[str, Any]:
    """The graph as dora's descriptor: each node this Python running one module of
    beltgrip/bench/dora_nodes/ with the run's parameter file; `recorder`: with the
    recorder node taking every output, as the e2e graph's recorder takes every topic."""

    def node(name: str, inputs: dict[str, Any], outputs: list[str]) -> dict[str, Any]:
        return {
            "id": name,
            "path": sys.executable,
            "args": f"-m beltgrip.bench.dora_nodes.{name} {params_file}",
            "inputs": inputs,
            "outputs": outputs,
        }

    every = 10_000  # a queue that never fills: the input keeps every message, in order
    graph: dict[str, Any] = {
        "nodes": [
            node("camera", {}, ["info", "state", "color"]),
            node(
                "perception",
                {
                    "color": {"source": source("camera", "color"), "queue_size": 1},  # "latest"
                    "info": {"source": source("camera", "info"), "queue_size": 1},
                    "control_state": {"source": source("controller", "state"), "queue_size": 1},
                },
                ["object"],
            ),
            node(
                "controller",
                {
                    "object": {"source": source("perception", "object"), "queue_size": every},
                    "state": {"source": source("camera", "state"), "queue_size": 1},  # "latest"
                },
                ["command", "state"],
            ),
            node(
                "motor_side",
                {
                    "command": {"source": source("controller", "command"), "queue_size": every},
                    "object": {"source": source("perception", "object"), "queue_size": every},
                },
                [],
            ),
        ]
    }
    if recorder:
        inputs = {
            input_id(n, o): {"source": source(n, o), "queue_size": every} for n, o in RECORDED
        }
        graph["nodes"].append(node("recorder", inputs, []))
    return graph


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _end(proc: subprocess.Popen[bytes], folder: Path) -> None:
    """Stop `dora run` and everything it started: Ctrl-C first (dora stops the graph),
    then its process group, then any node still alive (the nodes leave their pids in the
    run's folder; one is ended only if its command line names this run's folder)."""
    if proc.poll() is None:
        for sig, wait_s in ((signal.SIGINT, 10.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait_s)
                break
            except subprocess.TimeoutExpired:
                continue
    for f in (folder / "pids").glob("*"):
        pid = int(f.name)
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue  # gone
        if str(folder) in cmdline and _alive(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def run_graph(folder: Path, params_file: Path, timeout_s: float, recorder: bool = True) -> str:
    """`dora run` the graph (`dataflow`) in `folder` (its logs go there too) within
    `timeout_s`; the end of dora's log. The graph ends by itself when the camera is done."""
    cli = dora_cli()
    if cli is None:
        raise RuntimeError(NO_CLI)
    yml = folder / "dataflow.yml"
    yml.write_text(json.dumps(dataflow(params_file, recorder), indent=2))  # JSON is YAML
    log_path = folder / "dora.log"
    # RUST_BACKTRACE (set in some shells) would make each timed wait of the controller
    # capture a backtrace inside dora: a cost of the environment, not of dora.
    env = {**os.environ, "RUST_BACKTRACE": "0"}
    argv = [cli, "run", str(yml), "--stop-after", f"{math.ceil(timeout_s)}s"]
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            argv, cwd=folder, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
        try:
            proc.wait(timeout=timeout_s + 15.0)
        except subprocess.TimeoutExpired:
            pass
        finally:
            _end(proc, folder)
    text = log_path.read_text(errors="replace")
    if proc.returncode != 0:
        raise RuntimeError(f"dora run exited {proc.returncode}:\n{text[-3000:]}")
    return text[-3000:]


def _run_dora(
    folder: Path, pool_file: Path, phases: list[dict[str, Any]], recorder: bool, timeout_s: float
) -> dict[str, Any]:
    """One `dora run` of the graph in `folder` (a fresh one per run): the figures of each
    phase, as e2e.phase_figures gives ours, and, with the recorder, its counts."""
    folder.mkdir()
    params = RunParams(folder=str(folder), pool_file=str(pool_file), phases=phases)
    params_file = folder / "params.json"
    params_file.write_bytes(msgspec.json.encode(params))
    frames_s = sum(ph["count"] / ph["rate_hz"] for ph in phases)
    run_graph(folder, params_file, frames_s + params.linger_s + timeout_s, recorder)
    try:
        sent = json.loads((folder / "publisher.json").read_text())
        raw = json.loads((folder / "motor_side.json").read_text())
    except OSError as exc:
        log = (folder / "dora.log").read_text(errors="replace")[-3000:]
        raise RuntimeError(f"the graph left no figures ({exc}):\n{log}") from None
    cmd_ms = {int(k): v for k, v in raw["cmd_ms"].items()}
    instants = stages.read_traces(
        folder / "trace",
        {"camera": "bench_camera", "perception": "perception", "controller": "controller"},
    )
    for seq, t in raw["cmd_arrived"].items():
        instants[("motor_side", "control.command", int(seq), "arrived")] = int(t)
    out: dict[str, Any] = {
        "recorder": recorder,
        "phases": {
            ph["name"]: e2e.phase_figures(ph, cmd_ms, set(raw["obs"]), instants, STAGES)
            for ph in sent
            if ph["name"] != "warmup"
        },
        "observations_found": raw["obs_found"],
        "observations": len(raw["obs"]),
        "perception_processing_ms": e2e.stats_ms(raw["proc_ms"]),
        "bad_messages": raw["bad"],
    }
    if recorder:
        out["recorder_file"] = e2e.recorded_colour(folder / RECORDING, topics.DEFAULT_NAMESPACE)
    return out


def measure(
    rates_hz: list[float] | tuple[float, ...] = (30.0, 60.0, 90.0),
    seconds: float = 8.0,
    warmup_s: float = 2.0,
    pool_frames: int = 90,
    noise: float = IMAGE_NOISE_SIGMA,
    start_timeout_s: float = 60.0,
    module: str = "dora",
    baseline: bool = True,
) -> dict[str, Any]:
    """Run the graph on dora at each rate, with the recorder as the e2e section runs
    ours; the figures, or {"skipped": why} where dora is not installed (`module` is the
    import that says so). With `baseline`, first the pair without a recorder: our graph
    over Zenoh (e2e.measure, `ours_without_recorder`) and dora's (`without_recorder`)."""
    why = unavailable(module)
    if why is not None:
        return {"skipped": why}
    rates = [float(r) for r in rates_hz]
    phases = plan(rates, seconds, warmup_s)
    t_begin = time.monotonic()
    ours = None
    if baseline:
        e = e2e.measure(rates, seconds, warmup_s, pool_frames, noise, recorder=False)
        keep = ("frame_to_command", "lost_at_perception", "lost_at_controller", "slow_runs")
        ours = {
            "what": "our graph over Zenoh, recorder off (e2e.measure), just before dora's",
            "recorder": False,
            "phases": {n: {k: ph[k] for k in keep} for n, ph in e["phases"].items()},
            "wall_s": e["wall_s"],
        }
    pool = render_pool(pool_frames, noise=noise)
    out: dict[str, Any] = {
        "framework": versions(),
        "source": f"simulator frames square/large, {pool_frames}-frame pool played back and "
        f"forth, noise sigma {noise}, 848x480 bgr8, restamped at publication",
        "graph": "camera -> perception -> controller -> motor_side, one process each, "
        "and the recorder taking every output; dora run (one daemon, shared memory)",
    }
    with tempfile.TemporaryDirectory(prefix="beltgrip-dora-") as d:
        pool_file = Path(d) / "pool.pkl"
        with pool_file.open("wb") as f:
            pickle.dump(pool, f, protocol=pickle.HIGHEST_PROTOCOL)
        if baseline:
            out["without_recorder"] = _run_dora(
                Path(d) / "bare", pool_file, phases, False, start_timeout_s
            )
        out |= _run_dora(Path(d) / "recorded", pool_file, phases, True, start_timeout_s)
    if ours is not None:
        out["ours_without_recorder"] = ours
    out["cpu"] = cpu_model()
    out["wall_s"] = round(time.monotonic() - t_begin, 1)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    e2e.add_graph_arguments(ap)
    ap.add_argument(
        "--no-baseline",
        action="store_true",
        help="dora with the recorder only: leave out the pair without one (ours, dora's)",
    )
    ap.add_argument(
        "--dora-module",
        default="dora",
        help="the module whose import says dora-rs is installed (tests name a missing one)",
    )
    a = ap.parse_args(argv)
    rates = e2e.graph_rates(ap, a)
    out = measure(
        rates,
        a.seconds,
        a.warmup,
        a.pool,
        a.noise,
        module=a.dora_module,
        baseline=not a.no_baseline,
    )
    if "skipped" not in out:  # a skip is the reason alone: `beltgrip bench` reads it so
        out["cpu_count"] = os.cpu_count()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
