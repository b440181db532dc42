"""`beltgrip regress` on the reference sessions in recordings/ (and any real ones there):
they reproduce, and a change of the controller's behaviour is reported as a regression."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from beltgrip.commands import regress as cmd
from beltgrip.control import equations
from beltgrip.recording.regress import regress_file
from beltgrip.schemas.codec import decode
from beltgrip.schemas.messages import HandCommand, ObjectObservation

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"
SESSIONS = sorted(RECORDINGS.glob("*.mcap"))


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    rc = cmd.main(parser.parse_args(argv))
    return rc, capsys.readouterr().out


def smallest() -> Path:
    return min(SESSIONS, key=lambda p: p.stat().st_size)


def predicting() -> Path:
    """The session whose method uses eq. (1)-(3)'s prediction (Method A's success):
    Method B (the other two) never calls eq. (1), so a change there cannot show in them."""
    return RECORDINGS / "success.mcap"


def test_reference_sessions_exist_and_are_small() -> None:
    names = {p.stem for p in SESSIONS}
    assert {"success", "drop", "perception_loss"} <= names
    assert sum(p.stat().st_size for p in RECORDINGS.iterdir() if p.is_file()) < 20e6


def test_regress_reproduces_every_recording(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out = _run([str(RECORDINGS), "--json"], capsys)
    reports = json.loads(out)
    assert len(reports) == len(SESSIONS)
    for rep in reports:
        for topic in ("perception.object", "control.command", "control.state"):
            t = rep["topics"][topic]
            # every recorded message was reproduced with the same bytes
            assert t["identical"] == t["recorded"] > 0, (rep["file"], topic, t)
    assert rc == 0, out


def test_the_perception_loss_session_loses_and_finds_the_object() -> None:
    """The session is what the README says: not found in the middle, found around it."""
    from beltgrip.recording.reader import TopicFilter, open_recording

    with open_recording(RECORDINGS / "perception_loss.mcap") as f:
        found = [
            decode(ObjectObservation, m.data).found
            for m in f.messages(TopicFilter(["perception.object"]))
        ]
        phases = [
            decode(HandCommand, m.data).phase for m in f.messages(TopicFilter(["control.command"]))
        ]
    lost = [i for i, ok in enumerate(found) if not ok]
    assert lost and found[0] and found[-1] and 0 < lost[0] < lost[-1] < len(found) - 1
    assert "lost_object" in phases


def test_a_changed_gain_is_a_regression(capsys: pytest.CaptureFixture[str]) -> None:
    f = smallest()
    rc, out = _run([str(f), "--set", "controller.K_b_pos=0.12", "--json"], capsys)
    rep = json.loads(out)[0]
    assert rc == 1
    assert rep["regressed"]
    cmd_t = rep["topics"]["control.command"]
    assert cmd_t["differ"] > 0 and any("belt_vel_mm_s" in k for k in cmd_t["fields"])
    # perception's parameters were not touched: its outputs still match
    obs = rep["topics"]["perception.object"]
    assert obs["identical"] == obs["recorded"]


def test_a_changed_equation_is_a_regression(monkeypatch: pytest.MonkeyPatch) -> None:
    """A code change (not a parameter): eq. (1)'s radius 1 % larger."""
    orig = equations.eq1_radius_mm
    monkeypatch.setattr(equations, "eq1_radius_mm", lambda *a: 1.01 * orig(*a))
    rep = regress_file(predicting())
    assert rep.regressed
    assert rep.topics["control.command"].differ > 0
    assert "REGRESSION" in rep.text()


def test_atol_admits_small_float_differences(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tolerance is a real tolerance: 1e-9 relative noise on eq. (1)'s radius fails
    exactly and passes with --atol 1e-3 (the noise grows to ~5e-5 rad in phi: some of the
    contact geometry amplifies it, which is why the default is exact, not "small")."""
    orig = equations.eq1_radius_mm
    monkeypatch.setattr(equations, "eq1_radius_mm", lambda *a: orig(*a) * (1 + 1e-9))
    from beltgrip.recording.regress_compare import Tolerances

    exact = regress_file(predicting())
    loose = regress_file(predicting(), Tolerances(atol=1e-3))
    assert exact.regressed
    assert not loose.regressed and loose.topics["control.command"].within_tol > 0


def test_the_processes_over_the_bus_reproduce_the_recording() -> None:
    """--bus: the recorded inputs through the perception and controller *processes* and
    Zenoh (replayer in lock-step): observations, commands and controller states come back
    with the recorded bytes (the controller pairs each frame with a hand state at least as
    new as it, and its watchdog never answers a frame, so the bus adds no freedom)."""
    from beltgrip.recording.regress_bus import regress_over_bus

    rep = regress_over_bus(smallest(), timeout_s=60.0)
    assert not rep.regressed, rep.text()
    for topic in ("perception.object", "control.command", "control.state"):
        t = rep.topics[topic]
        assert t.identical == t.recorded > 0, rep.text()
