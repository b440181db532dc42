"""Recorder and replayer nodes over a real Zenoh router: same bytes as in-process; and
`beltgrip record` beside a pipeline's recorder, each with its own status key."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

import zenoh
from helpers import client_session, endpoint, launch, wait_until, write_pipeline

from beltgrip.nodes.test_pattern import make_frame
from beltgrip.recording.reader import TopicFilter, open_recording
from beltgrip.recording.recorder import Recorder
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import Image, NodeStatus

N = 30


def _frames(path: Path) -> list:
    with open_recording(path) as f:
        assert not f.report.damaged, f.report.problems
        return list(f.messages(TopicFilter(["camera.color"])))


def test_recorder_node_and_replayer_node_round_trip(tmp_path: Path) -> None:
    rec_params = {"output": str(tmp_path / "live.mcap"), "chunk_duration_s": 0.2}
    pipeline, _ = write_pipeline(
        tmp_path,
        {
            "cam": {
                "type": "test_pattern",
                "on_exit": "stop_all",
                "params": {"count": N, "width": 64, "height": 48, "start_delay_s": 2.0},
            },
            "recorder": {"type": "recorder", "params": rec_params},
        },
    )
    proc = launch(pipeline)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    live = _frames(tmp_path / "live.mcap")
    assert [m.sequence for m in live] == list(range(N)), out
    for m in live:  # the bytes are the publisher's: rebuild each frame from its header
        img = decode(Image, m.data)
        assert m.data == encode(make_frame(img.header.seq, 64, 48, img.header.stamp_ns))
        assert m.publish_time == img.header.stamp_ns
    # the in-process recorder, fed the same bytes, writes the same messages
    inproc = tmp_path / "inproc.mcap"
    r = Recorder(inproc)
    for m in live:
        r.receive(m.channel.topic, m.data, m.log_time)
    r.close()
    assert [(m.data, m.sequence, m.publish_time, m.log_time) for m in _frames(inproc)] == [
        (m.data, m.sequence, m.publish_time, m.log_time) for m in live
    ]

    # replay the live file into a fresh pipeline and record it again: same bytes, in order
    sub = tmp_path / "replay"
    sub.mkdir()
    pipeline2, _ = write_pipeline(
        sub,
        {
            "player": {
                "type": "replayer",
                "on_exit": "stop_all",
                "params": {
                    "file": str(tmp_path / "live.mcap"),
                    "mode": "fast",
                    "start_delay_s": 2.0,
                    "keyboard": False,
                },
            },
            "recorder": {"type": "recorder", "params": {"output": str(sub / "again.mcap")}},
        },
    )
    proc = launch(pipeline2)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    again = _frames(sub / "again.mcap")
    assert [m.data for m in again] == [m.data for m in live], out


def test_beltgrip_record_beside_a_pipeline_recorder_has_its_own_status_key(
    tmp_path: Path,
) -> None:
    """Both used to publish on `nodes/recorder/status`: two processes' heartbeats on one
    key, neither readable (and a lock-step simulator could take one for the other)."""
    pipeline, port = write_pipeline(
        tmp_path,
        {"recorder": {"type": "recorder", "params": {"output": str(tmp_path / "pipe.mcap")}}},
    )
    proc = launch(pipeline)
    seen: dict[str, list[NodeStatus]] = {}
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        st = decode(NodeStatus, sample.payload.to_bytes())
        with lock:
            seen.setdefault(str(sample.key_expr), []).append(st)

    def recorders() -> dict[str, list[NodeStatus]]:
        with lock:
            return {
                k: list(v) for k, v in seen.items() if any("subscribed" in s.counters for s in v)
            }

    session = client_session(port)
    record = None
    try:
        sub = session.declare_subscriber(topics.wildcard("node.status"), on)
        record = subprocess.Popen(
            [sys.executable, "-m", "beltgrip.cli", "record", "-o", str(tmp_path / "cli.mcap")]
            + ["--connect", endpoint(port), "--cpu-share", "0.5"],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        found = wait_until(lambda: len(recorders()) >= 2, 60)
        sub.undeclare()
    finally:
        for p in (record, proc):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        out = [p.communicate(timeout=60)[0] for p in (record, proc) if p is not None]
        session.close()
    got = recorders()
    assert found, (sorted(seen), out)
    assert topics.key("node.status", node="recorder") in got, sorted(got)
    cli_keys = [k for k in got if k.endswith(f"-{record.pid}/status")]
    assert len(cli_keys) == 1 and cli_keys[0].split("/")[-2].startswith("record-"), sorted(got)
    for key, statuses in got.items():  # one publisher per key: one node, seqs in order
        assert {s.node for s in statuses} == {key.split("/")[-2]}, key
        seqs = [s.header.seq for s in statuses]
        assert seqs == sorted(set(seqs)), (key, seqs)
    # --cpu-share reached the recorder (its options are in the file's start record)
    with open_recording(tmp_path / "cli.mcap") as f:
        assert json.loads(f.start_info()["options"])["cpu_share"] == 0.5


def test_beltgrip_replay_beside_a_pipeline_replayer_has_its_own_status_key(
    tmp_path: Path,
) -> None:
    """`beltgrip replay` used to run as node "replayer", the name a pipeline gives its
    replayer node: two processes' heartbeats on `nodes/replayer/status`."""
    recording = tmp_path / "in.mcap"
    r = Recorder(recording)
    for k in range(20):  # 1 s at the recorded pace, replayed in a loop by both
        frame = make_frame(k, 64, 48, k * 50_000_000)
        r.receive(topics.key("camera.color"), encode(frame), frame.header.stamp_ns)
    r.close()
    params = {"file": str(recording), "loop": True, "keyboard": False}
    pipeline, port = write_pipeline(tmp_path, {"replayer": {"type": "replayer", "params": params}})
    proc = launch(pipeline)
    seen: dict[str, list[NodeStatus]] = {}
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        st = decode(NodeStatus, sample.payload.to_bytes())
        with lock:
            seen.setdefault(str(sample.key_expr), []).append(st)

    def got() -> dict[str, list[NodeStatus]]:
        with lock:
            return {k: list(v) for k, v in seen.items()}

    session = client_session(port)
    replay = None
    try:
        sub = session.declare_subscriber(topics.wildcard("node.status"), on)
        replay = subprocess.Popen(
            [sys.executable, "-m", "beltgrip.cli", "replay", str(recording), "--loop"]
            + ["--connect", endpoint(port)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        pipeline_key = topics.key("node.status", node="replayer")

        def both() -> bool:
            keys = got()
            return pipeline_key in keys and any(k.endswith(f"-{replay.pid}/status") for k in keys)

        found = wait_until(both, 60)
        sub.undeclare()
    finally:
        for p in (replay, proc):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        out = [p.communicate(timeout=60)[0] for p in (replay, proc) if p is not None]
        session.close()
    keys = got()
    assert found, (sorted(keys), out)
    cli_keys = [k for k in keys if k.endswith(f"-{replay.pid}/status")]
    assert len(cli_keys) == 1 and cli_keys[0].split("/")[-2].startswith("replay-"), sorted(keys)
    for key in (pipeline_key, cli_keys[0]):  # one publisher per key: one node, seqs in order
        assert {s.node for s in keys[key]} == {key.split("/")[-2]}, key
        seqs = [s.header.seq for s in keys[key]]
        assert seqs == sorted(set(seqs)), (key, seqs)
