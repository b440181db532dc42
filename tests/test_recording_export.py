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
from beltgrip.recording.recorder import Recorder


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
        for schema, channel, msg in r.iter_messages():
            assert channel.message_encoding == "json"
            doc = json.loads(msg.data)
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic.endswith("camera/color"):
                assert schema.name == "foxglove.CompressedImage"
                assert doc["format"] == "jpeg"
                img = cv2.imdecode(np.frombuffer(base64.b64decode(doc["data"]), np.uint8), 1)
                assert img.shape == (8, 16, 3)
            else:
                assert schema.name.startswith("beltgrip.") and "header" in doc
    assert seen == {"hand0/camera/color": 12, "hand0/hand/state": 12, "hand0/control/command": 12}


def test_mp4_export_has_every_frame(tmp_path: Path) -> None:
    src = _rec(tmp_path)
    dst = tmp_path / "v.mp4"
    assert cli(["export", str(src), str(dst), "--format", "mp4"]) == 0
    cap = cv2.VideoCapture(str(dst))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 12
