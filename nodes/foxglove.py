"""The live view node: the bus, served to Foxglove over its WebSocket protocol.

A thin shell around `beltgrip.live.view.LiveView` (every conversion lives there, shared
with `beltgrip export --format foxglove`): it subscribes to the view's inputs, feeds
them to the view and logs what comes out on the SDK's channels (foxglove-sdk, the
`live` extra; `ws://HOST:PORT`, 127.0.0.1:8765 by default). What is the node's own is
that it must never slow the loop it shows:

- It runs at the lowest CPU priority (BACKGROUND, as the recorder): the JPEG encoding
  gets the cycles the loop leaves idle, never the loop's.
- It subscribes to a bus topic only while a client subscribes to a channel made of it
  (`beltgrip.live.view.MADE_OF`, checked every CHECK_CLIENTS_S), beyond the two small
  topics the turned angles count from: a node nobody watches costs the publishers
  nothing else. The camera: at most `image_hz` frames a second, the first to arrive
  after each period (the newest then), the others left on Zenoh's thread before they
  are copied or decoded (the runtime's `min_interval_s`, counted `thinned:camera.color`);
  each taken frame goes to one encoder thread through a one-frame slot (a frame still
  waiting there when a newer one comes is replaced, counted `image_dropped`).
- A client that stops reading: the SDK queues at most `message_backlog` messages per
  client and drops that client's oldest; `log` never waits for a socket, so a stuck
  viewer costs the others and the pipeline nothing (tests/test_live_node.py).
- Conversions are made only for channels some client subscribes to; a message that
  cannot be converted is counted (`view_errors:<topic>`), logged once per topic
  and skipped: the node never dies of a bad message (the runtime has already rejected
  the undecodable ones).
- The annotations of a frame are made and sent with its image only (`Pairing`); the
  scene at `scene_hz`; the signals at `signal_hz`. Perception's observations and the
  simulator's truth are taken whole (the turned angles count from them, and the chosen
  frame's observation must not be thinned away), and so is the controller state while
  the overlay is watched (each frame's prediction is drawn with it); their signals are
  thinned in the node (`signal_thinned:<channel>`). The other plotted topics are thinned
  before they are copied or decoded (`thinned:<topic>`). Either way the newest value is
  sent once its period is up, so a stream that stops still shows its last value (the
  trial's outcome, the final phase). A topic taken whole keeps only its newest message
  queued: a node starved of CPU lags by one message, never by an ever longer queue
  (`superseded:<topic>`).
"""

from __future__ import annotations

import threading
import time
from typing import Any, Literal

import msgspec

from beltgrip.bus.runtime import NodeContext
from beltgrip.hand import load_hand
from beltgrip.live.view import ALWAYS, CHANNELS, LiveView, Pairing, ViewMessage, needed_topics
from beltgrip.schemas.messages import Image, ObjectObservation

STOP_RANK = 7  # a consumer: after the loop's nodes, before the recorder (8) and router (9)
BACKGROUND = True  # the lowest CPU priority (bus/runtime.run_node): see the docstring
CHECK_CLIENTS_S = 0.2  # how often the node looks at what clients subscribe to
# The signal channel of each topic the node may take whole (`how`), whose signals it then
# thins to signal_hz itself; the other plotted topics are thinned on Zenoh's thread
SIGNAL_OF = {
    "perception.object": "perception",
    "sim.truth": "truth",
    "control.state": "controller",
}


class Params(msgspec.Struct, forbid_unknown_fields=True):
    # Where the WebSocket server listens. Loopback by default: the protocol has no access
    # control, so serving another machine (host = "0.0.0.0") is a deliberate choice.
    host: str = "127.0.0.1"
    port: int = 8765  # 0: any free port (the log line says which)
    image_hz: float = 10.0  # camera frames sent per second at most; 0: no image
    jpeg_quality: int = 80
    scene_hz: float = 20.0  # scene updates per second at most; 0: no scene
    # The plotted signals at most this many times a second; 0: every message. Hand state,
    # commands and (unless the overlay is watched) controller state are thinned on
    # Zenoh's thread before they are copied or decoded; the topics taken whole (see the
    # module docstring) have their signals sent at this rate.
    # A plot at 30 Hz shows what a person can see of a loop at 90; the loop's rate would
    # cost the node, the viewer and the two cores they share with the loop three times
    # the work for lines no one can tell apart (docs/benchmarks.md, "The live view").
    signal_hz: float = 30.0
    message_backlog: int = 256  # per client: the SDK drops the oldest beyond this
    direction: Literal["ccw", "cw"] = "ccw"  # the overlay's rotation direction
    server_name: str = "beltgrip"

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if self.image_hz < 0 or self.scene_hz < 0 or self.signal_hz < 0:
            raise ValueError("image_hz, scene_hz and signal_hz must be >= 0")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")
        if self.message_backlog < 1:
            raise ValueError("message_backlog must be >= 1")


class _Encoder:
    """One thread that JPEG-encodes the chosen frame and logs it; a one-frame slot."""

    def __init__(self, ctx: NodeContext, view: LiveView, channel: Any, quality: int) -> None:
        self._ctx, self._view, self._channel, self._quality = ctx, view, channel, quality
        self._slot: Image | None = None
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._loop, name="jpeg", daemon=True)
        self._thread.start()

    def offer(self, img: Image) -> Image | None:
        """Hand `img` over; the frame it replaced, not yet encoded (a drop), if any."""
        with self._cv:
            replaced, self._slot = self._slot, img
            self._cv.notify()
        return replaced

    def _loop(self) -> None:
        while not self._ctx.stopping.is_set():
            with self._cv:
                while self._slot is None and not self._ctx.stopping.is_set():
                    self._cv.wait(0.2)
                img, self._slot = self._slot, None
            if img is None:
                continue
            try:
                vm = self._view.image(img, self._quality)
            except Exception as exc:  # a frame that cannot be encoded costs that frame
                self._ctx.count("view_errors:camera.color")
                self._ctx.log(f"image not encoded: {type(exc).__name__}: {exc}")
                continue
            if vm is None:
                self._ctx.count("image_dropped")
                continue
            self._channel.log(vm.payload, log_time=time.time_ns())
            self._ctx.count("image_sent")

    def stop(self) -> None:
        with self._cv:
            self._cv.notify_all()
        self._thread.join(timeout=2.0)


class _Subscriptions:
    """The server's listener: counts what clients subscribe to (status gauges)."""

    def __init__(self, ctx: NodeContext) -> None:
        self._ctx = ctx
        self._subs: set[tuple[int, int]] = set()
        self._lock = threading.Lock()

    def _update(self) -> None:
        self._ctx.gauge("subscriptions", len(self._subs))
        self._ctx.gauge("clients", len({c for c, _ in self._subs}))

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._subs.add((client.id, channel.id))
            self._update()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self._subs.discard((client.id, channel.id))
            self._update()


def run(ctx: NodeContext, params: Params) -> int:
    try:
        import foxglove
    except ImportError:
        ctx.error("the live view needs foxglove-sdk: pip install 'beltgrip[live]'")
        return 2
    view = LiveView(ctx.hand or load_hand(), params.direction)
    fctx = foxglove.Context()
    channels = {
        name: foxglove.Channel(c.topic(ctx.namespace), schema=c.schema, context=fctx)
        for name, c in CHANNELS.items()
    }
    try:
        server = foxglove.start_server(
            name=params.server_name,
            host=params.host,
            port=params.port,
            context=fctx,
            server_listener=_Subscriptions(ctx),
            message_backlog_size=params.message_backlog,
        )
    except Exception as exc:  # the port taken, a bad host
        ctx.error(f"cannot serve the live view on {params.host}:{params.port}: {exc}")
        return 2
    ctx.log(f"live view on ws://{params.host}:{server.port} (Foxglove: open connection)")
    ctx.ready()  # serving: the idle class from now on (BACKGROUND), the server's threads too
    encoder = _Encoder(ctx, view, channels["image"], params.jpeg_quality)
    try:
        _loop(ctx, params, view, channels, encoder)
    finally:
        encoder.stop()
        server.stop()
    return 0


def _loop(
    ctx: NodeContext,
    params: Params,
    view: LiveView,
    channels: dict[str, Any],
    encoder: _Encoder,
) -> None:
    subscribed: dict[str, str] = {}  # topic -> how: "camera", "whole" or "thinned"
    watched: set[str] = set()
    pairing = Pairing()
    image_period = 1.0 / params.image_hz if params.image_hz > 0 else 0.0
    signal_period = 1.0 / params.signal_hz if params.signal_hz > 0 else 0.0
    scene_period = 1.0 / params.scene_hz if params.scene_hz > 0 else 0.0
    last_scene = last_check = -1e9
    last_signal: dict[str, float] = {}
    held_signals: dict[str, ViewMessage] = {}  # per channel: the newest one held back
    scene_due = False
    warned: set[str] = set()

    def how(t: str) -> str:
        """How the node takes topic `t`: the camera at image_hz; whole (the newest queued
        only, so a starved node's queue stays bounded) what the turned angles count from,
        what each annotation needs (the controller state of its own frame) and anything
        when signals are not thinned; the rest thinned to signal_hz before decoding."""
        if t == "camera.color":
            return "camera"
        if t in ALWAYS or (t == "control.state" and "overlay" in watched) or not signal_period:
            return "whole"
        return "thinned"

    def follow_clients() -> None:
        """Subscribe to what the watched channels are made of, and only to that (and the
        start angles' topics): a node nobody watches costs the bus two small topics."""
        nonlocal watched
        watched = {n for n, ch in channels.items() if ch.has_sinks()}
        if params.image_hz <= 0:
            watched.discard("image")
        if params.scene_hz <= 0:
            watched.discard("scene")
        wanted = {t: how(t) for t in needed_topics(watched)}
        for t in sorted(subscribed):
            if wanted.get(t) != subscribed[t]:
                ctx.unsubscribe(t)
                del subscribed[t]
        for t, mode in sorted(wanted.items()):
            if t in subscribed:
                continue
            if mode == "camera":  # a few frames a second, thinned before any copy
                ctx.subscribe(t, keep="latest", min_interval_s=image_period)
            elif mode == "whole":
                ctx.subscribe(t, keep="latest")
            else:
                ctx.subscribe(t, min_interval_s=signal_period)
            subscribed[t] = mode
        ctx.gauge("watched_channels", len(watched))

    def send(vm: ViewMessage | None) -> None:
        if vm is not None:
            channels[vm.channel].log(vm.payload, log_time=time.time_ns())
            ctx.count(f"sent:{vm.channel}")

    def send_signal(vm: ViewMessage, now: float) -> None:
        """A signal of a topic taken whole, at signal_hz: sent when its period is up, else
        held (replacing, and counting as thinned, one held before) until it is."""
        ch = vm.channel
        if held_signals.pop(ch, None) is not None:
            ctx.count(f"signal_thinned:{ch}")
        if now - last_signal.get(ch, -1e9) >= signal_period:
            last_signal[ch] = now
            send(vm)
        else:
            held_signals[ch] = vm

    def release_signals(now: float) -> None:
        due = [c for c in held_signals if now - last_signal.get(c, -1e9) >= signal_period]
        for ch in due:
            last_signal[ch] = now
            send(held_signals.pop(ch))

    follow_clients()
    for ev in ctx.events(timeout_s=min(0.1, signal_period or 0.1)):
        now = time.monotonic()
        if now - last_check >= CHECK_CLIENTS_S:
            last_check = now
            follow_clients()
        try:
            if ev.topic == "camera.color" and isinstance(ev.msg, Image):
                if "image" in watched:  # the runtime has thinned them to image_hz
                    replaced = encoder.offer(ev.msg)
                    if replaced is not None:
                        ctx.count("image_dropped")
                        pairing.image_dropped(replaced.header.seq)
                    chosen_obs = pairing.image_chosen(ev.msg.header.seq)
                    if chosen_obs is not None and "overlay" in watched:
                        send(view.annotation(chosen_obs))
                else:
                    ctx.count("image_dropped")
            elif ev.msg is not None:
                paired = "image" in watched and "overlay" in watched
                wanted = watched - {"overlay"} if paired else watched
                thin_here = signal_period and subscribed.get(ev.topic) == "whole"
                for vm in view.feed(ev.topic, ev.msg, wanted):
                    if thin_here and vm.channel == SIGNAL_OF.get(ev.topic):
                        send_signal(vm, now)
                    else:
                        send(vm)
                obs = ev.msg if isinstance(ev.msg, ObjectObservation) else None
                if paired and obs is not None and pairing.observation(obs):
                    send(view.annotation(obs))
                scene_due = scene_due or ev.topic in ("hand.state", "perception.object")
            release_signals(now)
            if scene_due and scene_period and now - last_scene >= scene_period:
                if "scene" in watched:
                    send(view.scene())
                last_scene, scene_due = now, False
        except Exception as exc:  # a message the view cannot show costs that message
            ctx.count(f"view_errors:{ev.topic}")
            if ev.topic not in warned:
                warned.add(ev.topic)
                what = f"{type(exc).__name__}: {exc}"
                ctx.error(f"{ev.topic} not shown: {what} (further ones only counted)")
