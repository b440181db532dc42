"""The controller's actuation delay in the loop, fixed and measured: the lock-step simulator
with every command acting one frame late (python -m beltgrip.bench.faults --latency-only),
the square of the hardware-in-the-loop run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from msgspec.structs import replace
from test_recording_data import hand_state

from beltgrip.pipeline import PIPELINES_DIR
from beltgrip.recording.recorder import Recorder
from beltgrip.schemas import topics
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import HandState
from beltgrip.sim.rules import CONTROL_PERIOD_S


def _faults_on_the_square(pipeline: Path) -> dict:
    cmd = [sys.executable, "-m", "beltgrip.bench.faults", "--pipeline", str(pipeline),
           "--objects", "square", "--sizes", "large", "--workers", "2",
           "--latency-only", "--latency-ms", "20", "--jitter-ms", "0"]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout)


def test_planning_for_the_delay_turns_the_square_that_one_frame_late_drops(
    tmp_path: Path,
) -> None:
    """A command 20 ms after its frame acts from the next frame (T = 22.9 ms). Planned as
    if it acted at once, the square drops at a corner; planned for the delay
    (actuation_delay_s = one period), it turns the full revolution, as it does with no
    delay at all."""
    text = (PIPELINES_DIR / "sim.toml").read_text()
    text = text.replace('hand = "hand.toml"', f'hand = "{PIPELINES_DIR / "hand.toml"}"')
    plain = tmp_path / "plain.toml"
    plain.write_text(text)
    planned = tmp_path / "planned.toml"
    planned.write_text(
        text.replace(
            'method = "proposed"', f'method = "proposed"\nactuation_delay_s = {CONTROL_PERIOD_S}'
        )
    )
    assert "actuation_delay_s" in planned.read_text()
    measured = tmp_path / "measured.toml"
    measured.write_text(
        text.replace('method = "proposed"', 'method = "proposed"\nactuation_delay_s = "measured"')
    )
    before, after = _faults_on_the_square(plain), _faults_on_the_square(planned)
    assert before["clean"]["outcomes"] == {"success": 1}  # no delay: it turns
    assert before["faults"]["outcomes"] == {"drop": 1}  # one frame late, unplanned
    assert after["faults"]["outcomes"] == {"success": 1}  # one frame late, planned for
    # Measured from the hand states (when each command first acted), with no delay given:
    # one frame late it plans for that; with none, for none (the clean run as it is).
    found = _faults_on_the_square(measured)
    assert found["faults"]["outcomes"] == {"success": 1}
    assert found["clean"] == before["clean"]


def test_beltgrip_info_reports_the_delay_the_hand_states_measured(tmp_path: Path) -> None:
    """`beltgrip info` on a recording: the loop's delay (exposure to the motors first given
    each command, from the hand states), each command once, so a rig's first run shows
    what the controller planned for; a recording whose states carry none shows no line.
    p50 and p95 by nearest rank (beltgrip.percentile): each a delay that was measured (17
    of 15, 16, 17 and 40), not the 16.5 between two."""

    def record(path: Path, lags_ms: list[float]) -> None:
        rec = Recorder(path)
        for k, lag in enumerate(lags_ms):
            for again in range(2):  # two states report each command: it counts once
                s = decode(HandState, hand_state(2 * k + again))
                stamp = 1_000_000_000 + k * 23_000_000
                if lag >= 0:
                    s = replace(
                        s, command_stamp_ns=stamp, command_applied_ns=stamp + int(lag * 1e6)
                    )
                rec.receive(topics.key("hand.state"), encode(s), stamp + 30_000_000 + again)
        rec.close()

    def info(path: Path) -> str:
        cmd = [sys.executable, "-m", "beltgrip.cli", "info", str(path)]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stderr[-2000:]
        return p.stdout

    record(tmp_path / "measured.mcap", [15.0, 17.0, 16.0, 40.0])
    assert "loop delay: 17.0 ms p50, 40.0 ms p95, exposure to the motors over 4 commands" in (
        info(tmp_path / "measured.mcap")
    )
    record(tmp_path / "none.mcap", [-1.0, -1.0])
    assert "loop delay" not in info(tmp_path / "none.mcap")
