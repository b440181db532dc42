"""End to end over Zenoh: a frame's publication -> its command's arrival at the motor side.

    python -m beltgrip.bench.e2e [--rates 30,60,90] [--seconds 8] [--noise 2.0]

What runs (all on loopback, a free port, a temporary folder):

- a router, perception, controller and recorder as separate processes, started by the
  Launcher from the parameters of pipelines/sim.toml (the shipped simulated hand), the
  recorder recording every topic of the namespace;
- a bench-only camera process (`publish`, below) that publishes pre-rendered simulator
  frames (848x480 bgr8) at each rate in turn, one warm-up phase first. Each frame is
  restamped with the wall clock (CLOCK_REALTIME, shared by all processes on this host)
  just before it is encoded and put, so the stamp is its publication time. Before each
  frame it publishes the hand state recorded with that frame, stamped the same: the
  controller pairs an observation with a hand state at least as new, as the robot's
  100 Hz motor state normally is (without it the controller would wait `state_wait_s`);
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
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import zenoh

from beltgrip.bench import stages
from beltgrip.bus.runtime import TRACE_ENV, NodeContext, run_node, zenoh_config
from beltgrip.control.controller import Controller
from beltgrip.eval.trial import IMAGE_NOISE_SIGMA
from beltgrip.hand import load_hand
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
from beltgrip.sim.objects import find_object
from beltgrip.sim.simulator import SimParams, Simulator

# Phases the controller answers without a frame (watchdog, start-up): not a frame's answer.
_NOT_FRAME_ANSWERS = {"no_observation"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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


# -- the frames ------------------------------------------------------------------------------
def render_pool(
    n: int, obj: str = "square", size: str = "large", noise: float = IMAGE_NOISE_SIGMA
) -> dict[str, Any]:
    """`n` consecutive frames of the simulator's closed loop (sim.toml's perception and
    controller parameters), with each frame's hand state and the camera info."""
    base = load_pipeline("sim.toml")
    hand = base.hand()
    sim = Simulator(hand, find_object(obj, size), SimParams(noise_sigma=noise), seed=0)
    perception = Perception(base.params["perception"], hand)
    controller = Controller(base.params["controller"], hand)
    info = sim.camera_info()
    datas, states = [], []
    for _ in range(n):
        state = sim.hand_state()
        color, _ = sim.render()
        datas.append(color.data)
        states.append(state)
        cmd, _ = controller.step(perception.step(color, info), state)
        if sim.status != "running":
            sim.reset()
        sim.step(cmd)
    c = hand.camera
    return {"info": info, "states": states, "datas": datas, "width": c.width, "height": c.height}


def playback_order(n_pool: int, n_frames: int) -> list[int]:
    """Pool indices for `n_frames` frames: 0..n-1, n-2..1, 0..n-1, ... (no jumps)."""
    if n_pool < 1:
        raise ValueError("the frame pool is empty")
    if n_pool == 1:
        return [0] * n_frames
    cycle = list(range(n_pool)) + list(range(n_pool - 2, 0, -1))
    return [cycle[k % len(cycle)] for k in range(n_frames)]


def plan(rates_hz: list[float], seconds: float, warmup_s: float) -> list[dict[str, Any]]:
    """The publication phases: a warm-up at the first rate, then each rate for `seconds`;
    seq numbers run on across phases."""
    if not rates_hz or any(r <= 0 for r in rates_hz) or seconds <= 0:
        raise ValueError(f"need positive rates and seconds, got {rates_hz}, {seconds}")
    phases, seq = [], 0
    for name, rate, secs in [("warmup", rates_hz[0], warmup_s)] + [
        (f"{r:g}fps", r, seconds) for r in rates_hz
    ]:
        count = max(1, int(round(rate * secs))) if secs > 0 else 0
        if count:
            phases.append({"name": name, "rate_hz": rate, "first_seq": seq, "count": count})
            seq += count
    return phases


# -- the floor ------------------------------------------------------------------------------
def floor(pool: dict[str, Any], phase: dict[str, Any]) -> dict[str, Any]:
    """The graph's logic in-process on the phase's frame sequence and stamp cadence."""
    base = load_pipeline("sim.toml")
    hand = base.hand()
    perception = Perception(base.params["perception"], hand)
    controller = Controller(base.params["controller"], hand)
    info: CameraInfo = pool["info"]
    w, h, datas = pool["width"], pool["height"], pool["datas"]
    order = playback_order(len(datas), phase["count"])
    period_ns = int(1e9 / phase["rate_hz"])
    compute, with_codec, found = [], [], 0
    for k, idx in enumerate(order):
        hdr = Header(seq=phase["first_seq"] + k, stamp_ns=10**18 + k * period_ns)
        color = Image(hdr, w, h, "bgr8", w * 3, datas[idx])
        state = msgspec.structs.replace(pool["states"][idx], header=hdr)
        t0 = time.perf_counter()
        obs = perception.step(color, info)
        cmd, _ = controller.step(obs, state)
        t1 = time.perf_counter()
        # the same work plus each message on the path crossing the bus once
        c2 = decode(Image, encode(color), "floor")
        s2 = decode(HandState, encode(state), "floor")
        obs2 = decode(ObjectObservation, encode(perception.step(c2, info)), "floor")
        cmd2 = decode(HandCommand, encode(controller.step(obs2, s2)[0]), "floor")
        t2 = time.perf_counter()
        compute.append((t1 - t0) * 1e3)
        with_codec.append((t2 - t1) * 1e3)
        found += obs.found and cmd2.header.seq == hdr.seq
    return {
        "frames": len(order),
        "found": int(found),
        "perception_plus_controller": stats_ms(compute),
        "with_codec": stats_ms(with_codec),
    }


# -- the bench-only camera process ----------------------------------------------------------
class PublisherParams(msgspec.Struct, forbid_unknown_fields=True):
    pool_file: str = ""
    phases: list[dict[str, Any]] = []
    start_delay_s: float = 0.5
    info_every: int = 100
    report: str = ""


def publisher_run(ctx: NodeContext, p: PublisherParams) -> int:
    """Publish the pool's frames by the phases' rates, restamped at publication."""
    with open(p.pool_file, "rb") as f:
        pool = pickle.load(f)
    info: CameraInfo = pool["info"]
    states: list[HandState] = pool["states"]
    datas: list[bytes] = pool["datas"]
    w, h = pool["width"], pool["height"]
    pub_info = ctx.publisher("camera.info")
    pub_state = ctx.publisher("hand.state")
    pub_color = ctx.publisher("camera.color")
    time.sleep(p.start_delay_s)
    pub_info.put(info)
    time.sleep(0.2)
    total = sum(ph["count"] for ph in p.phases)
    order = playback_order(len(datas), total)
    report = []
    for ph in p.phases:
        period = 1.0 / ph["rate_hz"]
        t_start = time.monotonic()
        late = sent = 0
        for k in range(ph["count"]):
            if ctx.stopping.is_set():
                break
            seq = ph["first_seq"] + k
            due = t_start + k * period
            dt = due - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            elif dt < -period:
                late += 1
            if p.info_every and seq % p.info_every == 0:
                pub_info.put(info)
            idx = order[seq]
            stamp = time.time_ns()
            ctx.trace("camera.color", seq, "stamp", stamp)
            hdr = Header(seq=seq, stamp_ns=stamp, frame_id="camera_color")
            pub_state.put(msgspec.structs.replace(states[idx], header=hdr))
            pub_color.put(Image(hdr, w, h, "bgr8", w * 3, datas[idx]))
            sent += 1
        wall = time.monotonic() - t_start
        report.append({**ph, "sent": sent, "late": late, "achieved_hz": round(sent / wall, 2)})
    if p.report:
        Path(p.report).write_text(json.dumps(report))
    return 0


# -- the run ---------------------------------------------------------------------------------
def _pipeline(folder: Path, port: int, overlay_every: int, recorder: bool = True) -> Path:
    """sim.toml's perception, controller and recorder (their parameters as shipped) with a
    router on `port` and the recording in `folder`; no simulator (the bench camera)."""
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

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def _recorded_colour(path: Path, ns: str) -> dict[str, Any]:
    """The recorder's own counts for the colour topic, from the file it closed."""
    try:
        with McapFile(path) as f:
            counts = f.recorded_counts()
    except Exception as exc:  # a missing/damaged file is a finding, not a crash
        return {"error": f"{type(exc).__name__}: {exc}"}
    c = counts.get(topics.key("camera.color", ns), {})
    return {k: c.get(k) for k in ("received", "written", "dropped", "seq_gaps")}


def measure(
    rates_hz: list[float] | tuple[float, ...] = (30.0, 60.0, 90.0),
    seconds: float = 8.0,
    warmup_s: float = 2.0,
    pool_frames: int = 90,
    noise: float = IMAGE_NOISE_SIGMA,
    overlay_every: int = 0,
    start_timeout_s: float = 60.0,
    recorder: bool = True,
) -> dict[str, Any]:
    """Run the pipeline over Zenoh at each rate and the in-process floor; the figures."""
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
        port = _free_port()
        pipeline_file = _pipeline(folder, port, overlay_every, recorder)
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
        try:
            need = {"perception", "controller"} | ({"recorder"} if recorder else set())
            deadline = time.monotonic() + start_timeout_s
            while time.monotonic() < deadline:
                with side.lock:
                    up = {n for n, s in side.status.items() if s.state == "running"}
                if need <= up:
                    break
                time.sleep(0.1)
            else:
                raise RuntimeError(
                    f"nodes not running after {start_timeout_s} s: {sorted(need - up)}\n"
                    + log.getvalue()[-2000:]
                )
            report = folder / "publisher.json"
            params = PublisherParams(str(pool_file), phases, report=str(report))
            pub = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "beltgrip.bench.e2e",
                    "publish",
                    "--pipeline",
                    str(pipeline_file),
                    "--params",
                    json.dumps(msgspec.to_builtins(params)),
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            total_s = sum(ph["count"] / ph["rate_hz"] for ph in phases)
            try:
                pub_log, _ = pub.communicate(timeout=total_s + start_timeout_s)
            except subprocess.TimeoutExpired:
                pub.kill()
                pub_log, _ = pub.communicate()
                raise RuntimeError(f"the bench camera did not finish: {pub_log[-2000:]}") from None
            if pub.returncode != 0:
                raise RuntimeError(f"the bench camera failed ({pub.returncode}): {pub_log[-2000:]}")
            sent = json.loads(report.read_text())
            last = phases[-1]["first_seq"] + phases[-1]["count"] - 1
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                with side.lock:
                    if last in side.cmd:
                        break
                time.sleep(0.05)
            time.sleep(0.3)  # stragglers of earlier seqs
        finally:
            side.close()
            session.close()
            done.set()
            lt.join(timeout=30)
            if pub is not None and pub.poll() is None:
                pub.kill()
        rec_path = folder / "e2e.mcap"
        if recorder:
            out["recorder_file"] = _recorded_colour(rec_path, ns)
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
    measured = [ph for ph in sent if ph["name"] != "warmup"]
    for ph in measured:
        seqs = range(ph["first_seq"], ph["first_seq"] + ph["count"])
        lat = [side.cmd[s] for s in seqs if s in side.cmd]
        out["phases"][ph["name"]] = {
            "rate_hz": ph["rate_hz"],
            "published": ph["sent"],
            "publisher_achieved_hz": ph["achieved_hz"],
            "publisher_late": ph["late"],
            "lost_at_perception": sum(1 for s in seqs if s not in side.obs),
            "lost_at_controller": sum(1 for s in seqs if s not in side.cmd),
            "frame_to_command": stats_ms(lat),
            "slow_runs": stall_episodes(lat, 20.0),
            "stages": stages.breakdown(instants, seqs),
        }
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


def _publish_main(a: argparse.Namespace) -> int:
    params = msgspec.convert(json.loads(a.params), PublisherParams)
    # a node of the pipeline on this host, as the camera node would be: its bus settings
    bus = load_pipeline(a.pipeline).bus()
    hand = load_hand()
    return run_node(
        "bench_camera", "bench_camera", publisher_run, params, bus, "hand0", hand, Path.cwd()
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd")
    pp = sub.add_parser("publish", help="(internal) the bench camera process")
    pp.add_argument("--pipeline", required=True, help="the run's pipeline file")
    pp.add_argument("--params", required=True, help="PublisherParams as JSON")
    ap.add_argument("--rates", default="30,60,90", help="comma-separated frame rates (Hz)")
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds per rate")
    ap.add_argument("--warmup", type=float, default=2.0, help="warm-up seconds (not counted)")
    ap.add_argument("--pool", type=int, default=90, help="pre-rendered frames")
    ap.add_argument("--noise", type=float, default=IMAGE_NOISE_SIGMA, help="sensor noise sigma")
    ap.add_argument("--overlay-every", type=int, default=0, help="perception overlay (0: off)")
    ap.add_argument("--no-recorder", action="store_true", help="leave the recorder out")
    a = ap.parse_args(argv)
    if a.cmd == "publish":
        return _publish_main(a)
    try:
        rates = [float(x) for x in a.rates.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--rates: not a list of numbers: {a.rates!r}")
    if a.seconds <= 0 or a.pool < 1 or not rates or any(r <= 0 or math.isnan(r) for r in rates):
        ap.error("--seconds, --pool and --rates must be positive")
    out = measure(
        rates, a.seconds, a.warmup, a.pool, a.noise, a.overlay_every, recorder=not a.no_recorder
    )
    out["cpu_count"] = os.cpu_count()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
