"""The replay schedule and player, with a fake clock (no Zenoh)."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import write_pipeline
from test_recording_data import session

from beltgrip.recording.reader import open_recording
from beltgrip.recording.recorder import Recorder
from beltgrip.recording.replay import (
    Player,
    PlayerControl,
    ReplayError,
    ReplayOptions,
    remap_key,
    schedule,
)


@pytest.fixture
def rec(tmp_path: Path):
    msgs = session(20)  # frames every 10 ms: state at +0, image +1 ms, command +5 ms
    path = tmp_path / "s.mcap"
    r = Recorder(path)
    for m in msgs:
        r.receive(*m)
    r.close()
    f = open_recording(path)
    yield f, msgs
    f.close()


def test_pace_follows_log_time_divided_by_rate(rec) -> None:
    f, msgs = rec
    items = list(schedule(f, ReplayOptions(rate=2.0)))
    assert [i.data for i in items] == [d for _, d, _ in msgs]
    t0 = msgs[0][2]
    assert [i.due_s for i in items] == pytest.approx([(t - t0) / 1e9 / 2 for _, _, t in msgs])


def test_filters_offset_duration_and_remap(rec) -> None:
    f, msgs = rec
    opts = ReplayOptions(
        include=("camera.*",), start_offset_s=0.05, duration_s=0.05, target_namespace="hand7"
    )
    items = list(schedule(f, opts))
    assert {i.key for i in items} == {"hand7/camera/color"}
    assert [i.sequence for i in items] == [5, 6, 7, 8, 9]
    assert items[0].due_s == pytest.approx(0.001)  # relative to the offset
    assert remap_key("hand0/nodes/x/status", "hand0", "hand1") == "hand1/nodes/x/status"
    assert remap_key("other/key", "hand0", "hand1") == "other/key"


def test_loop_repeats_after_one_period(rec) -> None:
    f, msgs = rec
    opts = ReplayOptions(include=("hand.state",), loop=True)
    it = schedule(f, opts)
    items = [next(it) for _ in range(40)]
    assert [i.loop_index for i in items] == [0] * 20 + [1] * 20
    assert items[20].due_s == pytest.approx(0.2)  # 20 frames of 10 ms


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, d: float) -> None:
        self.t += d


def test_player_publishes_on_time(rec) -> None:
    f, _ = rec
    clock = FakeClock()
    sent: list[tuple[float, int]] = []
    opts = ReplayOptions(include=("hand.state",))
    p = Player(
        schedule(f, opts),
        opts,
        lambda i: sent.append((clock.t - 100.0, i.sequence)),
        clock=clock,
        sleep=clock.sleep,
    )
    stats = p.run()
    assert stats.published == 20
    assert [s for _, s in sent] == list(range(20))
    assert [t for t, _ in sent] == pytest.approx([0.01 * i for i in range(20)], abs=1e-6)


def test_lockstep_waits_for_each_answer(rec) -> None:
    f, _ = rec
    opts = ReplayOptions(mode="lockstep", include=("camera.color", "hand.state"))
    log: list[str] = []

    def wait_answer(seq: int, timeout: float) -> bool:
        log.append(f"wait {seq}")
        return seq != 3  # frame 3 is never answered: a counted timeout

    p = Player(
        schedule(f, opts), opts, lambda i: log.append(f"{i.topic} {i.sequence}"), wait_answer
    )
    stats = p.run()
    assert log[:6] == [
        "hand.state 0",
        "camera.color 0",
        "wait 0",
        "hand.state 1",
        "camera.color 1",
        "wait 1",
    ]
    assert stats.triggers == 20 and stats.answered == 19 and stats.answer_timeouts == 1


def test_pause_and_single_step(rec) -> None:
    """Paused from the start, the player publishes nothing until stepped, one item per
    step, and all the rest once resumed. The control is scripted on the player's own
    waits (it waits only while paused), so the test needs no thread and no clock."""
    f, _ = rec
    sent: list[int] = []
    at_wait: list[int] = []  # len(sent) each time the player waited, paused

    class Scripted(PlayerControl):
        def wait(self, timeout_s: float) -> None:
            at_wait.append(len(sent))
            # a spurious wake-up, two single steps, then resume
            [lambda: None, self.step, self.step, self.toggle][len(at_wait) - 1]()

    ctl = Scripted()
    ctl.toggle()  # paused from the start
    opts = ReplayOptions(mode="fast", include=("hand.state",))
    Player(schedule(f, opts), opts, lambda i: sent.append(i.sequence), control=ctl).run()
    assert at_wait == [0, 0, 1, 2]
    assert sent == list(range(20))


def test_bad_options_are_named() -> None:
    with pytest.raises(ReplayError, match="rate"):
        ReplayOptions(rate=0)
    with pytest.raises(KeyError, match="unknown topic"):
        ReplayOptions(mode="lockstep", answer="no.such")


def _replay_onto_a_bus(tmp_path: Path, *options: str) -> tuple[int, str, set[str]]:
    """`beltgrip replay` of a reference session onto a router; the keys that arrived."""
    import subprocess
    import sys
    import threading

    from helpers import client_session, endpoint, launch, stop_launch, wait_until

    pipeline, port = write_pipeline(tmp_path, {"probe": {"type": "probe"}})
    proc = launch(pipeline)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    keys: set[str] = set()
    if not wait_until(lambda: any("routing on" in x for x in lines), 60):
        stop_launch(proc, lines)
        raise AssertionError(lines)
    bus = client_session(port)
    try:
        bus.declare_subscriber("hand0/**", lambda s: keys.add(str(s.key_expr)))
        argv = [sys.executable, "-m", "beltgrip.cli", "replay", str(REFERENCE), "--fast"]
        r = subprocess.run(
            [*argv, "--duration", "0.3", *options, "--connect", endpoint(port)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        wait_until(lambda: "hand0/camera/color" in keys, 5)
    finally:
        bus.close()
        stop_launch(proc, lines)
    return r.returncode, r.stdout + r.stderr, {k for k in keys if not k.endswith("/status")}


REFERENCE = Path(__file__).resolve().parent.parent / "recordings" / "drop.mcap"


def test_replay_publishes_only_the_inputs_by_default(tmp_path: Path) -> None:
    """Onto a live pipeline, the recorded outputs as well doubled perception.object and
    control.command there ("LOST 192 messages"): by default only the inputs go out, and
    the first line says what is published and what not."""
    rc, out, keys = _replay_onto_a_bus(tmp_path)
    assert rc == 0, out
    assert keys == {"hand0/camera/color", "hand0/camera/info", "hand0/hand/state"}, out
    assert "publishing camera.color, camera.info, hand.state: the recorded inputs" in out
    assert "not published: control.command, control.state" in out, out


def test_replay_all_publishes_the_outputs_too(tmp_path: Path) -> None:
    rc, out, keys = _replay_onto_a_bus(tmp_path, "--all")
    assert rc == 0, out
    assert {"hand0/control/command", "hand0/perception/object"} <= keys, (keys, out)
    assert "every recorded topic (--all)" in out


def test_replay_without_matching_topics_says_what_is_recorded(tmp_path: Path) -> None:
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "replay", str(REFERENCE), "--topic", "nope"]
        + ["--connect", "tcp/127.0.0.1:9"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    assert "no recorded topic matches --topic nope" in r.stderr
    assert "recorded: camera.color" in r.stderr and "Traceback" not in r.stderr


def test_the_replay_default_is_regress_inputs() -> None:
    from beltgrip.commands.replay import INPUTS
    from beltgrip.recording.regress import INPUTS as REGRESS_INPUTS

    assert INPUTS == REGRESS_INPUTS
