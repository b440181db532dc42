"""Hardware-in-the-loop simulator node: the simulated hand, in real time, whose four motors
are emulated Dynamixels on a pty that the real motor bridge drives through dynamixel_sdk.

All coupling logic is beltgrip.dynamixel.hil.HilSim (goal registers -> simulator step ->
present registers); this node only keeps the clock and publishes.

Publishes, per frame, like the sim node: `camera.info` (first frame and every
`info_every`), `camera.color`, `camera.depth` (if `sim.depth`), `sim.truth`. It does NOT
publish `hand.state` and subscribes to nothing: the motor bridge reads the motors and
publishes the hand state, and the commands reach the simulator only as the register
writes the bridge makes, as on the robot.

Clock: real time. The motors answer the bus from the start (so the bridge can start up),
but the simulated clock starts only when the bridge has switched torque on for all four
motors, plus `start_delay_s`: until then the hand is "unpowered" and no frame is
published, so a trial never starts without the bridge. The world then advances in parts
of about `part_ms` of physics, each computed as soon as its end is past on the wall
clock, with the goal registers as they are at that instant; frame k is published when
its period's last part is done, just after t0 + k T.

In parts, not a period at a time (as before 2026-12-25): computed in one go at t0 + k T,
a frame reached the bus the whole period's physics later (12-17 ms of the 22.9 on a
2-core VM), a camera latency that no D405 has and that grew with the machine's load; and
a command the bridge wrote mid-period was applied from the period's start, before it
was sent. In parts a frame is late by one part's physics, a command acts from the part
after it arrived, and the present registers follow the shafts within a part.

When the simulator cannot keep real time (its physics costs more than a period: a
face flat on a belt makes ~28 contacts a side, about three times the cost of a corner's),
frames fall behind their schedule. Up to `max_lag_frames` periods late it catches up, as a
camera delivers a late frame with its true exposure stamp. Beyond that the world slows
instead (a "slip"): the schedule, and the stamps with it, move on by the excess, so no
frame is stamped further in the past than that. Falling further behind would stamp every
frame, and so every command's deadline, ever further in the past, and the bridge would
hold the hand for the simulator's slowness, which the real world never has. Slips are
counted (`slips`, one for each part that slipped; `slipped_us`): a run with slips ran its
world slower than real time. The real-time factor (simulated over wall seconds since frame
0) is a gauge, and at the end the node logs whether its world kept real time
(beltgrip.sim.realtime; `beltgrip info` repeats it from the recording).

Stamps (`bus_clock`): true (default) puts every header's stamp_ns on the bus time base,
CLOCK_REALTIME (the capture node's, beltgrip.capture.timing): frame k's stamp is the wall
time of t0 plus k T, its nominal exposure. The controller's deadlines (stamp + validity)
are then on the bridge's clock, so the bridge checks them (`check_deadline = true`) as it
does on the robot, and pipeline latency is what it would be there. False keeps the
simulator's own stamps (0 at frame 0, k T after), as the sim node does; then the bridge
must run with `check_deadline = false` (only its 100 ms arrival timeout applies).

Exits 0 after publishing the final truth when the trial ends (if `exit_on_end`); the
emulated bus goes with it, so the bridge then reports the motors as gone until the
launcher stops it.
"""

from __future__ import annotations

import time
from pathlib import Path

from beltgrip.bus.runtime import NodeContext
from beltgrip.dynamixel.hil import HilSim
from beltgrip.nodes.sim import Frames, SourceParams, WorldClock
from beltgrip.sim.realtime import LATE_FRAMES, SLIPPED_US, SLIPS
from beltgrip.sim.simulator import simulator_for

# A source (camera frames) and the motors at once: it stops after the motor bridge (rank
# 1), so the bridge's shutdown writes (belts stop, fingers hold) still reach the motors,
# and before the recorder (8), so every frame it published is recorded.
STOP_RANK = 2


class Params(SourceParams, forbid_unknown_fields=True):
    # Where the motor bridge finds the bus: a symlink to the pty, made at start and
    # removed at exit. Relative paths are relative to the pipeline's folder.
    port_link: str = "/tmp/beltgrip-hil-motors"
    bus_clock: bool = True  # stamps on CLOCK_REALTIME (see the module docstring)
    torque_timeout_s: float = 60.0  # the bridge must have torque on by then, else exit 2
    start_delay_s: float = 0.0  # after torque on, before frame 0
    # How far behind its schedule a frame may fall before the world slows instead (module
    # docstring); 0: never slow, every frame keeps its schedule however late. CHOICE: a
    # D405 on a busy USB bus delivers a frame about a period late; two periods is past
    # what a camera does and well inside the command validity (100 ms).
    max_lag_frames: float = 2.0
    # The physics computed in one go (module docstring). CHOICE: about half the motor
    # bridge's 10 ms cycle, so every Bulk Write acts within 5 ms of arriving, and a frame
    # is late by ~1/5 of its period's physics; each part costs the Python around one
    # MuJoCo call (goal and present registers, the slew), ~0.1-0.2 ms.
    part_ms: float = 5.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.port_link:
            raise ValueError("port_link must name a path for the emulated bus")
        if self.torque_timeout_s <= 0 or self.start_delay_s < 0:
            raise ValueError("torque_timeout_s > 0 and start_delay_s >= 0")
        if not self.max_lag_frames >= 0:  # also refuses NaN
            raise ValueError(f"max_lag_frames must be >= 0, got {self.max_lag_frames}")
        if not self.part_ms > 0:
            raise ValueError(f"part_ms must be > 0, got {self.part_ms}")


def run(ctx: NodeContext, params: Params) -> int:
    if ctx.hand is None:
        ctx.error("the hil_sim node needs the hand configuration (pipeline `hand`)")
        return 2
    sim = simulator_for(ctx.hand, params, ctx.pipeline_dir)
    obj = sim.obj
    link = Path(params.port_link)
    if not link.is_absolute():
        link = ctx.pipeline_dir / link
    try:
        hil = HilSim(ctx.hand, sim, link=link)
    except OSError as exc:
        ctx.error(f"cannot make the emulated bus at {link}: {exc}")
        return 2
    with hil:
        ctx.log(f"{obj.name}/{obj.size} seed {params.seed}: motors on {link} -> {hil.port}")
        return _run(ctx, params, hil)


def _run(ctx: NodeContext, params: Params, hil: HilSim) -> int:
    deadline = time.monotonic() + params.torque_timeout_s
    while not hil.torque_on():
        if ctx.stopping.wait(0.01):
            return 0
        if time.monotonic() > deadline:
            ctx.error(
                f"no motor bridge switched the motors on within {params.torque_timeout_s} s "
                f"(is one running with port = {params.port_link!r}?)"
            )
            return 2
    ctx.log("torque on: the simulated clock starts")
    if params.start_delay_s and ctx.stopping.wait(params.start_delay_s):
        return 0
    sim = hil.sim
    # real time: the table's DROP, as a camera; the hand state is the motor bridge's
    frames = Frames(ctx, sim, params.info_every, paced_by_consumers=False, with_state=False)
    period = sim.params.control_period_s
    h = period / sim.n_sub  # one physics step
    part = hil.part_steps(params.part_ms)
    max_lag = params.max_lag_frames * period
    t0 = time.monotonic()
    if params.bus_clock:
        frames.offset_ns = time.time_ns()  # frame 0's exposure is now
    clock = WorldClock(ctx, sim, t0)  # t0 before any slip moves it
    try:
        frames.publish()
        frame_s = 0.0  # this frame's physics so far
        while not ctx.stopping.is_set():
            if sim.status != "running" and params.exit_on_end:
                tr = sim.truth()
                ctx.log(f"trial ended: {tr.status} at {tr.sim_time_s:.2f} s ({tr.detail})")
                break
            n, _ = sim.part(part)
            due = t0 + sim.seq * period + (sim.sub_step + n) * h  # when this part's end is past
            wait, slip = frame_timing(due, time.monotonic(), max_lag)
            if wait > 0 and ctx.stopping.wait(wait):
                break
            if slip:  # the world slows: this frame and the ones after are due later
                slip_ns = round(slip * 1e9)
                t0 += slip_ns * 1e-9
                due += slip_ns * 1e-9
                if params.bus_clock:
                    frames.offset_ns += slip_ns
                ctx.count(SLIPS)
                ctx.count(SLIPPED_US, round(slip * 1e6))  # a slip is often under 1 ms
            late = time.monotonic() - due
            t_step = time.perf_counter()
            done = hil.step_part(n)
            frame_s += time.perf_counter() - t_step
            if not done:
                continue
            if late > period:
                ctx.count(LATE_FRAMES)
            t_pub = time.perf_counter()
            frames.publish()
            frame_s += time.perf_counter() - t_pub
            clock.frame()
            ctx.gauge("frame_ms", frame_s * 1e3)  # the frame's physics in parts, and its publishing
            ctx.gauge("late_ms", max(0.0, late) * 1e3)
            ctx.count("frames")
            frame_s = 0.0
    finally:
        clock.report()  # however it ends: the trial's end, a stop, a failure
    return 0


def frame_timing(due_s: float, now_s: float, max_lag_s: float) -> tuple[float, float]:
    """(how long to wait before the frame due at `due_s`, how far its schedule slips) at
    `now_s`: a frame more than `max_lag_s` late (when > 0) is moved on by the excess, so it
    is that late, no later (module docstring)."""
    late = now_s - due_s
    if late <= 0:
        return -late, 0.0
    return 0.0, (late - max_lag_s if 0 < max_lag_s < late else 0.0)
