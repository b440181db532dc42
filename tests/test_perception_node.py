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
from beltgrip.schemas.messages import Image, NodeStatus, ObjectObservation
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
    # Every frame answered (the test sends them in a burst): the node's default, newest
    # frame only, would rightly skip overtaken ones (tested below).
    params = {"latest_frame_only": False}
    pipeline, port = write_pipeline(
        tmp_path, {"perception": {"type": "perception", "params": params}}
    )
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


def test_the_newest_frame_wins_and_skipped_frames_are_counted(tmp_path: Path) -> None:
    """latest_frame_only (the default): a frame overtaken by a newer one while perception
    was busy is skipped and counted, never answered late; the newest is always answered."""
    hand = load_hand()
    frames = [syn.draw(hand, syn.square(), theta=math.radians(2.0 * k), seq=k) for k in range(30)]
    pipeline, port = write_pipeline(tmp_path, {"perception": {"type": "perception"}})
    proc = launch(pipeline)
    got: list[int] = []
    status: list[NodeStatus] = []
    try:
        s = client_session(port)
        s.declare_subscriber(
            key("perception.object"),
            lambda smp: got.append(decode(ObjectObservation, smp.payload.to_bytes()).header.seq),
        )
        s.declare_subscriber(
            key("node.status", node="perception"),
            lambda smp: status.append(decode(NodeStatus, smp.payload.to_bytes())),
        )
        block = {"congestion_control": zenoh.CongestionControl.BLOCK}
        pub_info = s.declare_publisher(key("camera.info"), **block)
        pub_col = s.declare_publisher(key("camera.color"), **block)
        assert wait_until(lambda: any(x.state == "running" for x in status), 30)
        pub_info.put(encode(frames[0].info))
        wait_until(lambda: False, 0.5)
        for d in frames:  # a burst: far faster than perception answers
            pub_col.put(encode(d.image))

        def settled() -> bool:
            c = status[-1].counters if status else {}
            return (
                c.get("received:camera.color", 0) == len(frames)
                and bool(got)
                and (got[-1] == len(frames) - 1)
            )

        assert wait_until(settled, 30), (got, status[-1].counters if status else None)
        c = status[-1].counters
        s.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)
    assert got == sorted(set(got))  # in order, none twice
    skipped = c.get("superseded:camera.color", 0)
    assert skipped > 0 and skipped + len(got) == len(frames)
