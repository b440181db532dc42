"""Pipeline and hand files: every shipped file validates; errors name the field."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from beltgrip.cli import _verbs
from beltgrip.hand import ConfigError, load_hand
from beltgrip.launch import _endpoint_port
from beltgrip.pipeline import PIPELINES_DIR, load_pipeline, parse_pipeline

SHIPPED = sorted(p for p in PIPELINES_DIR.glob("*.toml") if p.name != "hand.toml")


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_pipelines_validate(path: Path) -> None:
    p = load_pipeline(path)
    p.hand()
    assert p.names()


@pytest.mark.parametrize("name", ["sim.toml", "hil.toml"])
def test_the_simulated_pipelines_listen_on_loopback_only(name: str) -> None:
    """The router and, the nodes being peers, each node's own listener."""
    p = load_pipeline(name)
    assert p.spec.bus.mode == "peer" and p.spec.bus.listen
    endpoints = list(p.spec.bus.listen)
    for node in p.names():
        if p.spec.nodes[node].type == "router":
            endpoints += p.params[node].listen
    for ep in endpoints:
        host, _ = _endpoint_port(ep)
        assert host == "127.0.0.1", ep


def test_a_client_bus_that_listens_is_refused(tmp_path: Path) -> None:
    doc = {
        "bus": {"mode": "client", "listen": ["tcp/127.0.0.1:0"]},
        "nodes": {"r": {"type": "router"}},
    }
    with pytest.raises(ConfigError, match=r"bus.listen is for mode = \"peer\" only"):
        parse_pipeline(doc, tmp_path / "p.toml")


def test_pipeline_errors_name_the_field(tmp_path: Path) -> None:
    base = {"nodes": {"r": {"type": "router", "params": {"listen": "tcp/x"}}}}
    with pytest.raises(ConfigError, match=r"nodes\.r\.params.*listen"):
        parse_pipeline(base, tmp_path / "p.toml")
    with pytest.raises(ConfigError, match=r"nodes\.r\.type.*unknown node type 'rooter'"):
        parse_pipeline({"nodes": {"r": {"type": "rooter"}}}, tmp_path / "p.toml")
    with pytest.raises(ConfigError, match=r"group"):
        parse_pipeline({"nodes": {"r": {"type": "router", "group": "cloud"}}}, tmp_path / "p")
    with pytest.raises(ConfigError, match=r"no such pipeline file"):
        load_pipeline(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[nodes\n")
    with pytest.raises(ConfigError, match=r"not valid TOML"):
        load_pipeline(bad)


def test_perception_and_controller_must_turn_one_way(tmp_path: Path) -> None:
    """The controller plans with perception's contacts as they are, which are computed
    for perception's direction: a pipeline turning them differently is refused, naming
    both, and so is the in-process loop built from such parameters."""
    from beltgrip.control.controller import ControllerParams
    from beltgrip.lockstep import Lockstep
    from beltgrip.perception.pipeline import PerceptionParams

    nodes = {
        "perception": {"type": "perception"},
        "controller": {"type": "controller", "params": {"direction": "cw", "theta_goal_deg": -90}},
    }
    with pytest.raises(ConfigError, match=r"nodes\.perception\.params\.direction = 'ccw'.*'cw'"):
        parse_pipeline({"nodes": nodes}, tmp_path / "p.toml")
    nodes["perception"]["params"] = {"direction": "cw"}
    assert parse_pipeline({"nodes": nodes}, tmp_path / "p.toml").names()
    bad = tmp_path / "two_ways.toml"
    bad.write_text(
        'hand = "' + str(PIPELINES_DIR / "hand.toml") + '"\n[nodes.sim]\ntype = "sim"\n'
        '[nodes.perception]\ntype = "perception"\n[nodes.controller]\ntype = "controller"\n'
        '[nodes.controller.params]\ndirection = "cw"\ntheta_goal_deg = -360\n'
    )
    cli = [sys.executable, "-m", "beltgrip.cli"]
    for argv in (
        [*cli, "launch", str(bad)],
        [*cli, "eval", "--quick", "--pipeline", str(bad), "--out", str(tmp_path / "out")],
    ):
        r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (argv, r.stdout, r.stderr)
        assert "must turn one way" in r.stderr, r.stderr
    with pytest.raises(ValueError, match="differ"):
        Lockstep(PerceptionParams(), ControllerParams(direction="cw", theta_goal_deg=-90),
                 load_hand(), 8)  # fmt: skip


def test_hand_file_errors_name_the_field(tmp_path: Path) -> None:
    text, n = re.subn(
        r"(?m)^lead_mm = [0-9.]+", 'lead_mm = "x"', (PIPELINES_DIR / "hand.toml").read_text()
    )
    assert n == 1
    f = tmp_path / "hand.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=r"finger\.lead_mm"):
        load_hand(f)
    f.write_text("[geometry]\n")
    with pytest.raises(ConfigError, match=str(f)):
        load_hand(f)


def test_help_lists_every_verb_and_each_verb_has_help() -> None:
    top = subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "--help"], capture_output=True, text=True, timeout=60
    )
    assert top.returncode == 0
    verbs = _verbs()
    for v in ("demo", "eval", "launch", "record", "replay", "info", "recover", "export"):
        assert v in verbs and v in top.stdout
    for v in verbs:
        r = subprocess.run(
            [sys.executable, "-m", "beltgrip.cli", v, "--help"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0 and "usage: beltgrip " + v in r.stdout, (v, r.stderr)
    unknown = subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "fly"], capture_output=True, text=True, timeout=60
    )
    assert unknown.returncode == 2 and "unknown verb" in unknown.stderr


def test_shipped_pipelines_record_under_runs_which_git_ignores() -> None:
    """Run outputs go under runs/ (ignored), not into the source tree (issue 19)."""
    root = PIPELINES_DIR.parent
    outputs = []
    for path in SHIPPED:
        p = load_pipeline(path)
        for name in p.names():
            if p.spec.nodes[name].type == "recorder":
                outputs.append((path.name, p.params[name].output))
    assert outputs
    for file, out in outputs:
        assert out.startswith("runs/"), f"{file}: recorder output {out!r} is not under runs/"
    probe = "runs/sim-20250101-000000.mcap"
    r = subprocess.run(
        ["git", "check-ignore", "-q", probe], cwd=root, capture_output=True, timeout=30
    )
    if r.returncode == 128:
        pytest.skip("not a git checkout")
    assert r.returncode == 0, f"{probe} is not ignored by .gitignore"
