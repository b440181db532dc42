"""The capture node over Zenoh gives the messages the in-process capture code gives."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

pytest.importorskip("pyrealsense2")

from helpers import client_session, launch, wait_until, write_pipeline  # noqa: E402
from test_capture_sdk import HAND, _drain, record_synthetic  # noqa: E402

from beltgrip.capture.realsense import open_capture  # noqa: E402
from beltgrip.capture.settings import CaptureSettings  # noqa: E402
from beltgrip.schemas import topics  # noqa: E402
from beltgrip.schemas.codec import decode  # noqa: E402


def test_recording_over_zenoh_equals_in_process(tmp_path: Path) -> None:
    bag = tmp_path / "session.db3"
    numbers = list(range(1, 11))
    record_synthetic(bag, numbers, 1_700_000_000_000.0, 1000 / 90)

    cap = open_capture(CaptureSettings(bag=str(bag), real_time=False), HAND)
    local = _drain(cap, 100)
    cap.stop()
    assert [f.frame_number for f in local] == numbers

    params = {"bag": bag.name, "real_time": False, "start_delay_s": 3.0}
    pipeline, port = write_pipeline(
        tmp_path, {"cam": {"type": "capture", "on_exit": "stop_all", "params": params}}
    )
    proc = launch(pipeline)
    got: dict[str, list] = {"camera.color": [], "camera.depth": [], "camera.info": []}
    lock = threading.Lock()
    session = client_session(port)
    try:
        subs = []
        for name in got:
            t = topics.topic(name)

            def on(sample, name=name, t=t) -> None:
                msg = decode(t.type, sample.payload.to_bytes(), where=name)
                with lock:
                    got[name].append(msg)

            subs.append(session.declare_subscriber(topics.key(name), on))
        out, _ = proc.communicate(timeout=45)
        assert proc.returncode == 0, out
        assert wait_until(lambda: len(got["camera.color"]) == len(numbers), 5), out
    finally:
        if proc.poll() is None:
            proc.kill()
        session.close()
    assert got["camera.color"] == [f.color for f in local]
    assert got["camera.depth"] == [f.depth for f in local]
    assert got["camera.info"] == [f.info for f in local]
