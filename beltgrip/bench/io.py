"""The machine's raw sequential write speed, the ceiling beside the recorder's MB/s.

    python -m beltgrip.bench.io [--mb 256] [--repeats 3] [--dir /tmp]

Writes `--mb` MiB of incompressible bytes in 4 MiB blocks to a fresh file in `--dir` (by
default the temporary folder, where `beltgrip.bench.recorder` writes its files), with
`os.write` and no Python buffering, and times it twice: up to the last `write` returning
(what the page cache absorbs, which is what a recorder without fsync sees for a burst), and
up to `fsync` returning (what the disk sustains). Prints JSON with the median and the best of
`--repeats` runs. Random rather than zero bytes so that a compressing or deduplicating
file system cannot make the figure look faster than the recorder's compressed output would.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

BLOCK = 4 * 1024 * 1024


def write_once(folder: Path, total_bytes: int, block: bytes) -> tuple[float, float]:
    """Seconds to write `total_bytes` (write returned, fsync returned) to a new file."""
    fd, name = tempfile.mkstemp(prefix="beltgrip-io-", suffix=".bin", dir=folder)
    try:
        t0 = time.perf_counter()
        left = total_bytes
        while left > 0:
            n = os.write(fd, block[: min(left, len(block))])
            left -= n
        t_write = time.perf_counter() - t0
        os.fsync(fd)
        t_sync = time.perf_counter() - t0
    finally:
        os.close(fd)
        os.unlink(name)
    return t_write, t_sync


def measure(folder: Path, mb: float = 256.0, repeats: int = 3) -> dict[str, object]:
    """Raw sequential write figures (MB/s, 1 MB = 1e6 bytes, as the recorder reports)."""
    if mb <= 0 or repeats < 1:
        raise ValueError(f"need mb > 0 and repeats >= 1, got mb={mb}, repeats={repeats}")
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder")
    total = int(mb * 1024 * 1024)
    block = os.urandom(BLOCK)
    writes, syncs = [], []
    for _ in range(repeats):
        tw, ts = write_once(folder, total, block)
        writes.append(total / tw / 1e6)
        syncs.append(total / ts / 1e6)
    return {
        "folder": str(folder),
        "bytes_per_run": total,
        "repeats": repeats,
        "block_bytes": BLOCK,
        "write_MB_s_median": round(statistics.median(writes), 1),
        "write_MB_s_best": round(max(writes), 1),
        "write_fsync_MB_s_median": round(statistics.median(syncs), 1),
        "write_fsync_MB_s_best": round(max(syncs), 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=256.0, help="MiB written per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs (median and best reported)")
    ap.add_argument("--dir", default=tempfile.gettempdir(), help="folder to write in")
    a = ap.parse_args(argv)
    try:
        out = measure(Path(a.dir), a.mb, a.repeats)
    except (ValueError, OSError) as exc:
        ap.error(str(exc))
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
