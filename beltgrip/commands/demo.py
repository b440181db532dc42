"""Rotate an object one revolution in the simulated pipeline (the main job).

Launches pipelines/sim.toml as separate processes over Zenoh (simulator, perception,
controller, recorder; lock-step by default, --realtime for wall-clock pacing), shows the
angle, loop rate and phase live, and writes into --out: recording.mcap (every topic),
summary.json, camera.mp4 (the camera view with the perception overlay), plot.png
(rotation, finger width and belt velocities against time) and nodes.log. A rerun into
the same --out first removes these files, so none is left from an earlier run (e.g. the
old camera.mp4 under --no-video). After the live line, each output being written is
named with its time, as the plot and the video of a long run take minutes. With
--realtime it also says whether the simulated world kept real time (a line `world:`, and
`simulated_world` in summary.json, empty in lock-step: late frames and the real-time
factor, from the simulator's newest recorded status): a world that fell behind makes every
latency of the run longer than the robot's would be.
--shapes-file F --object NAME rotates the outline NAME of F (simulator JSON) as drawn;
--size does not apply to it (its size is "custom").
--live adds the live view (nodes/foxglove.py) to the pipeline and prints the address to
open in Foxglove (ws://127.0.0.1:8765, --live-port); after the run and its outputs it
keeps serving the run, replayed from its recording in a loop, until Ctrl-C (a lock-step
run is often over before a viewer has connected; docs/live-view.md). Ctrl-C then ends the
demo with status 0.
Exit status: 0 when the run completed (whatever the outcome), 1 when the pipeline
failed to start or run, 2 for bad arguments (an unknown object, a bad shapes file, an
--out that cannot be written, named).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from beltgrip.commands._args import check_goal_deg, trial_seed_arg, writable_out
from beltgrip.commands._live import (
    DEFAULT_PORT,
    live_available,
    port_free,
    replay_pipeline,
    with_live_node,
)
from beltgrip.eval.bus_trial import Progress, run_over_bus
from beltgrip.eval.paper import METHODS
from beltgrip.eval.plots import plot_run
from beltgrip.eval.trial import TrialSpec, node_of_type, trial_pipeline
from beltgrip.hand import ConfigError
from beltgrip.pipeline import Pipeline, load_pipeline
from beltgrip.recording.reader import RecordingError
from beltgrip.recording.tools import simulated_worlds
from beltgrip.sim.objects import ObjectError, find_object
from beltgrip.sim.realtime import timings_dict


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--object", default="square", help="sample name (default square)")
    parser.add_argument("--size", default="large", choices=["large", "small"])
    parser.add_argument("--method", default="proposed", choices=list(METHODS))
    parser.add_argument("--shapes-file", default="", help="custom objects (simulator JSON)")
    parser.add_argument(
        "--goal-deg", type=float, default=None, help="rotation goal (default: the pipeline's, 360)"
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="pace the simulator by the wall clock (default lock-step)",
    )
    # demo's seed is the trial's own seed (eval's --seed is a base seed hashed into
    # 0..2**31-1 per trial), so demo accepts exactly that range and rejects a negative one
    parser.add_argument(
        "--seed", type=trial_seed_arg, default=0, help="the trial's seed, 0..2147483647"
    )
    parser.add_argument("--pipeline", default="sim.toml", help="pipeline file to run")
    parser.add_argument("--no-video", action="store_true", help="skip camera.mp4")
    parser.add_argument("--out", default="", help="output folder (default runs/demo-TIME)")
    parser.add_argument(
        "--live",
        action="store_true",
        help="serve the run to Foxglove (ws://127.0.0.1:PORT), then replay it there until Ctrl-C",
    )
    parser.add_argument(
        "--live-port",
        type=int,
        default=DEFAULT_PORT,
        metavar="PORT",
        help=f"the live view's port (default {DEFAULT_PORT})",
    )


# Every file a run writes into --out (bus_trial: recording.mcap, nodes.log, pipeline.json):
# removed before a rerun, so what is there afterwards is this run's.
OUTPUTS = (
    "summary.json", "recording.mcap", "pipeline.json", "nodes.log", "plot.png", "camera.mp4",
    "live-replay.json", "live.log",
)  # fmt: skip
LIVE_HOST = "127.0.0.1"


@contextmanager
def _step(what: str, tty: bool) -> Iterator[None]:
    """Name a post-processing step while it runs and say how long it took: after the
    live line stops, writing the plot and the video of a long run takes minutes, which
    looked like a hang. On a terminal the elapsed seconds count up in place."""
    t0 = time.monotonic()
    stop = threading.Event()
    print(f"beltgrip demo: writing {what} ...", end="" if tty else "\n", file=sys.stderr)
    sys.stderr.flush()

    def tick() -> None:
        while not stop.wait(1.0):
            print(f"\rbeltgrip demo: writing {what} ... {time.monotonic() - t0:4.0f} s",
                  end="", file=sys.stderr, flush=True)  # fmt: skip

    ticker = threading.Thread(target=tick, daemon=True) if tty else None
    if ticker:
        ticker.start()
    ok = False
    try:
        yield
        ok = True
    finally:
        stop.set()
        if ticker:
            ticker.join()
        took = f"in {time.monotonic() - t0:.1f} s"
        done = f"beltgrip demo: {'wrote' if ok else 'could not write'} {what} {took}"
        print(("\r" + done + " " * 8) if tty else done, file=sys.stderr, flush=True)


def _line(p: Progress, t0: float, tty: bool, last: list[float]) -> None:
    now = time.monotonic()
    if now - last[0] < (0.1 if tty else 5.0):
        return
    last[0] = now
    txt = (
        f"  {p.theta_deg:7.1f} deg  frame {p.frames:5d}  {p.fps:5.1f} fps  "
        f"{p.phase or p.status:<14} {now - t0:5.0f} s"
    )
    print(("\r" + txt) if tty else txt, end="" if tty else "\n", file=sys.stderr, flush=True)


def main(args: argparse.Namespace) -> int:
    size = args.size if not args.shapes_file else "custom"
    try:
        base = load_pipeline(args.pipeline)
        try:  # one: every recorder would be pointed at the run's one recording.mcap
            node_of_type(base, "recorder")
        except ConfigError as exc:
            raise ConfigError(
                f"{exc}: the demo's plot, video and summary are made from its recording "
                "(pipelines/sim.toml has one)"
            ) from None
        check_goal_deg(base, args.goal_deg)
        obj = find_object(args.object, args.size, args.shapes_file or None)
        spec = TrialSpec(args.method, obj.name, size, 0, args.seed, args.shapes_file)
        pipeline = trial_pipeline(base, spec, args.goal_deg, perturb=False)
        if args.live:
            problem = live_available() or _live_port_problem(args.live_port)
            if problem:
                raise ConfigError(problem)
            pipeline = with_live_node(pipeline, args.live_port, LIVE_HOST)
    except (ConfigError, ObjectError) as exc:
        print(f"beltgrip demo: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out or f"runs/demo-{time.strftime('%Y%m%d-%H%M%S')}").resolve()
    if not writable_out("demo", out, OUTPUTS):
        return 2
    clock = "real time" if args.realtime else "lock-step"
    print(
        f"beltgrip demo: {obj.name} ({size}), method {args.method}, {clock} -> {out}",
        file=sys.stderr,
    )
    if args.live:
        print(
            f"beltgrip demo: live view on ws://{LIVE_HOST}:{args.live_port}: in Foxglove, "
            "Open connection > Foxglove WebSocket, layout docs/foxglove-layout.json",
            file=sys.stderr,
            flush=True,
        )
    tty = sys.stderr.isatty()
    t0, last = time.monotonic(), [0.0]
    try:
        result = run_over_bus(
            pipeline, spec, out, args.realtime, on_progress=lambda p: _line(p, t0, tty, last)
        )
    except RuntimeError as exc:
        print(f"\nbeltgrip demo: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\nbeltgrip demo: interrupted", file=sys.stderr)
        return 130
    if tty:
        print(file=sys.stderr)
    mcap = out / "recording.mcap"
    outputs = {"mcap": str(mcap), "plot": str(out / "plot.png"), "log": str(out / "nodes.log")}
    try:
        with _step("plot.png", tty):
            title = f"{obj.name} ({size}), {args.method}: {result.outcome}"
            plot_run(mcap, out / "plot.png", title)
        if not args.no_video:
            from beltgrip.recording.tools import export_mp4

            with _step(f"camera.mp4 ({result.frames} frames)", tty):
                export_mp4(mcap, out / "camera.mp4")
            outputs["video"] = str(out / "camera.mp4")
        # did a simulated world on the wall clock keep real time? (beltgrip.sim.realtime;
        # lock-step has none, and says nothing)
        worlds = simulated_worlds(mcap)
    except RecordingError as exc:
        # the trial ran, but what shows it cannot be made: no summary of a half run
        print(
            f"beltgrip demo: outcome {result.outcome} ({result.detail}), but the recording "
            f"cannot be read: {exc} (the recorder's lines are in {out / 'nodes.log'})",
            file=sys.stderr,
        )
        return 1
    summary = {
        "outcome": result.outcome,
        "final_angle_deg": result.final_angle_deg,
        "max_angle_deg": result.max_angle_deg,
        "frames": result.frames,
        "loop_fps": result.loop_fps,
        "duration_s": result.duration_s,
        "detail": result.detail,
        "object": obj.name,
        "size": size,
        "method": args.method,
        "clock": "realtime" if args.realtime else "lockstep",
        "simulated_world": timings_dict(worlds),
        **outputs,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"outcome: {result.outcome} ({result.detail})")
    print(f"final angle: {result.final_angle_deg:.1f} deg (max {result.max_angle_deg:.1f})")
    print(f"frames: {result.frames}, loop rate {result.loop_fps:.1f} fps")
    for world in worlds.values():
        print(f"world: {world.text()}")
    print(
        f"outputs in {out}: summary.json, recording.mcap, plot.png"
        + ("" if args.no_video else ", camera.mp4")
        + ", nodes.log"
    )
    if args.live:
        return _serve_replay(pipeline, out, args.live_port)
    return 0


def _live_port_problem(port: int) -> str:
    if not 1 <= port <= 65535:
        return f"--live-port must be in 1..65535, got {port}"
    if not port_free(LIVE_HOST, port):
        return f"--live-port {port}: something already listens there (another demo --live?)"
    return ""


def _serve_replay(run: Pipeline, out: Path, port: int) -> int:
    """Serve the run's recording to the live view in a loop until Ctrl-C (why:
    beltgrip/commands/_live.py); 0 on Ctrl-C, 1 when the replay pipeline fails."""
    from beltgrip.launch import Launcher

    p = replay_pipeline(run, out / "recording.mcap", out, port, LIVE_HOST)
    print(
        f"beltgrip demo: replaying the run to ws://{LIVE_HOST}:{port} in a loop; Ctrl-C to stop",
        file=sys.stderr,
        flush=True,
    )
    with (out / "live.log").open("w") as log:
        try:
            code = Launcher(p, p.path, out=log).run(until=None)
        except KeyboardInterrupt:  # before the launcher took over Ctrl-C: nothing to stop
            code = 0
    print("beltgrip demo: live view stopped", file=sys.stderr)
    return 0 if code == 0 else 1
