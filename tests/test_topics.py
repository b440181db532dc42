"""The topic table is the only place topic strings are spelled."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from beltgrip.schemas import topics

ROOT = Path(__file__).resolve().parent.parent


def test_keys_and_lookup() -> None:
    assert topics.key("camera.color") == "hand0/camera/color"
    assert topics.key("node.status", "hand1", node="sim") == "hand1/nodes/sim/status"
    assert topics.topic_of_key("hand1/nodes/sim/status", "hand1").name == "node.status"
    assert topics.topic_of_key("hand0/camera/color").name == "camera.color"
    assert topics.topic_of_key("hand0/camera/colour") is None
    assert topics.topic_of_key("other/camera/color") is None
    with pytest.raises(KeyError, match="unknown topic"):
        topics.key("camera.colour")
    with pytest.raises(ValueError, match="per node"):
        topics.key("node.status")


def test_delivery_policy_lets_no_stalled_consumer_hold_up_a_loop() -> None:
    """Every topic a loop publishes drops towards a consumer that cannot take it (BLOCK
    stalls the publisher through the router: schemas/topics.py); only an operator's
    rare requests block. The loop's small messages go ahead of camera frames."""
    t = topics.TOPICS
    assert {n for n, x in t.items() if x.congestion == "block"} == {
        "control.goal",
        "motors.request",
    }
    order = ["real_time", "interactive_high", "interactive_low", "data_high", "data"]
    order += ["data_low", "background"]
    rank = {n: order.index(x.priority) for n, x in t.items()}
    for small in ("hand.state", "control.command", "perception.object"):
        assert rank[small] < rank["camera.color"] and t[small].express, small
    assert rank["perception.overlay"] > rank["camera.color"]  # a viewer's yields


def test_copied_header_topics_are_the_table_s() -> None:
    from beltgrip.recording.accounting import seq_is_copied

    copied = {n for n, x in topics.TOPICS.items() if x.copies_header}
    assert copied == {"perception.object", "perception.overlay", "control.command"} | {
        "control.state"
    }
    assert all(seq_is_copied(n) == (n in copied) for n in topics.TOPICS)
    assert not seq_is_copied("no.such.topic")


def test_no_topic_key_spelled_outside_the_table() -> None:
    keys = [t.key.replace("*", "[^/\"']+") for t in topics.TOPICS.values()]
    pattern = re.compile(r"[\"'](?:[\w.-]+/)?(" + "|".join(keys) + r")[\"']")
    offenders = []
    for folder in ("beltgrip", "nodes", "schemas"):
        for path in (ROOT / folder).rglob("*.py"):
            if path.name == "topics.py":
                continue
            for n, line in enumerate(path.read_text().splitlines(), 1):
                if pattern.search(line):
                    offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not offenders, "topic keys spelled outside schemas/topics.py:\n" + "\n".join(offenders)
