"""The recorder on a full disk, and every recording tool on damaged files.

Full disk: the recorder runs in a child process whose file-size limit (RLIMIT_FSIZE, with
SIGXFSZ ignored) makes a write fail part-way through the recording, as a full disk does
(the error is EFBIG "File too large" instead of ENOSPC, the code path is the same: a
write raising OSError). The recorder must stop with a clear error, and the file written so
far must still be readable (every complete chunk) and recoverable, and its count of
messages written must be what a reader gets back.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from test_recording_data import session

from beltgrip.cli import main as cli
from beltgrip.recording.mcap_writer import WriterOptions
from beltgrip.recording.reader import open_recording
from beltgrip.recording.recorder import Recorder, RecorderOptions
from beltgrip.recording.tools import recover
from beltgrip.schemas.codec import decode
from beltgrip.schemas.messages import Image

LIMIT = 3_000_000  # bytes the "disk" takes

CHILD = textwrap.dedent(
    """
    import json, os, resource, signal, sys, time
    from beltgrip.recording.recorder import Recorder, RecorderOptions
    from beltgrip.recording.mcap_writer import WriterOptions
    from beltgrip.schemas import topics
    from beltgrip.schemas.codec import encode
    from beltgrip.schemas.messages import Header, Image
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a killed process
    path, limit = sys.argv[1], int(sys.argv[2])
    opts = WriterOptions(compression="none", chunk_size_bytes=200_000)
    rec = Recorder(path, options=RecorderOptions(writer=opts))
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    rnd = os.urandom(100 * 100 * 3)
    for k in range(100):  # 3 MB of frames: past the limit
        img = Image(header=Header(seq=k, stamp_ns=k * 10**7), width=100, height=100,
                    encoding="bgr8", step=300, data=rnd)
        rec.receive(topics.key("camera.color"), encode(img))
        time.sleep(0.002)
    summary = rec.close()
    st = summary.stats[topics.key("camera.color")]
    print(json.dumps({"error": summary.error, "received": st.received, "written": st.written,
                      "lost": st.lost_at_close, "lines": summary.lines()}))
    """
)


def test_recorder_on_a_full_disk_errors_clearly_and_keeps_what_it_wrote(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    res = subprocess.run(
        [sys.executable, "-c", CHILD, str(path), str(LIMIT)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr  # the recorder itself did not crash
    result = json.loads(res.stdout.strip().splitlines()[-1])
    error = result["error"]
    assert "File too large" in error or "No space" in error, error
    assert path.stat().st_size <= LIMIT
    with open_recording(path) as f:
        msgs = list(f.messages())
        rep = f.report
    assert rep.damaged and rep.chunks_ok >= 5, rep  # complete chunks before the failure
    assert len(msgs) >= 5 * 6, rep  # 200 kB chunks of 30 kB frames
    seqs = [decode(Image, m.data).header.seq for m in msgs]
    assert seqs == list(range(len(seqs)))  # every frame up to the failure, in order
    out = tmp_path / "recovered.mcap"
    recover(path, out)
    with open_recording(out, allow_damaged=False) as f:
        assert len(list(f.messages())) == len(msgs)
    # "written" is what reached the file: the chunk that failed, and any still open, are
    # not, and they are counted lost (before, they were "written": 10 written, 8 kept)
    assert result["written"] == len(msgs), (result, len(msgs))
    assert result["lost"] == result["received"] - len(msgs) > 0, result
    assert any(f"LOST {result['lost']} messages" in line for line in result["lines"]), result


@pytest.fixture(scope="module")
def damaged(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("damaged")
    good = d / "good.mcap"
    opts = RecorderOptions(writer=WriterOptions(chunk_size_bytes=3000), cpu_share=None)
    rec = Recorder(good, options=opts)  # no CPU share: it would count the test's own CPU
    for m in session(60):
        rec.receive(*m)
    rec.close()
    raw = good.read_bytes()
    files = {
        "empty": b"",
        "truncated": raw[: len(raw) // 2],
        "corrupted": raw[:200] + bytes(b ^ 0xA5 for b in raw[200:400]) + raw[400:],
        "foreign": b"PK\x03\x04 a zip file, not a recording",
    }
    out = {}
    for name, content in files.items():
        out[name] = d / f"{name}.mcap"
        out[name].write_bytes(content)
    return out


@pytest.mark.parametrize("kind", ["empty", "truncated", "corrupted", "foreign"])
@pytest.mark.parametrize("verb", ["info", "recover", "export", "replay"])
def test_every_tool_on_a_damaged_file_gives_a_clear_answer(
    damaged: dict[str, Path], kind: str, verb: str, tmp_path: Path, capsys
) -> None:
    p = damaged[kind]
    args = {
        "info": ["info", str(p)],
        "recover": ["recover", str(p), str(tmp_path / "r.mcap")],
        "export": ["export", str(p), str(tmp_path / "e.mcap"), "--format", "foxglove"],
        # port 9 (discard): nothing listens, the file check must come before the bus
        "replay": ["replay", str(p), "--fast", "--connect", "tcp/127.0.0.1:9"],
    }[verb]
    code = cli(args)  # an exception escaping here is the failure this test looks for
    cap = capsys.readouterr()
    err = cap.err
    if kind in ("empty", "foreign"):
        assert code != 0 and str(p) in err, (code, err)  # nothing usable: say which file
    else:
        # damaged but with complete chunks: the tools either work on what is complete
        # (recover, export, info report the damage) or refuse naming the file (replay
        # refuses a damaged file unless told otherwise); never a traceback
        if verb == "info":  # 3: damaged, and what is readable is listed
            text = (cap.out + err).lower()
            assert code == 3 and ("truncat" in text or "unreadable" in text), (code, cap.out)
        else:
            assert code == 0 or str(p) in err, (code, err)
        if verb == "recover" and code == 0:
            with open_recording(tmp_path / "r.mcap", allow_damaged=False) as f:
                assert len(list(f.messages())) > 0
    assert "Traceback" not in err
