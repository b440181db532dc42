"""The replayer's logic, without Zenoh: which recorded messages go out, where, and when.

`schedule()` turns a recording into `ReplayItem`s (target key, bytes, due time relative
to the replay's start). `Player` walks a schedule against a clock: at the recorded pace
times `rate`, as fast as possible, or lock-step (after each *trigger* message, e.g. a
colour frame, it waits until the pipeline has answered that frame's seq on the *answer*
topic, e.g. `control.command`, before sending anything else). Pause, resume and single
step come through `PlayerControl`, which the node drives from the keyboard.

Pace is the recorded *receive* time (log time): it is when the pipeline saw each
message, so a replay at rate 1 reproduces the live interleaving of topics.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Literal

from beltgrip.recording.reader import McapFile, TopicFilter
from beltgrip.schemas import topics

Mode = Literal["pace", "fast", "lockstep"]


class ReplayError(ValueError):
    """Replay options that cannot work (the text names the option)."""


@dataclass(frozen=True)
class ReplayOptions:
    mode: Mode = "pace"
    rate: float = 1.0
    include: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ("node.status",)  # recorded heartbeats would confuse monitors
    start_offset_s: float = 0.0
    duration_s: float = 0.0  # 0: to the end
    loop: bool = False
    source_namespace: str = ""  # "" : each channel's recorded namespace
    target_namespace: str = ""  # "" : same as the source (no remap)
    trigger: str = "camera.color"
    answer: str = "control.command"
    answer_timeout_s: float = 2.0

    def __post_init__(self) -> None:
        if self.mode not in ("pace", "fast", "lockstep"):
            raise ReplayError(f"mode must be pace, fast or lockstep, got {self.mode!r}")
        if self.mode == "pace" and not self.rate > 0:
            raise ReplayError(f"rate must be > 0, got {self.rate}")
        if self.start_offset_s < 0 or self.duration_s < 0:
            raise ReplayError("start offset and duration must be >= 0")
        if self.mode == "lockstep":
            topics.topic(self.trigger)  # KeyError naming the known topics
            topics.topic(self.answer)


@dataclass(frozen=True)
class ReplayItem:
    key: str  # where to publish
    topic: str  # topic-table name ("" if the key is not in the table)
    data: bytes
    due_s: float  # seconds after the replay's start (already divided by the rate)
    sequence: int
    loop_index: int = 0


def remap_key(key: str, source_ns: str, target_ns: str) -> str:
    """`hand0/camera/color` -> `hand1/camera/color`; keys outside `source_ns` unchanged."""
    if not target_ns or target_ns == source_ns:
        return key
    prefix = f"{source_ns}/" if source_ns else ""
    if prefix and not key.startswith(prefix):
        return key
    rest = key[len(prefix) :]
    return f"{target_ns}/{rest}"


def schedule(f: McapFile, opts: ReplayOptions) -> Iterator[ReplayItem]:
    """The messages to publish, in recorded order, with their due times."""
    keep = TopicFilter(opts.include, opts.exclude)
    first: int | None = None
    span = 0.0
    loop = 0
    while True:
        n = 0
        t_lo = t_hi = None
        for m in f.messages():
            if first is None:  # offsets count from the recording's start, not the topic's
                first = m.log_time
            if not keep(m.channel):
                continue
            t = (m.log_time - first) / 1e9
            if t < opts.start_offset_s:
                continue
            if opts.duration_s and t >= opts.start_offset_s + opts.duration_s:
                break
            t_lo = t if t_lo is None else t_lo
            t_hi = t
            rel = t - opts.start_offset_s + loop * span
            src = opts.source_namespace or m.channel.namespace
            yield ReplayItem(
                key=remap_key(m.channel.topic, src, opts.target_namespace),
                topic=m.channel.topic_name,
                data=m.data,
                due_s=rel / opts.rate if opts.mode == "pace" else 0.0,
                sequence=m.sequence,
                loop_index=loop,
            )
            n += 1
        if not opts.loop or n == 0:
            return
        if loop == 0 and t_lo is not None and t_hi is not None:
            # the next pass starts one mean message interval after this one's last message
            span = (t_hi - t_lo) * n / (n - 1) if n > 1 else 1.0
        loop += 1


@dataclass
class PlayerControl:
    """Pause/resume/step/quit from another thread (the keyboard)."""

    paused: threading.Event = field(default_factory=threading.Event)
    quit: threading.Event = field(default_factory=threading.Event)
    _steps: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _wake: threading.Event = field(default_factory=threading.Event)

    def toggle(self) -> bool:
        if self.paused.is_set():
            self.paused.clear()
        else:
            self.paused.set()
        self._wake.set()
        return self.paused.is_set()

    def step(self) -> None:
        with self._lock:
            self._steps += 1
        self._wake.set()

    def stop(self) -> None:
        self.quit.set()
        self._wake.set()

    def take_step(self) -> bool:
        with self._lock:
            if self._steps:
                self._steps -= 1
                return True
        return False

    def wait(self, timeout_s: float) -> None:
        self._wake.wait(timeout_s)
        self._wake.clear()


@dataclass
class PlayStats:
    published: int = 0
    triggers: int = 0
    answered: int = 0
    answer_timeouts: int = 0
    late_s_max: float = 0.0


class Player:
    """Publishes a schedule through `publish(item)`.

    `wait_answer(seq, timeout_s) -> bool` is the lock-step hook: it returns once an
    answer for that seq has arrived (True) or the timeout passed (False, counted).
    """

    def __init__(
        self,
        items: Iterator[ReplayItem],
        opts: ReplayOptions,
        publish: Callable[[ReplayItem], None],
        wait_answer: Callable[[int, float], bool] | None = None,
        control: PlayerControl | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if opts.mode == "lockstep" and wait_answer is None:
            raise ReplayError("lock-step replay needs an answer hook")
        self.items = items
        self.opts = opts
        self.publish = publish
        self.wait_answer = wait_answer
        self.control = control or PlayerControl()
        self.clock = clock
        self.sleep = sleep
        self.stats = PlayStats()

    def run(self, stopping: threading.Event | None = None) -> PlayStats:
        stop = stopping or threading.Event()
        ctl = self.control
        t0 = self.clock()
        paused_total = 0.0
        for item in self.items:
            if stop.is_set() or ctl.quit.is_set():
                break
            if ctl.paused.is_set():
                p0 = self.clock()
                while ctl.paused.is_set() and not ctl.take_step():
                    if stop.is_set() or ctl.quit.is_set():
                        return self.stats
                    ctl.wait(0.1)
                if ctl.paused.is_set():  # a single step: it is due now, the pace restarts here
                    t0 = self.clock() - item.due_s
                    paused_total = 0.0
                else:
                    paused_total += self.clock() - p0
            if self.opts.mode == "pace":
                due = t0 + paused_total + item.due_s
                while (d := due - self.clock()) > 0:
                    if stop.is_set() or ctl.quit.is_set():
                        return self.stats
                    self.sleep(min(d, 0.05))
                self.stats.late_s_max = max(self.stats.late_s_max, self.clock() - due)
            self.publish(item)
            self.stats.published += 1
            if self.opts.mode == "lockstep" and item.topic == self.opts.trigger:
                self.stats.triggers += 1
                assert self.wait_answer is not None
                if self.wait_answer(item.sequence, self.opts.answer_timeout_s):
                    self.stats.answered += 1
                else:
                    self.stats.answer_timeouts += 1
        return self.stats
