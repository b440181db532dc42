"""Comparing what today's code produced with what a recording holds, message by message.

Matching: produced and recorded messages are paired by (header seq, occurrence), per
topic (the simulator's start-up handshake repeats frame 0, so a seq can occur twice).

Tolerances (`Tolerances`): by default none. The logic is deterministic (no wall clock, no
randomness: the controller's dt comes from stamps), so unchanged code on the same inputs
gives the same bytes, and any difference is a change of behaviour. Two exceptions:
- `perception.object.processing_ms` is the wall time the step took, a measurement, not a
  result: never compared; nor `control.command.state_seq`, the pairing's input (regress.py);
  a recorded message is compared as decoded by today's schema, so a field added since
  (with its default) is no difference;
- `atol` (default 0) admits float differences for a recording made on another machine,
  where OpenCV's SIMD paths may round the last bits differently. Use it knowingly.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

import msgspec

from beltgrip.lockstep import WATCHDOG_PHASE
from beltgrip.recording.reader import McapFile
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode, to_builtins
from beltgrip.schemas.messages import Header, Message

COMPARED = ("perception.object", "control.command", "control.state")
MAX_EXAMPLES = 5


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
