"""Pipeline files: which nodes run, with which parameters, on which host group.

A pipeline file is TOML (or JSON, as the demo writes for a run's effective pipeline):

    namespace = "hand0"            # prefix of every topic key
    hand = "hand.toml"             # the hand configuration, relative to this file
    calibration = "~/.config/beltgrip/hand0.toml"  # this hand's calibration (optional;
                                   # beltgrip/calibration/store.py; "" = none)

    [bus]                          # how every node reaches the bus
    connect = ["tcp/127.0.0.1:7447"]

    [nodes.router]                 # one process per table under [nodes]
    type = "router"                # the module beltgrip.nodes.<type>
    group = "workstation"          # robot | workstation (`beltgrip launch --only GROUP`)
    [nodes.router.params]          # validated against beltgrip.nodes.<type>.Params
    listen = ["tcp/127.0.0.1:7447"]

Errors name the file and the field (`nodes.sim.params.seed: Expected int, got str`).
"""

from __future__ import annotations

import importlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import msgspec

from beltgrip.bus.runtime import BusConfig
from beltgrip.control.workspace import goal_problem
from beltgrip.hand import ConfigError, HandConfig, expand_path, load_hand

PIPELINES_DIR = Path(__file__).resolve().parent.parent / "pipelines"
_NOT_NODE_TYPES = {"__init__"}


class NodeSpec(msgspec.Struct, forbid_unknown_fields=True):
    type: str
    group: Literal["robot", "workstation"] = "workstation"
    # What the launcher does when this node exits by itself: "report" it and keep the
    # others running, or "stop_all" (the simulator ending a trial ends the pipeline).
    on_exit: Literal["report", "stop_all"] = "report"
    params: dict[str, Any] = {}


class BusSpec(msgspec.Struct, forbid_unknown_fields=True):
    # "client": every sample goes through the router (two hops); the mode for nodes on
    # two hosts and for the secure pipelines, where the router enforces the access
    # control. "peer": nodes on one host open direct links to each other (learnt through
    # the router, which still bridges anything else), one hop instead of two: the
    # simulated pipelines' mode (docs/benchmarks.md, the e2e stages, says what it saves).
    mode: Literal["client", "peer"] = "client"
    connect: list[str] = []
    # peer mode only: where each node listens for its peers' direct links (port 0: any
    # free port); loopback keeps them on this host.
    listen: list[str] = []
    # Extra Zenoh settings as {"path/in/config": value} (TLS, access control, ...).
    zenoh: dict[str, Any] = {}
    # How long a node keeps trying to reach the bus at start-up.
    connect_timeout_ms: int = 10000

    def __post_init__(self) -> None:
        if self.listen and self.mode != "peer":
            raise ValueError('bus.listen is for mode = "peer" only (a client cannot listen)')


class PipelineSpec(msgspec.Struct, forbid_unknown_fields=True):
    nodes: dict[str, NodeSpec]
    namespace: str = "hand0"
    hand: str = "hand.toml"
    # The hand's calibration file (beltgrip/calibration/store.py), "~" expanded, relative
    # to this file; "" = none (the nominal camera pose and finger zero, said at start).
    calibration: str = ""
    bus: BusSpec = msgspec.field(default_factory=BusSpec)


@dataclass
class Pipeline:
    """A validated pipeline: the spec, where it came from, each node's typed params."""

    spec: PipelineSpec
    path: Path
    params: dict[str, Any]

    @property
    def dir(self) -> Path:
        return self.path.parent

    def hand(self) -> HandConfig:
        return load_hand(self.hand_path())

    def hand_path(self) -> Path:
        return (self.dir / self.spec.hand).resolve()

    def calibration_path(self) -> Path | None:
        """The calibration file this pipeline names (it may not exist yet), or None."""
        c = self.spec.calibration
        return expand_path(c, self.dir).resolve() if c else None

    def bus(self, connect: tuple[str, ...] = ()) -> BusConfig:
        """The `[bus]` section's settings, optionally with other `connect` endpoints (a
        tool of the command line that joins this pipeline's bus)."""
        b = self.spec.bus
        extra = dict(b.zenoh)
        if b.mode == "client":
            extra.setdefault("connect/timeout_ms", b.connect_timeout_ms)
        return BusConfig(
            mode=b.mode,
            connect=connect or tuple(b.connect),
            listen=tuple(b.listen),
            zenoh_config=extra,
        )

    def bus_for(self, name: str) -> BusConfig:
        """The bus settings node `name` runs with (a node type may override them)."""
        base = self.bus()
        module = node_module(self.spec.nodes[name].type)
        override = getattr(module, "bus_config", None)
        return override(self.params[name], base) if override else base

    def names(self, group: str | None = None) -> list[str]:
        return [n for n, s in self.spec.nodes.items() if group is None or s.group == group]

    def to_json(self) -> bytes:
        return msgspec.json.format(msgspec.json.encode(self.spec), indent=2)


def node_types() -> list[str]:
    nodes_dir = Path(importlib.import_module("beltgrip.nodes").__file__).parent
    return sorted(p.stem for p in nodes_dir.glob("*.py") if p.stem not in _NOT_NODE_TYPES)


def node_module(node_type: str) -> ModuleType:
    if node_type not in node_types():
        raise ConfigError(f"unknown node type {node_type!r}; known: {', '.join(node_types())}")
    return importlib.import_module(f"beltgrip.nodes.{node_type}")


def _read(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such pipeline file") from None
    try:
        return json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not valid {path.suffix[1:].upper()}: {exc}") from None


def parse_pipeline(raw: dict[str, Any], path: Path) -> Pipeline:
    """Validate a decoded pipeline document; every error names `path` and the field."""
    try:
        spec = msgspec.convert(raw, PipelineSpec)
    except msgspec.ValidationError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    if not spec.nodes:
        raise ConfigError(f"{path}: no nodes")
    params: dict[str, Any] = {}
    for name, node in spec.nodes.items():
        if not name.replace("_", "").replace("-", "").isalnum():
            raise ConfigError(f"{path}: nodes.{name}: a node name is letters, digits, - and _")
        try:
            module = node_module(node.type)
        except ConfigError as exc:
            raise ConfigError(f"{path}: nodes.{name}.type: {exc}") from None
        try:
            params[name] = msgspec.convert(node.params, module.Params)
        except msgspec.ValidationError as exc:
            raise ConfigError(f"{path}: nodes.{name}.params: {exc}") from None
    _check_one_direction(spec, params, path)
    pipeline = Pipeline(spec, path.resolve(), params)
    _check_goals(pipeline, path)
    return pipeline


def _check_goals(pipeline: Pipeline, path: Path) -> None:
    """A controller's goal parameters must lie in the hand's workspace
    (beltgrip.control.workspace): refused here, before any node or trial runs, naming the
    file and the node; the controller would refuse them at start-up anyway. Where the hand
    file cannot be read, the nodes that need it say so when they start."""
    ctls = [n for n, node in pipeline.spec.nodes.items() if node.type == "controller"]
    if not ctls:
        return
    try:
        hand = pipeline.hand()
    except ConfigError:
        return
    for name in ctls:
        p = pipeline.params[name]
        problem = goal_problem(hand, p.X_goal_mm, p.Y_goal_mm, math.radians(p.theta_goal_deg))
        if problem:
            raise ConfigError(
                f"{path}: nodes.{name}.params (X_goal_mm, Y_goal_mm, theta_goal_deg): {problem}"
            )


def _check_one_direction(spec: PipelineSpec, params: dict[str, Any], path: Path) -> None:
    """Perception computes the contacts, next contacts and betas for its `direction`, and
    the controller plans with them as they are (perception/contacts.py): a controller
    turning the other way would plan with the wrong side's next contacts, silently. So
    the perception and controller nodes of one pipeline must share one direction."""
    dirs = {
        name: params[name].direction
        for name, node in spec.nodes.items()
        if node.type in ("perception", "controller")
    }
    if len(set(dirs.values())) > 1:
        listed = ", ".join(f"nodes.{n}.params.direction = {d!r}" for n, d in dirs.items())
        raise ConfigError(f"{path}: perception and controller must turn one way: {listed}")


def resolve_pipeline(path: str | Path) -> Path:
    """The pipeline file `path` names: a path as given when it exists, else a name in
    pipelines/ with or without its suffix (`sim`, `sim.toml`), as `launch --help` promises;
    a user at the lab types the name, not the repository's layout. A name that is none of
    these is a ConfigError listing the names there are."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    for cand in (PIPELINES_DIR / p, PIPELINES_DIR / f"{p}.toml", PIPELINES_DIR / f"{p}.json"):
        if cand.is_file():
            return cand
    names = ", ".join(sorted(f.stem for f in PIPELINES_DIR.glob("*.toml") if f.stem != "hand"))
    raise ConfigError(
        f"{path}: no such pipeline file, nor a name in {PIPELINES_DIR}/ (known: {names})"
    )


def load_pipeline(path: str | Path) -> Pipeline:
    p = resolve_pipeline(path)
    return parse_pipeline(_read(p), p)
