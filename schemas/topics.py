"""The one table of topics: key expression, message type and delivery policy.

Nothing else in the project spells a topic string: code asks for `key("hand.state", ns)`.
Keys live under a namespace (default `hand0`), so two hands can share one bus.

Delivery policy, per topic (the only place it is set: nodes/runtime.py's publishers read
it), chosen so that a stalled consumer costs nothing but its own samples:

- `congestion`: what a publisher, *and every router on the way*, does when the queue
  towards one subscriber is full. A Zenoh router forwards a sample from the receive task
  of the link it came on; under BLOCK that task waits for the slowest face, so one stuck
  subscriber stops the router reading the publisher's link, and the publisher's `put`
  then blocks too, holding up every topic of its loop. Measured (beltgrip/bench/stall.py,
  1.22 MB frames at 44 Hz + a 100 Hz small topic from one loop, one subscriber
  SIGSTOPped for 2 s, rates in the stop window vs the window before it): all BLOCK, the
  publisher fell to 20/44 frames and 44/100 small, its loop stood still for 1.05 s, and
  the *healthy* subscriber got 15/44 frames; two routers (robot/workstation) the same
  (32/44, loop still for 0.55 s). Priorities and express do not help under BLOCK (frames
  BLOCK + small REAL_TIME express: still 24/44, 0.93 s). With DROP on both, publisher
  and healthy subscriber kept 44/44 and 100/100 (longest put gap 15 ms, 30 ms over two
  routers), and only the stopped subscriber lost samples (60 of 282 frames). Hence
  `drop` for every topic published from a loop (camera, hand state, perception,
  controller, simulator, heartbeats): a consumer that falls behind loses its own
  samples, counted where it sees them (the runtime's `lost:<topic>` from seq gaps, the
  recorder's `lost:<key>`). The cost of DROP under pressure: a frame that cannot be
  queued within `max_wait_before_drop_fragments` (Zenoh default 50 ms; a fragmented
  sample is dropped whole) is dropped, on a busy link as at a stuck face; for a 43.6 Hz
  loop such a frame is two periods stale anyway. Lowering that wait on the router to
  5 ms changed nothing measurable, so the routers keep Zenoh's defaults. BLOCK_FIRST
  also kept the loop going, but it has one slot per priority and link: with colour and
  depth published back to back, the healthy subscriber lost 2 of 282 depth frames that
  DROP delivered, so it is not used. A subscriber that is merely slow in its callback
  (60 ms a frame) cost nothing in any variant (Zenoh buffers on the receive side); the
  stopped process, whose socket fills, is the case that matters.
  `block` remains only for rare operator requests (a goal, a motor reboot) whose loss
  would be silent and whose publisher is not a loop: it can only hold up itself.
- `priority` and `express`: each priority has its own transmit queue on every link, and
  the higher one goes first, so the loop's small messages (hand state, commands,
  observations) are not queued behind the ~19 fragments of a camera frame on a shared
  link; express sends them at once instead of waiting to fill a batch. Frames go at the
  default DATA; what only a viewer needs (overlay) and heartbeats yield to them.
- `keep="all"`: a consumer handles every sample in order. `keep="latest"`: a consumer that
  only wants the newest (a real-time controller facing a late frame) replaces an
  unhandled older sample; the consumer counts what it skipped (`superseded:<topic>`).
- `copies_header`: the message carries the header of the camera frame it derives from
  (schemas/messages.py), so a gap in its seq is a frame its node skipped, not a loss
  (beltgrip/recording/accounting.py); other topics number their own messages.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from beltgrip.schemas import messages as m

DEFAULT_NAMESPACE = "hand0"


Priority = Literal[
    "real_time",
    "interactive_high",
    "interactive_low",
    "data_high",
    "data",
    "data_low",
    "background",
]


@dataclass(frozen=True)
class Topic:
    name: str
    key: str  # relative to the namespace; may hold one `*` (per-node topics)
    type: type[m.Message]
    congestion: Literal["block", "drop"]
    keep: Literal["all", "latest"]
    doc: str
    priority: Priority = "data"
    express: bool = False
    copies_header: bool = False  # seq is the frame's: gaps are skips, not losses


# the loop's small messages: ahead of frames on every link, sent at once
_LOOP: dict[str, Any] = {"priority": "real_time", "express": True}

TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (
        Topic("camera.color", "camera/color", m.Image, "drop", "all", "colour frames (bgr8)"),
        Topic("camera.depth", "camera/depth", m.Image, "drop", "all", "depth aligned to colour"),
        Topic("camera.info", "camera/info", m.CameraInfo, "drop", "latest", "intrinsics"),
        Topic("hand.state", "hand/state", m.HandState, "drop", "latest", "motor state", **_LOOP),
        Topic(
            "perception.object",
            "perception/object",
            m.ObjectObservation,
            "drop",
            "all",
            "contour, hull, contacts, beta, theta",
            priority="interactive_high",
            express=True,
            copies_header=True,
        ),
        Topic(
            "perception.overlay",
            "perception/overlay",
            m.Image,
            "drop",
            "all",
            "camera frame with the paper's Fig. 8 drawn on it",
            priority="data_low",  # a viewer's: yields to the camera on a shared link
            copies_header=True,
        ),
        Topic(
            "control.command",
            "control/command",
            m.HandCommand,
            "drop",
            "all",
            "motor goals",
            **_LOOP,
            copies_header=True,
        ),
        Topic(
            "control.state",
            "control/state",
            m.ControllerState,
            "drop",
            "all",
            "eqs. (1)-(11) intermediates",
            copies_header=True,
        ),
        Topic(
            "control.goal",
            "control/goal",
            m.Goal,
            "block",
            "latest",
            "X, Y, theta goal (an operator's)",
            priority="interactive_low",
            express=True,
        ),
        Topic(
            "motors.request",
            "motors/request",
            m.MotorRequest,
            "block",
            "all",
            "an operator's reboot request to the motor bridge",
            priority="interactive_low",
            express=True,
        ),
        Topic("sim.truth", "sim/truth", m.SimTruth, "drop", "all", "simulator ground truth"),
        Topic(
            "node.status",
            "nodes/*/status",
            m.NodeStatus,
            "drop",
            "all",
            "heartbeats",
            priority="data_low",
        ),
    )
}


def topic(name: str) -> Topic:
    try:
        return TOPICS[name]
    except KeyError:
        raise KeyError(f"unknown topic {name!r}; known: {', '.join(TOPICS)}") from None


def key(name: str, namespace: str = DEFAULT_NAMESPACE, node: str | None = None) -> str:
    """The full key expression of topic `name`; per-node topics need `node`."""
    rel = topic(name).key
    if "*" in rel:
        if node is None:
            raise ValueError(f"topic {name!r} is per node: pass node=")
        rel = rel.replace("*", node)
    return f"{namespace}/{rel}" if namespace else rel


def wildcard(name: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """A key expression that matches every instance of topic `name`."""
    rel = topic(name).key
    return f"{namespace}/{rel}" if namespace else rel


def namespace_wildcard(namespace: str = DEFAULT_NAMESPACE) -> str:
    return f"{namespace}/**" if namespace else "**"


def topic_of_key(full_key: str, namespace: str = DEFAULT_NAMESPACE) -> Topic | None:
    """The table entry a concrete key belongs to, or None for a key not in the table."""
    prefix = f"{namespace}/" if namespace else ""
    if not full_key.startswith(prefix):
        return None
    rel = full_key[len(prefix) :].split("/")
    for t in TOPICS.values():
        parts = t.key.split("/")
        if len(parts) == len(rel) and all(p in ("*", r) for p, r in zip(parts, rel, strict=True)):
            return t
    return None
