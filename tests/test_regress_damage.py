"""`beltgrip regress` on empty, truncated, corrupted and incomplete files: a clear error,
and with --allow-damaged what is readable is compared."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from beltgrip.commands import regress as cmd
from beltgrip.recording.reader import RecordingError
from beltgrip.recording.recorder import Recorder
from beltgrip.recording.regress import RegressError, regress_file

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"


def _source() -> Path:
    return min(RECORDINGS.glob("*.mcap"), key=lambda p: p.stat().st_size)


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    rc = cmd.main(parser.parse_args(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_empty_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    rc, _, err = _run([str(empty)], capsys)
    assert rc == 2 and "empty file" in err and str(empty) in err


def test_not_a_recording_and_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello, not mcap")
    rc, _, err = _run([str(junk), str(tmp_path / "nope.mcap")], capsys)
    assert rc == 2 and "not an MCAP file" in err and "no such file" in err


def test_truncated_file_refused_then_prefix_compared(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _source().read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    rc, _, err = _run([str(cut)], capsys)
    assert rc == 2 and "damaged recording" in err and "beltgrip recover" in err
    rep = regress_file(cut, allow_damaged=True)
    full = regress_file(_source())
    t = rep.topics["control.command"]
    # the readable prefix is compared and reproduces
    assert not rep.regressed and 0 < t.identical < full.topics["control.command"].identical
    assert any("truncated" in d for d in rep.damage)


def test_corrupted_chunk_compared_up_to_the_damage(tmp_path: Path) -> None:
    data = bytearray(_source().read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(64)  # zero a stretch inside some chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="damaged recording"):
        regress_file(bad)
    rep = regress_file(bad, allow_damaged=True)
    assert rep.stopped_at_damage  # the rest cannot be reproduced across lost frames
    assert "compared up to the damage" in rep.text()
    assert not rep.regressed and rep.topics["control.command"].identical > 0


def test_recording_without_pipeline_text(tmp_path: Path) -> None:
    """A recording made without provenance: the parameters are unknown, so it says so
    (and --pipeline would supply them)."""
    from beltgrip.recording.reader import open_recording

    plain = tmp_path / "plain.mcap"
    rec = Recorder(plain, info={"format_version": "1"})
    with open_recording(_source()) as f:
        for m in f.messages():
            rec.receive(m.channel.topic, m.data, m.log_time)
    rec.close()
    with pytest.raises(RegressError, match="no pipeline text.*--pipeline"):
        regress_file(plain)
    # with the parameters given, it runs (sim.toml's perception and controller defaults)
    rep = regress_file(plain, pipeline="sim.toml")
    assert rep.topics["perception.object"].identical == rep.topics["perception.object"].recorded


def test_recording_without_outputs(tmp_path: Path) -> None:
    from beltgrip.recording.reader import TopicFilter, open_recording

    inputs = tmp_path / "inputs.mcap"
    with open_recording(_source()) as f:
        rec = Recorder(inputs, info=f.meta("beltgrip"))
        for m in f.messages(TopicFilter(["camera.*", "hand.state"])):
            rec.receive(m.channel.topic, m.data, m.log_time)
    rec.close()
    with pytest.raises(RegressError, match="nothing to compare"):
        regress_file(inputs)


def test_bad_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _run([str(_source()), "--set", "sim.seed=3"], capsys)
    assert rc == 2 and "perception.* and controller.*" in err
    rc, _, err = _run([str(_source()), "--set", "controller.K_theta=fast"], capsys)
    assert rc == 2 and "K_theta" in err
    rc, _, err = _run([str(tmp_path)], capsys)
    assert rc == 2 and "no .mcap files" in err
    with pytest.raises(SystemExit):
        _run([str(_source()), "--set", "K_theta"], capsys)
