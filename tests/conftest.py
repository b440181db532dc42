import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

# tests/helpers.py is imported as `helpers` by the tests.
sys.path.insert(0, str(Path(__file__).parent))

# A home of the suite's own: the robot pipelines name a calibration under ~/.config, and a
# developer's machine may hold the calibration of a real hand there, which would then
# drive the tests' emulated hands (its fingers never homed on them). The child processes
# the tests start inherit it.
os.environ["HOME"] = tempfile.mkdtemp(prefix="beltgrip-tests-home-")


@pytest.fixture
def calibration_bus(tmp_path: Path) -> Iterator[tuple[Path, int]]:
    """A router on a fresh loopback port, and a pipeline naming calibration `cal.toml` in
    tmp_path (with a probe of an unrelated topic: a launch ends when only its router is
    left), for the `beltgrip calibrate` verbs that read frames off a bus."""
    from helpers import client_session, launch, stop_launch, write_pipeline

    probe = {"idle": {"type": "probe", "params": {"topic": "hand.state"}}}
    pipeline, port = write_pipeline(tmp_path, probe, calibration="cal.toml")
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        client_session(port).close()  # the router is up (it waits up to 10 s for it)
        yield pipeline, port
    finally:
        stop_launch(proc, lines)
