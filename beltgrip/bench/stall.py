"""What does a stalled subscriber cost the publisher and the other subscribers?

Real processes on a loopback Zenoh router (or two routers, as the robot/workstation
split): one publisher of 1.22 MB frames at 44 Hz plus a small 100 Hz topic from the same
loop (as the simulator publishes camera frames and hand state), one healthy subscriber,
and one subscriber that is SIGSTOPped for `--stop-s` (a stuck process: its socket fills,
then the router's queue towards it). For each QoS variant it prints the rates over the
stop window against an equal window just before it, in the same run:

- `pub frames` / `pub small`: puts completed by the publisher (did its loop stall?);
- `healthy frames` / `healthy small`: what the healthy subscriber received;
- `max put gap`: the longest time the publisher's loop stood still;
- `stalled got`: what the stopped subscriber received over the whole run.

    python -m beltgrip.bench.stall [--variants all|NAME,...] [--stop-s 2] [--two-routers]

The figures behind the QoS choices in schemas/topics.py come from this script.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from beltgrip.bus.loopback import free_port
from beltgrip.hand import load_hand

FRAME_HZ = 44.0
SMALL_HZ = 100.0


@dataclass(frozen=True)
class Qos:
    congestion: str  # "block", "drop", "block_first"
    priority: str = "data"  # zenoh.Priority member, lower case
    express: bool = False


@dataclass(frozen=True)
class Variant:
    name: str
    frame: Qos
    small: Qos
    router: dict[str, Any] = field(default_factory=dict)  # extra router config paths


_RT = Qos("drop", "real_time", True)
VARIANTS = [
    Variant("all-block", Qos("block"), Qos("block")),
    Variant("all-drop", Qos("drop"), Qos("drop")),
    Variant("frame-block_first", Qos("block_first"), Qos("drop")),
    Variant("frame-drop+small-rt", Qos("drop", "data_low"), _RT),
    Variant("frame-block+small-rt", Qos("block", "data_low"), _RT),
    Variant(
        "frame-drop+small-rt+router-frag5ms",
        Qos("drop", "data_low"),
        _RT,
        {"transport/link/tx/queue/congestion_control/drop/max_wait_before_drop_fragments": 5000},
    ),
]


def _cc(name: str) -> zenoh.CongestionControl:
    return getattr(zenoh.CongestionControl, name.upper())


def _prio(name: str) -> zenoh.Priority:
    return getattr(zenoh.Priority, name.upper())


def _conf(mode: str, connect: list[str], listen: list[str], extra: dict[str, Any]) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(listen))
    for k, v in extra.items():
        c.insert_json5(k, json.dumps(v))
    return c


_stop = False


def _on_term(_signum: int, _frame: object) -> None:
    global _stop
    _stop = True


def role_router(args: argparse.Namespace) -> None:
    connect = [args.connect] if args.connect else []
    s = zenoh.open(_conf("router", connect, [args.listen], json.loads(args.extra)))
    while not _stop:
        time.sleep(0.05)
    s.close()


def role_pub(args: argparse.Namespace) -> None:
    v = Variant(args.variant, Qos(*json.loads(args.frame)), Qos(*json.loads(args.small)))
    s = zenoh.open(_conf("client", [args.connect], [], {}))

    def declare(key: str, q: Qos) -> zenoh.Publisher:
        return s.declare_publisher(
            key, congestion_control=_cc(q.congestion), priority=_prio(q.priority), express=q.express
        )

    fp, sp = declare("bench/frame", v.frame), declare("bench/small", v.small)
    dp = declare("bench/depth", v.frame) if args.depth else None
    frame = bytearray(load_hand().camera.bgr8_bytes)
    times: dict[str, list[float]] = {"frame": [], "small": [], "depth": []}
    t0 = time.monotonic()
    next_frame = t0
    k = 0
    while not _stop:
        k += 1
        now = time.monotonic()
        if now >= next_frame:
            frame[:8] = len(times["frame"]).to_bytes(8, "little")
            fp.put(bytes(frame))
            times["frame"].append(time.monotonic())
            if dp is not None:  # right after colour, as the camera publishes depth
                dp.put(bytes(frame))
                times["depth"].append(time.monotonic())
            next_frame += 1 / FRAME_HZ
        sp.put(len(times["small"]).to_bytes(8, "little"))
        times["small"].append(time.monotonic())
        time.sleep(max(0.0, t0 + k / SMALL_HZ - time.monotonic()))
    Path(args.out).write_text(json.dumps(times))
    s.close()


_slow = False


def _on_usr1(_signum: int, _frame: object) -> None:
    global _slow
    _slow = not _slow


def role_sub(args: argparse.Namespace) -> None:
    """A subscriber; after SIGUSR1 it takes `--slow-ms` over each frame on Zenoh's thread
    (a consumer, or a link, slower than the camera: the socket is read that slowly)."""
    signal.signal(signal.SIGUSR1, _on_usr1)
    s = zenoh.open(_conf("client", [args.connect], [], {}))
    times: dict[str, list[float]] = {"frame": [], "small": [], "depth": []}

    def on(n: str) -> Any:
        def cb(_sample: zenoh.Sample) -> None:
            times[n].append(time.monotonic())
            if _slow and n != "small":
                time.sleep(args.slow_ms / 1000)

        return cb

    subs = [s.declare_subscriber(f"bench/{n}", on(n)) for n in times]
    while not _stop:
        time.sleep(0.05)
    for x in subs:
        x.undeclare()
    Path(args.out).write_text(json.dumps(times))
    s.close()


def _wait_port(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"router on {port} did not come up")


def _spawn(*argv: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "beltgrip.bench.stall", *argv])


def run_variant(
    v: Variant, stop_s: float, two_routers: bool, folder: Path, slow_ms: float, depth: bool
) -> dict[str, Any]:
    """One run of `v`: returns the figures (rates in Hz) described in the module doc."""
    ep = lambda p: f"tcp/127.0.0.1:{p}"  # noqa: E731
    pa = free_port()
    procs = [_spawn("router", "--listen", ep(pa), "--extra", json.dumps(v.router))]
    _wait_port(pa)
    sub_port = pa
    if two_routers:  # subscribers on a second router, as the workstation's
        pb = free_port()
        extra = json.dumps(v.router)
        procs.append(_spawn("router", "--listen", ep(pb), "--connect", ep(pa), "--extra", extra))
        _wait_port(pb)
        sub_port = pb
    out = {n: folder / f"{v.name}-{n}.json" for n in ("pub", "healthy", "stalled")}
    sub_args = ("sub", "--connect", ep(sub_port), "--slow-ms", str(slow_ms), "--out")
    healthy = _spawn(*sub_args, str(out["healthy"]))
    stalled = _spawn(*sub_args, str(out["stalled"]))
    time.sleep(1.5)
    pub = _spawn(
        "pub",
        "--connect",
        ep(pa),
        "--out",
        str(out["pub"]),
        "--variant",
        v.name,
        "--frame",
        json.dumps([v.frame.congestion, v.frame.priority, v.frame.express]),
        "--small",
        json.dumps([v.small.congestion, v.small.priority, v.small.express]),
        *(["--depth"] if depth else []),
    )
    time.sleep(max(3.0, stop_s + 0.5))
    t_stop = time.monotonic()
    # stalled: stopped outright, or (slow_ms) reading each frame slowly for the window
    stalled.send_signal(signal.SIGUSR1 if slow_ms else signal.SIGSTOP)
    time.sleep(stop_s)
    stalled.send_signal(signal.SIGUSR1 if slow_ms else signal.SIGCONT)
    time.sleep(1.5)
    for p in (pub, healthy, stalled):
        p.send_signal(signal.SIGTERM)
    for p in (pub, healthy, stalled):
        p.wait(timeout=30)
    for p in procs:
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=30)
    data = {n: json.loads(f.read_text()) for n, f in out.items()}

    def rate(ts: list[float], a: float, b: float) -> float:
        return sum(a <= t < b for t in ts) / (b - a)

    before, during = (t_stop - stop_s, t_stop), (t_stop, t_stop + stop_s)
    res: dict[str, Any] = {"variant": v.name}
    kinds = ("frame", "depth", "small") if depth else ("frame", "small")
    for who in ("pub", "healthy"):
        for n in kinds:
            res[f"{who} {n}s Hz"] = (rate(data[who][n], *before), rate(data[who][n], *during))
    small = [t for t in data["pub"]["small"] if before[0] <= t < during[1] + 1.0]
    res["max put gap s"] = max((b - a for a, b in zip(small, small[1:], strict=False)), default=0)
    for who in ("pub", "healthy", "stalled"):
        res[f"{who} total"] = {n: len(data[who][n]) for n in kinds}
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="role")
    bench = sub.add_parser("bench")
    bench.add_argument("--variants", default="all")
    bench.add_argument("--stop-s", type=float, default=2.0)
    bench.add_argument("--two-routers", action="store_true")
    bench.add_argument("--slow-ms", type=float, default=0.0, help="slow, not stopped")
    bench.add_argument("--depth", action="store_true", help="a second frame topic")
    r = sub.add_parser("router")
    r.add_argument("--listen", required=True)
    r.add_argument("--connect", default="")
    r.add_argument("--extra", default="{}")
    for name in ("pub", "sub"):
        p = sub.add_parser(name)
        p.add_argument("--connect", required=True)
        p.add_argument("--out", required=True)
        p.add_argument("--slow-ms", type=float, default=0.0)
        if name == "pub":
            p.add_argument("--depth", action="store_true")
            p.add_argument("--variant", required=True)
            p.add_argument("--frame", required=True)
            p.add_argument("--small", required=True)
    args = ap.parse_args(argv if argv is not None else (sys.argv[1:] or ["bench"]))
    signal.signal(signal.SIGTERM, _on_term)
    if args.role == "router":
        role_router(args)
    elif args.role == "pub":
        role_pub(args)
    elif args.role == "sub":
        role_sub(args)
    else:
        chosen = (
            VARIANTS
            if args.variants == "all"
            else [v for v in VARIANTS if v.name in args.variants.split(",")]
        )
        frame_mb = load_hand().camera.bgr8_bytes / 1e6
        print(
            f"frames {frame_mb:.2f} MB at {FRAME_HZ:g} Hz + small at {SMALL_HZ:g} Hz"
            + (" + depth" if args.depth else "")
            + "; one subscriber "
            + (f"taking {args.slow_ms:g} ms a frame" if args.slow_ms else "SIGSTOPped")
            + f" for {args.stop_s:g} s; "
            f"{'two routers' if args.two_routers else 'one router'}; "
            "rates: window before the stop -> during it",
            flush=True,
        )
        with tempfile.TemporaryDirectory() as d:
            for v in chosen:
                res = run_variant(
                    v, args.stop_s, args.two_routers, Path(d), args.slow_ms, args.depth
                )
                cells = [res.pop("variant")]
                for k, val in res.items():
                    if isinstance(val, tuple):
                        cells.append(f"{k} {val[0]:.0f}->{val[1]:.0f}")
                    elif isinstance(val, float):
                        cells.append(f"{k} {val:.3f}")
                    else:
                        cells.append(f"{k} {val}")
                print(" | ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
