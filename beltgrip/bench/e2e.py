"""End to end over Zenoh: a frame's publication -> its command's arrival at the motor side.

    python -m beltgrip.bench.e2e [--rates 30,60,90] [--seconds 8] [--noise 2.0]

What runs (all on loopback, a free port, a temporary folder):

- a router, perception, controller and recorder as separate processes, started by the
  Launcher from the parameters of pipelines/sim.toml (the shipped simulated hand), the
  recorder recording every topic of the namespace;
- a bench-only camera process (beltgrip/bench/e2e_camera.py) that publishes pre-rendered
  simulator frames (848x480 bgr8) at each rate in turn, one warm-up phase first, each
  restamped at publication and preceded by its hand state (without it the controller
  would wait `state_wait_s`);
- this process as the motor side: it subscribes control.command (the command carries its
  frame's header, so arrival time - header.stamp_ns is the latency), perception.object
  (frames lost at perception) and reads the recording afterwards (frames lost at the
  recorder: the recorder's own counts on close).

The frames come from the simulator's closed loop in-process (Simulator.render, perception
and controller in lock-step for `--pool` frames), played forward then backward so the
object turns smoothly back and forth instead of jumping when the pool wraps; perception
then finds the object in every frame (found=True path, the one that matters).

Beside it, the floor: the same perception and controller objects (same parameters) called
in-process on the same frame sequence with the same stamp cadence: per frame
perception.step + controller.step, and that plus encoding/decoding each message the bus
carries on the path (Image, ObjectObservation, HandCommand, HandState). The bus's share is
the end-to-end figure minus this floor.

Prints JSON. `measure()` is the function `beltgrip bench` calls.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Container, Mapping
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import zenoh

from beltgrip.bench import stages
from beltgrip.bench.e2e_camera import PublisherParams, playback_order, render_pool
from beltgrip.bench.pacing import plan
from beltgrip.bus.loopback import free_port
from beltgrip.bus.runtime import TRACE_ENV, zenoh_config
from beltgrip.control.controller import Controller
from beltgrip.eval.trial import IMAGE_NOISE_SIGMA
from beltgrip.launch import Launcher
from beltgrip.perception.pipeline import Perception
from beltgrip.pipeline import load_pipeline, parse_pipeline
from beltgrip.recording.reader import McapFile
from beltgrip.schemas import topics
from beltgrip.schemas.codec import MessageError, decode, encode
from beltgrip.schemas.messages import (
    CameraInfo,
    HandCommand,
    HandState,
    Header,
    Image,
    NodeStatus,
    ObjectObservation,
)

# Phases the controller answers without a frame (watchdog, start-up): not a frame's answer.
_NOT_FRAME_ANSWERS = {"no_observation"}


def stats_ms(values_ms: list[float] | np.ndarray) -> dict[str, float | int]:
    """n, p50, p99, max and mean of a list of milliseconds (empty: n = 0 only)."""
    a = np.asarray(values_ms, dtype=float)
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "p50_ms": round(float(np.median(a)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
        "max_ms": round(float(a.max()), 3),
        "mean_ms": round(float(a.mean()), 3),
    }


def stall_episodes(lat_ms: list[float], threshold_ms: float) -> dict[str, int]:
    """Runs of consecutive frames slower than `threshold_ms`: one stall of any process on
    the path delays every frame queued behind it, so a tail made of a few long runs points
    at stalls (scheduling, a pause), a tail of scattered frames at per-frame cost."""
    runs, cur = [], 0
    for x in lat_ms:
        if x > threshold_ms:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    if cur:
        runs.append(cur)
    return {
        "threshold_ms": int(threshold_ms),
        "frames_over": sum(runs),
        "episodes": len(runs),
        "longest_run": max(runs, default=0),
    }


# -- the floor ------------------------------------------------------------------------------
def _through_codec(
    perception: Perception,
    controller: Controller,
    color: Image,
    state: HandState,
    info: CameraInfo,
) -> HandCommand:
    """The graph's logic with each message on the path crossing the bus once (encoded and
    decoded), in-process."""
    c2 = decode(Image, encode(color), "floor")
    s2 = decode(HandState, encode(state), "floor")
    obs2 = decode(ObjectObservation, encode(perception.step(c2, info)), "floor")
    return decode(HandCommand, encode(controller.step(obs2, s2)[0]), "floor")


def floor(pool: dict[str, Any], phase: dict[str, Any]) -> dict[str, Any]:
    """The graph's logic in-process on the phase's frame sequence and stamp cadence.

    `with_codec` (the issue's floor) runs the frames back to back, each right after the
    same frame's `perception_plus_controller` pass: hot caches. `paced_with_codec` runs
    the same chain once per frame at the phase's rate, waiting for each frame's due time
    as a pipeline fed by a camera does (fresh nodes): on this project's 2-core VM the same
    perception step in the same process took 2.4x as long with 11 ms of sleep before it
    as back to back (0.86 -> 2.1 ms, 2026-12-24, nothing else running), so a paced
    pipeline, in one process or several, cannot reach the hot floor there."""
    base = load_pipeline("sim.toml")
    hand = base.hand()
    perception = Perception(base.params["perception"], hand)
    controller = Controller(base.params["controller"], hand)
    info: CameraInfo = pool["info"]
    w, h, datas = pool["width"], pool["height"], pool["datas"]
    order = playback_order(len(datas), phase["count"])
    period_ns = int(1e9 / phase["rate_hz"])

    def frame(k: int, idx: int) -> tuple[Image, HandState, Header]:
        hdr = Header(seq=phase["first_seq"] + k, stamp_ns=10**18 + k * period_ns)
        state = msgspec.structs.replace(pool["states"][idx], header=hdr)
        return Image(hdr, w, h, "bgr8", w * 3, datas[idx]), state, hdr

    compute, with_codec, found = [], [], 0
    for k, idx in enumerate(order):
        color, state, hdr = frame(k, idx)
        t0 = time.perf_counter()
        obs = perception.step(color, info)
        cmd, _ = controller.step(obs, state)
        t1 = time.perf_counter()
        cmd2 = _through_codec(perception, controller, color, state, info)
        t2 = time.perf_counter()
        compute.append((t1 - t0) * 1e3)
        with_codec.append((t2 - t1) * 1e3)
        found += obs.found and cmd2.header.seq == hdr.seq
    perception = Perception(base.params["perception"], hand)
    controller = Controller(base.params["controller"], hand)
    paced = []
    due = time.perf_counter()
    for k, idx in enumerate(order):
        color, state, _ = frame(k, idx)
        due += period_ns * 1e-9
        if (wait := due - time.perf_counter()) > 0:
            time.sleep(wait)
        t1 = time.perf_counter()
        _through_codec(perception, controller, color, state, info)
        paced.append((time.perf_counter() - t1) * 1e3)
    return {
        "frames": len(order),
        "found": int(found),
        "perception_plus_controller": stats_ms(compute),
        "with_codec": stats_ms(with_codec),
        "paced_with_codec": stats_ms(paced),
    }


# -- the run ---------------------------------------------------------------------------------
def _pipeline(
    folder: Path,
    port: int,
    overlay_every: int,
    recorder: bool = True,
    extra_nodes: dict[str, Any] | None = None,
) -> Path:
    """sim.toml's perception, controller and recorder (their parameters as shipped) with a
    router on `port` and the recording in `folder`; no simulator (the bench camera).
    `extra_nodes`: more node tables (name -> {"type", "params"}), e.g. the live view."""
    base = load_pipeline("sim.toml")
    ep = f"tcp/127.0.0.1:{port}"
    nodes: dict[str, Any] = {"router": {"type": "router", "params": {"listen": [ep]}}}
    names = ["perception", "controller"] + (["recorder"] if recorder else [])
    for name in names:
        spec = base.spec.nodes[name]
        nodes[name] = {"type": spec.type, "params": msgspec.to_builtins(base.params[name])}
    nodes["perception"]["params"]["overlay_every"] = overlay_every
    if recorder:
        nodes["recorder"]["params"]["output"] = str(folder / "e2e.mcap")
        nodes["recorder"]["params"]["progress_every_s"] = 3600.0
    nodes.update(extra_nodes or {})
    # sim.toml's bus (its mode: peers on one host), on this run's port
    bus = {**msgspec.to_builtins(base.spec.bus), "connect": [ep]}
    doc = {"hand": str(base.hand_path()), "bus": bus, "nodes": nodes}
    path = folder / "e2e.json"
    path.write_text(json.dumps(doc, indent=2))
    parse_pipeline(json.loads(path.read_text()), path)  # fail here, not in a child
    return path


class _MotorSide:
    """The motor side's subscriptions: command arrivals, observations, node heartbeats."""

    def __init__(self, session: zenoh.Session, ns: str) -> None:
        self.lock = threading.Lock()
        self.cmd: dict[int, float] = {}  # seq -> latency ms (first answer)
        self.cmd_arrived: dict[int, int] = {}  # seq -> CLOCK_REALTIME ns (first answer)
        self.obs: set[int] = set()
        self.obs_found = 0
        self.proc_ms: list[float] = []
        self.status: dict[str, NodeStatus] = {}
        self.bad = 0
        self._subs = [
            session.declare_subscriber(topics.key("control.command", ns), self._on_cmd),
            session.declare_subscriber(topics.key("perception.object", ns), self._on_obs),
            session.declare_subscriber(topics.wildcard("node.status", ns), self._on_status),
        ]

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        t = time.time_ns()
        try:
            msg = decode(HandCommand, sample.payload.to_bytes(), "control.command")
        except MessageError:
            self.bad += 1
            return
        if msg.phase in _NOT_FRAME_ANSWERS:
            return
        with self.lock:
            self.cmd.setdefault(msg.header.seq, (t - msg.header.stamp_ns) / 1e6)
            self.cmd_arrived.setdefault(msg.header.seq, t)

    def _on_obs(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(ObjectObservation, sample.payload.to_bytes(), "perception.object")
        except MessageError:
            self.bad += 1
            return
        with self.lock:
            self.obs.add(msg.header.seq)
            self.obs_found += msg.found
            self.proc_ms.append(msg.processing_ms)

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(NodeStatus, sample.payload.to_bytes(), "node.status")
        except MessageError:
            return
        with self.lock:
            self.status[msg.node] = msg

    def wait_running(self, names: set[str], timeout_s: float, log: io.StringIO) -> None:
        """Until every node in `names` has said `running`; the launch log if not."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                up = {n for n, s in self.status.items() if s.state == "running"}
            if names <= up:
                return
            time.sleep(0.1)
        raise RuntimeError(
            f"nodes not running after {timeout_s} s: {sorted(names - up)}\n"
            + log.getvalue()[-2000:]
        )

    def wait_answered(self, last_seq: int, timeout_s: float) -> None:
        """Until the last frame is answered (or `timeout_s`), then a moment for stragglers
        of earlier seqs."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if last_seq in self.cmd:
                    break
            time.sleep(0.05)
        time.sleep(0.3)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def recorded_colour(path: Path, ns: str) -> dict[str, Any]:
    """The recorder's own counts for the colour topic, from the file it closed."""
    try:
        with McapFile(path) as f:
            counts = f.recorded_counts()
    except Exception as exc:  # a missing/damaged file is a finding, not a crash
        return {"error": f"{type(exc).__name__}: {exc}"}
    c = counts.get(topics.key("camera.color", ns), {})
    return {k: c.get(k) for k in ("received", "written", "dropped", "seq_gaps")}


def _start_camera(pipeline_file: Path, params: PublisherParams) -> subprocess.Popen[str]:
    """The bench camera (beltgrip/bench/e2e_camera.py) as a node of the run's pipeline."""
    return subprocess.Popen(
        [sys.executable, "-m", "beltgrip.bench.e2e_camera", "--pipeline", str(pipeline_file)]
        + ["--params", json.dumps(msgspec.to_builtins(params))],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _wait_camera(pub: subprocess.Popen[str], timeout_s: float) -> None:
    """Until the bench camera has sent every phase; its log in the error if it failed."""
    try:
        pub_log, _ = pub.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pub.kill()
        pub_log, _ = pub.communicate()
        raise RuntimeError(f"the bench camera did not finish: {pub_log[-2000:]}") from None
    if pub.returncode != 0:
        raise RuntimeError(f"the bench camera failed ({pub.returncode}): {pub_log[-2000:]}")


def phase_figures(
    ph: dict[str, Any],
    cmd_ms: Mapping[int, float],
    obs: Container[int],
    instants: stages.Instants,
    table: tuple[stages.Stage, ...] | None = None,
) -> dict[str, Any]:
    """One phase's figures: what was published, answered and lost, the latencies and the
    per-stage breakdown of its frames. `cmd_ms`: seq -> frame-to-command ms of the frames
    answered; `obs`: the seqs perception answered; `table`: see stages.breakdown. The
    dora bench makes its figures with this too, so the two compare key for key."""
    seqs = range(ph["first_seq"], ph["first_seq"] + ph["count"])
    lat = [cmd_ms[s] for s in seqs if s in cmd_ms]
    return {
        "rate_hz": ph["rate_hz"],
        "published": ph["sent"],
        "publisher_achieved_hz": ph["achieved_hz"],
        "publisher_late": ph["late"],
        "lost_at_perception": sum(1 for s in seqs if s not in obs),
        "lost_at_controller": sum(1 for s in seqs if s not in cmd_ms),
        # which: a frame lost at perception is also one the controller never answered
        "unanswered_seqs": [s for s in seqs if s not in cmd_ms][:20],
        "frame_to_command": stats_ms(lat),
        "slow_runs": stall_episodes(lat, 20.0),
        "stages": stages.breakdown(instants, seqs, table),
    }


def measure(
    rates_hz: list[float] | tuple[float, ...] = (30.0, 60.0, 90.0),
    seconds: float = 8.0,
    warmup_s: float = 2.0,
    pool_frames: int = 90,
    noise: float = IMAGE_NOISE_SIGMA,
    overlay_every: int = 0,
    start_timeout_s: float = 60.0,
    recorder: bool = True,
    extra_nodes: dict[str, Any] | None = None,
    while_running: Callable[[], Callable[[], None]] | None = None,
) -> dict[str, Any]:
    """Run the pipeline over Zenoh at each rate and the in-process floor; the figures.

    `extra_nodes` join the pipeline (waited for like the others); `while_running` is
    called once they run, before the first frame, and what it returns after the last
    (beltgrip/bench/live.py: a viewer that stops reading, for the whole run)."""
    rates = [float(r) for r in rates_hz]
    phases = plan(rates, seconds, warmup_s)
    t_begin = time.monotonic()
    pool = render_pool(pool_frames, noise=noise)
    ns = topics.DEFAULT_NAMESPACE
    out: dict[str, Any] = {
        "source": f"simulator frames square/large, {pool_frames}-frame pool played back and "
        f"forth, noise sigma {noise}, 848x480 bgr8, restamped at publication",
        "overlay_every": overlay_every,
        "recorder": recorder,
        "phases": {},
    }
    with tempfile.TemporaryDirectory(prefix="beltgrip-e2e-") as d:
        folder = Path(d)
        pool_file = folder / "pool.pkl"
        with pool_file.open("wb") as f:
            pickle.dump(pool, f, protocol=pickle.HIGHEST_PROTOCOL)
        port = free_port()
        pipeline_file = _pipeline(folder, port, overlay_every, recorder, extra_nodes)
        pipeline = load_pipeline(pipeline_file)
        # every node of the run (and the bench camera) writes its trace here on stop
        trace_dir = folder / "trace"
        os.environ[TRACE_ENV] = str(trace_dir)
        log = io.StringIO()
        launcher = Launcher(pipeline, pipeline_file, out=log)
        done = threading.Event()
        lt = threading.Thread(target=launcher.run, kwargs={"until": done}, daemon=True)
        lt.start()
        # the motor side joins as a node of the pipeline would (peer or client)
        session = zenoh.open(zenoh_config(pipeline.bus()))
        side = _MotorSide(session, ns)
        pub: subprocess.Popen[str] | None = None
        undo: Callable[[], None] | None = None
        try:
            need = {"perception", "controller"} | ({"recorder"} if recorder else set())
            side.wait_running(need | set(extra_nodes or {}), start_timeout_s, log)
            if while_running is not None:
                undo = while_running()
            report = folder / "publisher.json"
            params = PublisherParams(str(pool_file), phases, report=str(report))
            pub = _start_camera(pipeline_file, params)
            _wait_camera(pub, sum(ph["count"] / ph["rate_hz"] for ph in phases) + start_timeout_s)
            sent = json.loads(report.read_text())
            side.wait_answered(phases[-1]["first_seq"] + phases[-1]["count"] - 1, 5.0)
        finally:
            if undo is not None:
                undo()
            side.close()
            session.close()
            done.set()
            lt.join(timeout=30)
            if pub is not None and pub.poll() is None:
                pub.kill()
        rec_path = folder / "e2e.mcap"
        if recorder:
            out["recorder_file"] = recorded_colour(rec_path, ns)
            out["recorder_file"]["file_MB"] = (
                round(rec_path.stat().st_size / 1e6, 1) if rec_path.exists() else None
            )
        out["launcher_exit_codes"] = dict(launcher.exit_codes)
        os.environ.pop(TRACE_ENV, None)
        instants = stages.read_traces(
            trace_dir,
            {"camera": "bench_camera", "perception": "perception", "controller": "controller"},
        )
        for seq, t in side.cmd_arrived.items():
            instants[("motor_side", "control.command", seq, "arrived")] = t
    for ph in sent:
        if ph["name"] != "warmup":
            out["phases"][ph["name"]] = phase_figures(ph, side.cmd, side.obs, instants)
    all_seqs = range(sent[0]["first_seq"], sent[-1]["first_seq"] + sent[-1]["count"])
    rec = out.get("recorder_file", {})
    out["lost_at_recorder"] = (
        len(all_seqs) - rec["written"] if isinstance(rec.get("written"), int) else None
    )
    out["observations_found"] = side.obs_found
    out["observations"] = len(side.obs)
    out["perception_processing_ms_over_bus"] = stats_ms(side.proc_ms)
    out["bad_messages"] = side.bad
    out["floor_in_process"] = {
        ph["name"]: floor(pool, ph) for ph in phases if ph["name"] != "warmup"
    }
    out["wall_s"] = round(time.monotonic() - t_begin, 1)
    return out


def add_graph_arguments(ap: argparse.ArgumentParser) -> None:
    """The frame source's settings, shared by this bench and the dora one (bench/dora.py),
    so the two graphs are driven alike."""
    ap.add_argument("--rates", default="30,60,90", help="comma-separated frame rates (Hz)")
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds per rate")
    ap.add_argument("--warmup", type=float, default=2.0, help="warm-up seconds (not counted)")
    ap.add_argument("--pool", type=int, default=90, help="pre-rendered frames")
    ap.add_argument("--noise", type=float, default=IMAGE_NOISE_SIGMA, help="sensor noise sigma")


def graph_rates(ap: argparse.ArgumentParser, a: argparse.Namespace) -> list[float]:
    """--rates as numbers, with --seconds and --pool checked (ap.error otherwise)."""
    try:
        rates = [float(x) for x in a.rates.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--rates: not a list of numbers: {a.rates!r}")
    if a.seconds <= 0 or a.pool < 1 or not rates or any(r <= 0 or math.isnan(r) for r in rates):
        ap.error("--seconds, --pool and --rates must be positive")
    return rates


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_graph_arguments(ap)
    ap.add_argument("--overlay-every", type=int, default=0, help="perception overlay (0: off)")
    ap.add_argument("--no-recorder", action="store_true", help="leave the recorder out")
    a = ap.parse_args(argv)
    rates = graph_rates(ap, a)
    out = measure(
        rates, a.seconds, a.warmup, a.pool, a.noise, a.overlay_every, recorder=not a.no_recorder
    )
    out["cpu_count"] = os.cpu_count()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
