"""The live view node over Zenoh and the Foxglove WebSocket protocol, seen by a plain
WebSocket client (tests/foxglove_ws.py): the channels it advertises, that what it sends
is what the in-process view makes of the same messages, and that a client that stops
reading costs the bus and the other clients nothing."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zenoh
from foxglove_ws import Client, open_client
from helpers import client_session, free_port, launch, wait_matched, wait_until, write_pipeline
from live_data import run

from beltgrip.hand import load_hand
from beltgrip.live.primitives import time_of
from beltgrip.live.view import CHANNELS, INPUTS, LiveView
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import LR, HandState, Header, Image, NodeStatus
from beltgrip.schemas.topics import key

pytest.importorskip("foxglove")

BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}  # DROP may lose MB frames
TOPIC = {name: c.topic() for name, c in CHANNELS.items()}


def _start(tmp_path: Path, **params: object) -> tuple[object, int, int, list[str]]:
    ws_port = free_port()
    node = {"type": "foxglove", "params": {"port": ws_port, **params}}
    pipeline, port = write_pipeline(tmp_path, {"live": node})
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()  # type: ignore[union-attr]
    return proc, port, ws_port, lines


def _stop(proc: object, lines: list[str]) -> None:
    import signal

    proc.send_signal(signal.SIGINT)  # type: ignore[attr-defined]
    proc.wait(timeout=30)  # type: ignore[attr-defined]
    print("".join(lines[-60:]))  # shown by pytest when the test fails


def _advertised(c: Client) -> None:
    assert c.pump(lambda: set(TOPIC.values()) <= set(c.channels), 30), c.channels.keys()


def test_the_node_serves_what_the_in_process_view_makes(tmp_path: Path) -> None:
    """Every channel is advertised with its schema; after subscribing, each bus message
    comes back as the view message the in-process LiveView makes of it (the camera as a
    JPEG, the annotations with their frame's image, the signals, the scene), with the
    observation's contacts as annotation points; a bad sample is rejected and the node
    serves on."""
    info, frames = run()
    proc, port, ws_port, lines = _start(tmp_path, image_hz=1000.0, scene_hz=1e6, signal_hz=0)
    status: list[NodeStatus] = []
    try:
        c = open_client(ws_port)
        _advertised(c)
        assert c.server_info.get("name") == "beltgrip"
        for name, ch in CHANNELS.items():
            adv = c.channels[TOPIC[name]]
            assert (adv["encoding"], adv["schemaEncoding"]) == ("json", "jsonschema")
            assert adv["schemaName"] == ch.schema_name
            assert json.loads(adv["schema"]) == ch.schema
        c.subscribe(list(TOPIC.values()))

        s = client_session(port)
        s.declare_subscriber(
            key("node.status", node="live"),
            lambda smp: status.append(decode(NodeStatus, smp.payload.to_bytes())),
        )
        pubs = {t: s.declare_publisher(key(t), **BLOCK) for t in INPUTS}
        for t, pub in pubs.items():
            assert wait_matched(pub), f"the node never subscribed to {t}"

        view = LiveView(load_hand())
        expected: dict[str, list[object]] = {name: [] for name in CHANNELS}

        def expect(topic: str, msg: msgspec.Struct) -> None:
            for vm in view.feed(topic, msg):  # type: ignore[arg-type]
                expected[vm.channel].append(json.loads(vm.payload))
            if topic in ("hand.state", "perception.object"):
                scene = view.scene()
                assert scene is not None
                expected["scene"].append(json.loads(scene.payload))

        def send(topic: str, msg: msgspec.Struct) -> None:
            """Publish, then wait until the node has answered it on every channel."""
            expect(topic, msg)
            pubs[topic].put(encode(msg))  # type: ignore[arg-type]
            ok = c.pump(lambda: all(len(c.of(TOPIC[n])) >= len(v) for n, v in expected.items()), 30)
            got = {n: len(c.of(TOPIC[n])) for n in expected}
            assert ok, (topic, got, {n: len(v) for n, v in expected.items()})

        # camera info first (it only changes the view's projection), then the controller
        # state, the barrier: once its signal is back, the info has been taken too
        view.feed("camera.info", info)
        pubs["camera.info"].put(encode(info))
        send("control.state", frames[0].ctrl)
        for f in frames:
            img = view.image(f.image)
            assert img is not None
            expected["image"].append(json.loads(img.payload))
            send("camera.color", f.image)
            for topic, msg in f.messages():
                send(topic, msg)
        pubs["perception.object"].put(b"not a message")  # rejected, the node lives on
        truth = msgspec.structs.replace(frames[-1].truth, x_mm=1.0)
        send("sim.truth", truth)

        def counted() -> bool:
            cnt = status[-1].counters if status else {}
            return (
                cnt.get("image_sent") == len(frames) and cnt.get("rejected:perception.object") == 1
            )

        assert wait_until(counted, 10), status[-1].counters if status else None
        s.close()
        c.close()
    finally:
        _stop(proc, lines)
    for name, docs in expected.items():
        got = [m.json() for m in c.of(TOPIC[name])]
        assert got == docs, name
    for f, ann in zip(frames, c.of(TOPIC["overlay"]), strict=True):
        at = {(d["position"]["x"], d["position"]["y"]) for d in ann.json()["circles"]}
        for p in (f.obs.contact_left_px, f.obs.contact_right_px):
            assert (p[0] + 0.5, p[1] + 0.5) in at  # Foxglove: origin at the pixel corner
    assert [m.json()["timestamp"] for m in c.of(TOPIC["image"])] == [
        time_of(f.image.header.stamp_ns) for f in frames
    ]


def _noise_frame(seq: int, rng: np.random.Generator) -> Image:
    """A frame that compresses badly (~0.4 MB of JPEG), to fill a stuck client's socket."""
    data = rng.integers(0, 256, (480, 848, 3), np.uint8).tobytes()
    return Image(
        header=Header(seq=seq, stamp_ns=(seq + 1) * 20_000_000, frame_id="camera"),
        width=848,
        height=480,
        encoding="bgr8",
        step=848 * 3,
        data=data,
    )


def _state(seq: int) -> HandState:
    return HandState(
        header=Header(seq=seq, stamp_ns=(seq + 1) * 20_000_000),
        finger_pos_mm=LR(-20.0, 20.0 + seq * 0.01),
        finger_vel_mm_s=LR(0.0, 0.0),
        belt_pos_mm=LR(0.0, 0.0),
        belt_vel_mm_s=LR(5.0, -5.0),
        current_ma=[0.0] * 4,
        hw_error=[0] * 4,
        torque_enabled=True,
    )


def test_a_client_that_stops_reading_costs_the_bus_and_the_others_nothing(
    tmp_path: Path,
) -> None:
    """One client subscribes to everything and then never reads (its socket fills, the
    SDK drops its oldest messages beyond the backlog); meanwhile the node accounts for
    every sample the bus brings (taken, or thinned to its rate before any copy; nothing
    lost, nothing waiting) and a second client receives every hand state the node sent.
    The stuck client's own losses show that it was stuck: its 150 JPEGs of noise
    (~75 MB) far exceed its socket's buffers and the 64 messages the SDK queues for it.
    The hand states and observations come at several times its default signal_hz
    (30 Hz): hand states are thinned before they are decoded, observations taken whole
    (the turned angle counts from them) and only their signals thinned; either way the
    last one still goes out."""
    n = 150
    rng = np.random.default_rng(0)
    _, frames = run(1)
    obs0 = frames[0].obs
    proc, port, ws_port, lines = _start(tmp_path, image_hz=1000.0, message_backlog=64)
    status: list[NodeStatus] = []
    try:
        stuck = open_client(ws_port, max_queue=1)
        _advertised(stuck)
        stuck.subscribe(list(TOPIC.values()))
        healthy = open_client(ws_port)
        _advertised(healthy)
        healthy.subscribe([TOPIC["hand"]])

        s = client_session(port)
        s.declare_subscriber(
            key("node.status", node="live"),
            lambda smp: status.append(decode(NodeStatus, smp.payload.to_bytes())),
        )
        pub_img = s.declare_publisher(key("camera.color"), **BLOCK)
        pub_state = s.declare_publisher(key("hand.state"), **BLOCK)
        pub_obs = s.declare_publisher(key("perception.object"), **BLOCK)
        assert wait_matched(pub_state) and wait_matched(pub_img) and wait_matched(pub_obs)
        for k in range(n):
            pub_img.put(encode(_noise_frame(k, rng)))
            header = Header(seq=k, stamp_ns=(k + 1) * 20_000_000)
            pub_obs.put(encode(msgspec.structs.replace(obs0, header=header)))
            pub_state.put(encode(_state(k)))
            healthy.pump(lambda: False, 0.005)  # the healthy one reads as it goes

        def settled() -> bool:
            cnt = status[-1].counters if status else {}
            received = cnt.get("received:hand.state", 0)
            taken = cnt.get("sent:hand", 0) + cnt.get("superseded:hand.state", 0)
            obs_taken = sum(
                cnt.get(c, 0)
                for c in (
                    "sent:perception",
                    "signal_thinned:perception",
                    "superseded:perception.object",
                )
            )
            return (
                received + cnt.get("thinned:hand.state", 0) == n
                and taken == received
                and cnt.get("received:perception.object", 0) == n
                and obs_taken == n
            )

        assert wait_until(settled, 30), status[-1].counters if status else None
        counters = status[-1].counters
        sent = counters["sent:hand"]
        assert healthy.pump(lambda: len(healthy.of(TOPIC["hand"])) == sent, 60), (
            len(healthy.of(TOPIC["hand"])),
            sent,
        )
        # the last state of the burst too: thinning holds the newest back, never drops it
        assert healthy.of(TOPIC["hand"])[-1].json()["seq"] == n - 1
        # now let the stuck client read what it was left with
        stuck.pump(lambda: False, 3.0)
        s.close()
        healthy.close()
        stuck.close()
    finally:
        _stop(proc, lines)
    # every hand state the node took (the table keeps the newest hand state only: one
    # that a newer overtook in the node's queue is counted as superseded), in order
    seqs = [m.json()["seq"] for m in healthy.of(TOPIC["hand"])]
    assert seqs == sorted(set(seqs)) and len(seqs) == sent
    assert counters.get("thinned:hand.state", 0) > 0, counters
    assert counters.get("signal_thinned:perception", 0) > 0, counters
    # every frame reached the node: taken, or thinned to image_hz before any copy
    taken = counters.get("received:camera.color", 0)
    assert taken + counters.get("thinned:camera.color", 0) == n
    # the stuck client lost images the node sent (it was stuck, the others were not held)
    assert len(stuck.of(TOPIC["image"])) < counters.get("image_sent", 0)
