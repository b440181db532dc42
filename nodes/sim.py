"""The simulator as a node: publishes the camera, the hand state and the ground truth,
applies the controller's commands (beltgrip.sim.simulator does all the work).

Publishes `camera.info` (at start and every `info_every` frames), `hand.state`,
`camera.color`, `camera.depth` (if `sim.depth`), `sim.truth`; subscribes
`control.command`, and `node.status` only until its recorders have subscribed (below).

Clocks
- `lockstep` (deterministic): publish frame k (hand.state, camera.depth, then
  camera.color), wait for the command whose header.seq == k (or `command_timeout_s`,
  then the frame is answered by None: belts stop, fingers hold), step one control
  period. A dropped frame (image realism) publishes no image, so nothing will answer it:
  the last command applies, if its deadline allows. Frame 0 is republished every
  `handshake_s` until the pipeline answers it (at most `first_command_timeout_s`), so
  nodes that connect late miss nothing. Before frame 0 it waits (a separate wait of the
  same length) until every recorder of its pipeline file reports `subscribed` in its
  node.status: the handshake waits only for the controller, and a recorder that
  subscribed after the answer missed frame 0 of every topic, which no loss counter can
  see (seen on a loaded machine: a reference session began at seq 1 and `beltgrip
  regress` could not reproduce it).
- `realtime`: frame k is published at wall time start + k T; a command applies as on the
  motor bridge (beltgrip.validity, the one rule for both): the newest one *received*,
  for at most the hand file's motors.command_timeout_ms after it arrived and not past
  its deadline, and one stamped further ahead than that timeout is refused. The clock is
  the stamps' own, simulated time: a command arrives at the stamp of the frame shown
  then, and applies to the steps within the timeout of it (5 at 43.6 Hz and 100 ms).
  Not wall time: a simulator running late catches up by stepping back to back, so
  100 ms of wall time can span many more steps (seen with wall time: a one-off forged
  command opened the fingers for 8 steps, enough to drop the large square). Pipeline
  latency matters as on the robot. Not the highest header.seq, as before: one forged
  command with seq 2^62 outranked every later one and kept the fingers opening until the
  object fell (issue 18, 4a). Frames more than a period late are counted, the real-time
  factor is a gauge, and at the end the node logs whether its world kept real time
  (`WorldClock`, beltgrip.sim.realtime).

In both clocks a command is refused (counted `commands_rejected`, the first reason
logged) if beltgrip.validity refuses it; in lock-step, against the frame's stamp, so an
honest answer (stamped as its frame) is never refused and the run stays deterministic.

Exits 0 after publishing the final truth when the trial ends (if `exit_on_end`).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Literal

import msgspec

from beltgrip.bus.runtime import Event, NodeContext, Publisher
from beltgrip.schemas.messages import HandCommand, Header, Message, NodeStatus
from beltgrip.sim.realtime import LATE_FRAMES, REAL_TIME_FACTOR, WorldTiming, real_time_factor
from beltgrip.sim.simulator import SimParams, Simulator, simulator_for
from beltgrip.validity import CommandLatch


class SourceParams(msgspec.Struct, forbid_unknown_fields=True):
    """What the sim and hil_sim nodes share: the trial's object and seed, the simulator's
    parameters, and how the frames are published."""

    object: str = "square"  # a sample name (objects.md) or a name in `shapes_file`
    # "custom" for an object of `shapes_file` (used as drawn, no size), as the trial's
    # record and the eval tables name it; large/small are ignored with a shapes file
    size: Literal["large", "small", "custom"] = "large"
    shapes_file: str = ""  # custom objects (JSON), relative to the pipeline's folder
    seed: int = 0
    # camera.info with every frame by default (~300 bytes): a restarted perception node has
    # the intrinsics with its next frame, and the recorder's seq gaps stay real losses.
    info_every: int = 1  # republish camera.info every N frames (0: only at start)
    exit_on_end: bool = True
    sim: SimParams = msgspec.field(default_factory=SimParams)

    def __post_init__(self) -> None:
        # a custom size names no sample: without a shapes file the simulator would fail
        # deep inside find_object instead of here, where the pipeline file is named
        if self.size == "custom" and not self.shapes_file:
            raise ValueError('size "custom" needs a shapes_file (custom objects come from one)')
        if self.info_every < 0:
            raise ValueError(f"info_every must be >= 0, got {self.info_every}")


class Params(SourceParams, forbid_unknown_fields=True):
    clock: Literal["lockstep", "realtime"] = "lockstep"
    command_timeout_s: float = 1.0  # lockstep: wait this long for the answer to frame k
    first_command_timeout_s: float = 30.0  # lockstep: for frame 0 (pipeline start-up)
    handshake_s: float = 0.5  # lockstep: republish frame 0 this often until answered
    start_delay_s: float = 0.0  # realtime: wait before frame 0


def restamp(msg: Message, offset_ns: int) -> Message:
    """`msg` with its header's stamp moved by `offset_ns` (seq and frame_id kept).

    A hand state's command times (HandState.command_stamp_ns, command_applied_ns) are left
    as they are: they hold the stamps of the commands the simulator obeyed, on whatever
    clock those were stamped. Only hil_sim sets an offset, and it publishes no state (the
    motor bridge does, on the bus clock); a source that published one would first have to
    move its commands back onto the simulator's clock (Frames refuses it)."""
    if not offset_ns:
        return msg
    h = msg.header  # type: ignore[attr-defined]
    return msgspec.structs.replace(
        msg, header=Header(seq=h.seq, stamp_ns=h.stamp_ns + offset_ns, frame_id=h.frame_id)
    )


class Frames:
    """Publishes one frame's messages in the fixed order: camera info (the first frame and
    every `info_every`), the hand state (`with_state`: the hil_sim node leaves it to the
    motor bridge, which reads it from the motors), depth, colour, truth; every stamp moved
    by `offset_ns` (hil_sim's bus clock). The one frame protocol of both simulator nodes."""

    def __init__(
        self,
        ctx: NodeContext,
        sim: Simulator,
        info_every: int,
        paced_by_consumers: bool,
        with_state: bool = True,
    ) -> None:
        self.ctx, self.sim, self.info_every = ctx, sim, info_every
        self._offset_ns = 0

        def pub(name: str) -> Publisher:
            return ctx.publisher(name, paced_by_consumers=paced_by_consumers)

        self.info = pub("camera.info")
        self.state = pub("hand.state") if with_state else None
        self.color = pub("camera.color")
        self.depth = pub("camera.depth") if sim.params.depth else None
        self.truth = pub("sim.truth")

    @property
    def offset_ns(self) -> int:
        """How far the published stamps are ahead of the simulator's clock (hil_sim's bus
        clock; 0 for the sim node)."""
        return self._offset_ns

    @offset_ns.setter
    def offset_ns(self, ns: int) -> None:
        if ns and self.state is not None:
            raise ValueError(
                "a clock offset with the hand state published: its command times would be "
                "on another clock than its stamp (restamp)"
            )
        self._offset_ns = ns

    def publish(self) -> bool:
        """Publish the current frame; False when its image was dropped."""
        sim, n, off = self.sim, self.info_every, self.offset_ns
        if sim.seq == 0 or (n > 0 and sim.seq % n == 0):
            self.info.put(restamp(sim.camera_info(), off))
        if self.state is not None:
            self.state.put(restamp(sim.hand_state(), off))
        dropped = sim.frame_dropped()
        if dropped:
            self.ctx.count("frames_dropped")
        else:
            color, depth = sim.render()
            # depth first: perception uses a depth frame only if it has arrived by the time
            # the colour frame with its seq does (as the camera publishes)
            if self.depth is not None and depth is not None:
                self.depth.put(restamp(depth, off))
            self.color.put(restamp(color, off))
        self.truth.put(restamp(sim.truth(), off))
        return not dropped


class WorldClock:
    """A world on the wall clock (the sim node's "realtime", hil_sim): its real-time factor
    as a gauge after every frame, and at the end the one sentence saying whether it kept
    real time (beltgrip.sim.realtime), which `beltgrip info` repeats from the recording."""

    def __init__(self, ctx: NodeContext, sim: Simulator, t0: float) -> None:
        self.ctx, self.sim = ctx, sim
        self.t0 = t0  # monotonic: when frame 0 was due, the schedule's start

    def frame(self) -> None:
        """After each frame: simulated time over wall time since frame 0."""
        rtf = real_time_factor(self.sim.sim_time_s, time.monotonic() - self.t0)
        if rtf is not None:
            self.ctx.gauge(REAL_TIME_FACTOR, rtf)

    def report(self) -> None:
        """Log the sentence (at the end: what the last status carries too)."""
        timing = WorldTiming.of_status(*self.ctx.figures())
        self.ctx.log(timing.text() if timing else "ended at frame 0: no real-time figures")


def run(ctx: NodeContext, params: Params) -> int:
    if ctx.hand is None:
        ctx.error("the sim node needs the hand configuration")
        return 2
    sim = simulator_for(ctx.hand, params, ctx.pipeline_dir)
    obj = sim.obj
    ctx.subscribe("control.command")
    recorders = _recorders(ctx) if params.clock == "lockstep" else set()
    if recorders:
        ctx.subscribe("node.status")
    # lock-step: the pipeline sets the pace, so frames wait rather than drop
    # (runtime.publisher_qos); real time: the table's DROP, as a camera
    frames = Frames(ctx, sim, params.info_every, paced_by_consumers=params.clock == "lockstep")
    ctx.log(
        f"{obj.name}/{obj.size} seed {params.seed}, {params.clock} clock, "
        f"period {sim.params.control_period_s * 1000:.2f} ms"
    )
    if params.clock == "lockstep":
        return _lockstep(ctx, sim, frames, params, recorders)
    return _realtime(ctx, sim, frames, params)


def _recorders(ctx: NodeContext) -> set[str]:
    """Names of the recorder nodes in this node's pipeline file (none without one)."""
    return {name for name, typ in ctx.pipeline_nodes.items() if typ == "recorder"}


def _wait_for_recorders(
    ctx: NodeContext, events: Iterator[Event], names: set[str], limit_s: float
) -> None:
    """Block until each recorder in `names` has reported `subscribed` (at most limit_s;
    then an error names the ones missing), or until the node is asked to stop."""
    waiting = set(names)
    t0 = time.monotonic()
    for ev in events:
        if ev.topic == "node.status":
            st = ev.msg
            assert isinstance(st, NodeStatus)
            if st.counters.get("subscribed", 0) > 0:
                waiting.discard(st.node)
        if not waiting:
            return
        if time.monotonic() - t0 >= limit_s:
            ctx.error(f"recorder(s) {sorted(waiting)} not subscribed after {limit_s} s: "
                      "starting without them; they miss the first frames")  # fmt: skip
            return


def _latch(ctx: NodeContext) -> CommandLatch:
    """The bridge's rule, with the bridge's arrival timeout (the hand file's)."""
    assert ctx.hand is not None
    return CommandLatch(int(round(ctx.hand.motors.command_timeout_ms * 1e6)))


def _refused(ctx: NodeContext, problem: str) -> None:
    """Count a refused command; log the first reason only (a flood of forged commands
    must not flood the log, the counter says how many)."""
    if ctx.counters["commands_rejected"] == 0:
        ctx.log(f"command refused: {problem} (later ones only counted: commands_rejected)")
    ctx.count("commands_rejected")


def _ended(ctx: NodeContext, sim: Simulator, params: Params) -> bool:
    if sim.status != "running" and params.exit_on_end:
        tr = sim.truth()
        ctx.log(f"trial ended: {tr.status} at {tr.sim_time_s:.2f} s ({tr.detail})")
        return True
    return False


def _lockstep(
    ctx: NodeContext, sim: Simulator, frames: Frames, params: Params, recorders: set[str]
) -> int:
    events = ctx.events(timeout_s=0.005)
    if recorders:
        _wait_for_recorders(ctx, events, recorders, params.first_command_timeout_s)
        ctx.unsubscribe("node.status")
    latch = _latch(ctx)
    last: HandCommand | None = None
    while not ctx.stopping.is_set():
        shown = frames.publish()
        if _ended(ctx, sim, params):
            return 0
        k = sim.seq
        cmd: HandCommand | None = None
        if shown:
            first = k == 0
            limit = params.first_command_timeout_s if first else params.command_timeout_s
            t0 = time.monotonic()
            t_pub = t0
            for ev in events:
                now = time.monotonic()
                if ev.topic == "control.command":
                    msg = ev.msg
                    assert isinstance(msg, HandCommand)
                    if msg.header.seq != k:
                        ctx.count("commands_stale")
                    elif (problem := latch.submit(msg, sim.stamp_ns)) is not None:
                        _refused(ctx, problem)
                    else:
                        cmd = msg
                        break
                if now - t0 >= limit:
                    ctx.count("command_timeouts")
                    break
                if first and params.handshake_s > 0 and now - t_pub >= params.handshake_s:
                    frames.publish()
                    t_pub = now
            else:
                return 0  # stopping
        else:
            cmd = last
        if cmd is not None:
            last = cmd
        sim.step(cmd)
    return 0


def _realtime(ctx: NodeContext, sim: Simulator, frames: Frames, params: Params) -> int:
    if params.start_delay_s > 0:
        time.sleep(params.start_delay_s)
    period = sim.params.control_period_s
    events = ctx.events(timeout_s=0.001)
    latch = _latch(ctx)  # on simulated time (module doc), the clock the stamps are on
    clock = WorldClock(ctx, sim, time.monotonic())
    try:
        frames.publish()
        if _ended(ctx, sim, params):
            return 0
        for ev in events:
            if ev.topic == "control.command":
                problem = latch.submit(ev.msg, sim.stamp_ns)
                if problem is not None:
                    _refused(ctx, problem)
            due = clock.t0 + (sim.seq + 1) * period
            now = time.monotonic()
            if now < due:
                continue
            if now - due > period:
                ctx.count(LATE_FRAMES)
            sim.step(latch.in_force(sim.stamp_ns))  # None: belts stop, fingers hold
            frames.publish()
            clock.frame()
            if _ended(ctx, sim, params):
                return 0
        return 0
    finally:
        clock.report()  # however it ends: the trial's end, a stop, a failure
