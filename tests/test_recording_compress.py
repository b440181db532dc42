"""`beltgrip compress`: a recording stored uncompressed (over the recorder's CPU share, or
behind) rewritten smaller, with every message, time, sequence and metadata record kept, as
the `mcap` package's own reader sees them."""

from __future__ import annotations

from pathlib import Path

import mcap.reader
import pytest
from mcap.records import Chunk, Metadata
from mcap.stream_reader import StreamReader
from test_recording_data import session

from beltgrip.cli import main as cli
from beltgrip.recording.mcap_writer import WriterOptions
from beltgrip.recording.recorder import Recorder, RecorderOptions
from beltgrip.recording.tools import info


def _stored(path: Path, n: int = 60) -> Path:
    opts = WriterOptions(compression="none", chunk_size_bytes=3000)  # several chunks
    rec = Recorder(path, options=RecorderOptions(writer=opts))
    for key, data, t in session(n):
        rec.receive(key, data, t)
    rec.close()
    return path


def _contents(path: Path) -> tuple[list[tuple], list[str], list[tuple[str, dict]]]:
    """(messages, chunk compressions, metadata) as the mcap package reads them."""
    with open(path, "rb") as f:
        r = mcap.reader.make_reader(f)
        msgs = [
            (
                ch.topic,
                ch.message_encoding,
                sc.name if sc else "",
                m.data,
                m.log_time,
                m.publish_time,
                m.sequence,
            )
            for sc, ch, m in r.iter_messages()
        ]
        chunks = [c.compression for c in r.get_summary().chunk_indexes]
        meta = [(m.name, dict(m.metadata)) for m in r.iter_metadata()]
    return msgs, chunks, meta


def test_compress_to_a_new_file_keeps_every_message_and_record(tmp_path: Path, capsys) -> None:
    src = _stored(tmp_path / "session.mcap")
    before = src.read_bytes()
    msgs, chunks, meta = _contents(src)
    assert set(chunks) == {""}  # stored
    out = tmp_path / "small.mcap"
    assert cli(["compress", str(src), "-o", str(out), "--level", "3"]) == 0
    said = capsys.readouterr()
    assert "(" in said.out  # the report line with the ratio
    assert f"compress session.mcap [{'#' * 24}] {len(msgs)}/{len(msgs)}" in said.err
    got_msgs, got_chunks, got_meta = _contents(out)
    assert got_msgs == msgs
    assert set(got_chunks) == {"zstd"}
    assert got_meta[: len(meta)] == meta
    assert got_meta[len(meta)][0] == "beltgrip.compress"
    assert got_meta[len(meta)][1]["level"] == "3"
    assert out.stat().st_size < src.stat().st_size
    assert src.read_bytes() == before  # with -o, IN is kept
    a, b = info(src), info(out)
    assert (a.losses, a.clean_stop, a.damaged) == (b.losses, b.clean_stop, b.damaged)
    assert (a.chunks_stored, b.chunks_stored) == (len(chunks), 0)
    assert {k: c.count for k, c in a.channels.items()} == {
        k: c.count for k, c in b.channels.items()
    }


def test_compress_in_place_replaces_each_file(tmp_path: Path) -> None:
    files = [_stored(tmp_path / f"s{i}.mcap", 20 + 10 * i) for i in range(2)]
    msgs = [_contents(f)[0] for f in files]
    sizes = [f.stat().st_size for f in files]
    assert cli(["compress", *map(str, files)]) == 0
    for f, m, size in zip(files, msgs, sizes, strict=True):
        got, chunks, _ = _contents(f)
        assert got == m and set(chunks) == {"zstd"} and f.stat().st_size < size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s0.mcap", "s1.mcap"]  # no temp


def test_a_damaged_file_is_refused_and_left_as_it_was(tmp_path: Path, capsys) -> None:
    good = _stored(tmp_path / "good.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size * 2 // 3])
    before = cut.read_bytes()
    good_msgs = _contents(good)[0]
    assert cli(["compress", str(cut), str(good)]) == 1
    err = capsys.readouterr().err
    assert "cut.mcap" in err and "beltgrip recover" in err
    assert cut.read_bytes() == before
    got, chunks, _ = _contents(good)  # the other file was still done
    assert got == good_msgs and set(chunks) == {"zstd"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap", "good.mcap"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{a}", "{b}", "-o", "{tmp}/out.mcap"], "-o takes one IN"),
        (["{a}", "--level", "0"], "--level must be 1-22"),
        (["{a}", "--level", "23"], "--level must be 1-22"),
        (["{a}", "-o", "{a}"], "OUT is IN"),
    ],
)
def test_bad_arguments_exit_2_and_write_nothing(
    args: list[str], message: str, tmp_path: Path, capsys
) -> None:
    a, b = _stored(tmp_path / "a.mcap", 5), _stored(tmp_path / "b.mcap", 5)
    before = a.read_bytes()
    argv = [x.format(a=a, b=b, tmp=tmp_path) for x in args]
    assert cli(["compress", *argv]) == 2
    assert message in capsys.readouterr().err
    assert a.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap", "b.mcap"]


def test_info_points_a_stored_recording_to_compress(tmp_path: Path, capsys) -> None:
    src = _stored(tmp_path / "session.mcap")
    assert cli(["info", str(src)]) == 0
    assert f"`beltgrip compress {src}`" in capsys.readouterr().out
    assert cli(["compress", str(src)]) == 0
    capsys.readouterr()
    assert cli(["info", str(src)]) == 0
    assert "beltgrip compress" not in capsys.readouterr().out


def _layout(path: Path) -> list[str]:
    """The file's top-level records in order: metadata by name, each run of chunks as one
    "chunks"."""
    out: list[str] = []
    with open(path, "rb") as f:
        for r in StreamReader(f, emit_chunks=True).records:
            if isinstance(r, Metadata):
                out.append(r.name)
            elif isinstance(r, Chunk) and (not out or out[-1] != "chunks"):
                out.append("chunks")
    return out


def test_the_stop_record_stays_after_the_data(tmp_path: Path) -> None:
    """So a compressed copy cut short does not read as closed cleanly, as its source
    would not."""
    src = _stored(tmp_path / "session.mcap")
    assert _layout(src) == ["beltgrip", "chunks", "beltgrip.stop"]
    out = tmp_path / "small.mcap"
    assert cli(["compress", str(src), "-o", str(out)]) == 0
    assert _layout(out) == ["beltgrip", "chunks", "beltgrip.stop", "beltgrip.compress"]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    assert not info(cut).clean_stop


def test_a_compressed_or_empty_file_is_left_as_it_is(tmp_path: Path, capsys) -> None:
    src = _stored(tmp_path / "session.mcap")
    msgs = _contents(src)[0]
    assert cli(["compress", str(src)]) == 0
    capsys.readouterr()
    once = src.read_bytes()
    assert cli(["compress", str(src)]) == 0  # nothing stored any more: nothing to do
    assert "left as it is" in capsys.readouterr().out and src.read_bytes() == once
    assert cli(["compress", str(src), "--force", "--level", "9"]) == 0
    assert src.read_bytes() != once and _contents(src)[0] == msgs

    empty = tmp_path / "empty.mcap"
    Recorder(empty).close()  # a recorder that received nothing
    before = empty.read_bytes()
    assert cli(["compress", str(empty)]) == 0
    assert "no messages" in capsys.readouterr().out and empty.read_bytes() == before


def test_a_missing_input_among_others_reads_none(tmp_path: Path, capsys) -> None:
    a = _stored(tmp_path / "a.mcap", 5)
    before = a.read_bytes()
    assert cli(["compress", str(a), str(tmp_path / "gone.mcap")]) == 2
    assert "gone.mcap: no such file" in capsys.readouterr().err
    assert a.read_bytes() == before


def test_an_output_that_cannot_be_written_keeps_the_input(tmp_path: Path, capsys) -> None:
    a = _stored(tmp_path / "a.mcap", 5)
    before = a.read_bytes()
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli(["compress", str(a), "-o", str(blocker / "out.mcap")]) == 1
    assert "out.mcap: cannot create" in capsys.readouterr().err
    folder = tmp_path / "folder"
    folder.mkdir()
    assert cli(["compress", str(a), "-o", str(folder)]) == 1  # the writer's error, not unlink's
    assert "folder: cannot create" in capsys.readouterr().err
    assert a.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap", "file", "folder"]
