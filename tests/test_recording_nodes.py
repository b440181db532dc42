"""Recorder and replayer nodes over a real Zenoh router: same bytes as in-process."""

from __future__ import annotations

from pathlib import Path

from helpers import launch, write_pipeline

from beltgrip.nodes.test_pattern import make_frame
from beltgrip.recording.reader import TopicFilter, open_recording
from beltgrip.recording.writer import Recorder
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import Image

N = 30


def _frames(path: Path) -> list:
    with open_recording(path) as f:
        assert not f.report.damaged, f.report.problems
        return list(f.messages(TopicFilter(["camera.color"])))


def test_recorder_node_and_replayer_node_round_trip(tmp_path: Path) -> None:
    rec_params = {"output": "live.mcap", "chunk_duration_s": 0.2}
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
            "recorder": {"type": "recorder", "params": {"output": "again.mcap"}},
        },
    )
    proc = launch(pipeline2)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    again = _frames(sub / "again.mcap")
    assert [m.data for m in again] == [m.data for m in live], out
