"""The bus itself: a Zenoh router that every other node of a launch connects to.

Every node connects to this router, so a deployment has one address to configure (the
robot listens, the workstation connects) and nothing relies on multicast scouting. As
clients (two hosts, the secure pipelines) they send everything through it; as peers (one
host: `[bus] mode = "peer"`) it introduces them and they link directly. The default
simulated pipeline listens on loopback only.
"""

from __future__ import annotations

import msgspec

from beltgrip.bus.runtime import BusConfig, NodeContext
from beltgrip.launch import ROUTER_RANK

STOP_RANK = ROUTER_RANK  # the last to stop: every other node flushes through it first


class Params(msgspec.Struct, forbid_unknown_fields=True):
    listen: list[str] = msgspec.field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    # Extra Zenoh settings for the router only (TLS keys, access control).
    zenoh: dict[str, object] = {}


def bus_config(params: Params, base: BusConfig) -> BusConfig:
    extra = {**base.zenoh_config, **params.zenoh}
    extra.pop("connect/timeout_ms", None)
    return BusConfig(mode="router", listen=tuple(params.listen), zenoh_config=extra)


def run(ctx: NodeContext, params: Params) -> int:
    ctx.log(f"routing on {', '.join(params.listen)}")
    for _ in ctx.events(timeout_s=1.0):
        pass
    return 0
