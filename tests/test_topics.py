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


def test_recorded_topics_block_rather_than_drop() -> None:
    assert all(t.congestion == "block" for t in topics.TOPICS.values())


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
