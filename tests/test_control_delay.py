"""The controller's actuation delay in the loop, fixed and measured: the lock-step simulator
with every command acting one frame late (python -m beltgrip.bench.faults --latency-only),
the square of the hardware-in-the-loop run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from beltgrip.pipeline import PIPELINES_DIR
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
