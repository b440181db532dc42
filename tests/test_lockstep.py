"""One lock-step loop (beltgrip.lockstep): the nodes over Zenoh, `beltgrip eval`'s
in-process trial and `beltgrip regress`'s replay give the same commands, byte for byte."""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest
from test_control_controller import hand_state, observation, rect

from beltgrip.control.controller import ControllerParams
from beltgrip.eval.bus_trial import run_over_bus
from beltgrip.eval.trial import TrialSpec, run_in_process, trial_pipeline, trial_seed
from beltgrip.hand import load_hand
from beltgrip.lockstep import WATCHDOG_PHASE, Answer, ControlStep, StateWait, paired_depth
from beltgrip.pipeline import load_pipeline
from beltgrip.recording.reader import open_recording
from beltgrip.recording.regress import regress_file
from beltgrip.schemas.codec import decode, encode
from beltgrip.schemas.messages import HandCommand, Header, Image

GOAL = 10.0  # the proposed method's eqs. (9)-(10) on a square: ~50 frames, a few seconds
DROP_PROB = 0.1  # a few frames without an image, answered by the previous command


def test_nodes_eval_and_regress_give_the_same_commands(tmp_path: Path) -> None:
    spec = TrialSpec("proposed", "square", "large", 0, trial_seed(0, "square", "large", 0))
    base = load_pipeline("sim.toml")
    sim = msgspec.to_builtins(trial_pipeline(base, spec, goal_deg=GOAL).params["sim"].sim)
    extra = {"sim": {"sim": {**sim, "drop_prob": DROP_PROB}}}
    p = trial_pipeline(base, spec, goal_deg=GOAL, extra=extra)

    answers: list[Answer] = []
    local = run_in_process(p, spec, on_answer=answers.append)
    bus = run_over_bus(p, spec, tmp_path / "bus")
    assert (bus.outcome, bus.frames) == (local.outcome, local.frames)
    assert bus.final_angle_deg == local.final_angle_deg

    rec = tmp_path / "bus" / "recording.mcap"
    with open_recording(rec) as f:
        recorded = [m.data for m in f.messages() if m.channel.topic_name == "control.command"]
    # frame 0 can be answered twice (the simulator's start-up handshake): the first counts
    by_seq: dict[int, bytes] = {}
    for data in recorded:
        by_seq.setdefault(decode(HandCommand, data).header.seq, data)
    assert 30 < len(answers) < local.frames + 1  # dozens of frames, and some dropped
    assert list(by_seq) == [a.cmd.header.seq for a in answers]
    assert all(by_seq[a.cmd.header.seq] == encode(a.cmd) for a in answers)  # eval == nodes

    rep = regress_file(rec)  # regress == nodes, hence == eval
    cmds = rep.topics["control.command"]
    assert cmds.identical == cmds.recorded == len(recorded), rep.text()
    assert not rep.regressed, rep.text()


def test_depth_is_paired_by_seq_only() -> None:
    def img(seq: int) -> Image:
        return Image(Header(seq, seq * 10), 1, 1, "z16", 2, b"\x00\x00")

    assert paired_depth(img(3), img(3)) == img(3)
    assert paired_depth(img(2), img(3)) is None  # a late depth never mixes two instants
    assert paired_depth(None, img(3)) is None


def test_control_step_plans_with_the_newest_state_and_the_frames_own_belts() -> None:
    hand = load_hand()
    params = ControllerParams(method="proposed")
    errors: list[str] = []
    step = ControlStep(params, hand, state_history=8, on_error=errors.append)
    obs = [observation(k, rect(0.3 + 0.012 * k), 0.012 * k) for k in range(3)]
    assert step.answer(obs[0], step.latest)[0].phase == "no_hand_state"
    states = [hand_state(k, b=(-0.1 * k, 0.1 * k), bv=(-5.0, 5.0)) for k in range(3)]
    step.add_state(states[0])
    step.answer(obs[0], step.latest)
    step.add_state(states[1])
    step.add_state(states[2])  # a live bus: the newest state is a frame ahead of frame 1
    assert step.is_current(obs[2]) and step.history.at_frame(obs[1].header) == states[1]
    # the newest state plans, the frame's own (state 1) gives eqs. (9)-(10)'s belts
    ref, newest_only = (ControlStep(params, hand, 8).controller for _ in range(2))
    ref.step(obs[0], states[0])
    newest_only.step(obs[0], states[0])
    want = ref.step(obs[1], states[2], states[1])
    assert step.answer(obs[1], step.latest) == want != newest_only.step(obs[1], states[2])

    def bug(*_: object) -> None:
        raise RuntimeError("boom")

    step.controller.step = bug  # type: ignore[method-assign]
    assert step.answer(obs[2], step.latest)[0].phase == "waiting"  # a bug costs one frame
    assert errors == ["step failed on seq 2: RuntimeError: boom"]

    hold, _ = step.watchdog_hold(obs[1].header)
    assert hold.phase == WATCHDOG_PHASE
    # it answers no new frame, and its deadline counts from the newest stamp known
    assert hold.header.seq == 1 and hold.header.stamp_ns == states[2].header.stamp_ns


def test_state_wait_answers_with_the_frames_state_or_once_it_can_wait_no_more() -> None:
    """The node's rule of when to answer (nodes/controller.py and the dora bench's
    controller both use StateWait): at once when the frame's state is in, else when that
    state comes, when a newer frame overtakes it, or when the wait runs out."""
    step = ControlStep(ControllerParams(method="proposed"), load_hand(), state_history=8)
    wait = StateWait(step, wait_s=0.05)
    obs = [observation(k, rect(0.3), 0.0) for k in range(4)]
    # no state yet at all: answered at once (by a hold), nothing to wait for
    assert wait.observation(obs[0], now=0.0) == [(obs[0], False)]
    assert wait.state(hand_state(0)) == [] and wait.left_s(0.0) is None
    # frame 1 before its state: it waits, and its state releases it
    assert wait.observation(obs[1], now=1.0) == [] and wait.left_s(1.01) == pytest.approx(0.04)
    assert wait.due(now=1.04) == []
    assert wait.state(hand_state(1)) == [(obs[1], False)] and wait.pending is None
    # frame 2 waits; frame 3 overtakes it: 2 is answered first, as it stands
    assert wait.observation(obs[2], now=2.0) == []
    assert wait.observation(obs[3], now=2.01) == [(obs[2], True)]
    # frame 3 waits out its time
    assert wait.due(now=2.05) == [] and wait.due(now=2.07) == [(obs[3], True)]
    assert wait.due(now=3.0) == [] and wait.flush() == []
    # a frame whose state is already in is answered at once
    step.add_state(hand_state(9))
    assert wait.observation(obs[3], now=4.0) == [(obs[3], False)]
