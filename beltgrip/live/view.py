"""The live view's channels, and the conversion of a stream of bus messages into them.

`LiveView` is the one conversion the live node (nodes/foxglove.py) and the export
(`beltgrip export --format foxglove`) share: bus messages in, in arrival order; view
messages out, each a (channel, stamp, JSON payload). It keeps what a view message needs
from other topics: the newest camera info (its projection puts the controller's
prediction on the image), controller state (the prediction), hand state and observation
(the scene), and the start orientations of the turned angles. Pure: no bus, no socket,
no clock. What the node adds is when to send (rates, the newest frame, the image its
annotations belong to: `Pairing`).

Channel topics are the namespace's (`hand0/...`): the image is the camera's own key
(schemas/topics.py), as the export has always named it, the rest are under `view/`.
"""

from __future__ import annotations

import collections
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import msgspec

from beltgrip.hand import HandConfig
from beltgrip.live import foxglove_schemas as fs
from beltgrip.live import signals as sg
from beltgrip.live.annotations import overlay_annotations
from beltgrip.live.image import compressed_image
from beltgrip.live.scene import hand_entity, object_entity, scene_update
from beltgrip.perception.overlay import Fig8
from beltgrip.perception.projection import Projection, ProjectionError, projection_from_info
from beltgrip.schemas import topics
from beltgrip.schemas.messages import (
    CameraInfo,
    ControllerState,
    HandCommand,
    HandState,
    Image,
    Message,
    ObjectObservation,
    SimTruth,
)


@dataclass(frozen=True)
class ViewChannel:
    name: str
    path: str  # below the namespace; "" for the image, whose topic is camera.color's key
    schema: dict[str, Any]
    doc: str

    def topic(self, namespace: str = topics.DEFAULT_NAMESPACE) -> str:
        if not self.path:
            return topics.key("camera.color", namespace)
        return f"{namespace}/{self.path}" if namespace else self.path

    @property
    def schema_name(self) -> str:
        return str(self.schema["title"])


CHANNELS: dict[str, ViewChannel] = {
    c.name: c
    for c in (
        ViewChannel("image", "", fs.COMPRESSED_IMAGE, "the colour camera, JPEG"),
        ViewChannel("overlay", "view/overlay", fs.IMAGE_ANNOTATIONS, "Fig. 8 on the image"),
        ViewChannel(
            "perception",
            "view/perception",
            fs.struct_schema(sg.PerceptionSignal, "beltgrip.view.Perception"),
            "perceived rotation, betas, centroid",
        ),
        ViewChannel(
            "truth",
            "view/truth",
            fs.struct_schema(sg.TruthSignal, "beltgrip.view.Truth"),
            "the simulator's true rotation",
        ),
        ViewChannel(
            "hand",
            "view/hand",
            fs.struct_schema(sg.HandSignal, "beltgrip.view.Hand"),
            "finger positions, width, measured belt velocities",
        ),
        ViewChannel(
            "command",
            "view/command",
            fs.struct_schema(sg.CommandSignal, "beltgrip.view.Command"),
            "commanded finger and belt velocities, phase",
        ),
        ViewChannel(
            "controller",
            "view/controller",
            fs.struct_schema(sg.ControllerSignal, "beltgrip.view.Controller"),
            "the controller's phase and eqs. (1)-(11)",
        ),
        ViewChannel("scene", "view/scene", fs.SCENE_UPDATE, "the hand in mm, 2D"),
    )
}

# The bus topics each channel is made of: a node serving the view needs a topic only
# while a client subscribes to a channel made of it.
MADE_OF: dict[str, tuple[str, ...]] = {
    "image": ("camera.color",),
    "overlay": ("perception.object", "control.state", "camera.info"),
    "perception": ("perception.object",),
    "truth": ("sim.truth",),
    "hand": ("hand.state",),
    "command": ("control.command",),
    "controller": ("control.state",),
    "scene": ("hand.state", "perception.object", "control.state"),
}
# Followed whether watched or not: the turned angles count from the run's first frame,
# not from when a viewer connected.
ALWAYS = ("perception.object", "sim.truth")
# Every bus topic the view is made of.
INPUTS = tuple(dict.fromkeys(t for ts in MADE_OF.values() for t in ts))


def needed_topics(watched: Collection[str]) -> set[str]:
    """The bus topics a node serving the view needs while clients watch `watched`."""
    return set(ALWAYS).union(*(MADE_OF[c] for c in watched))


@dataclass(frozen=True)
class ViewMessage:
    channel: str  # a name of CHANNELS
    stamp_ns: int  # the source's stamp
    payload: bytes  # JSON
    seq: int = 0


class LiveView:
    """Bus messages in, view messages out (see the module docstring)."""

    def __init__(self, hand: HandConfig, direction: str = "ccw") -> None:
        self.hand = hand
        self.fig8 = Fig8(direction)
        self.turned_obs = sg.Turned()
        self.turned_truth = sg.Turned()
        self.projection: Projection | None = None
        self._info: CameraInfo | None = None
        self.ctrl: ControllerState | None = None
        self.state: HandState | None = None
        self.obs: ObjectObservation | None = None
        self._json = msgspec.json.Encoder()

    def _out(self, channel: str, msg: Any, stamp_ns: int, seq: int) -> ViewMessage:
        return ViewMessage(channel, stamp_ns, self._json.encode(msg), seq)

    def feed(
        self, topic_name: str, msg: Message, wanted: Collection[str] | None = None
    ) -> list[ViewMessage]:
        """The view messages one bus message makes (images: see `image`; the scene: see
        `scene`), only those of the channels in `wanted` (default all); the view's state
        follows every message either way. A topic the view does not show makes none."""
        want = CHANNELS.keys() if wanted is None else wanted
        h = msg.header  # type: ignore[attr-defined]
        out: list[ViewMessage] = []
        if topic_name == "camera.info" and isinstance(msg, CameraInfo):
            if msg != self._info:
                self._info = msg
                try:
                    self.projection = projection_from_info(msg)
                except ProjectionError:
                    self.projection = None
        elif topic_name == "perception.object" and isinstance(msg, ObjectObservation):
            self.obs = msg
            if "overlay" in want:
                out.append(self.annotation(msg))
            else:
                self.fig8.observe(msg)
            sig = sg.perception_signal(msg, self.turned_obs)
            if "perception" in want:
                out.append(self._out("perception", sig, h.stamp_ns, h.seq))
        elif topic_name == "control.state" and isinstance(msg, ControllerState):
            self.ctrl = msg
            if "controller" in want:
                out.append(self._out("controller", sg.controller_signal(msg), h.stamp_ns, h.seq))
        elif topic_name == "control.command" and isinstance(msg, HandCommand):
            if "command" in want:
                out.append(self._out("command", sg.command_signal(msg), h.stamp_ns, h.seq))
        elif topic_name == "hand.state" and isinstance(msg, HandState):
            self.state = msg
            if "hand" in want:
                out.append(self._out("hand", sg.hand_signal(msg), h.stamp_ns, h.seq))
        elif topic_name == "sim.truth" and isinstance(msg, SimTruth):
            sig = sg.truth_signal(msg, self.turned_truth)
            if "truth" in want:
                out.append(self._out("truth", sig, h.stamp_ns, h.seq))
        return out

    def annotation(self, obs: ObjectObservation) -> ViewMessage:
        """Fig. 8 of `obs` on its frame, with the newest controller state and projection
        (feed() makes it for every observation when "overlay" is wanted; a node that
        annotates only the frames it sends calls this for those)."""
        ann = overlay_annotations(obs, self.ctrl, self.projection, self.fig8)
        return self._out("overlay", ann, obs.header.stamp_ns, obs.header.seq)

    def image(self, img: Image, jpeg_quality: int = 80) -> ViewMessage | None:
        """The camera frame as a CompressedImage (the caller chooses which frames)."""
        payload = compressed_image(img, jpeg_quality)
        if payload is None:
            return None
        return ViewMessage("image", img.header.stamp_ns, payload, img.header.seq)

    def scene(self) -> ViewMessage | None:
        """The scene of the newest hand state and observation; None before either."""
        entities = []
        stamp, seq = 0, 0
        if self.state is not None:
            entities.append(hand_entity(self.hand, self.state, self.obs))
            stamp, seq = self.state.header.stamp_ns, self.state.header.seq
        if self.obs is not None:
            entities.append(object_entity(self.obs, self.ctrl))
            if self.obs.header.stamp_ns > stamp:
                stamp, seq = self.obs.header.stamp_ns, self.obs.header.seq
        if not entities:
            return None
        return self._out("scene", scene_update(entities), stamp, seq)


class Pairing:
    """Which frames' annotations go out: those whose image went out, once each.

    The node sends the image of some frames only (its rate); Foxglove's Image panel shows
    annotations on the image with the same stamp, so annotations of the frames between
    would be drawn on no image or the wrong one, and building them would be wasted. An
    observation arrives after its frame was chosen, or (rarely: the two come by
    different routes) before: both orders are paired. Bounded: perception may never
    answer a chosen frame (it skips overtaken ones), and most observations are of frames
    never chosen."""

    def __init__(self, keep: int = 32) -> None:
        self._chosen: collections.deque[int] = collections.deque(maxlen=keep)
        self._held: collections.OrderedDict[int, ObjectObservation] = collections.OrderedDict()
        self._keep = keep

    def image_chosen(self, seq: int) -> ObjectObservation | None:
        """Frame `seq`'s image goes out: its observation, if it came first."""
        self._chosen.append(seq)
        return self._held.pop(seq, None)

    def image_dropped(self, seq: int) -> None:
        """Frame `seq`'s image will not go out after all (a newer one replaced it before it
        was encoded): its annotation must not go out either."""
        if seq in self._chosen:
            self._chosen.remove(seq)

    def observation(self, obs: ObjectObservation) -> bool:
        """True when `obs`'s frame went out (annotate it now), else False (held in case
        the frame goes out later)."""
        seq = obs.header.seq
        if seq in self._chosen:
            self._chosen.remove(seq)
            return True
        self._held[seq] = obs
        while len(self._held) > self._keep:
            self._held.popitem(last=False)
        return False
