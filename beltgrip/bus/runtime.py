"""The node runtime: a Zenoh session, typed publishers and subscribers, one event loop.

Every node is a module `beltgrip.nodes.<type>` with a `Params` struct and a
`run(ctx, params) -> int` function written as a plain loop over typed events (as dora's
Python nodes are). The runtime gives it:

- a Zenoh session opened from the pipeline's bus section: explicit endpoints, multicast
  scouting off (containers, CI, a robot and a workstation on a routed network);
- typed publishers whose congestion control, priority and express flag come from the
  topic table (why each topic has its own: schemas/topics.py), never from the node;
- subscriptions whose samples are decoded and validated on Zenoh's thread: a bad sample is
  counted (`rejected:<topic>`), logged once per topic with what was wrong, and dropped, so
  a node never sees, or dies of, a bad message;
- a `NodeStatus` heartbeat with the node's counters;
- a clean stop on SIGINT/SIGTERM: `events()` ends, the node returns, the session closes.

Topics the table marks `keep="latest"` replace an unhandled older sample of the same
topic in the event queue (counted as `superseded:<topic>`); all others queue in order.
Nothing here blocks Zenoh's thread, so a slow node only grows its own queue.

Samples this node never received are counted where they were lost, by this node:
`lost:<topic>`, the seq gaps of a topic whose publisher numbers its own messages (the
accounting of beltgrip/recording/accounting.py, as the recorder's). Every loop topic is
DROP (schemas/topics.py), so a node that stalls (stopped, swapped out, on a slow link)
loses its own samples in the router rather than holding up the publisher; this counter is
where a user sees that it did. Topics that copy a frame's header are not counted: a gap
there is a frame the upstream node skipped, not a loss.

With `BELTGRIP_TRACE_DIR` set, every node writes `<dir>/<node>.trace.json` when it stops:
for each message it received or published, keyed by topic and header seq, the
CLOCK_REALTIME instants it arrived on Zenoh's thread, was decoded, was taken by the node's
loop, and began and finished being published. Messages derived from a frame copy its
header, so one seq follows one frame through every process on a host; `beltgrip bench`'s
stage breakdown (beltgrip/bench/stages.py) joins the files. Off, it costs one test per
message.
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import gc
import json
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from beltgrip.bus.priority import idle_priority
from beltgrip.hand import ConfigError, HandConfig
from beltgrip.recording.accounting import SeqCount
from beltgrip.schemas import topics
from beltgrip.schemas.codec import MessageError, decode, encode
from beltgrip.schemas.messages import Header, Message, NodeStatus
from beltgrip.signals import StopSignals

TRACE_ENV = "BELTGRIP_TRACE_DIR"
_ENV_REF = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


def expand_env(value: Any, where: str = "bus") -> Any:
    """`value` with every `${NAME}` in its strings replaced by the environment's NAME.

    Certificate and key paths come from the environment (BELTGRIP_CERT_DIR) rather than
    the pipeline file, so the repository holds no deployment's secrets or paths. An unset
    variable is a ConfigError naming it and the setting: a TLS link with an empty path
    would fail later with a far less clear message."""
    if isinstance(value, str):

        def sub(mt: re.Match[str]) -> str:
            name = mt.group(1)
            if name not in os.environ:
                raise ConfigError(f"{where}: environment variable {name} is not set")
            return os.environ[name]

        return _ENV_REF.sub(sub, value)
    if isinstance(value, list | tuple):
        return type(value)(expand_env(v, where) for v in value)
    if isinstance(value, dict):
        return {k: expand_env(v, f"{where}.{k}") for k, v in value.items()}
    return value


@dataclass(frozen=True)
class BusConfig:
    """How a node reaches the bus; see the pipeline file's `[bus]` table. `${NAME}` in
    endpoints and Zenoh settings is taken from the environment (expand_env)."""

    mode: str = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    zenoh_config: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "connect", expand_env(tuple(self.connect), "bus.connect"))
        object.__setattr__(self, "listen", expand_env(tuple(self.listen), "bus.listen"))
        object.__setattr__(self, "zenoh_config", expand_env(dict(self.zenoh_config), "bus.zenoh"))


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    """A Zenoh config with explicit endpoints and multicast scouting off."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(bus.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if bus.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
    if bus.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(bus.listen)))
    for path, value in bus.zenoh_config.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


@dataclass
class Event:
    """One input of a node: a decoded message of topic `topic` (a name from the table),
    or `topic == "tick"` and `msg is None` when `events()` timed out with nothing to do."""

    topic: str
    key: str
    msg: Message | None
    received_ns: int = 0  # decoded and queued (CLOCK_REALTIME)
    arrived_ns: int = 0  # on Zenoh's thread, before the payload was copied and decoded


def publisher_qos(t: topics.Topic, paced_by_consumers: bool = False) -> dict[str, Any]:
    """The `declare_publisher` keywords of topic `t`'s delivery policy (the table's).

    `paced_by_consumers`: a publisher whose pace its consumers set (the lock-step
    simulator waits for each frame's command; a replay as fast as possible or in lock-step
    goes as fast as the pipeline takes it) blocks whatever the table says. The table's DROP
    is for a source paced by the world (a camera, the motors, a real-time simulator), which
    must not wait for a stalled consumer; a source paced by its consumers must not lose a
    frame to a merely busy link, which under DROP it does (a fragmented frame not queued
    within 50 ms is dropped whole), and a lost frame breaks a lock-step run's determinism."""
    block = paced_by_consumers or t.congestion == "block"
    return {
        "congestion_control": (
            zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        ),
        "priority": getattr(zenoh.Priority, t.priority.upper()),
        "express": t.express,
        "reliability": zenoh.Reliability.RELIABLE,
    }


class Publisher:
    """A typed publisher for one topic; `put` encodes and sends."""

    def __init__(
        self,
        ctx: NodeContext,
        topic_name: str,
        node: str | None = None,
        paced_by_consumers: bool = False,
    ) -> None:
        self.topic = topics.topic(topic_name)
        self.key = topics.key(topic_name, ctx.namespace, node=node)
        self._ctx = ctx
        qos = publisher_qos(self.topic, paced_by_consumers)
        self._pub = ctx.session.declare_publisher(self.key, **qos)

    def put(self, msg: Message) -> None:
        if not isinstance(msg, self.topic.type):
            raise TypeError(
                f"{self.key} carries {self.topic.type.__name__}, not {type(msg).__name__}"
            )
        ctx = self._ctx
        t0 = time.time_ns() if ctx.tracing else 0
        self.put_bytes(encode(msg))
        if ctx.tracing:
            ctx.trace(self.topic.name, msg.header.seq, "put_start", t0)
            ctx.trace(self.topic.name, msg.header.seq, "put_end", time.time_ns())

    def put_bytes(self, data: bytes) -> None:
        """Publish already-encoded bytes (the replayer forwards recorded payloads as-is)."""
        self._pub.put(data)
        self._ctx.count(f"published:{self.topic.name}")

    def undeclare(self) -> None:
        self._pub.undeclare()


class Thinning:
    """At most one sample per `interval_ns` (monotonic clock: a wall-clock step must not
    silence a stream): the first to arrive once the interval since the last one taken is
    up is taken at once; one arriving sooner is held back, replacing any held before it
    (the replaced one is thinned away), and is taken when its interval is up if nothing
    newer came first (`due`, from the node's event loop). So a stream that stops still
    delivers its last value, and a stream at any rate yields at most one per interval.
    Zenoh's thread offers; the node's thread takes what is due: one lock."""

    def __init__(self, interval_ns: int) -> None:
        self.interval_ns = interval_ns
        self._last_taken = -(1 << 62)
        self._held: Any = None
        self._lock = threading.Lock()

    def offer(self, item: Any, now_ns: int) -> tuple[Any, bool]:
        """(the item to take now or None, whether a held item was replaced unseen)."""
        with self._lock:
            replaced = self._held is not None
            self._held = None
            if now_ns - self._last_taken >= self.interval_ns:
                self._last_taken = now_ns
                return item, replaced
            self._held = item
            return None, replaced

    def due(self, now_ns: int) -> Any:
        """The held item once its interval is up (it is then taken), else None."""
        with self._lock:
            if self._held is None or now_ns - self._last_taken < self.interval_ns:
                return None
            item, self._held = self._held, None
            self._last_taken = now_ns
            return item

    def left_s(self, now_ns: int) -> float | None:
        """Seconds until the held item is due; None when none is held."""
        with self._lock:
            if self._held is None:
                return None
            return max(0.0, (self._last_taken + self.interval_ns - now_ns) / 1e9)

    def drop_held(self) -> bool:
        """Forget the held item (an unsubscribe); whether there was one."""
        with self._lock:
            had, self._held = self._held is not None, None
            return had


class NodeContext:
    """What a running node gets from the runtime (see the module docstring)."""

    def __init__(
        self,
        name: str,
        session: zenoh.Session,
        namespace: str = topics.DEFAULT_NAMESPACE,
        hand: HandConfig | None = None,
        pipeline_dir: Path | None = None,
        heartbeat_s: float = 1.0,
        pipeline_path: Path | None = None,
        hand_path: Path | None = None,
        pipeline_nodes: Mapping[str, str] | None = None,
        calibration_path: Path | None = None,
        background: bool = False,
    ) -> None:
        self.name = name
        # a node off the control path (its module's BACKGROUND): idle class once ready()
        self.background = background
        self.session = session
        self.namespace = namespace
        self.hand = hand
        self.pipeline_dir = pipeline_dir or Path.cwd()
        # the files, for the recorder's provenance
        self.pipeline_path = pipeline_path
        self.hand_path = hand_path
        # the pipeline's calibration file (may not exist); nodes read it with
        # beltgrip.calibration.store.for_node and say what they found
        self.calibration_path = calibration_path
        # every node of the pipeline file as loaded at launch, name -> type (the lock-step
        # sim finds its recorders here, without reading the file again)
        self.pipeline_nodes: dict[str, str] = dict(pipeline_nodes or {})
        self.stopping = threading.Event()
        self.counters: collections.Counter[str] = collections.Counter()
        self.gauges: dict[str, float] = {}
        self.rates_hz: dict[str, float] = {}
        self.last_error = ""
        self._queue: collections.deque[Event] = collections.deque()
        self._cv = threading.Condition()
        self._subs: list[Any] = []
        self._subs_by_topic: dict[str, list[Any]] = {}  # subscribe()'s, for unsubscribe()
        # subscribe(min_interval_s=)'s: each thinning and how to deliver what it held back
        self._thinnings: dict[str, list[tuple[Thinning, Callable[[Any, int], None]]]] = {}
        self._warned: set[str] = set()
        self._lock = threading.Lock()
        self._status_seq = 0
        trace_dir = os.environ.get(TRACE_ENV, "")
        self._trace_dir = Path(trace_dir) if trace_dir else None
        self._trace: list[tuple[str, int, str, int]] = []
        self.tracing = self._trace_dir is not None
        self._status_pub = Publisher(self, "node.status", node=name)
        self._heartbeat_s = heartbeat_s
        self._hb_thread = threading.Thread(target=self._heartbeat, daemon=True)
        self._hb_thread.start()

    # -- bookkeeping -----------------------------------------------------------------------
    def count(self, counter: str, n: int = 1) -> None:
        with self._lock:
            self.counters[counter] += n

    def gauge(self, name: str, value: float) -> None:
        """A latest value for NodeStatus.gauges (a cycle time, a queue depth)."""
        with self._lock:
            self.gauges[name] = float(value)

    def rate(self, name: str, hz: float) -> None:
        """A rate for NodeStatus.rates_hz (a loop rate measured by the node)."""
        with self._lock:
            self.rates_hz[name] = float(hz)

    def trace(self, topic_name: str, seq: int, what: str, t_ns: int) -> None:
        """One instant of message (`topic_name`, `seq`) in the trace (see the module
        docstring); nothing when tracing is off."""
        if self.tracing and topic_name != "node.status":
            self._trace.append((topic_name, seq, what, t_ns))

    def _write_trace(self) -> None:
        if self._trace_dir is None:
            return
        try:
            self._trace_dir.mkdir(parents=True, exist_ok=True)
            path = self._trace_dir / f"{self.name}.trace.json"
            path.write_text(json.dumps({"node": self.name, "events": self._trace}))
        except OSError as exc:
            self.log(f"trace not written: {exc}")

    def log(self, text: str) -> None:
        print(f"[{self.name}] {text}", file=sys.stderr, flush=True)

    def error(self, text: str) -> None:
        self.last_error = text
        self.count("errors")
        self.log(f"error: {text}")

    def ready(self) -> None:
        """The node has made its subscriptions: a background node (the recorder, the live
        view) now moves to the idle scheduling class, every thread of it (bus/priority.py:
        its start ran in the normal class, so that a busy CPU could not hold it back
        until after the first frames). Nothing for any other node."""
        if self.background:
            for problem in idle_priority(os.getpid()):
                self.log(f"cpu priority not lowered: {problem}")

    def figures(self) -> tuple[dict[str, int], dict[str, float]]:
        """A consistent copy of the counters and gauges, as the next status carries them
        (Zenoh's threads count too, so not a bare read of the dicts)."""
        with self._lock:
            return dict(self.counters), dict(self.gauges)

    def status(self, state: str = "running") -> NodeStatus:
        with self._lock:
            counters = dict(self.counters)
            gauges = dict(self.gauges)
            rates = dict(self.rates_hz)
            # seq and stamp with the figures: the heartbeat's thread and the node's own last
            # status may build one at once, and their order must be their figures' (a reader
            # takes the newest: recording.tools._Worlds)
            self._status_seq += 1
            seq, stamp_ns = self._status_seq, time.time_ns()
        return NodeStatus(
            header=Header(seq=seq, stamp_ns=stamp_ns, frame_id=self.name),
            node=self.name,
            state=state,  # type: ignore[arg-type]
            counters=counters,
            rates_hz=rates,
            gauges=gauges,
            last_error=self.last_error,
        )

    def publish_status(self, state: str = "running") -> None:
        try:
            self._status_pub.put(self.status(state))
        except Exception as exc:  # a closing session must not kill the node
            self.log(f"status not published: {exc}")

    def _heartbeat(self) -> None:
        self.publish_status("starting")
        while not self.stopping.wait(self._heartbeat_s):
            self.publish_status("running")

    # -- publish / subscribe ---------------------------------------------------------------
    def publisher(self, topic_name: str, paced_by_consumers: bool = False) -> Publisher:
        """A publisher of `topic_name`; see publisher_qos for `paced_by_consumers`."""
        return Publisher(self, topic_name, paced_by_consumers=paced_by_consumers)

    def subscribe(
        self,
        topic_name: str,
        key_expr: str | None = None,
        keep: str | None = None,
        min_interval_s: float = 0.0,
    ) -> None:
        """Deliver decoded messages of `topic_name` through `events()`.

        `keep` overrides the topic table's policy for this consumer: "latest" for one that
        only wants the newest sample (what it skips is counted as `superseded:<topic>`).
        `min_interval_s` > 0: at most one sample per interval (`Thinning`): the first to
        arrive after it, or, when the stream pauses, the newest held back, delivered once
        its interval is up (so the last value of a stream that stops is not lost). The
        others are left on Zenoh's thread before their payload is copied or decoded,
        counted as `thinned:<topic>`, and their seqs are not counted as lost (for a viewer
        that shows a few camera frames a second, and must not spend a copy and a decode of
        1.2 MB on each of the others)."""
        t = topics.topic(topic_name)
        ke = key_expr or topics.wildcard(topic_name, self.namespace)
        latest = (keep or t.keep) == "latest"
        seqs: dict[str, SeqCount] = {}  # per concrete key: lost:<topic> from seq gaps
        thin_ns = int(min_interval_s * 1e9)
        thinning = Thinning(thin_ns) if thin_ns else None

        def on_sample(sample: zenoh.Sample) -> None:
            arrived = time.time_ns()
            if thinning is not None:
                taken, replaced = thinning.offer((sample, arrived), time.monotonic_ns())
                if replaced:
                    self.count(f"thinned:{t.name}")
                if taken is None:
                    return
                sample, arrived = taken
            take(sample, arrived)

        def take(sample: zenoh.Sample, arrived: int) -> None:
            key = str(sample.key_expr)
            try:
                msg = decode(t.type, sample.payload.to_bytes(), where=key)
            except MessageError as exc:
                self.count(f"rejected:{t.name}")
                if t.name not in self._warned:
                    self._warned.add(t.name)
                    self.error(f"rejected bad message: {exc} (further rejects only counted)")
                return
            self.count(f"received:{t.name}")
            if not t.copies_header and not thin_ns:
                sc = seqs.get(key)
                if sc is None:
                    sc = seqs[key] = SeqCount()
                before = sc.seq_gaps
                sc.count_seq(msg.header.seq, msg.header.stamp_ns)
                if sc.seq_gaps > before:
                    self.count(f"lost:{t.name}", sc.seq_gaps - before)
            decoded = time.time_ns()
            if self.tracing:
                self.trace(t.name, msg.header.seq, "arrived", arrived)
                self.trace(t.name, msg.header.seq, "decoded", decoded)
            self._push(Event(t.name, key, msg, decoded, arrived), latest)

        sub = self.session.declare_subscriber(ke, on_sample)
        self._subs.append(sub)
        self._subs_by_topic.setdefault(t.name, []).append(sub)
        if thinning is not None:
            self._thinnings.setdefault(t.name, []).append((thinning, take))

    def _release_held(self) -> float | None:
        """Deliver every held-back thinned sample whose interval is up; the seconds until
        the next one is due (None: none held)."""
        now = time.monotonic_ns()
        soonest: float | None = None
        for pairs in list(self._thinnings.values()):
            for thinning, take in pairs:
                held = thinning.due(now)
                if held is not None:
                    take(*held)
                left = thinning.left_s(now)
                if left is not None and (soonest is None or left < soonest):
                    soonest = left
        return soonest

    def unsubscribe(self, topic_name: str) -> None:
        """Stop delivering `topic_name` (every subscribe() of it) and drop its queued
        events: for a node that needed a topic only for a while (the lock-step sim waits
        on node.status for its recorders, then has no more use for the heartbeats)."""
        for sub in self._subs_by_topic.pop(topic_name, []):
            with contextlib.suppress(Exception):
                sub.undeclare()
            self._subs.remove(sub)
        for thinning, _ in self._thinnings.pop(topic_name, []):
            if thinning.drop_held():
                self.count(f"thinned:{topic_name}")
        with self._cv:
            self._queue = collections.deque(e for e in self._queue if e.topic != topic_name)

    def subscribe_raw(self, key_expr: str, callback: Callable[[str, bytes, int], None]) -> None:
        """Raw bytes of every sample on `key_expr`, on Zenoh's thread (for the recorder,
        which writes what it receives without decoding it)."""

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())

        self._subs.append(self.session.declare_subscriber(key_expr, on_sample))

    def _push(self, ev: Event, latest: bool) -> None:
        with self._cv:
            if latest:
                for i, old in enumerate(self._queue):
                    if old.topic == ev.topic:
                        del self._queue[i]
                        self.count(f"superseded:{ev.topic}")
                        break
            self._queue.append(ev)
            self._cv.notify()

    def events(self, timeout_s: float = 0.1) -> Iterator[Event]:
        """The node's inputs in arrival order, a `tick` after `timeout_s` of silence; ends
        when the node is asked to stop."""
        while not self.stopping.is_set():
            due_s = self._release_held() if self._thinnings else None
            with self._cv:
                if not self._queue:
                    self._cv.wait(timeout_s if due_s is None else min(timeout_s, due_s))
                ev = self._queue.popleft() if self._queue else None
            if self.stopping.is_set():
                return
            if ev is None:
                ev = Event("tick", "", None, time.time_ns())
            elif self.tracing and ev.msg is not None:
                self.trace(ev.topic, ev.msg.header.seq, "dequeued", time.time_ns())
            yield ev

    def wake(self) -> None:
        with self._cv:
            self._cv.notify_all()

    def close(self) -> None:
        self.stopping.set()
        self.wake()
        self.publish_status("stopping")
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        self._subs.clear()
        self._subs_by_topic.clear()
        self._thinnings.clear()
        self._write_trace()


def _stop_on_signal(ctx: NodeContext, signals: StopSignals, poll_s: float = 0.02) -> None:
    """Turn a caught stop signal into `ctx.stopping`, from this thread (beltgrip.signals:
    a handler must not set an Event itself)."""
    while not ctx.stopping.is_set():
        if signals.received:
            ctx.log(f"{signal.Signals(signals.received).name}: stopping")
            ctx.stopping.set()
            ctx.wake()
            return
        time.sleep(poll_s)


# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
KEEP_FREED_BYTES = 64 << 20


def keep_freed_memory() -> bool:
    """Have glibc keep freed frame-sized buffers for the next frame instead of handing
    them back to the kernel; False where the C library is not glibc (nothing changes).

    Every frame a node allocates megabytes and frees them again: the copy out of Zenoh
    (1.2 MB of colour, 0.8 MB of depth), the overlay and its encoding. By default glibc
    maps a large block on its own and unmaps it when freed, or trims the heap once more
    than twice the largest such block lies free at its top, and several buffers freed
    together pass that. Each next frame then faults every 4 KiB page in again, zeroed
    by the kernel: in the hardware-in-the-loop run perception took 23-27 thousand page
    faults a second and 9-10 % of a core in the kernel (docs/benchmarks.md). Serving
    blocks up to half KEEP_FREED_BYTES from the heap (glibc's most), and trimming it only
    beyond KEEP_FREED_BYTES free, costs a node at most that much resident memory kept
    for reuse."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(
        mallopt(_M_MMAP_THRESHOLD, KEEP_FREED_BYTES // 2)
        and mallopt(_M_TRIM_THRESHOLD, KEEP_FREED_BYTES)
    )


def freeze_startup_heap() -> int:
    """Leave what the process has made so far (the imported modules, the session, the
    node's context) out of every later garbage collection; the number of objects frozen.

    A full collection traverses every tracked object, and a node that has imported
    numpy, OpenCV, Zenoh and MuJoCo holds some hundred thousand: measured in the e2e
    bench, 30-48 ms for one full collection in the bench camera, during the run (the
    frames behind it went out together, and perception dropped one of them as
    superseded: the bench's one unanswered frame), and 15-27 ms in perception, the
    controller, the recorder and the router. On the robot such a pause is a late frame or
    a late command whenever it comes. After `gc.freeze()` a collection looks only at what
    the node made since; the objects frozen are never freed, which they would not be
    anyway (they live as long as the process)."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def run_node(
    name: str,
    node_type: str,
    run: Callable[[NodeContext, Any], int],
    params: Any,
    bus: BusConfig,
    namespace: str,
    hand: HandConfig | None,
    pipeline_dir: Path | None,
    pipeline_path: Path | None = None,
    hand_path: Path | None = None,
    pipeline_nodes: Mapping[str, str] | None = None,
    background: bool = False,
    calibration_path: Path | None = None,
) -> int:
    """Open the session, run the node until it returns or a signal stops it, close cleanly.

    `background`: the node runs at the lowest CPU priority once it calls `ctx.ready()`
    (every thread, Zenoh's too; bus/priority.py). For a node off the control path that
    must never take CPU time from it (the recorder, whose compression would otherwise
    take a core's time slices from perception on two cores): it still gets every cycle
    the loop leaves idle, and its queue absorbs the rest. Its start-up before ready() runs
    in the normal class, so that it is subscribed before the sources' first frames.

    A bus that cannot be opened (router unreachable, a TLS key file missing or refused)
    is reported in one line naming the node and exits 2, not with a traceback."""
    keep_freed_memory()
    try:
        session = zenoh.open(zenoh_config(bus))
    except Exception as exc:
        print(f"[{name}] error: cannot open the bus: {exc}", file=sys.stderr, flush=True)
        return 2
    ctx = NodeContext(
        name,
        session,
        namespace,
        hand,
        pipeline_dir,
        pipeline_path=pipeline_path,
        hand_path=hand_path,
        pipeline_nodes=pipeline_nodes,
        calibration_path=calibration_path,
        background=background,
    )

    signals = StopSignals().install()
    threading.Thread(target=_stop_on_signal, args=(ctx, signals), daemon=True).start()
    freeze_startup_heap()
    code = 1
    try:
        code = int(run(ctx, params) or 0)
    except Exception as exc:
        ctx.error(f"{node_type} node failed: {type(exc).__name__}: {exc}")
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        ctx.close()
        with contextlib.suppress(Exception):
            session.close()
    return code
