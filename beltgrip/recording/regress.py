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

The comparison (pairing, tolerances, the report): beltgrip/recording/regress_compare.py;
the same replay through processes: beltgrip/recording/regress_bus.py.

Damage: a file with unreadable parts is refused unless `allow_damaged`; then the
messages up to the first damage are compared and the rest is reported as not compared
(the controller's state cannot be rebuilt across lost frames).
"""

from __future__ import annotations

import json
import tempfile
import tomllib
from collections import Counter, defaultdict, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from beltgrip.hand import ConfigError, HandConfig, load_hand
from beltgrip.lockstep import WATCHDOG_PHASE, Lockstep
from beltgrip.pipeline import Pipeline, load_pipeline, parse_pipeline
from beltgrip.recording.provenance import META_START
from beltgrip.recording.reader import McapFile, RecordedMessage, open_recording
from beltgrip.recording.regress_compare import COMPARED, Comparer, RegressReport, Tolerances
from beltgrip.schemas import topics
from beltgrip.schemas.codec import MessageError, decode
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


class RegressError(Exception):
    """A recording that cannot be regressed (unreadable, no pipeline, no inputs); the text
    names the file and what is missing."""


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


def inventory(f: McapFile, cfg: SessionConfig) -> set[str]:
    """The topics (names, not keys) of the session's namespace that the file holds."""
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
    have = inventory(f, cfg)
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
