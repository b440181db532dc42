"""The replayer node: recorded messages back onto the bus.

Thin shell around `beltgrip.recording.replay`: opens the file (a damaged one is refused
unless `allow_damaged`, with the reason and the `recover` hint), publishes each scheduled
item's bytes unchanged on its (possibly remapped) key with the topic's delivery policy
(blocking when the pipeline sets the pace: as fast as possible or lock-step),
and in lock-step mode waits for the pipeline's answer (header seq of the `answer` topic)
to each trigger message. Topics not selected keep coming from the live pipeline. When
attached to a terminal: space pauses/resumes, `s` sends one message while paused, `q`
quits.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from pathlib import Path
from typing import Literal

import msgspec
import zenoh

from beltgrip.bus.runtime import NodeContext, publisher_qos
from beltgrip.recording.reader import McapFile, RecordingError, TopicFilter, open_recording
from beltgrip.recording.recorder import read_header
from beltgrip.recording.replay import (
    Player,
    PlayerControl,
    ReplayError,
    ReplayItem,
    ReplayOptions,
    schedule,
)
from beltgrip.schemas import topics

STOP_RANK = 0  # a source: stops first


class Params(msgspec.Struct, forbid_unknown_fields=True):
    file: str = ""  # relative to the pipeline file's folder
    mode: Literal["pace", "fast", "lockstep"] = "pace"
    rate: float = 1.0
    include: list[str] = []
    exclude: list[str] = msgspec.field(default_factory=lambda: ["node.status"])
    start_offset_s: float = 0.0
    duration_s: float = 0.0
    loop: bool = False
    remap: str = ""  # target namespace; "" : the node's namespace
    trigger: str = "camera.color"
    answer: str = "control.command"
    answer_timeout_s: float = 2.0
    start_delay_s: float = 0.5  # let subscribers' declarations propagate first
    keyboard: bool = True
    allow_damaged: bool = False
    exit_when_done: bool = True


def recorded_topics(f: McapFile) -> list[str]:
    """The topic names (the key where the topic table has none) of a scanned file."""
    return sorted({ch.topic_name or ch.topic for ch in f.channels.values()})


def select(f: McapFile, include: list[str], exclude: list[str]) -> list[str]:
    """The topics of `f` a replay with these filters publishes (the schedule's filter, on
    key and topic name), so that what goes onto the bus can be said before it does."""
    keep = TopicFilter(include, exclude)
    return sorted({ch.topic_name or ch.topic for ch in f.channels.values() if keep(ch)})


def keyboard(ctl: PlayerControl, log) -> None:  # type: ignore[no-untyped-def]
    """Space: pause/resume; s: one step while paused; q: quit (a terminal only)."""
    import termios
    import tty

    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while not ctl.quit.is_set():
            ch = sys.stdin.read(1)
            if ch == " ":
                log("paused (space: resume, s: step)" if ctl.toggle() else "resumed")
            elif ch in ("s", "."):
                ctl.step()
            elif ch in ("q", ""):
                ctl.stop()
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def run(ctx: NodeContext, params: Params) -> int:
    if not params.file:
        ctx.error("no file to replay (params.file)")
        return 2
    path = Path(params.file)
    path = path if path.is_absolute() else ctx.pipeline_dir / path
    try:
        f = open_recording(path, allow_damaged=params.allow_damaged)
        opts = ReplayOptions(
            mode=params.mode,
            rate=params.rate,
            include=tuple(params.include),
            exclude=tuple(params.exclude),
            start_offset_s=params.start_offset_s,
            duration_s=params.duration_s,
            loop=params.loop,
            target_namespace=params.remap or ctx.namespace,
            trigger=params.trigger,
            answer=params.answer,
            answer_timeout_s=params.answer_timeout_s,
        )
    except (RecordingError, ReplayError, KeyError) as exc:
        ctx.error(str(exc).strip('"'))
        return 2
    if f.report.damaged:
        ctx.log(f"replaying the readable part of a damaged file: {f.report.problems[:3]}")
    recorded = recorded_topics(f)
    published = select(f, params.include, params.exclude)
    left = [t for t in recorded if t not in published]
    ctx.log(
        f"publishing {', '.join(published) or 'nothing'} from {path}"
        + (f"; not published: {', '.join(left)}" if left else "")
    )
    pubs: dict[str, zenoh.Publisher] = {}

    def publish(item: ReplayItem) -> None:
        pub = pubs.get(item.key)
        if pub is None:
            t = topics.TOPICS.get(item.topic)
            # at the recorded pace the replay stands in for the sources (the table's QoS);
            # as fast as possible or lock-step the pipeline sets its pace: it waits
            paced = params.mode != "pace"
            qos = (
                publisher_qos(t, paced_by_consumers=paced)
                if t is not None
                else {
                    "congestion_control": zenoh.CongestionControl.BLOCK,
                    "reliability": zenoh.Reliability.RELIABLE,
                }
            )
            pub = pubs[item.key] = ctx.session.declare_publisher(item.key, **qos)
        pub.put(item.data)
        ctx.count(f"replayed:{item.topic or item.key}")

    answered = threading.Condition()
    last_answer: list[int] = []

    def on_answer(_key: str, data: bytes, _t: int) -> None:
        try:
            seq = read_header(data).seq & 0xFFFFFFFF
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError):
            return
        with answered:
            last_answer.append(seq)
            answered.notify_all()

    def wait_answer(seq: int, timeout_s: float) -> bool:
        with answered:
            ok = answered.wait_for(
                lambda: seq in last_answer or ctx.stopping.is_set(), timeout=timeout_s
            )
            last_answer.clear()
            return bool(ok) and not ctx.stopping.is_set()

    if params.mode == "lockstep":
        target = params.remap or ctx.namespace
        ctx.subscribe_raw(topics.wildcard(params.answer, target), on_answer)
    ctl = PlayerControl()
    if params.keyboard and sys.stdin is not None and sys.stdin.isatty():
        threading.Thread(target=keyboard, args=(ctl, ctx.log), daemon=True).start()
        ctx.log("keys: space pause/resume, s step, q quit")
    ctx.stopping.wait(params.start_delay_s)
    player = Player(schedule(f, opts), opts, publish, wait_answer, ctl)
    try:
        stats = player.run(ctx.stopping)
    finally:
        f.close()
    ctx.log(
        f"replayed {stats.published} messages"
        + (
            f", {stats.answered}/{stats.triggers} answered, {stats.answer_timeouts} timeouts"
            if params.mode == "lockstep"
            else ""
        )
    )
    if not params.exit_when_done:
        ctx.stopping.wait()
    for p in pubs.values():
        with contextlib.suppress(Exception):
            p.undeclare()
    return 0
