"""The perception node over Zenoh gives the same observations as the in-process pipeline."""

from __future__ import annotations

import math
import signal
from pathlib import Path

import msgspec
import zenoh
from helpers import client_session, launch, wait_until, write_pipeline

from beltgrip.hand import load_hand
from beltgrip.perception import synthetic as syn
from beltgrip.perception.pipeline import Perception, PerceptionParams
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import Image, ObjectObservation
from beltgrip.schemas.topics import key


def _same(a: ObjectObservation, b: ObjectObservation) -> bool:
    return msgspec.structs.replace(a, processing_ms=0.0) == msgspec.structs.replace(
        b, processing_ms=0.0
    )


def test_node_over_zenoh_matches_in_process(tmp_path: Path) -> None:
    hand = load_hand()
    frames = [
        syn.draw(
            hand,
            syn.l_shape(),
            theta=math.radians(40 * k),
            marker=(-6, -6),
            seq=k,
            noise=2.0,
            seed=k,
            supersample=2,
        )
        for k in range(10)
    ]
    frames[4] = syn.draw(hand, syn.l_shape(), marker_r=0, seq=4)  # marker lost: theta held
    expected = []
    p = Perception(PerceptionParams(), hand)
    for d in frames:
        expected.append(p.step(d.image, d.info))
    pipeline, port = write_pipeline(tmp_path, {"perception": {"type": "perception"}})
    proc = launch(pipeline)
    got: list[ObjectObservation] = []
    overlays: list[Image] = []
    try:
        s = client_session(port)
        s.declare_subscriber(
            key("perception.object"),
            lambda smp: got.append(decode(ObjectObservation, smp.payload.to_bytes())),
        )
        s.declare_subscriber(
            key("perception.overlay"),
            lambda smp: overlays.append(decode(Image, smp.payload.to_bytes())),
        )
        block = {"congestion_control": zenoh.CongestionControl.BLOCK}  # DROP loses MB frames
        pub_info = s.declare_publisher(key("camera.info"), **block)
        pub_col = s.declare_publisher(key("camera.color"), **block)
        # before camera info: an answer with the reason, not silence
        # (repeated until the node, still starting, has subscribed)
        for _ in range(60):
            pub_col.put(encode(frames[0].image))
            if wait_until(lambda: len(got) >= 1, 0.5):
                break
        assert got, "perception node did not answer"
        assert not got[0].found and "camera info" in got[0].reason
        pub_col.put(b"not a message")  # rejected by the runtime, the node lives on
        pub_info.put(encode(frames[0].info))
        wait_until(lambda: False, 0.5)
        got.clear()
        overlays.clear()
        for d in frames:
            pub_col.put(encode(d.image))
        ok = wait_until(lambda: len(got) >= len(frames) and len(overlays) >= 10, 30)
        assert ok, (len(got), len(overlays), [o.reason for o in got])
        s.close()
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        print(out)  # shown by pytest when the test fails
    assert [o.header.seq for o in got] == list(range(10))
    assert all(_same(a, b) for a, b in zip(got, expected, strict=True))
    assert got[4].found and not got[4].marker_found and "marker" in got[4].reason
    assert got[4].theta_rad == got[3].theta_rad
    assert overlays[-1].width == 848 and overlays[-1].header == frames[-1].image.header
