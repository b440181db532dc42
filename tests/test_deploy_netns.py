"""The robot/workstation split across two real network stacks, and the link cut.

Why: tests/test_deploy_two_machines.py and tests/test_security_tls.py run the split on
loopback, where no link can fail. A lab's first field failure is the link: a pulled cable,
Wi-Fi roaming. Here pipelines/secure_robot.toml (router, real motor bridge; the
hardware-in-the-loop simulator as camera and emulated motors on a pty) runs in one network
namespace and pipelines/secure_workstation.toml (perception, controller, recorder) in
another, joined by a veth pair, with mutual TLS across it (beltgrip.bench.netns, shared
with the benchmark). An observer session in the robot's namespace sees what the bridge
sees: the commands when they arrive and the hand state as read from the motors.

The scenario runs once (module fixture) and the tests read it:
- the link is cut for 2 s (`ip link set <robot's veth> down`), then restored; later it is
  cut for longer than the Zenoh lease (the sessions then really close), then restored;
- during each cut the hand holds: belts at 0 within the command validity, fingers do not
  open, torque stays on;
- after each restore the loop resumes without a restart: fresh commands reach the robot
  and the belts turn again, with the same node processes;
- nothing queued during the cut drives the motors late: the belts stay at 0 until the
  first command that is still valid when it arrives;
- the recorder counts the 2 s gap as a loss: the camera's frames are DROP across the
  link (schemas/topics.py), so they are not queued through the cut and delivered late.

Needs root and network namespaces (ip netns); skipped with the reason otherwise.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pytest

from beltgrip.bench.netns import Link, Split, netns_unavailable
from beltgrip.dynamixel.units import finger_current_limit_ma
from beltgrip.hand import load_hand
from beltgrip.sim.model import FINGER_SERVO_ERROR_AT_LIMIT_MM

pytestmark = pytest.mark.timeout(600)

HAND = load_hand()
VALIDITY_NS = int(HAND.motors.command_timeout_ms * 1e6)  # the bridge's arrival timeout
CYCLE_NS = 10_000_000  # the bridge's cycle (rate_hz 100, the pipeline's default)
SAG_MM_PER_MA = FINGER_SERVO_ERROR_AT_LIMIT_MM / finger_current_limit_ma(HAND)
# Motors moving when the hold begins stop from full speed in max_vel / max_acc (inertia:
# hand.toml's accelerations, 40 ms for fingers and belts alike), a finger STOP_MM further on.
STOP_NS = int(max(m.max_vel_mm_s / m.max_acc_mm_s2 for m in (HAND.finger, HAND.belt)) * 1e9)
STOP_MM = HAND.finger.max_vel_mm_s**2 / (2 * HAND.finger.max_acc_mm_s2)
SHORT_CUT_S = 2.0
LEASE_S = 10.0  # Zenoh's default link lease: no pipeline file sets another
LONG_CUT_S = LEASE_S + 2.0


@dataclass
class Cut:
    seconds: float
    down_ns: int = 0
    up_ns: int = 0
    resumed: bool = False  # a fresh command and turning belts after the restore
    # the recorder's live counters (its heartbeats, as they reach the robot) around the cut
    recorder_before: dict[str, int] = field(default_factory=dict)
    recorder_after: dict[str, int] = field(default_factory=dict)


@dataclass
class Run:
    cuts: list[Cut]
    states: list[dict[str, Any]]
    cmds: list[dict[str, Any]]
    exit_codes: dict[str, int]
    logs: dict[str, list[str]]

    def tail(self) -> str:
        return "\n".join(f"--- {k}\n" + "".join(v[-40:]) for k, v in self.logs.items())


def _fresh(c: dict[str, Any]) -> bool:
    """A command still valid when it reached the robot."""
    return c["t"] <= c["deadline"]


def _moving(s: dict[str, Any]) -> bool:
    return s["belt"] != [0.0, 0.0]


def _wait_resumed(split: Split, after_ns: int, timeout_s: float) -> bool:
    """Until a fresh command sent after `after_ns` reached the robot and a later hand state
    shows the belts turning."""
    obs = split.obs
    assert obs is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with obs.lock:
            first = next((c["t"] for c in obs.cmds if c["stamp"] > after_ns and _fresh(c)), None)
            moving = first is not None and any(_moving(s) for s in obs.states if s["stamp"] > first)
        if moving:
            return True
        time.sleep(0.1)
    return False


@pytest.fixture(scope="module")
def run() -> Run:
    why = netns_unavailable()
    if why:
        pytest.skip(why)
    cuts = [Cut(SHORT_CUT_S), Cut(LONG_CUT_S)]
    with tempfile.TemporaryDirectory(prefix="beltgrip-netns-test-") as tmp, Link() as link:
        # no compression: the recorder keeps up on a shared 2-core machine (zstd of 1.2 MB
        # frames at 43 Hz does not), and the recording is not what is compressed here
        split = Split(Path(tmp), link, {"compression": "none"})
        with split:
            assert split.wait_flowing(120), split.tail()
            obs = split.obs
            assert obs is not None
            for cut in cuts:
                time.sleep(3.0)  # a steady loop, and fresh recorder heartbeats, before each cut
                with obs.lock:
                    cut.recorder_before = dict(obs.status.get("recorder", {}))
                cut.down_ns = time.time_ns()
                link.set_up(False)
                time.sleep(cut.seconds)
                link.set_up(True)
                cut.up_ns = time.time_ns()
                cut.resumed = _wait_resumed(split, cut.up_ns, 60.0)
                time.sleep(3.0)  # the recorder's heartbeats after the gap
                with obs.lock:
                    cut.recorder_after = dict(obs.status.get("recorder", {}))
            exit_codes = split.close()
            with obs.lock:
                result = Run(cuts, list(obs.states), list(obs.cmds), exit_codes, split.logs)
    if os.environ.get("BELTGRIP_NETNS_DUMP"):  # the raw observations, for a post-mortem
        Path(os.environ["BELTGRIP_NETNS_DUMP"]).write_text(json.dumps(asdict(result)))
    return result


def _during(run: Run, cut: Cut, stopped: bool = True) -> list[dict[str, Any]]:
    """Hand states read by the bridge while the link was down, from the hold on (the last
    command's validity and two bridge cycles after the cut) and, with `stopped`, from
    when the motors have stopped (STOP_NS later)."""
    start = cut.down_ns + VALIDITY_NS + 2 * CYCLE_NS + (STOP_NS if stopped else 0)
    return [s for s in run.states if start <= s["stamp"] <= cut.up_ns]


def _width(s: dict[str, Any]) -> float:
    return s["finger"][1] - s["finger"][0]


@pytest.mark.parametrize("k", [pytest.param(0, id="2s"), pytest.param(1, id="beyond-lease")])
def test_the_hand_holds_while_the_link_is_down(run: Run, k: int) -> None:
    cut = run.cuts[k]
    before = [s for s in run.states if s["stamp"] <= cut.down_ns]
    held = _during(run, cut)
    # the bridge read the motors all along (its stamps cover the cut, whenever they arrived)
    assert len(held) > cut.seconds * 50, (len(held), run.tail())
    assert not any(_moving(s) for s in held), [s for s in held if _moving(s)][:3]
    assert all(s["torque"] for s in held)
    # Fingers do not open once the hold has begun. The last command may move them for its
    # validity, and a finger still moving then (opening at up to full speed, if that
    # command opened the grip) stops at most STOP_MM further on: so while the motors stop
    # the width grows by at most both fingers' stopping distance, and once they have
    # stopped at most by the finger servo's sag at the grip force, plus an encoder pulse
    # (as in tests/test_deploy_two_machines.py). Judged from the hold's first cycle, a cut
    # during an opening read as the fingers opening by 0.15 mm, or as belts still turning
    # (once in ten runs of the 2 s cut, 2026-12-24, and the long cut's "known defect").
    grip_ma = [max(abs(s["current"][j]) for s in before[-10:]) for j in (0, 1)]
    relax = sum(grip_ma) * SAG_MM_PER_MA + 0.002
    stopping = _during(run, cut, stopped=False)
    assert max(_width(s) for s in stopping) <= _width(stopping[0]) + 2 * STOP_MM + relax
    assert max(_width(s) for s in held) <= _width(held[0]) + relax, held[0]


@pytest.mark.parametrize("k", [0, 1], ids=["2s", "beyond-lease"])
def test_the_loop_resumes_after_restore_without_a_restart(run: Run, k: int) -> None:
    """Belts turning again on a fresh command after each cut, the lease's too. (Until
    2026-12-24 the long cut was marked a known defect, "the loop does not always resume":
    the controller then had a one-revolution goal, and a cut late in the revolution came
    back to goal_reached with the belts still, in 4 of 10 runs; the bus had resumed in
    every one. The workstation's controller now turns until stopped, bench/netns.py.)"""
    cut = run.cuts[k]
    assert cut.resumed, run.tail()
    # the same processes: every node started once, none exited before the stop
    for side, lines in run.logs.items():
        started = re.findall(r"\[launch\] started (\S+)", "".join(lines))
        assert len(started) == len(set(started)), (side, started)
        assert not any("exited with code" in line for line in lines), run.tail()
    assert run.exit_codes["robot"] == 0, run.tail()
    assert run.exit_codes["workstation"] == 0, run.tail()


@pytest.mark.parametrize("k", [0, 1], ids=["2s", "beyond-lease"])
def test_nothing_queued_during_the_cut_drives_the_motors_late(run: Run, k: int) -> None:
    """Commands made before or during the cut and delivered after the restore are past
    their validity: the belts stay at 0 until the first command valid on arrival."""
    cut = run.cuts[k]
    first = next(c["t"] for c in run.cmds if c["t"] > cut.up_ns and _fresh(c))
    # the observer sees a command a little after the bridge does: stop the window early
    window = [s for s in run.states if cut.down_ns + VALIDITY_NS + 2 * CYCLE_NS < s["stamp"]]
    window = [s for s in window if s["stamp"] < first - 5 * CYCLE_NS]
    stale = [c for c in run.cmds if cut.up_ns < c["t"] < first]
    assert not any(_moving(s) for s in window), (len(stale), [s for s in window if _moving(s)])


def test_the_recorder_counts_the_2s_gap_as_a_loss(run: Run) -> None:
    cut = run.cuts[0]
    key = "lost:hand0/camera/color"
    assert cut.recorder_after.get(key, 0) > cut.recorder_before.get(key, 0), cut
