"""The hardware-in-the-loop pipeline end to end: does the object turn, and how the loop runs.

    python -m beltgrip.bench.hil [--object square] [--size large] [--timeout-s 180] [--runs 10]

Launches pipelines/hil.toml as it is (router, hil_sim, the real motor bridge over the
emulated bus, perception, controller, recorder) except for what must not clash with other
runs on the machine: a free loopback port, a private pty link and a temporary recording.
Watches the bus until the simulator's trial ends (or `--timeout-s` of wall time) and prints
one JSON object:

- outcome, detail (the simulator's verdict; its "turned" angle counts from frame 0),
  final_deg / max_deg (ground-truth rotation since the first truth this script received,
  `first_seq`: frames published before its subscription was in place are not seen), sim_s;
- frames, late_frames, frame_ms (hil_sim's compute per frame), slips and slipped_s (how
  often, and for how long in all, the simulator could not keep real time and slowed its
  world rather than fall further behind; since 2026-12-25 a slip is counted per 5 ms
  part, not per frame: compare slipped_s across that date), from its NodeStatus;
- bridge: cycles, cycle_hz, commands accepted (received) and rejected, cycles_holding;
- command latency: control.command receipt here minus its stamp (the frame's exposure on
  CLOCK_REALTIME), median and 95th percentile, ms: camera -> perception -> controller;
  and the same split in two (`latency_split`): the frame's own lateness on the bus (the
  simulated camera: the simulator's physics and rendering after the exposure) and the
  loop's share (the frame on the bus -> the command);
- controller phases (counters), launcher exit code;
- world: whether the simulated world kept real time (beltgrip.sim.realtime: frames, late
  frames, slips, the real-time factor) from hil_sim's last status;
- machine_probe: the simulator's held physics measured just before (how fast the machine
  is now); with --runs, a summary: successes, the p95 range and how many runs had p95
  within one frame period (the issue's goals), runs with slips, and how many runs' world
  kept real time and how many of those had p95 within a period.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

from beltgrip.bus.loopback import free_port
from beltgrip.bus.runtime import BusConfig, zenoh_config
from beltgrip.percentile import nearest_rank
from beltgrip.pipeline import PIPELINES_DIR
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode
from beltgrip.schemas.messages import HandCommand, NodeStatus, SimTruth
from beltgrip.sim.objects import ObjectError
from beltgrip.sim.realtime import LATE_FRAMES, SLIPPED_US, SLIPS, WorldTiming
from beltgrip.sim.rules import CONTROL_PERIOD_S


def hil_pipeline(
    folder: Path, obj: str, size: str, port: int, recorder: bool = True, overlay_every: int = -1
) -> Path:
    """pipelines/hil.toml with a private port, pty link and recording, as JSON in folder;
    optionally without the recorder, or with another overlay rate (-1: the file's)."""
    doc = tomllib.loads((PIPELINES_DIR / "hil.toml").read_text())
    ep = f"tcp/127.0.0.1:{port}"
    doc["hand"] = str((PIPELINES_DIR / doc.get("hand", "hand.toml")).resolve())
    doc["bus"]["connect"] = [ep]
    nodes = doc["nodes"]
    nodes["router"]["params"]["listen"] = [ep]
    link = str(folder / "motors.pty")
    nodes["hil"]["params"].update(object=obj, size=size, port_link=link)
    nodes["motor_bridge"]["params"]["port"] = link
    nodes["recorder"]["params"]["output"] = str(folder / "hil.mcap")
    if not recorder:
        del nodes["recorder"]
    if overlay_every >= 0:
        nodes["perception"].setdefault("params", {})["overlay_every"] = overlay_every
    path = folder / "hil.json"
    path.write_text(json.dumps(doc, indent=2))
    return path


def latency_split(
    commands: list[tuple[int, int, int]], frames: dict[int, tuple[int, int]]
) -> dict[str, dict[str, float | int | None]]:
    """The command latency in two parts, ms (n, p50, p95 each): `frame_on_bus` (when the
    frame reached the bus, less its exposure stamp: the simulated camera's lateness) and
    `loop` (the command's receipt less the frame's: perception, the controller, the bus).

    `commands`: (seq, stamp_ns, receipt_ns) of each control.command; `frames`: seq ->
    (stamp_ns, receipt_ns) of each sim.truth. The truth stands for the frame: hil_sim
    publishes it right after the frame's depth and colour images (nodes/sim.Frames), so
    the colour's put and the truth's own fall in the frame's lateness and the loop's share
    reads short by them (the colour's put: 0.2-0.4 ms p50, docs/benchmarks.md's stages).
    Both reach this script the same way, through the router (it is a client), so that
    hop is in the frame's lateness and cancels out of the loop's share but for its
    jitter. Each part has its own percentiles: they do not add up to the whole's. A
    command whose frame's truth was not received (published before this script
    subscribed) is left out of both parts, so they count the same commands."""
    lag, loop = [], []
    for seq, stamp_ns, rx_ns in commands:
        if seq not in frames:
            continue
        f_stamp, f_rx = frames[seq]
        if f_stamp != stamp_ns:  # not this frame's command (a restarted simulator)
            continue
        lag.append((f_rx - f_stamp) / 1e6)
        loop.append((rx_ns - f_rx) / 1e6)

    def stats(xs: list[float]) -> dict[str, float | int | None]:
        return {"n": len(xs), "p50": nearest_rank(xs, 0.5, 1), "p95": nearest_rank(xs, 0.95, 1)}

    return {"frame_on_bus": stats(lag), "loop": stats(loop)}


def run(
    obj: str, size: str, timeout_s: float, recorder: bool = True, overlay_every: int = -1
) -> dict:
    import zenoh

    with tempfile.TemporaryDirectory(prefix="beltgrip-hil-") as tmp:
        port = free_port()
        path = hil_pipeline(Path(tmp), obj, size, port, recorder, overlay_every)
        proc = subprocess.Popen(
            [sys.executable, "-m", "beltgrip.cli", "launch", str(path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        lines: list[str] = []
        threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
        truths: list[SimTruth] = []
        truth_rx: dict[int, tuple[int, int]] = {}  # seq -> (stamp, receipt), ns
        latency_ms: list[float] = []
        commands: list[tuple[int, int, int]] = []  # (seq, stamp, receipt), ns
        status: dict[str, NodeStatus] = {}
        lock = threading.Lock()

        def on_truth(s: zenoh.Sample) -> None:
            rx = time.time_ns()
            t = decode(SimTruth, s.payload.to_bytes())
            with lock:
                truths.append(t)
                truth_rx[t.header.seq] = (t.header.stamp_ns, rx)

        def on_cmd(s: zenoh.Sample) -> None:
            rx = time.time_ns()
            m = decode(HandCommand, s.payload.to_bytes())
            with lock:
                latency_ms.append((rx - m.header.stamp_ns) / 1e6)
                commands.append((m.header.seq, m.header.stamp_ns, rx))

        def on_status(s: zenoh.Sample) -> None:
            m = decode(NodeStatus, s.payload.to_bytes())
            with lock:
                status[m.node] = m

        bus = BusConfig(
            mode="client",
            connect=(f"tcp/127.0.0.1:{port}",),
            zenoh_config={"connect/timeout_ms": 30000},
        )
        t0 = time.monotonic()
        session = zenoh.open(zenoh_config(bus))
        subs = [
            session.declare_subscriber(topics.key("sim.truth"), on_truth),
            session.declare_subscriber(topics.key("control.command"), on_cmd),
            session.declare_subscriber(topics.wildcard("node.status"), on_status),
        ]
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.send_signal(2)
            proc.wait(timeout=30)
        wall = time.monotonic() - t0
        for s in subs:
            s.undeclare()
        session.close()
    with lock:
        first, last = (truths[0], truths[-1]) if truths else (None, None)
        max_deg = max((math.degrees(t.theta_rad - first.theta_rad) for t in truths), default=0)
        hil = status.get("hil")
        br = status.get("motor_bridge")
        ctl = status.get("controller")
        out = {
            "object": f"{obj}/{size}",
            "recorder": recorder,
            "overlay_every": overlay_every,
            "outcome": last.status if last else "no_truth",
            "detail": last.detail if last else "",
            "final_deg": round(math.degrees(last.theta_rad - first.theta_rad), 2) if last else None,
            "max_deg": round(max_deg, 2),
            "first_seq": first.header.seq if first else None,
            "sim_s": round(last.sim_time_s, 2) if last else None,
            "wall_s": round(wall, 1),
            "frames": hil.counters.get("frames") if hil else None,
            "late_frames": hil.counters.get(LATE_FRAMES, 0) if hil else None,
            # the world ran slower than real time (nodes/hil_sim.py): how often, how long
            "slips": hil.counters.get(SLIPS, 0) if hil else None,
            "slipped_s": round(hil.counters.get(SLIPPED_US, 0) / 1e6, 2) if hil else None,
            "frame_ms": round(hil.gauges.get("frame_ms", math.nan), 2) if hil else None,
            # late frames, slips and the real-time factor in one verdict (sim/realtime.py)
            "world": _world(hil),
            "bridge": {
                "cycles": br.counters.get("cycles"),
                "cycle_hz": br.rates_hz.get("cycles", 0.0),
                "commands_received": br.counters.get("received:control.command", 0),
                "commands_rejected": br.counters.get("commands_rejected", 0),
                "cycles_holding": br.counters.get("cycles_holding", 0),
            }
            if br
            else None,
            "command_latency_ms": {
                "n": len(latency_ms),
                "p50": nearest_rank(latency_ms, 0.5, 1),
                "p95": nearest_rank(latency_ms, 0.95, 1),
            },
            "command_latency_split_ms": latency_split(commands, truth_rx),
            "controller_phases": {k: v for k, v in ctl.counters.items() if k.startswith("phase:")}
            if ctl
            else None,
            "launch_rc": proc.returncode,
        }
    if proc.returncode != 0 or not truths:
        out["log_tail"] = lines[-30:]
    return out


def _within(p95_ms: float | None, period_ms: float) -> bool:
    """The issue's latency goal for one run: its p95 within one frame period."""
    return p95_ms is not None and p95_ms <= period_ms


def _world(status: NodeStatus | None) -> dict | None:
    """Whether the run's simulated world kept real time, from hil_sim's last status."""
    world = WorldTiming.of_status(status.counters, status.gauges) if status else None
    return world.to_dict() if world else None


def machine_probe(obj: str) -> dict[str, float]:
    """How fast this machine is right now, measured before the runs: the simulator's
    physics holding `obj` (its large sample, whatever the runs' size: a speed probe, not
    the run's own cost) still from the start pose (bench/sim.held, 50 frames, one
    thread). A shared machine's speed can swing 2x within minutes (docs/benchmarks.md),
    and this run's share of the margin with it, so the figure travels with the runs."""
    from beltgrip.bench.sim import held
    from beltgrip.sim.simulator import SimParams

    return held(obj, 50, SimParams())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="square")
    ap.add_argument("--size", default="large", choices=["large", "small"])
    ap.add_argument("--timeout-s", type=float, default=180.0, help="wall seconds")
    ap.add_argument("--no-recorder", action="store_true", help="leave the recorder out")
    ap.add_argument(
        "--overlay-every", type=int, default=-1, help="perception overlay rate (0: none)"
    )
    ap.add_argument(
        "--runs", type=int, default=1, help="runs one after another (issue 20's goal: 10)"
    )
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be >= 1")
    try:
        probe = machine_probe(args.object)
    except ObjectError as exc:
        ap.error(f"--object: {exc}")
    runs = []
    for i in range(args.runs):
        res = run(args.object, args.size, args.timeout_s, not args.no_recorder, args.overlay_every)
        runs.append(res)
        lat = res.get("command_latency_ms") or {}
        split = res.get("command_latency_split_ms") or {}
        lag, loop = split.get("frame_on_bus") or {}, split.get("loop") or {}
        print(
            f"hil run {i + 1}/{args.runs}: {res.get('outcome')} at {res.get('max_deg')} deg, "
            f"command latency p50 {lat.get('p50')} / p95 {lat.get('p95')} ms "
            f"(p95 of the frame's lateness {lag.get('p95')}, of the loop {loop.get('p95')}), "
            f"world slowed {res.get('slipped_s')} s of {res.get('wall_s')} s wall",
            file=sys.stderr,
            flush=True,
        )
    if args.runs == 1:
        print(json.dumps({**runs[0], "machine_probe": probe}, indent=2))
        return
    p95 = [r["command_latency_ms"]["p95"] for r in runs if r.get("command_latency_ms")]
    splits = [r["command_latency_split_ms"] for r in runs if r.get("command_latency_split_ms")]
    lag95 = [x["frame_on_bus"]["p95"] for x in splits if x["frame_on_bus"]["p95"] is not None]
    loop95 = [x["loop"]["p95"] for x in splits if x["loop"]["p95"] is not None]
    period_ms = CONTROL_PERIOD_S * 1e3
    kept = [r for r in runs if (r.get("world") or {}).get("kept_real_time")]
    summary = {
        "runs": args.runs,
        "successes": sum(r.get("outcome") == "success" for r in runs),
        "outcomes": [r.get("outcome") for r in runs],
        "latency_p95_ms_range": [min(p95), max(p95)] if p95 else None,
        # the latency goal, run by run: p95 within one frame period
        "runs_with_p95_within_a_period": sum(_within(x, period_ms) for x in p95),
        # the same latency in two parts (latency_split): where a late command's time went
        "frame_on_bus_p95_ms_range": [min(lag95), max(lag95)] if lag95 else None,
        "loop_p95_ms_range": [min(loop95), max(loop95)] if loop95 else None,
        "runs_with_loop_p95_within_a_period": sum(x <= period_ms for x in loop95),
        "period_ms": round(period_ms, 1),
        "machine_probe": probe,
        # runs in which the simulator could not keep real time (its world slowed)
        "runs_with_slips": sum(bool(r.get("slips")) for r in runs),
        # runs whose world kept real time (no frame a period late, no slip), and of those
        # the ones with p95 within a period: the loop's verdict where the world did its part
        "runs_world_kept_real_time": len(kept),
        "runs_world_kept_real_time_with_p95_within_a_period": sum(
            _within(r["command_latency_ms"]["p95"], period_ms) for r in kept
        ),
    }
    print(json.dumps({"summary": summary, "runs": runs}, indent=2))


if __name__ == "__main__":
    main()
