"""Foxglove and mp4 exports."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import cv2
import mcap.reader
import numpy as np
from test_recording_data import session

from beltgrip.cli import main as cli
from beltgrip.hand import load_hand
from beltgrip.live.view import CHANNELS, LiveView
from beltgrip.recording.recorder import Recorder
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode


def _rec(tmp_path: Path) -> Path:
    path = tmp_path / "s.mcap"
    r = Recorder(path)
    for m in session(12):
        r.receive(*m)
    r.close()
    return path


def test_foxglove_export_is_json_with_compressed_images(tmp_path: Path) -> None:
    src = _rec(tmp_path)
    dst = tmp_path / "fox.mcap"
    assert cli(["export", str(src), str(dst), "--format", "foxglove"]) == 0
    with open(dst, "rb") as f:
        r = mcap.reader.make_reader(f)
        seen: dict[str, int] = {}
        views: dict[str, tuple[str, object]] = {}
        for schema, channel, msg in r.iter_messages():
            assert channel.message_encoding == "json"
            doc = json.loads(msg.data)
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic.endswith("camera/color"):
                assert schema.name == "foxglove.CompressedImage"
                assert doc["format"] == "jpeg"
                img = cv2.imdecode(np.frombuffer(base64.b64decode(doc["data"]), np.uint8), 1)
                assert img.shape == (8, 16, 3)
            elif "/view/" in channel.topic:
                views[channel.topic] = (schema.name, json.loads(schema.data))
            else:
                assert schema.name.startswith("beltgrip.") and "header" in doc
    assert seen == {
        "hand0/camera/color": 12,
        "hand0/hand/state": 12,
        "hand0/control/command": 12,
        # the live view's channels, made by its own conversion
        "hand0/view/hand": 12,
        "hand0/view/command": 12,
        "hand0/view/scene": 12,
    }
    for name in ("hand", "command", "scene"):
        c = CHANNELS[name]
        assert views[c.topic()] == (c.schema_name, c.schema)  # the live node's schemas


def test_foxglove_export_holds_what_the_live_view_sends(tmp_path: Path) -> None:
    """The export's view messages are the live view's conversion of the recorded
    messages, byte for byte, with the same schemas (so one layout shows both)."""
    src = _rec(tmp_path)
    dst = tmp_path / "fox.mcap"
    assert cli(["export", str(src), str(dst), "--format", "foxglove"]) == 0
    view = LiveView(load_hand())
    expected: list[tuple[str, bytes]] = []
    with open(src, "rb") as f:
        for _, channel, msg in mcap.reader.make_reader(f).iter_messages(log_time_order=True):
            name = channel.metadata["beltgrip.topic"]
            decoded = decode(topics.topic(name).type, msg.data)
            expected += [(CHANNELS[v.channel].topic(), v.payload) for v in view.feed(name, decoded)]
            if name == "hand.state":
                scene = view.scene()
                assert scene is not None
                expected.append((CHANNELS["scene"].topic(), scene.payload))
    with open(dst, "rb") as f:
        got = [
            (channel.topic, msg.data)
            for _, channel, msg in mcap.reader.make_reader(f).iter_messages(log_time_order=True)
            if "/view/" in channel.topic
        ]
    assert sorted(got) == sorted(expected) and len(got) == 36
    assert cli(["export", str(src), str(tmp_path / "plain.mcap"), "--format", "foxglove",
                "--no-view"]) == 0  # fmt: skip
    with open(tmp_path / "plain.mcap", "rb") as f:
        topics_out = {c.topic for c in mcap.reader.make_reader(f).get_summary().channels.values()}
    assert not any("/view/" in t for t in topics_out)


def test_mp4_export_has_every_frame(tmp_path: Path) -> None:
    src = _rec(tmp_path)
    dst = tmp_path / "v.mp4"
    assert cli(["export", str(src), str(dst), "--format", "mp4"]) == 0
    cap = cv2.VideoCapture(str(dst))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 12
