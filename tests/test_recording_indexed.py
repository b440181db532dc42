"""The indexed read of an intact file gives what the tolerant pass gives; damage still counts.

`McapFile` reads an intact file through its summary and chunk indexes and anything else
through the tolerant pass. These tests pin that the two paths agree (the same `info`
report, the same filtered messages) and that damage is still found: a corrupt chunk in a
file with an intact tail is reported identically, and a file whose index is unusable
(truncated, a chunk header overwritten) is read tolerantly.
"""

from __future__ import annotations

from pathlib import Path

import mcap.reader
import pytest
from test_recording_data import session

from beltgrip.recording import reader
from beltgrip.recording.mcap_writer import WriterOptions
from beltgrip.recording.reader import McapFile, TopicFilter
from beltgrip.recording.recorder import Recorder, RecorderOptions
from beltgrip.recording.tools import info


@pytest.fixture
def good(tmp_path: Path) -> Path:
    path = tmp_path / "good.mcap"
    # no CPU share: in this process it would count the test's own CPU, and store chunks
    opts = RecorderOptions(writer=WriterOptions(chunk_size_bytes=3000), cpu_share=None)
    rec = Recorder(path, options=opts)
    for m in session(60):
        rec.receive(*m)
    rec.close()
    return path


def _chunks(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        idx = mcap.reader.make_reader(f).get_summary().chunk_indexes
    return [(c.chunk_start_offset, c.chunk_length) for c in idx]


def _read(path: Path, keep: TopicFilter | None = None) -> tuple[bool, list[tuple], dict]:
    with McapFile(path) as f:
        msgs = [
            (m.channel, m.log_time, m.publish_time, m.sequence, m.data) for m in f.messages(keep)
        ]
        rep = f.report
        state = {
            "chunks": (rep.chunks_ok, rep.chunks_bad, rep.bytes_unreadable, rep.complete),
            "problems": list(rep.problems),
            "metadata": list(f.metadata),
            "channels": dict(f.channels),
            "header": (f.profile, f.library),
        }
        return f.indexed, msgs, state


def _both(path: Path, monkeypatch: pytest.MonkeyPatch, keep: TopicFilter | None = None):
    indexed = _read(path, keep)
    with monkeypatch.context() as m:
        m.setattr(reader.McapFile, "_read_index", lambda self: None)
        tolerant = _read(path, keep)
    assert not tolerant[0]
    return indexed, tolerant


def test_info_on_an_intact_file_is_the_same_through_the_index(good, monkeypatch) -> None:
    with McapFile(good) as f:
        assert f.indexed  # the intact file takes the indexed path
    via_index = info(good)
    with monkeypatch.context() as m:
        m.setattr(reader.McapFile, "_read_index", lambda self: None)
        via_pass = info(good)
    assert via_index.to_dict() == via_pass.to_dict()
    assert via_index.text() == via_pass.text()
    assert via_index.recorder_counts and via_index.start_meta and via_index.stop_meta
    assert not via_index.damaged


@pytest.mark.parametrize("topics", [None, ["hand.state"], ["camera.*", "control.command"]])
def test_messages_are_the_same_through_the_index(good, monkeypatch, topics) -> None:
    keep = None if topics is None else TopicFilter(topics)
    (ix, im, ist), (_, tm, tst) = _both(good, monkeypatch, keep)
    assert ix and im == tm and len(im) > 0
    if keep is not None:
        # A filtered indexed read skips the chunks that hold none of the topics, and its
        # report describes the chunks it read (McapFile._indexed_messages): fewer or as
        # many as the pass, none bad. Which chunks hold a topic depends on the messages'
        # sizes (the hand state's two delay fields moved one chunk's last hand state out).
        (ok, bad, lost, complete), (t_ok, t_bad, t_lost, t_complete) = (
            ist.pop("chunks"),
            tst.pop("chunks"),
        )
        assert 0 < ok <= t_ok and bad == t_bad == 0 and lost == t_lost == 0
        assert complete == t_complete
    assert ist == tst


def test_a_filtered_read_skips_chunks_without_the_topic(good, tmp_path: Path) -> None:
    # a recording where one topic lives in few chunks: only those chunks are decoded
    path = tmp_path / "rare.mcap"
    # no CPU share: in this process it would count the test's own CPU, and store chunks
    opts = RecorderOptions(writer=WriterOptions(chunk_size_bytes=3000), cpu_share=None)
    rec = Recorder(path, options=opts)
    for i, m in enumerate(session(60)):
        if i > 10 and m[0].endswith("/hand/state"):
            continue  # hand.state only at the start
        rec.receive(*m)
    rec.close()
    with McapFile(path) as f:
        got = list(f.messages(TopicFilter(["hand.state"])))
        assert f.indexed and len(got) == 4
        assert 0 < f.report.chunks_ok < len(_chunks(path))


def test_a_corrupt_chunk_under_an_intact_tail_is_reported_the_same(
    good, tmp_path: Path, monkeypatch
) -> None:
    start, length = _chunks(good)[1]
    data = bytearray(good.read_bytes())
    data[start + length - 10] ^= 0xFF  # inside the compressed data of chunk 2
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    (ix, im, ist), (_, tm, tst) = _both(bad, monkeypatch)
    assert ix  # the tail is intact, so the index is used ...
    assert ist["chunks"][1] == 1 and ist == tst and im == tm  # ... and the damage is found
    assert info(bad).damaged


def test_a_damaged_index_or_tail_goes_through_the_tolerant_pass(good, tmp_path: Path) -> None:
    start, length = _chunks(good)[1]
    data = bytearray(good.read_bytes())
    data[start] = 0x7E  # the chunk's opcode: the index now points at no chunk
    header = tmp_path / "header.mcap"
    header.write_bytes(bytes(data))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[: start + length // 2])  # no footer, no summary
    for path in (header, cut):
        with McapFile(path) as f:
            assert not f.indexed
            list(f.messages())
            assert f.report.problems
        assert info(path).damaged
