"""`beltgrip demo --live`: the live view node added to a run's pipeline, and the pipeline
that keeps serving the run afterwards (a replay of its recording, in a loop).

Why the replay: a lock-step demo turns its object in about 15 s, often over before a
person has opened Foxglove and connected. So after the run (and its plot and video) the
demo replays the run's recording onto a bus of its own with the same live node on the
same port, at the recorded pace and in a loop, until Ctrl-C: the viewer sees the run
whenever it connects, and a client that stays connected across the switch reconnects
(Foxglove does so by itself).
(The leading underscore keeps this module out of the verb list: beltgrip/cli.py.)
"""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any

import msgspec

from beltgrip.bus.loopback import free_port
from beltgrip.hand import ConfigError
from beltgrip.live.view import INPUTS
from beltgrip.pipeline import Pipeline, parse_pipeline

LIVE_NODE = "live"
DEFAULT_PORT = 8765


def live_available() -> str:
    """ "" when the live view's SDK is installed, else what to do about it."""
    try:
        import foxglove  # noqa: F401
    except ImportError:
        return "--live needs foxglove-sdk: pip install 'beltgrip[live]' (./setup.sh installs it)"
    return ""


def port_free(host: str, port: int) -> bool:
    """Whether `port` on `host` can be listened on now (a second `demo --live` on the same
    port would otherwise fail inside its node, after the run has begun). With
    SO_REUSEADDR, as the SDK's server binds: a port whose last connections linger in
    TIME_WAIT is free to it, one that something listens on is not."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _raw(p: Pipeline) -> dict[str, Any]:
    raw = msgspec.to_builtins(p.spec)
    for name, node in raw["nodes"].items():
        node["params"] = msgspec.to_builtins(p.params[name])
    raw["hand"] = str(p.hand_path())
    return raw


def _direction(p: Pipeline) -> str:
    for name, node in p.spec.nodes.items():
        if node.type == "perception":
            return str(p.params[name].direction)
    return "ccw"


def with_live_node(p: Pipeline, port: int, host: str = "127.0.0.1") -> Pipeline:
    """`p` with a live view node (nodes/foxglove.py) on `host:port`, turning the way the
    pipeline's perception does."""
    raw = _raw(p)
    if LIVE_NODE in raw["nodes"]:
        raise ConfigError(f"{p.path}: already has a node named {LIVE_NODE!r}")
    params = {"host": host, "port": port, "direction": _direction(p)}
    raw["nodes"][LIVE_NODE] = {"type": "foxglove", "params": params}
    return parse_pipeline(raw, p.path)


def replay_pipeline(
    run: Pipeline, recording: Path, folder: Path, port: int, host: str = "127.0.0.1"
) -> Pipeline:
    """A pipeline of its own (router on a free loopback port, the live node on `port`, a
    replayer of `recording` looping at the recorded pace) written to `folder`."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    raw = {
        "namespace": run.spec.namespace,
        "hand": str(run.hand_path()),
        "bus": {"mode": "client", "connect": [ep]},
        "nodes": {
            "router": {"type": "router", "params": {"listen": [ep]}},
            LIVE_NODE: {
                "type": "foxglove",
                "params": {"host": host, "port": port, "direction": _direction(run)},
            },
            "replay": {
                "type": "replayer",
                "params": {
                    "file": str(recording.resolve()),
                    "mode": "pace",
                    "include": list(INPUTS),  # what the view shows, not the depth
                    "loop": True,
                    "keyboard": False,
                    "start_delay_s": 1.0,
                },
            },
        },
    }
    path = folder / "live-replay.json"
    p = parse_pipeline(raw, path)
    path.write_bytes(p.to_json())
    return p
