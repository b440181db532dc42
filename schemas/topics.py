"""The one table of topics: key expression, message type and delivery policy.

Nothing else in the project spells a topic string: code asks for `key("hand.state", ns)`.
Keys live under a namespace (default `hand0`), so two hands can share one bus.

Delivery policy, per topic:
- `congestion="block"`: the publisher waits rather than drop (Zenoh's default DROP can
  silently drop MB-sized camera frames even without real congestion). Every topic the
  recorder must keep is BLOCK.
- `keep="all"`: a consumer handles every sample in order. `keep="latest"`: a consumer that
  only wants the newest (a real-time controller facing a late frame) replaces an
  unhandled older sample; nothing is dropped on the wire, and the consumer counts what it
  skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from beltgrip.schemas import messages as m

DEFAULT_NAMESPACE = "hand0"


@dataclass(frozen=True)
class Topic:
    name: str
    key: str  # relative to the namespace; may hold one `*` (per-node topics)
    type: type[m.Message]
    congestion: Literal["block", "drop"]
    keep: Literal["all", "latest"]
    doc: str


TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (
        Topic("camera.color", "camera/color", m.Image, "block", "all", "colour frames (bgr8)"),
        Topic("camera.depth", "camera/depth", m.Image, "block", "all", "depth aligned to colour"),
        Topic("camera.info", "camera/info", m.CameraInfo, "block", "latest", "intrinsics"),
        Topic("hand.state", "hand/state", m.HandState, "block", "latest", "motor state"),
        Topic(
            "perception.object",
            "perception/object",
            m.ObjectObservation,
            "block",
            "all",
            "contour, hull, contacts, beta, theta",
        ),
        Topic(
            "perception.overlay",
            "perception/overlay",
            m.Image,
            "block",
            "all",
            "camera frame with the paper's Fig. 8 drawn on it",
        ),
        Topic("control.command", "control/command", m.HandCommand, "block", "all", "motor goals"),
        Topic(
            "control.state",
            "control/state",
            m.ControllerState,
            "block",
            "all",
            "eqs. (1)-(11) intermediates",
        ),
        Topic("control.goal", "control/goal", m.Goal, "block", "latest", "X, Y, theta goal"),
        Topic(
            "motors.request",
            "motors/request",
            m.MotorRequest,
            "block",
            "all",
            "an operator's reboot request to the motor bridge",
        ),
        Topic("sim.truth", "sim/truth", m.SimTruth, "block", "all", "simulator ground truth"),
        Topic("node.status", "nodes/*/status", m.NodeStatus, "block", "all", "heartbeats"),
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
