"""Replay-based regression: does today's perception and controller reproduce a recording?

A recording holds the pipeline's inputs (camera.color, camera.depth, camera.info,
hand.state) and its outputs (perception.object, control.command, control.state), plus
the pipeline text it ran with (metadata record `beltgrip`). `regress_file` rebuilds the
perception and controller with *those* parameters (and the recorded hand file), feeds the
recorded inputs through them in lock-step, in the recorded order, and compares what they
produce with what was recorded, message by message.

Lock-step order: the frame, depth and hand-state pairing is beltgrip.lockstep's, the
one the nodes, `beltgrip eval` and this replay share (perception answers each colour
frame with the depth frame of its seq, if one came before it; the controller plans with
the newest hand state and takes eqs. (9)-(10)'s belts from the frame's own). What is the
replay's own is reading the recorded order back into what each node had received:
- camera info: the newest one stamped at or before the frame (`_Replay._info_for`);
- the controller's newest hand state: the recorder's receive order across topics is not
  causal (each publisher reaches it by its own link: observation 47 was seen logged after
  hand state 48, which the simulator only published after command 47), so the step is
  replayed at the recorded command's position (the controller's own publishing order)
  with the hand state the command names (`HandCommand.state_seq`), waiting for it if the
  recorder logged it later. A recording made before commands carried it (state_seq -1)
  gets the latest hand state logged before the earlier of the recorded observation and
  command, which reproduced those sessions, but not every session of peers that link
  directly (sim.toml's bus). A recording without commands has each step replayed right
  after perception;
- the controller node's watchdog (`no_observation` holds, wall-clock driven) is replayed
  where the recording has one, with the recorded header: a hold forgets the previous
  frame, so leaving it out would change the next frame's eq. (10) cancellation.

Matching: produced and recorded messages are paired by (header seq, occurrence), per
topic (the simulator's start-up handshake repeats frame 0, so a seq can occur twice).

Tolerances (`Tolerances`): by default none. The logic is deterministic (no wall clock, no
randomness: the controller's dt comes from stamps), so unchanged code on the same inputs
gives the same bytes, and any difference is a change of behaviour. Two exceptions:
- `perception.object.processing_ms` is the wall time the step took, a measurement, not a
  result: never compared; nor `control.command.state_seq`, the pairing's input (above);
  a recorded message is compared as decoded by today's schema, so a field added since
  (with its default) is no difference;
- `atol` (default 0) admits float differences for a recording made on another machine,
  where OpenCV's SIMD paths may round the last bits differently. Use it knowingly.

Damage: a file with unreadable parts is refused unless `allow_damaged`; then the
messages up to the first damage are compared and the rest is reported as not compared
(the controller's state cannot be rebuilt across lost frames).
"""

from __future__ import annotations

import json
import math
import tempfile
import tomllib
from collections import Counter, defaultdict, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from beltgrip.hand import ConfigError, HandConfig, load_hand
from beltgrip.lockstep import WATCHDOG_PHASE, Lockstep
from beltgrip.pipeline import Pipeline, load_pipeline, parse_pipeline
from beltgrip.recording.provenance import META_START
from beltgrip.recording.reader import McapFile, RecordedMessage, RecordingError, open_recording
from beltgrip.schemas import topics
from beltgrip.schemas.codec import MessageError, decode, encode, to_builtins
from beltgrip.schemas.messages import (
    CameraInfo,
    HandCommand,
    HandState,
    Header,
    Image,
    Message,
    ObjectObservation,
)

INPUTS = ("camera.color", "camera.depth", "camera.info", "hand.state")
COMPARED = ("perception.object", "control.command", "control.state")
MAX_EXAMPLES = 5


class RegressError(Exception):
    """A recording that cannot be regressed (unreadable, no pipeline, no inputs); the text
    names the file and what is missing."""


@dataclass(frozen=True)
class Tolerances:
    """What may differ between a recorded and a reproduced message (see module doc)."""

    atol: float = 0.0
    ignore: tuple[str, ...] = ("perception.object.processing_ms", "control.command.state_seq")

    def __post_init__(self) -> None:
        if not (self.atol >= 0 and math.isfinite(self.atol)):
            raise ValueError(f"atol must be a finite number >= 0, got {self.atol}")


@dataclass
class TopicDiff:
    """The comparison of one output topic."""

    topic: str
    recorded: int = 0
    produced: int = 0
    identical: int = 0  # same bytes (after the ignored fields)
    within_tol: int = 0  # different bytes, every float within atol
    differ: int = 0
    only_recorded: int = 0  # recorded, but the replay produced nothing with that seq
    only_produced: int = 0  # produced, but nothing recorded with that seq
    fields: Counter[str] = field(default_factory=Counter)  # field -> messages differing
    max_abs: dict[str, float] = field(default_factory=dict)
    examples: list[str] = field(default_factory=list)

    @property
    def compared(self) -> int:
        return self.identical + self.within_tol + self.differ

    @property
    def regressed(self) -> bool:
        # `only_produced` is no regression by itself: the last frames of a session are
        # often not answered before the pipeline stopped (the recording ends first).
        return bool(self.differ or self.only_recorded)

    def to_dict(self) -> dict[str, Any]:
        return {
            "topic": self.topic,
            "recorded": self.recorded,
            "produced": self.produced,
            "compared": self.compared,
            "identical": self.identical,
            "within_tolerance": self.within_tol,
            "differ": self.differ,
            "only_recorded": self.only_recorded,
            "only_produced": self.only_produced,
            "fields": dict(self.fields.most_common()),
            "max_abs": self.max_abs,
            "examples": self.examples,
        }


@dataclass
class RegressReport:
    file: str
    mode: str = "in-process"
    topics: dict[str, TopicDiff] = field(default_factory=dict)
    frames: int = 0  # colour frames replayed
    watchdog_holds: int = 0  # recorded no_observation holds replayed
    extra_holds: int = 0  # --bus: watchdog holds the replay produced (not compared)
    params_from: str = ""
    damage: list[str] = field(default_factory=list)
    stopped_at_damage: str = ""

    @property
    def regressed(self) -> bool:
        return any(t.regressed for t in self.topics.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "mode": self.mode,
            "regressed": self.regressed,
            "frames": self.frames,
            "watchdog_holds": self.watchdog_holds,
            "extra_holds": self.extra_holds,
            "params_from": self.params_from,
            "damage": self.damage,
            "stopped_at_damage": self.stopped_at_damage,
            "topics": {k: v.to_dict() for k, v in self.topics.items()},
        }

    def text(self) -> str:
        verdict = "REGRESSION" if self.regressed else "ok"
        out = [
            f"{self.file}: {verdict} ({self.mode}, {self.frames} frames, "
            f"params from {self.params_from})"
        ]
        if self.watchdog_holds:
            out.append(f"  {self.watchdog_holds} recorded watchdog holds replayed in place")
        if self.extra_holds:
            out.append(
                f"  {self.extra_holds} watchdog holds on the bus that the recording does not "
                "have (not compared; a stall > observation_timeout_s changes what follows)"
            )
        for d in self.damage:
            out.append(f"  note: {d}")
        if self.stopped_at_damage:
            out.append(f"  compared up to the damage only: {self.stopped_at_damage}")
        head = (
            f"  {'topic':<20} {'recorded':>8} {'produced':>8} {'same':>6} {'~tol':>5} "
            f"{'differ':>6} {'only rec':>8} {'only new':>8}"
        )
        out.append(head)
        for t in self.topics.values():
            out.append(
                f"  {t.topic:<20} {t.recorded:>8} {t.produced:>8} {t.identical:>6} "
                f"{t.within_tol:>5} {t.differ:>6} {t.only_recorded:>8} {t.only_produced:>8}"
            )
        for t in self.topics.values():
            if t.fields:
                fl = ", ".join(
                    f"{k} ({n}" + (f", max |d| {t.max_abs[k]:.3g})" if k in t.max_abs else ")")
                    for k, n in t.fields.most_common(8)
                )
                out.append(f"  {t.topic} fields that differ: {fl}")
            for ex in t.examples:
                out.append(f"    {ex}")
        return "\n".join(out)


# -- the session's configuration ---------------------------------------------------------------
@dataclass
class SessionConfig:
    perception: Any  # the perception node's Params (a PerceptionParams)
    controller: Any  # the controller node's Params (a ControllerParams)
    hand: HandConfig
    source: str  # where they came from, for the report
    namespace: str
    hand_text: str  # the hand file's text (--bus writes it for the nodes)


def _recorded_pipeline(f: McapFile) -> tuple[dict[str, Any], Path]:
    meta = f.meta(META_START) or {}
    text = meta.get("pipeline_toml", "")
    name = meta.get("pipeline_file", "")
    if not text or text.startswith("<unreadable"):
        raise RegressError(
            f"{f.path}: the recording holds no pipeline text (metadata `{META_START}`), so "
            "the parameters it ran with are unknown: pass --pipeline FILE"
        )
    try:
        raw = json.loads(text) if text.lstrip().startswith("{") else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise RegressError(f"{f.path}: the recorded pipeline text does not parse: {exc}") from None
    return raw, Path(name or f.path)


def _recorded_hand(f: McapFile) -> tuple[HandConfig, str] | None:
    """The hand the session ran with, from its recorded text (validated like a file)."""
    text = (f.meta(META_START) or {}).get("hand_toml", "")
    if not text or text.startswith("<unreadable"):
        return None
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as tmp:
        tmp.write(text)
    try:
        return load_hand(tmp.name), text
    except ConfigError as exc:
        raise RegressError(f"{f.path}: the recorded hand file is not valid now: {exc}") from None
    finally:
        Path(tmp.name).unlink(missing_ok=True)


def _merge(params: Any, changes: dict[str, Any], where: str) -> Any:
    """`params` (a msgspec Struct) with `changes` applied, validated like the file."""
    if not changes:
        return params
    raw = msgspec.to_builtins(params)
    raw.update(changes)
    try:
        return msgspec.convert(raw, type(params))
    except (msgspec.ValidationError, ValueError) as exc:
        raise RegressError(f"{where}: {exc}") from None


def session_config(
    f: McapFile,
    pipeline: str | Path | None = None,
    overrides: dict[str, dict[str, Any]] | None = None,
) -> SessionConfig:
    """The perception and controller parameters and the hand of the session in `f`: from
    the recorded pipeline text (or `pipeline`, a file, instead), with `overrides`
    ({"controller": {"K_theta": 0.4}}, by node type) applied on top."""
    from beltgrip.eval.trial import node_of_type

    try:
        if pipeline is not None:
            p: Pipeline = load_pipeline(pipeline)
            source, hand = str(p.path), (p.hand(), p.hand_path().read_text())
        else:
            raw, path = _recorded_pipeline(f)
            p = parse_pipeline(raw, path)
            source = f"the recording ({path.name})"
            hand = _recorded_hand(f) or (p.hand(), p.hand_path().read_text())
        names = {t: node_of_type(p, t) for t in ("perception", "controller")}
    except ConfigError as exc:
        raise RegressError(
            f"{f.path}: cannot rebuild the session's parameters: {exc}"
            + ("" if pipeline else " (the recorded pipeline no longer validates?)")
        ) from None
    ov = overrides or {}
    unknown = set(ov) - set(names)
    if unknown:
        raise RegressError(f"--set: only perception.* and controller.* fields, not {unknown}")
    if ov:
        source += " with " + ", ".join(
            f"{t}.{k}={v!r}" for t, d in ov.items() for k, v in d.items()
        )
    return SessionConfig(
        perception=_merge(p.params[names["perception"]], ov.get("perception", {}), "perception"),
        controller=_merge(p.params[names["controller"]], ov.get("controller", {}), "controller"),
        hand=hand[0],
        source=source,
        namespace=p.spec.namespace,
        hand_text=hand[1],
    )


# -- comparing ---------------------------------------------------------------------------------
def _diff(a: Any, b: Any, path: str, atol: float, out: dict[str, float | None]) -> None:
    """Walk two to_builtins() trees; out[field] = max |float diff| (None: not numeric)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in a.keys() | b.keys():
            _diff(a.get(k), b.get(k), f"{path}.{k}" if path else k, atol, out)
        return
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            out[f"{path} (length {len(a)} -> {len(b)})"] = None
            return
        for x, y in zip(a, b, strict=True):
            _diff(x, y, path, atol, out)
        return
    num = (int, float)
    if isinstance(a, num) and isinstance(b, num) and not isinstance(a, bool | str):
        fa, fb = float(a), float(b)
        if fa == fb or (math.isnan(fa) and math.isnan(fb)):
            return
        d = abs(fa - fb)
        if isinstance(a, int) and isinstance(b, int) or not d <= atol:
            prev = out.get(path, 0.0)
            out[path] = max(prev or 0.0, d) if math.isfinite(d) else math.inf
        return
    if a != b:
        out[path] = None


def _short(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


class Comparer:
    """Pairs produced and recorded messages of one topic by (seq, occurrence)."""

    def __init__(self, topic: str, tol: Tolerances) -> None:
        self.topic = topic
        self.type = topics.topic(topic).type
        self.tol = tol
        self.ignore = [i.split(".")[-1] for i in tol.ignore if i.rsplit(".", 1)[0] == topic]
        self.recorded: dict[tuple[Any, ...], list[bytes]] = defaultdict(list)
        self.produced: dict[tuple[Any, ...], list[Message]] = defaultdict(list)
        self.diff = TopicDiff(topic)

    @staticmethod
    def _key(msg: Message) -> tuple[Any, ...]:
        h: Header = msg.header  # type: ignore[attr-defined]
        watchdog = getattr(msg, "phase", "") == WATCHDOG_PHASE
        return (watchdog, h.seq)

    def add_recorded(self, data: bytes, where: str) -> None:
        msg = decode(self.type, data, where)
        self.recorded[self._key(msg)].append(data)
        self.diff.recorded += 1

    def add_produced(self, msg: Message) -> None:
        self.produced[self._key(msg)].append(msg)
        self.diff.produced += 1

    def finish(self, skip_watchdog: bool = False) -> TopicDiff:
        """Pair and compare. `skip_watchdog`: leave watchdog holds out on both sides (the
        bus replay cannot reproduce when the wall-clock watchdog fired)."""
        d = self.diff
        for key in sorted(self.recorded.keys() | self.produced.keys()):
            recs, prods = self.recorded.get(key, []), self.produced.get(key, [])
            if skip_watchdog and key[0]:
                d.produced -= len(prods)
                d.recorded -= len(recs)
                continue
            for i in range(max(len(recs), len(prods))):
                if i >= len(prods):
                    d.only_recorded += 1
                    if len(d.examples) < MAX_EXAMPLES:
                        d.examples.append(f"seq {key[1]}: recorded, not reproduced")
                    continue
                if i >= len(recs):
                    d.only_produced += 1
                    continue
                self._compare(key[1], recs[i], prods[i])
        return d

    def _compare(self, seq: int, rec_bytes: bytes, prod: Message) -> None:
        d = self.diff
        rec = decode(self.type, rec_bytes, f"recorded {self.topic}")
        if self.ignore:
            prod = msgspec.structs.replace(prod, **{k: getattr(rec, k) for k in self.ignore})
        if encode(prod) == encode(rec):
            d.identical += 1
            return
        found: dict[str, float | None] = {}
        _diff(to_builtins(rec), to_builtins(prod), "", self.tol.atol, found)
        if not found:
            d.within_tol += 1
            return
        d.differ += 1
        for k, v in found.items():
            d.fields[k] += 1
            if v is not None:
                d.max_abs[k] = max(d.max_abs.get(k, 0.0), v)
        if len(d.examples) < MAX_EXAMPLES:
            rb, pb = to_builtins(rec), to_builtins(prod)
            parts = []
            for k in list(found)[:3]:
                name = k.split(" ")[0]
                parts.append(f"{k}: {_short(_get(rb, name))} -> {_short(_get(pb, name))}")
            d.examples.append(f"seq {seq}: " + "; ".join(parts))


def _get(tree: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        tree = tree.get(part) if isinstance(tree, dict) else None
    return tree


# -- the in-process replay ---------------------------------------------------------------------
def _namespaced(f: McapFile, ns: str) -> Callable[[RecordedMessage], str]:
    """The topic-table name of a recorded message ("" for keys outside the table)."""

    def name(m: RecordedMessage) -> str:
        if m.channel.topic_name:
            return m.channel.topic_name
        t = topics.topic_of_key(m.channel.topic, m.channel.namespace or ns)
        return t.name if t else ""

    return name


def _messages_until_damage(f: McapFile, rep: RegressReport) -> Iterator[RecordedMessage]:
    """The file's messages; stops at the first damage (a problem the reader reports while
    reading), recording where, because frames after a gap cannot be reproduced."""
    for m in f.messages():
        if f.report.problems:
            rep.stopped_at_damage = f.report.problems[0]
            return
        yield m


class _Replay:
    """The recorded session's order around the shared lock-step loop (module docstring)."""

    def __init__(self, cfg: SessionConfig, infos: list[CameraInfo], by_command: bool) -> None:
        self.loop = Lockstep(cfg.perception, cfg.controller, cfg.hand, cfg.controller.state_history)
        self.infos = sorted(infos, key=lambda i: i.header.stamp_ns)
        self.by_command = by_command
        self.depth: Image | None = None
        self.observations: dict[int, list[ObjectObservation]] = defaultdict(list)
        # recorded controller outputs waiting for their input: (seq, hand state, header
        # of a watchdog hold or None), in the controller's own publishing order
        self.requests: deque[tuple[int, HandState | int | None, Header | None]] = deque()
        # the hand state as of each recorded observation, until its command comes
        self.state_at_obs: dict[int, deque[HandState | None]] = defaultdict(deque)
        # every hand state logged so far, by seq (a command names the one it used)
        self.states: dict[int, HandState] = {}
        self.obs_to_skip: Counter[int] = Counter()
        self.out: list[tuple[str, Message]] = []

    @property
    def state(self) -> HandState | None:
        """The latest hand state logged so far."""
        return self.loop.control.latest

    def add_state(self, state: HandState) -> None:
        self.loop.add_state(state)
        self.states[state.header.seq] = state
        self._drain()  # a step may have waited for this state

    def _info_for(self, img: Image) -> CameraInfo | None:
        """The newest camera info stamped at or before the frame. Not the file order: the
        recorder's receive order across topics is not causal (a 1 MB frame can arrive
        after the small messages published after it), and a source publishes the
        intrinsics before the frames they describe."""
        best = None
        for info in self.infos:
            if info.header.stamp_ns > img.header.stamp_ns:
                break
            best = info
        return best

    def color(self, img: Image) -> None:
        obs = self.loop.perceive(img, self._info_for(img), self.depth)
        self.out.append(("perception.object", obs))
        if self.by_command:
            self.observations[obs.header.seq].append(obs)
            self._drain()
        else:
            self._control(obs, self.state)

    def observation(self, seq: int) -> None:
        """A recorded observation: the controller node cannot have stepped it with a hand
        state the recorder got after both the observation and the command."""
        if self.obs_to_skip[seq]:
            self.obs_to_skip[seq] -= 1
        else:
            self.state_at_obs[seq].append(self.state)

    def command(self, cmd: HandCommand) -> bool:
        """A recorded command: the controller node stepped (or held) here, with the hand
        state it names (`state_seq`), or, in a recording from before commands named it,
        the latest one logged before the earlier of the recorded observation and the
        recorded command (both arrive at the recorder after the controller had them, by
        different links, so the earlier one bounds it better). True for a watchdog hold."""
        seq = cmd.header.seq
        if cmd.phase == WATCHDOG_PHASE:
            self.requests.append((seq, self.state, cmd.header))
        else:
            q = self.state_at_obs.get(seq)
            if q:
                state = q.popleft()
            else:
                state = self.state
                self.obs_to_skip[seq] += 1
            # where the command names its state, that one (an int: looked up when drained)
            self.requests.append((seq, cmd.state_seq if cmd.state_seq >= 0 else state, None))
        self._drain()
        return cmd.phase == WATCHDOG_PHASE

    def _drain(self) -> None:
        while self.requests:
            seq, state, hold = self.requests[0]
            if hold is not None:
                cmd, cs = self.loop.control.hold(hold, WATCHDOG_PHASE)
                self.out += [("control.command", cmd), ("control.state", cs)]
            else:
                q = self.observations.get(seq)
                if not q:
                    return  # its frame has not been replayed yet (or is not recorded)
                if isinstance(state, int):  # the seq the command names
                    if state not in self.states:
                        return  # the recorder logged that state after the command
                    state = self.states[state]
                self._control(q.pop(0), state)
            self.requests.popleft()

    def _control(self, obs: ObjectObservation, state: HandState | None) -> None:
        cmd, cs = self.loop.control.answer(obs, state)
        self.out += [("control.command", cmd), ("control.state", cs)]


def regress_file(
    path: str | Path,
    tol: Tolerances | None = None,
    pipeline: str | Path | None = None,
    overrides: dict[str, dict[str, Any]] | None = None,
    allow_damaged: bool = False,
) -> RegressReport:
    """Replay `path`'s inputs through perception and controller in-process and compare.

    Raises RegressError (or RecordingError) when the file cannot be regressed at all."""
    tol = tol or Tolerances()
    f = open_recording(path, allow_damaged=allow_damaged)
    try:
        return _regress_open(f, tol, pipeline, overrides)
    finally:
        f.close()


def _inventory(f: McapFile, cfg: SessionConfig) -> set[str]:
    name = _namespaced(f, cfg.namespace)
    have = set()
    for ch in f.channels.values():
        n = ch.topic_name or (name(RecordedMessage(ch, 0, 0, 0, b"")))
        have.add(n)
    if "camera.color" not in have:
        raise RegressError(f"{f.path}: no camera.color in the recording: nothing to replay")
    if not have & {"control.command", "perception.object"}:
        raise RegressError(
            f"{f.path}: neither perception.object nor control.command was recorded: nothing "
            "to compare with"
        )
    return have


def _regress_open(
    f: McapFile,
    tol: Tolerances,
    pipeline: str | Path | None,
    overrides: dict[str, dict[str, Any]] | None,
) -> RegressReport:
    cfg = session_config(f, pipeline, overrides)
    have = _inventory(f, cfg)
    rep = RegressReport(str(f.path), params_from=cfg.source, damage=list(f.report.problems))
    comp = {t: Comparer(t, tol) for t in COMPARED if t in have}
    name = _namespaced(f, cfg.namespace)
    infos = [
        decode(CameraInfo, m.data, f"{f.path}: camera info")
        for m in f.messages()
        if name(m) == "camera.info"
    ]
    run = _Replay(cfg, infos, by_command="control.command" in have)
    for m in _messages_until_damage(f, rep):
        t = name(m)
        where = f"{f.path}: {m.channel.topic} seq {m.sequence}"
        try:
            if t == "camera.color":
                run.color(decode(Image, m.data, where))
                rep.frames += 1
            elif t == "camera.depth":
                run.depth = decode(Image, m.data, where)
            elif t == "hand.state":
                run.add_state(decode(HandState, m.data, where))
            elif t in comp:
                comp[t].add_recorded(m.data, where)
                if t == "perception.object":
                    run.observation(m.sequence)
                elif t == "control.command" and run.command(decode(HandCommand, m.data, where)):
                    rep.watchdog_holds += 1
        except MessageError as exc:
            # the live node never saw an undecodable message (the runtime drops it): so
            # neither does the replay; the recorded outputs are simply not compared
            rep.damage.append(f"undecodable message skipped: {exc}")
        for topic, msg in run.out:
            if topic in comp:
                comp[topic].add_produced(msg)
        run.out.clear()
    # the observations the recording's controller never got are not stepped: the live
    # controller did not answer them either (the pipeline stopped first)
    rep.topics = {t: c.finish() for t, c in comp.items()}
    return rep


def compare_outputs(
    recorded: McapFile, produced: list[tuple[str, bytes]], tol: Tolerances
) -> dict[str, TopicDiff]:
    """Compare a recording's outputs with messages from elsewhere (the --bus replay);
    watchdog holds are left out on both sides."""
    comp = {t: Comparer(t, tol) for t in COMPARED}
    for m in recorded.messages():
        t = m.channel.topic_name
        if t in comp:
            comp[t].add_recorded(m.data, f"{recorded.path}: {t} seq {m.sequence}")
    for t, data in produced:
        comp[t].add_produced(decode(comp[t].type, data, f"bus {t}"))
    return {t: c.finish(skip_watchdog=True) for t, c in comp.items() if c.diff.recorded}


def _bus_pipeline(cfg: SessionConfig, hand_file: Path, port: int) -> dict[str, Any]:
    ep = f"tcp/127.0.0.1:{port}"
    return {
        "namespace": cfg.namespace,
        "hand": str(hand_file),
        "bus": {"connect": [ep]},
        "nodes": {
            "router": {"type": "router", "params": {"listen": [ep]}},
            "perception": {
                "type": "perception",
                "params": {**msgspec.to_builtins(cfg.perception), "overlay_every": 0},
            },
            "controller": {"type": "controller", "params": msgspec.to_builtins(cfg.controller)},
        },
    }


def regress_over_bus(
    path: str | Path,
    tol: Tolerances | None = None,
    pipeline: str | Path | None = None,
    overrides: dict[str, dict[str, Any]] | None = None,
    allow_damaged: bool = False,
    timeout_s: float = 120.0,
) -> RegressReport:
    """The same comparison through processes: `beltgrip launch` of router, perception and
    controller (the session's parameters), then `beltgrip replay --lockstep` of the
    recorded inputs; the outputs are collected from the bus by a client session.

    Lock-step answer: control.command, so the replayer sends frame k+1's hand state only
    after the controller has answered frame k: the order is causal, as with the simulator
    (waiting for perception's answer instead let the next hand state race the observation
    to the controller by another route, and a frame was paired with the next state now
    and then). The controller's watchdog holds carry the last answered seq, so none can be
    taken for an answer. The last answers are awaited here, on the
    collected commands, not by the replayer. Overlays are switched off (not compared).
    """
    import signal
    import socket
    import subprocess
    import sys
    import threading
    import time

    import zenoh

    from beltgrip.bus.runtime import BusConfig, zenoh_config
    from beltgrip.launch import wait_for_endpoint
    from beltgrip.schemas.messages import NodeStatus

    tol = tol or Tolerances()
    f = open_recording(path, allow_damaged=allow_damaged)
    try:
        cfg = session_config(f, pipeline, overrides)
        have = _inventory(f, cfg)
        expected = sum(
            1
            for m in f.messages()
            if m.channel.topic_name == "control.command"
            and decode(HandCommand, m.data).phase != WATCHDOG_PHASE
        )
        rep = RegressReport(str(f.path), "bus", params_from=cfg.source)
        rep.damage = list(f.report.problems)
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        got: list[tuple[str, bytes]] = []
        running: set[str] = set()
        lock = threading.Lock()
        with tempfile.TemporaryDirectory(prefix="beltgrip-regress-") as tmp:
            hand_file = Path(tmp) / "hand.toml"
            hand_file.write_text(cfg.hand_text)
            pipe = Path(tmp) / "regress.json"
            pipe.write_text(json.dumps(_bus_pipeline(cfg, hand_file, port), indent=2))
            cmd = [sys.executable, "-m", "beltgrip.cli"]
            launcher = subprocess.Popen(
                [*cmd, "launch", str(pipe)],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            session = None
            try:
                ep = f"tcp/127.0.0.1:{port}"
                if not wait_for_endpoint(ep, 30.0):
                    raise RegressError(f"{path}: --bus: the router did not come up on {ep}")
                bus = BusConfig("client", (ep,), zenoh_config={"connect/timeout_ms": 30000})
                session = zenoh.open(zenoh_config(bus))
                subs = []
                for t in COMPARED:

                    def keep(sample: zenoh.Sample, t: str = t) -> None:
                        with lock:
                            got.append((t, bytes(sample.payload.to_bytes())))

                    subs.append(session.declare_subscriber(topics.wildcard(t, cfg.namespace), keep))

                def status(sample: zenoh.Sample) -> None:
                    try:
                        st = decode(NodeStatus, sample.payload.to_bytes())
                    except MessageError:
                        return
                    if st.state == "running":
                        with lock:
                            running.add(st.node)

                subs.append(
                    session.declare_subscriber(
                        topics.wildcard("node.status", cfg.namespace), status
                    )
                )
                deadline = time.monotonic() + timeout_s
                while not {"perception", "controller"} <= running:
                    if time.monotonic() > deadline or launcher.poll() is not None:
                        raise RegressError(
                            f"{path}: --bus: the perception and controller nodes did not come "
                            f"up (running: {sorted(running)})"
                        )
                    time.sleep(0.05)
                replay = subprocess.run(
                    [
                        *cmd,
                        "replay",
                        str(Path(path).absolute()),
                        "--lockstep",
                        "--connect",
                        ep,
                        "--namespace",
                        cfg.namespace,
                        "--answer",
                        "control.command",
                        "--answer-timeout",
                        "10",
                        *[a for t in INPUTS if t in have for a in ("--topic", t)],
                        *(["--allow-damaged"] if allow_damaged else []),
                    ],  # fmt: skip
                    capture_output=True,
                    text=True,
                    timeout=timeout_s * 10,
                    stdin=subprocess.DEVNULL,
                )
                if replay.returncode != 0:
                    raise RegressError(f"{path}: --bus: replay failed: {replay.stderr[-2000:]}")

                def answers() -> int:
                    with lock:
                        return sum(
                            1
                            for t, d in got
                            if t == "control.command"
                            and decode(HandCommand, d).phase != WATCHDOG_PHASE
                        )

                last, t_last = answers(), time.monotonic()
                while last < expected and time.monotonic() - t_last < min(timeout_s, 10.0):
                    time.sleep(0.1)
                    n = answers()
                    if n != last:
                        last, t_last = n, time.monotonic()
            finally:
                if session is not None:
                    session.close()
                launcher.send_signal(signal.SIGINT)
                try:
                    launcher.communicate(timeout=30)
                except subprocess.TimeoutExpired:
                    launcher.kill()
                    launcher.communicate()
        rep.topics = compare_outputs(f, got, tol)
        rep.frames = sum(1 for m in f.messages() if m.channel.topic_name == "camera.color")
        rep.watchdog_holds = sum(
            1
            for m in f.messages()
            if m.channel.topic_name == "control.command"
            and decode(HandCommand, m.data).phase == WATCHDOG_PHASE
        )
        holds = [
            decode(HandCommand, d).header.seq
            for t, d in got
            if t == "control.command" and decode(HandCommand, d).phase == WATCHDOG_PHASE
        ]
        rep.extra_holds = len(holds)
        if holds:
            rep.damage.append(f"bus watchdog holds at hand-state seqs {sorted(set(holds))}")
        return rep
    finally:
        f.close()


def recording_files(paths: list[str]) -> list[Path]:
    """FILES as given: each a .mcap file or a folder (its *.mcap, sorted)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise RegressError(f"{p}: no .mcap files in this folder")
            out += found
        else:
            out.append(p)
    return out


__all__ = [
    "COMPARED",
    "INPUTS",
    "RecordingError",
    "RegressError",
    "RegressReport",
    "SessionConfig",
    "Tolerances",
    "TopicDiff",
    "compare_outputs",
    "recording_files",
    "regress_file",
    "regress_over_bus",
    "session_config",
]
