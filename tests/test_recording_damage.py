"""Truncated, corrupted, empty and crashed files: clear errors, and what is complete is kept."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.records import Message
from mcap.stream_reader import StreamReader
from test_recording_data import session

from beltgrip.cli import main as cli
from beltgrip.recording.mcap_writer import WriterOptions
from beltgrip.recording.reader import McapFile, RecordingError, open_recording
from beltgrip.recording.recorder import Recorder, RecorderOptions
from beltgrip.recording.tools import info, recover


@pytest.fixture
def good(tmp_path: Path) -> tuple[Path, list[tuple[str, bytes, int]]]:
    msgs = session(60)
    path = tmp_path / "good.mcap"
    # no CPU share: in this process it would count the test's own CPU, and store chunks
    opts = RecorderOptions(writer=WriterOptions(chunk_size_bytes=3000), cpu_share=None)
    rec = Recorder(path, options=opts)
    for m in msgs:
        rec.receive(*m)
    rec.close()
    return path, msgs


def _chunk_offsets(path: Path) -> list[tuple[int, int]]:
    import mcap.reader

    with open(path, "rb") as f:
        idx = mcap.reader.make_reader(f).get_summary().chunk_indexes
    return [(c.chunk_start_offset, c.chunk_length) for c in idx]


def _independent(path: Path) -> list[bytes]:
    with open(path, "rb") as f:
        return [
            r.data for r in StreamReader(f, validate_crcs=True).records if isinstance(r, Message)
        ]


def test_truncated_file_keeps_every_complete_chunk(good, tmp_path: Path) -> None:
    path, msgs = good
    chunks = _chunk_offsets(path)
    assert len(chunks) >= 4
    start, length = chunks[2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: start + length // 2])  # half of the third chunk
    with McapFile(cut) as f:
        got = [m.data for m in f.messages()]
        assert f.report.truncated_at == start and not f.report.complete
    # exactly the messages of the first two chunks, in order
    assert got == [d for _, d, _ in msgs][: len(got)] and len(got) > 0
    rep = info(cut)
    assert rep.damaged and any("truncated" in p for p in rep.problems)
    out = tmp_path / "rec.mcap"
    r = recover(cut, out)
    assert sum(r.messages.values()) == len(got) and not r.source_complete
    assert _independent(out) == got  # recovered file is valid for the mcap package
    assert not info(out).damaged


def test_corrupted_chunk_is_skipped_and_the_rest_kept(good, tmp_path: Path) -> None:
    path, msgs = good
    start, length = _chunk_offsets(path)[1]
    data = bytearray(path.read_bytes())
    data[start + length - 10] ^= 0xFF  # inside the compressed data of chunk 2
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with McapFile(bad) as f:
        got = [m.data for m in f.messages()]
        assert f.report.chunks_bad == 1 and f.report.complete
    everything = [d for _, d, _ in msgs]
    assert 0 < len(got) < len(everything) and set(got) < set(everything)
    assert got[0] == everything[0] and got[-1] == everything[-1]
    out = tmp_path / "rec.mcap"
    recover(bad, out)
    assert _independent(out) == got


def test_corrupted_record_header_resyncs_at_next_chunk(good, tmp_path: Path) -> None:
    path, msgs = good
    start, _ = _chunk_offsets(path)[1]
    data = bytearray(path.read_bytes())
    data[start] = 0x7E  # the chunk's opcode: the reader no longer knows its length
    data[start + 1 : start + 9] = b"\xff" * 8
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with McapFile(bad) as f:
        got = [m.data for m in f.messages()]
        assert any("invalid record header" in p for p in f.report.problems)
    assert got[-1] == msgs[-1][1]  # everything after the damage was found again


@pytest.mark.parametrize("content", [b"", b"hello world, not mcap", b"\x89MCAP0\r\n"])
def test_empty_or_foreign_files_give_a_clear_error(tmp_path: Path, content: bytes, capsys) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    with pytest.raises(RecordingError, match=str(p)):
        open_recording(p)
    with pytest.raises(RecordingError):
        recover(p, tmp_path / "out.mcap")
    assert cli(["info", str(p)]) in (1, 3)
    assert cli(["recover", str(p), str(tmp_path / "out.mcap")]) == 1
    assert cli(["replay", str(p), "--connect", "tcp/127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert str(p) in err


def test_damaged_file_is_refused_by_strict_readers(good, tmp_path: Path) -> None:
    path, _ = good
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(RecordingError, match="recover"):
        open_recording(cut, allow_damaged=False)
    assert open_recording(cut).report.damaged


CHILD = r"""
import sys, time
from beltgrip.recording.recorder import Recorder, RecorderOptions
from beltgrip.recording.mcap_writer import WriterOptions
from beltgrip.schemas import topics
sys.path.insert(0, sys.argv[2])
from test_recording_data import image
rec = Recorder(sys.argv[1], options=RecorderOptions(writer=WriterOptions(chunk_duration_s=0.5)))
seq = 0
while True:
    t = time.time_ns()
    rec.receive(topics.key("camera.color"), image(seq, 32, 16), t)
    print(seq, t, flush=True)
    seq += 1
    time.sleep(0.01)
"""


def test_sigkill_mid_run_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(Path(__file__).parent)],
        stdout=subprocess.PIPE,
        text=True,
    )
    sent: list[tuple[int, int]] = []
    try:
        t_end = time.monotonic() + 2.5
        while time.monotonic() < t_end:
            line = proc.stdout.readline()  # type: ignore[union-attr]
            if not line:
                break
            s, t = line.split()
            sent.append((int(s), int(t)))
    finally:
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    assert len(sent) > 50, "the recorder child did not run"
    out = tmp_path / "recovered.mcap"
    rep = recover(path, out)
    assert not rep.source_clean_stop
    with McapFile(out) as f:
        kept = {m.sequence for m in f.messages()}
        assert not f.report.damaged
    must_have = {s for s, t in sent if t < kill_ns - 1_000_000_000}
    assert must_have and must_have <= kept
    assert kept <= {s for s, _ in sent}
