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
published, so a trial never starts without the bridge. Frame k is then computed at wall
time t0 + k T and stepped with the goal registers as they are at that instant.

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

import msgspec

from beltgrip.bus.runtime import NodeContext
from beltgrip.dynamixel.hil import HilSim
from beltgrip.schemas.messages import Header, Message
from beltgrip.sim.simulator import SimParams, simulator_for

# A source (camera frames) and the motors at once: it stops after the motor bridge (rank
# 1), so the bridge's shutdown writes (belts stop, fingers hold) still reach the motors,
# and before the recorder (8), so every frame it published is recorded.
STOP_RANK = 2


class Params(msgspec.Struct, forbid_unknown_fields=True):
    object: str = "square"  # a sample name (objects.md) or a name in `shapes_file`
    size: str = "large"  # large | small
    shapes_file: str = ""  # custom objects (JSON), relative to the pipeline's folder
    seed: int = 0
    # Where the motor bridge finds the bus: a symlink to the pty, made at start and
    # removed at exit. Relative paths are relative to the pipeline's folder.
    port_link: str = "/tmp/beltgrip-hil-motors"
    bus_clock: bool = True  # stamps on CLOCK_REALTIME (see the module docstring)
    torque_timeout_s: float = 60.0  # the bridge must have torque on by then, else exit 2
    start_delay_s: float = 0.0  # after torque on, before frame 0
    # camera.info with every frame by default (~300 bytes): a restarted perception node has
    # the intrinsics with its next frame, and the recorder's seq gaps stay real losses.
    info_every: int = 1  # republish camera.info every N frames (0: only at start)
    exit_on_end: bool = True
    sim: SimParams = msgspec.field(default_factory=SimParams)

    def __post_init__(self) -> None:
        if self.size not in ("large", "small"):
            raise ValueError(f"size must be 'large' or 'small', got {self.size!r}")
        if not self.port_link:
            raise ValueError("port_link must name a path for the emulated bus")
        if self.torque_timeout_s <= 0 or self.start_delay_s < 0 or self.info_every < 0:
            raise ValueError("torque_timeout_s > 0, start_delay_s >= 0, info_every >= 0")


def restamp(msg: Message, offset_ns: int) -> Message:
    """`msg` with its header's stamp moved by `offset_ns` (seq and frame_id kept)."""
    h = msg.header  # type: ignore[attr-defined]
    return msgspec.structs.replace(
        msg, header=Header(seq=h.seq, stamp_ns=h.stamp_ns + offset_ns, frame_id=h.frame_id)
    )


class _Frames:
    """Publishes one frame: info (sometimes), depth, colour, truth; stamps moved."""

    def __init__(self, ctx: NodeContext, hil: HilSim, params: Params) -> None:
        self.ctx, self.sim, self.params = ctx, hil.sim, params
        self.info = ctx.publisher("camera.info")
        self.color = ctx.publisher("camera.color")
        self.depth = ctx.publisher("camera.depth") if hil.sim.params.depth else None
        self.truth = ctx.publisher("sim.truth")
        self.offset_ns = 0

    def publish(self) -> None:
        sim, n, off = self.sim, self.params.info_every, self.offset_ns
        if sim.seq == 0 or (n > 0 and sim.seq % n == 0):
            self.info.put(restamp(sim.camera_info(), off))
        if sim.frame_dropped():
            self.ctx.count("frames_dropped")
        else:
            color, depth = sim.render()
            if self.depth is not None and depth is not None:
                self.depth.put(restamp(depth, off))
            self.color.put(restamp(color, off))
        self.truth.put(restamp(sim.truth(), off))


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
    frames = _Frames(ctx, hil, params)
    period = sim.params.control_period_s
    t0 = time.monotonic()
    if params.bus_clock:
        frames.offset_ns = time.time_ns()  # frame 0's exposure is now
    frames.publish()
    while not ctx.stopping.is_set():
        if sim.status != "running" and params.exit_on_end:
            tr = sim.truth()
            ctx.log(f"trial ended: {tr.status} at {tr.sim_time_s:.2f} s ({tr.detail})")
            return 0
        due = t0 + (sim.seq + 1) * period
        wait = due - time.monotonic()
        if wait > 0 and ctx.stopping.wait(wait):
            break
        late = time.monotonic() - due
        if late > period:
            ctx.count("late_frames")
        t_step = time.perf_counter()
        hil.step()
        frames.publish()
        ctx.gauge("frame_ms", (time.perf_counter() - t_step) * 1e3)
        ctx.gauge("late_ms", max(0.0, late) * 1e3)
        ctx.count("frames")
    return 0
