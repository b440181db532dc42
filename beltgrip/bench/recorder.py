"""Does the recorder keep up with the camera? 848x480 bgr8 colour + z16 depth at 90 fps.

Feeds `Recorder.receive` from a producer thread at the camera's rate (hand.toml [camera])
for `--seconds`, as the Zenoh subscriber thread would, then reports input MB/s, file
MB/s, losses (received - written), the largest queue, whether the producer was ever
held back, and the recorder's CPU: the process's CPU time less the producer thread's own
(encoding the frames is the camera's work, not the recorder's). Two image contents
bracket reality: `noisy` (a scene plus +-3 levels of sensor noise: compresses like a
real sensor, the hard case) and `flat` (a clean render, as from the simulator). A last
run is unpaced, to show the headroom.

Then `compressions`: the noisy case at 90 fps once per compression in COMPARED, the
measurement the recorder's default (recording/mcap_writer.py, WriterOptions) is chosen by,
beside the recorder's CPU budget (BUDGET_CORE_FRACTION).

    python -m beltgrip.bench.recorder [--seconds 5] [--compression zstd] [--level 1]
        [--hash-log 10]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from beltgrip.hand import load_hand
from beltgrip.recording.mcap_writer import WriterError, WriterOptions
from beltgrip.recording.recorder import DEFAULT_CPU_SHARE, Recorder, RecorderOptions
from beltgrip.schemas import topics
from beltgrip.schemas.codec import encode
from beltgrip.schemas.messages import Header, Image

DEFAULT_COMPRESSION = WriterOptions().compression  # the recorder node's too
DEFAULT_LEVEL = WriterOptions().compression_level
DEFAULT_HASH_LOG = WriterOptions().zstd_hash_log
# (compression, level, zstd hash log) compared; zstd's negative levels are its fast
# modes, hash log 0 is the level's own match-finder table
COMPARED: tuple[tuple[str, int, int], ...] = (
    ("zstd", 3, 0),
    ("zstd", 1, 0),
    ("zstd", 1, 12),
    ("zstd", 1, 10),
    ("zstd", 1, 8),
    ("zstd", -1, 0),
    ("zstd", -5, 0),
    ("lz4", 0, 0),
    ("none", 0, 0),
)
# The recorder may use at most this much of one core at 90 fps colour + depth (issue 20:
# two cores, and the loop's nodes need the rest): the recorder's own default share.
BUDGET_CORE_FRACTION = DEFAULT_CPU_SHARE


def frames(kind: str, w: int, h: int, n: int = 8) -> list[tuple[Image, Image]]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        img = np.full((h, w, 3), 110, np.uint8)
        img[h // 4 : 3 * h // 4, w // 3 + 4 * i : 2 * w // 3 + 4 * i] = (30, 200, 40)
        depth = np.full((h, w), 700, np.uint16)
        depth[h // 4 : 3 * h // 4, w // 3 : 2 * w // 3] = 650
        if kind == "noisy":
            img = (img + rng.integers(-3, 4, img.shape)).clip(0, 255).astype(np.uint8)
            depth = (depth + rng.integers(-5, 6, depth.shape)).astype(np.uint16)
        out.append(
            (
                Image(Header(i, 0), w, h, "bgr8", w * 3, img.tobytes()),
                Image(Header(i, 0), w, h, "z16", w * 2, depth.astype("<u2").tobytes()),
            )
        )
    return out


def run(
    kind: str,
    seconds: float,
    fps: float,
    compression: str,
    paced: bool,
    level: int = DEFAULT_LEVEL,
    hash_log: int = DEFAULT_HASH_LOG,
    cpu_share: float | None = BUDGET_CORE_FRACTION,
) -> dict:
    cam = load_hand().camera
    pool = frames(kind, cam.width, cam.height)
    kc, kd = topics.key("camera.color"), topics.key("camera.depth")
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.mcap"
        opts = WriterOptions(
            compression=compression,  # type: ignore[arg-type]
            compression_level=level,
            zstd_hash_log=hash_log,
        )
        rec = Recorder(path, options=RecorderOptions(writer=opts, cpu_share=cpu_share))
        n = int(seconds * fps)
        late = 0
        producer_cpu_s = 0.0
        cpu0 = os.times()
        t0 = time.monotonic()

        def produce() -> None:
            nonlocal late, producer_cpu_s
            c0 = time.thread_time()
            for seq in range(n):
                due = t0 + seq / fps
                if paced:
                    dt = due - time.monotonic()
                    if dt > 0:
                        time.sleep(dt)
                    elif dt < -1.0 / fps:
                        late += 1
                c, dep = pool[seq % len(pool)]
                stamp = time.time_ns()
                c.header = Header(seq, stamp)
                dep.header = Header(seq, stamp)
                rec.receive(kc, encode(c))
                rec.receive(kd, encode(dep))
            producer_cpu_s = time.thread_time() - c0

        th = threading.Thread(target=produce)
        th.start()
        th.join()
        t_produced = time.monotonic() - t0
        summary = rec.close()
        t_total = time.monotonic() - t0
        cpu1 = os.times()
        size = sum(f.stat().st_size for f in summary.files)
    st = summary.stats
    bytes_in = sum(s.bytes for s in st.values())
    return {
        "images": kind,
        "compression": compression,
        "level": level,
        "zstd_hash_log": hash_log if compression == "zstd" else None,
        "cpu_share": cpu_share,
        "uncompressed_chunks": summary.uncompressed_chunks,
        "stored_chunks": summary.stored_chunks,
        "paced_fps": fps if paced else None,
        "frames": n,
        "seconds_to_produce": round(t_produced, 3),
        "seconds_incl_close": round(t_total, 3),
        "achieved_fps": round(n / t_total, 1),
        "input_MB_s": round(bytes_in / t_total / 1e6, 1),
        "file_MB_s": round(size / t_total / 1e6, 1),
        "compression_ratio": round(bytes_in / size, 2),
        "received": sum(s.received for s in st.values()),
        "written": sum(s.written for s in st.values()),
        "lost": sum(s.lost_at_close for s in st.values()),
        "producer_late_frames": late,
        "producer_blocked": summary.blocked,
        "max_queue_MB": round(summary.max_queue_bytes / 1e6, 1),
        # the recorder's own: the process's CPU less the producer thread's (encoding)
        "cpu_s": round((cpu1.user - cpu0.user) + (cpu1.system - cpu0.system) - producer_cpu_s, 2),
        "producer_cpu_s": round(producer_cpu_s, 2),
        "error": summary.error,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--compression", default=DEFAULT_COMPRESSION, choices=["zstd", "lz4", "none"])
    ap.add_argument("--level", type=int, default=DEFAULT_LEVEL, help="compression level")
    ap.add_argument(
        "--hash-log",
        type=int,
        default=DEFAULT_HASH_LOG,
        help="zstd's match-finder table, log2 entries (0: the level's own)",
    )
    ap.add_argument("--no-compare", action="store_true", help="skip the compression comparison")
    a = ap.parse_args(argv)
    try:  # a bad level or table is named before any run, not in a traceback
        WriterOptions(
            compression=a.compression, compression_level=a.level, zstd_hash_log=a.hash_log
        )
    except WriterError as exc:
        ap.error(str(exc))
    fps = float(load_hand().camera.fps)
    mode = {"level": a.level, "hash_log": a.hash_log}
    results = [
        run("noisy", a.seconds, fps, a.compression, paced=True, **mode),
        run("flat", a.seconds, fps, a.compression, paced=True, **mode),
        run("noisy", a.seconds, fps, a.compression, paced=False, **mode),
    ]
    doc = {"cpu_count": os.cpu_count(), "runs": results}
    if not a.no_compare:
        compared = [
            # each compression's own cost: no share, every chunk compressed
            run("noisy", a.seconds, fps, c, paced=True, level=lv, hash_log=hl, cpu_share=None)
            for c, lv, hl in COMPARED
        ]
        keys = ("compression", "level", "zstd_hash_log", "compression_ratio", "file_MB_s", "lost")
        doc["compressions"] = [
            {k: r[k] for k in keys}
            | {"core_fraction": round(r["cpu_s"] / r["seconds_incl_close"], 3)}
            for r in compared
        ]
        doc["budget_core_fraction"] = BUDGET_CORE_FRACTION
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
