"""The recorder's files, read back by the `mcap` package and `msgpack` alone."""

from __future__ import annotations

import json
from pathlib import Path

import mcap.reader
import msgpack
import pytest
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from test_recording_data import hand_state, image, session

from beltgrip.recording.mcap_writer import WRITE_SLICE_BYTES, WriterError, WriterOptions
from beltgrip.recording.recorder import (
    STORED_BEHIND,
    STORED_OVER_SHARE,
    Recorder,
    RecorderOptions,
    split_path,
)
from beltgrip.schemas import topics


def _record(path: Path, msgs, **opts) -> object:
    """Record `msgs`; with no CPU share unless one is given: in this process the share
    would count the test's own CPU, which the recorder node's process does not have."""
    rec = Recorder(path, options=RecorderOptions(**{"cpu_share": None, **opts}))
    for key, data, t in msgs:
        rec.receive(key, data, t)
    return rec.close()


def _stream(path: Path):
    with open(path, "rb") as f:
        return list(StreamReader(f, validate_crcs=True).records)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_independent_reader_gets_every_message_intact(tmp_path: Path, compression: str) -> None:
    msgs = session(40)
    path = tmp_path / "s.mcap"
    summary = _record(
        path, msgs, writer=WriterOptions(compression=compression, chunk_size_bytes=2000)
    )
    assert summary.error == ""
    records = _stream(path)
    schemas = {r.id: r for r in records if isinstance(r, Schema)}
    channels = {r.id: r for r in records if isinstance(r, Channel)}
    got = [r for r in records if isinstance(r, Message)]
    assert [(channels[m.channel_id].topic, m.data, m.log_time) for m in got] == msgs
    for m in got:
        ch = channels[m.channel_id]
        assert ch.message_encoding == "msgpack"
        sc = schemas[ch.schema_id]
        assert sc.encoding == "jsonschema"
        t = topics.topic_of_key(ch.topic)
        assert sc.name == t.type.schema_name()
        assert json.loads(sc.data) == json.loads(
            json.dumps(
                __import__("beltgrip.schemas.codec", fromlist=["json_schema"]).json_schema(t.type)
            )
        )
        doc = msgpack.unpackb(m.data)
        assert m.publish_time == doc["header"]["stamp_ns"]
        assert m.sequence == doc["header"]["seq"]
    # more than one chunk was written, and the indexed (seeking) reader agrees
    with open(path, "rb") as f:
        r = mcap.reader.make_reader(f)
        stats = r.get_summary().statistics
        assert stats.message_count == len(msgs) and stats.chunk_count > 1
        assert [m.data for _, _, m in r.iter_messages(log_time_order=False)] == [
            d for _, d, _ in msgs
        ]


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_a_chunk_written_in_slices_reads_back_whole(tmp_path: Path, compression: str) -> None:
    """A chunk larger than WRITE_SLICE_BYTES goes to the file in several writes; the
    mcap package's readers (CRCs checked) get every byte back."""
    w, h = 848, 480  # 1.2 MB a frame: a 4 MiB chunk holds three
    msgs = [(topics.key("camera.color"), image(k, w, h), 10 + k) for k in range(7)]
    path = tmp_path / "s.mcap"
    opts = WriterOptions(compression=compression, chunk_size_bytes=4 * 1024 * 1024)
    assert opts.chunk_size_bytes > 4 * WRITE_SLICE_BYTES
    assert _record(path, msgs, writer=opts).error == ""
    assert [m.data for m in _stream(path) if isinstance(m, Message)] == [d for _, d, _ in msgs]
    with open(path, "rb") as f:
        r = mcap.reader.make_reader(f)
        assert r.get_summary().statistics.chunk_count >= 2
        got = [m.data for _, _, m in r.iter_messages(log_time_order=False)]
    assert got == [d for _, d, _ in msgs]


def test_metadata_has_provenance_and_counts(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    key = topics.key("hand.state")
    msgs = [(key, hand_state(s), 1000 + s) for s in (0, 1, 2, 5, 6, 4)]
    _record(path, msgs)
    meta = {r.name: r.metadata for r in _stream(path) if isinstance(r, Metadata)}
    start, stop = meta["beltgrip"], meta["beltgrip.stop"]
    assert "[geometry]" in start["hand_toml"]
    assert start["git_revision"] and start["project_version"] and start["start_wall_time"]
    assert int(stop["stop_wall_time_ns"]) >= int(start["start_wall_time_ns"])
    counts = json.loads(stop["counts"])[key]
    assert counts["received"] == counts["written"] == 6
    assert counts["seq_gaps"] == 2  # 3 and 4 missing between 2 and 5
    assert counts["seq_backwards"] == 1  # 4 after 6


def test_undecodable_and_unknown_keys_are_still_recorded(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    msgs = [
        (topics.key("hand.state"), b"\x01\x02not msgpack", 5),
        ("hand0/something/else", hand_state(3), 6),
    ]
    s = _record(path, msgs)
    got = [r for r in _stream(path) if isinstance(r, Message)]
    assert [m.data for m in got] == [d for _, d, _ in msgs]
    assert s.stats[topics.key("hand.state")].undecodable == 1
    chans = {r.topic: r for r in _stream(path) if isinstance(r, Channel)}
    assert chans["hand0/something/else"].schema_id == 0


def test_old_chunk_is_on_disk_while_recording(tmp_path: Path) -> None:
    """A chunk is written once it is chunk_duration old, not only when full: a crash
    then loses at most that much of a slow topic."""
    from helpers import wait_until

    path = tmp_path / "s.mcap"
    rec = Recorder(path, options=RecorderOptions(writer=WriterOptions(chunk_duration_s=0.1)))
    try:
        rec.receive(topics.key("hand.state"), hand_state(0))

        def on_disk() -> bool:
            data = path.read_bytes()
            return hand_state(0) in _raw_chunks(data)

        assert wait_until(on_disk, 10)
    finally:
        rec.close()


def _raw_chunks(data: bytes) -> bytes:
    from io import BytesIO

    out = b""
    try:
        for r in StreamReader(BytesIO(data), validate_crcs=True).records:
            if isinstance(r, Message):
                out += r.data
    except Exception:  # the file is unfinished: what was read so far is what counts
        pass
    return out


def test_split_by_size_gives_valid_files_holding_everything(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    msgs = [(topics.key("camera.color"), image(i, 64, 32), 1000 + i) for i in range(60)]
    opts = WriterOptions(chunk_size_bytes=20_000, compression="none")
    s = _record(path, msgs, split_bytes=60_000, writer=opts)
    assert len(s.files) > 1 and s.files[0] == split_path(path, 0)
    datas = []
    for f in s.files:
        datas += [r.data for r in _stream(f) if isinstance(r, Message)]
    assert datas == [d for _, d, _ in msgs]


def test_bad_options_are_named() -> None:
    with pytest.raises(WriterError, match="compression"):
        WriterOptions(compression="gzip")  # type: ignore[arg-type]
    with pytest.raises(WriterError, match="chunk_duration_s"):
        WriterOptions(chunk_duration_s=0)
    with pytest.raises(WriterError, match="zstd_hash_log"):
        WriterOptions(zstd_hash_log=3)
    with pytest.raises(WriterError, match="split_bytes"):
        RecorderOptions(split_bytes=0)


def test_unwritable_path_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(WriterError, match="cannot create"):
        Recorder(tmp_path / "no" / "such" / "dir" / "x.mcap")


def test_drop_mode_counts_what_it_drops(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "s.mcap", options=RecorderOptions(queue_bytes=1, on_full="drop"))
    # the writer thread may take some before the queue fills: whatever it did not take
    # is counted as dropped, and received == written + dropped
    for i in range(200):
        rec.receive(topics.key("camera.color"), image(i))
    s = rec.close()
    st = s.stats[topics.key("camera.color")]
    assert st.received == 200 and st.written + st.dropped == 200
    assert st.lost == st.dropped


def test_queued_messages_are_not_counted_as_lost_while_recording() -> None:
    from beltgrip.recording.recorder import TopicStats

    s = TopicStats(received=10, written=7, dropped=1, seq_gaps=2)
    assert (s.lost, s.pending, s.lost_at_close) == (3, 2, 5)


def test_a_recorder_behind_stores_chunks_uncompressed_and_loses_nothing(tmp_path: Path) -> None:
    """Behind by more than spill_bytes, chunks go to disk as they are (the disk is far
    faster than the compressor) instead of the queue filling up and dropping: every
    message is read back intact, from chunks marked uncompressed."""
    msgs = session(60)
    behind = tmp_path / "behind.mcap"
    small = {"writer": WriterOptions(compression="zstd", chunk_size_bytes=2000)}
    summary = _record(behind, msgs, spill_bytes=1, **small)  # always "behind"
    assert summary.error == "" and summary.uncompressed_chunks > 0
    assert summary.stored_chunks == {STORED_BEHIND: summary.uncompressed_chunks}
    assert any("stored uncompressed to catch up" in line for line in summary.lines())
    with open(behind, "rb") as f:
        reader = mcap.reader.make_reader(f)
        chunks = [c.compression for c in reader.get_summary().chunk_indexes]
        got = [(ch.topic, m.data, m.log_time) for _, ch, m in reader.iter_messages()]
    assert got == msgs
    assert chunks.count("") == summary.uncompressed_chunks == len(chunks)

    on_time = tmp_path / "on_time.mcap"
    summary = _record(on_time, msgs, **small)
    assert summary.uncompressed_chunks == 0
    with open(on_time, "rb") as f:
        reader = mcap.reader.make_reader(f)
        assert {c.compression for c in reader.get_summary().chunk_indexes} == {"zstd"}


def _chunk_compressions(path: Path) -> list[str]:
    with open(path, "rb") as f:
        return [c.compression for c in mcap.reader.make_reader(f).get_summary().chunk_indexes]


def test_a_recorder_over_its_cpu_share_stores_chunks_and_loses_nothing(tmp_path: Path) -> None:
    """Over its share of a core, the recorder stores chunks as they are (counted apart
    from the chunks stored to catch up, and named in the summary with the tool that
    compresses afterwards); within it, it compresses. Every message is read back either
    way."""
    msgs = session(60)
    small = {"writer": WriterOptions(compression="zstd", chunk_size_bytes=2000)}
    over = tmp_path / "over.mcap"
    summary = _record(over, msgs, cpu_share=1e-9, **small)  # spent at once
    n = summary.uncompressed_chunks
    assert summary.error == "" and n == len(_chunk_compressions(over)) > 1
    assert summary.stored_chunks == {STORED_OVER_SHARE: n}
    assert any("`beltgrip compress`" in line for line in summary.lines())
    with open(over, "rb") as f:
        got = [
            (ch.topic, m.data, m.log_time)
            for _, ch, m in mcap.reader.make_reader(f).iter_messages()
        ]
    assert got == msgs

    within = tmp_path / "within.mcap"
    summary = _record(within, msgs, cpu_share=1e6, **small)  # far more than any machine has
    assert summary.stored_chunks == {} and set(_chunk_compressions(within)) == {"zstd"}
