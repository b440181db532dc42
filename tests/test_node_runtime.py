"""The node runtime's subscriptions (beltgrip.bus.runtime.NodeContext), on a real
Zenoh session (peer, loopback, its own port)."""

from __future__ import annotations

import json

import zenoh
from helpers import endpoint, free_port, wait_until

from beltgrip.bus.runtime import TRACE_ENV, BusConfig, NodeContext, zenoh_config
from beltgrip.schemas.messages import LR, HandCommand, Header


def _drain(ctx: NodeContext, quiet_s: float = 0.3) -> list[str]:
    """Topics of the events queued now and arriving until `quiet_s` of silence."""
    got = []
    for ev in ctx.events(timeout_s=quiet_s):
        if ev.topic == "tick":
            return got
        got.append(ev.topic)
    return got


def test_unsubscribe_stops_a_topic_and_drops_what_is_queued() -> None:
    """The lock-step sim needs node.status only until its recorders have subscribed;
    after unsubscribe() it must see no more heartbeats, queued or new, while its other
    topics still arrive."""
    bus = BusConfig(mode="peer", listen=(endpoint(free_port()),))
    session = zenoh.open(zenoh_config(bus))
    ctx = NodeContext("runtime-test", session, "", None, None)
    try:
        ctx.subscribe("node.status")
        ctx.subscribe("control.command")
        # a second, raw subscriber on the same session: it sees each status sample the
        # moment the unsubscribed one would have
        witness: list[int] = []
        ctx.subscribe_raw("**/nodes/runtime-test/status", lambda k, b, t: witness.append(t))
        cmd_pub = ctx.publisher("control.command")
        cmd = HandCommand(Header(0, 0), LR(0.0, 0.0), LR(0.0, 0.0), 10**9)
        ctx.publish_status("running")
        assert wait_until(lambda: ctx.counters.get("received:node.status", 0) >= 1, 10.0)
        ctx.publish_status("running")  # queued, not yet read
        assert wait_until(lambda: ctx.counters.get("received:node.status", 0) >= 2, 10.0)

        ctx.unsubscribe("node.status")
        received = ctx.counters["received:node.status"]
        seen = len(witness)
        ctx.publish_status("running")
        cmd_pub.put(cmd)
        assert wait_until(lambda: ctx.counters.get("received:control.command", 0) >= 1, 10.0)
        assert wait_until(lambda: len(witness) > seen, 10.0)  # the new status has landed
        topics_seen = _drain(ctx)
        assert topics_seen == ["control.command"]
        assert ctx.counters["received:node.status"] == received
    finally:
        ctx.close()
        session.close()


def test_a_traced_node_writes_each_instant_of_a_message_in_order(tmp_path, monkeypatch) -> None:
    """BELTGRIP_TRACE_DIR: on close, the node's trace file gives, for the message it
    published and received back (topic, header seq), put start/end, arrival on Zenoh's
    thread, decode and the loop's take, in that order: what the bench's stage breakdown
    joins across processes."""
    monkeypatch.setenv(TRACE_ENV, str(tmp_path))
    bus = BusConfig(mode="peer", listen=(endpoint(free_port()),))
    session = zenoh.open(zenoh_config(bus))
    ctx = NodeContext("traced", session, "", None, None)
    try:
        ctx.subscribe("control.command")
        pub = ctx.publisher("control.command")
        pub.put(HandCommand(Header(7, 1), LR(0.0, 0.0), LR(0.0, 0.0), 10**9))
        for ev in ctx.events(timeout_s=5.0):
            assert ev.topic == "control.command" and ev.msg.header.seq == 7
            break
    finally:
        ctx.close()
        session.close()
    events = json.loads((tmp_path / "traced.trace.json").read_text())["events"]
    mine = [(what, t) for topic, seq, what, t in events if (topic, seq) == ("control.command", 7)]
    by_what = dict(mine)
    assert set(by_what) == {"put_start", "put_end", "arrived", "decoded", "dequeued"}
    order = ["put_start", "arrived", "decoded", "dequeued"]
    assert [by_what[w] for w in order] == sorted(by_what[w] for w in order)
    assert by_what["put_start"] <= by_what["put_end"]
    assert not any(topic == "node.status" for topic, *_ in events)  # heartbeats left out


def test_a_thinned_subscription_takes_one_sample_per_interval_and_loses_none() -> None:
    """min_interval_s (the live view's camera): within an interval only the first sample
    is delivered; the rest are counted as thinned, and their seq gaps are not losses."""
    from beltgrip.schemas.messages import HandState

    bus = BusConfig(mode="peer", listen=(endpoint(free_port()),))
    session = zenoh.open(zenoh_config(bus))
    ctx = NodeContext("runtime-test", session, "", None, None)
    try:
        ctx.subscribe("hand.state", min_interval_s=3600.0)
        pub = ctx.publisher("hand.state")
        n = 20
        for k in range(n):
            pub.put(
                HandState(
                    Header(k, k),
                    LR(0.0, 0.0),
                    LR(0.0, 0.0),
                    LR(0.0, 0.0),
                    LR(0.0, 0.0),
                    [0.0] * 4,
                    [0] * 4,
                    True,
                )  # fmt: skip
            )
        thinned = lambda: ctx.counters.get("thinned:hand.state", 0)  # noqa: E731
        assert wait_until(lambda: thinned() + ctx.counters.get("received:hand.state", 0) == n, 10)
        assert ctx.counters["received:hand.state"] == 1 and thinned() == n - 1
        assert "lost:hand.state" not in ctx.counters
        first = next(ctx.events(timeout_s=0.3))
        assert first.msg is not None and first.msg.header.seq == 0
    finally:
        ctx.close()
        session.close()
