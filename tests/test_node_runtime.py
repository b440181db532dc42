"""The node runtime's subscriptions (beltgrip.bus.runtime.NodeContext), on a real
Zenoh session (peer, loopback, its own port)."""

from __future__ import annotations

import json

import pytest
import zenoh
from helpers import endpoint, free_port, wait_until

from beltgrip.bus.runtime import TRACE_ENV, BusConfig, NodeContext, Thinning, zenoh_config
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


def test_a_thinned_subscription_takes_one_sample_per_interval_and_the_last_one() -> None:
    """min_interval_s (the live view's camera and signals): of a burst, the first sample
    is delivered at once and the newest when its interval is up (a stream that stops
    still shows its last value); those in between are counted as thinned, and their seq
    gaps are not losses."""
    from beltgrip.schemas.messages import HandState

    def state(k: int) -> HandState:
        zero = LR(0.0, 0.0)
        return HandState(Header(k, k), zero, zero, zero, zero, [0.0] * 4, [0] * 4, True)

    bus = BusConfig(mode="peer", listen=(endpoint(free_port()),))
    session = zenoh.open(zenoh_config(bus))
    ctx = NodeContext("runtime-test", session, "", None, None)
    n = 20
    try:
        ctx.subscribe("hand.state", min_interval_s=0.3)
        pub = ctx.publisher("hand.state")
        for k in range(n):
            pub.put(state(k))
        seqs = []
        for ev in ctx.events(timeout_s=0.1):
            if ev.msg is not None:
                seqs.append(ev.msg.header.seq)
            if len(seqs) == 2 or ctx.counters.get("thinned:hand.state", 0) > n:
                break
        assert seqs == [0, n - 1]
        assert ctx.counters["received:hand.state"] == 2
        assert ctx.counters["thinned:hand.state"] == n - 2
        assert "lost:hand.state" not in ctx.counters

    finally:
        ctx.close()
        session.close()


def test_thinning_takes_the_first_at_once_and_the_newest_when_its_interval_is_up() -> None:
    """The rule under subscribe(min_interval_s=), on explicit clocks (ns)."""
    th = Thinning(100)
    assert th.offer("a", 1000) == ("a", False)  # the first: at once
    assert th.offer("b", 1010) == (None, False) and th.left_s(1010) == pytest.approx(9e-8)
    assert th.offer("c", 1020) == (None, True)  # replaces b, which is thinned away
    assert th.due(1099) is None and th.due(1100) == "c"  # the newest, once due
    assert th.left_s(1100) is None and th.due(5000) is None  # nothing held
    assert th.offer("d", 1150) == (None, False)
    assert th.offer("e", 1200) == ("e", True)  # due anyway: the new one, d thinned
    assert th.offer("f", 1250) == (None, False) and th.drop_held() and not th.drop_held()


_FAULTS_PER_FRAME = """
import resource, sys
from beltgrip.bus.runtime import keep_freed_memory
if sys.argv[1] == "kept" and not keep_freed_memory():
    print("unsupported"); raise SystemExit
n = 1_200_000  # a colour frame's bytes
def frame():
    bufs = [b"x" * n for _ in range(3)]  # the copy out of Zenoh, the overlay, its encoding
    del bufs
for _ in range(5):
    frame()
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    frame()
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / 20)
"""


def test_a_node_keeps_freed_frame_buffers_instead_of_faulting_them_in_again() -> None:
    """run_node's keep_freed_memory: three frame-sized buffers freed together, frame after
    frame, are served again from glibc's heap; by default each frame faults their pages in
    again (the hardware-in-the-loop run's perception: ~800 page faults a frame)."""
    import subprocess
    import sys

    def faults(mode: str) -> str:
        out = subprocess.run(
            [sys.executable, "-c", _FAULTS_PER_FRAME, mode],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
        return out.stdout.strip()

    kept = faults("kept")
    if kept == "unsupported":
        pytest.skip("the C library is not glibc: nothing to tune")
    default = float(faults("default"))
    assert default > 200, f"the default heap faults only {default} pages a frame"
    assert float(kept) < 20, f"kept: {kept} page faults a frame"


_FROZEN_HEAP = """
import gc, sys
from beltgrip.bus.runtime import BusConfig, run_node

def run(ctx, params):
    cycle = []
    cycle.append(cycle)  # garbage the node makes: still collected
    del cycle
    print(gc.get_freeze_count(), len(gc.get_objects()), gc.collect())
    return 0

bus = BusConfig(mode="peer", listen=("tcp/127.0.0.1:0",))
sys.exit(run_node("frozen", "test", run, None, bus, "frozen_heap_test", None, None))
"""


def test_a_node_leaves_its_startup_heap_out_of_garbage_collections() -> None:
    """run_node's freeze_startup_heap: what the process made before the node's loop (its
    imports, the session) is frozen, so a full collection traverses only what the node
    made since, and what it makes is still collected. Counted in objects, not timed: a
    full collection of the unfrozen heap took 15-48 ms in the e2e bench's processes."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", _FROZEN_HEAP], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr[-2000:]
    frozen, tracked, collected = (int(x) for x in out.stdout.split()[-3:])
    assert frozen > 10_000, f"only {frozen} objects frozen"
    assert tracked < frozen / 10, f"{tracked} objects still tracked against {frozen} frozen"
    assert collected >= 1  # the node's own cycle
