"""The e2e bench's camera: pre-rendered simulator frames published at set rates.

    python -m beltgrip.bench.e2e_camera --pipeline RUN.json --params '{...}'

A node of the bench's pipeline (beltgrip/bench/e2e.py starts it as its own process): it
publishes the pool's frames (848x480 bgr8) phase by phase at each rate, each restamped
with the wall clock (CLOCK_REALTIME, shared by all processes on this host) just before it
is encoded and put, so the stamp is its publication time. Right after each frame it
publishes the hand state recorded with that frame, stamped the same: the controller
pairs an observation with a hand state at least as new, as the robot's 100 Hz motor
state normally is, and the state is there long before perception's observation. After
the frame, not before it: on the robot the states come from the motor bridge, not from
the camera's process, and a state put first delayed every frame's publication (0.22-
0.27 ms p50, the `state_first` stage) and its whole path (0.7-1.0 ms p50 at 90 fps,
docs/benchmarks.md). It writes what it sent (per phase: sent, late, achieved rate) to a
report.
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgspec

from beltgrip.bench.pacing import paced_seqs
from beltgrip.bus.runtime import NodeContext, run_node
from beltgrip.control.controller import Controller
from beltgrip.eval.trial import IMAGE_NOISE_SIGMA
from beltgrip.hand import load_hand
from beltgrip.perception.pipeline import Perception
from beltgrip.pipeline import load_pipeline
from beltgrip.schemas.messages import CameraInfo, HandState, Header, Image
from beltgrip.sim.objects import find_object
from beltgrip.sim.simulator import SimParams, Simulator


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


class PublisherParams(msgspec.Struct, forbid_unknown_fields=True):
    pool_file: str = ""
    phases: list[dict[str, Any]] = []
    start_delay_s: float = 0.5
    info_every: int = 100
    report: str = ""


def paced_frames(
    pool: dict[str, Any],
    phases: list[dict[str, Any]],
    info_every: int,
    report: list[dict[str, Any]],
    stopping: Callable[[], bool] | None = None,
) -> Iterator[tuple[bool, HandState, Image]]:
    """The pool's frames phase by phase at each rate, each restamped with the wall clock
    when its time comes: (camera info due first, the frame's hand state, the frame), the
    state stamped as the frame. Per phase, `report` gets what was sent, how many were
    late and the rate achieved. The bench camera and the dora graph's camera both send
    what this yields, so the two graphs are fed alike."""
    states: list[HandState] = pool["states"]
    datas: list[bytes] = pool["datas"]
    w, h = pool["width"], pool["height"]
    order = playback_order(len(datas), sum(ph["count"] for ph in phases))
    for seq in paced_seqs(phases, report, stopping):
        idx = order[seq]
        hdr = Header(seq=seq, stamp_ns=time.time_ns(), frame_id="camera_color")
        state = msgspec.structs.replace(states[idx], header=hdr)
        info_due = bool(info_every and seq % info_every == 0)
        yield info_due, state, Image(hdr, w, h, "bgr8", w * 3, datas[idx])


def publisher_run(ctx: NodeContext, p: PublisherParams) -> int:
    """Publish the pool's frames by the phases' rates, restamped at publication."""
    with open(p.pool_file, "rb") as f:
        pool = pickle.load(f)
    info: CameraInfo = pool["info"]
    pub_info = ctx.publisher("camera.info")
    pub_state = ctx.publisher("hand.state")
    pub_color = ctx.publisher("camera.color")
    time.sleep(p.start_delay_s)
    pub_info.put(info)
    time.sleep(0.2)
    report: list[dict[str, Any]] = []
    for info_due, state, image in paced_frames(
        pool, p.phases, p.info_every, report, ctx.stopping.is_set
    ):
        if info_due:
            pub_info.put(info)
        ctx.trace("camera.color", image.header.seq, "stamp", image.header.stamp_ns)
        pub_color.put(image)
        pub_state.put(state)  # after the frame: see paced_frames
    if p.report:
        Path(p.report).write_text(json.dumps(report))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pipeline", required=True, help="the run's pipeline file")
    ap.add_argument("--params", required=True, help="PublisherParams as JSON")
    a = ap.parse_args(argv)
    params = msgspec.convert(json.loads(a.params), PublisherParams)
    # a node of the pipeline on this host, as the camera node would be: its bus settings
    bus = load_pipeline(a.pipeline).bus()
    hand = load_hand()
    return run_node(
        "bench_camera", "bench_camera", publisher_run, params, bus, "hand0", hand, Path.cwd()
    )


if __name__ == "__main__":
    raise SystemExit(main())
