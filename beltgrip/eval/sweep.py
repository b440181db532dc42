"""A parameter sweep: the same grid of trials once per value of one or more parameters.

A parameter is named by its path in the pipeline file (`nodes.sim.params.sim.
friction_scale`, `nodes.sim.params.sim.belt_segments`) or, prefixed `hand.`, in the hand
file the pipeline names (`hand.belt_rubber.friction_on_pla`). Each point of the sweep
(one value of each parameter; several parameters: every combination) gets a folder
`<out>/<path>=<value>[,<path>=<value>]` holding a complete `beltgrip eval` run: the
pipeline and hand files it ran with (pipeline.json, hand.toml), trials.jsonl,
results.json, the tables and plots. A rerun resumes each folder as eval does. Beside
them, sweep.json and sweep.md (the rates of every point side by side) and sweep.png
(the success and dropping rates against the first parameter, one line per method).

A hand-file path must exist in the hand file (a typo there would otherwise be a new,
unread key); a pipeline path is checked by the pipeline's own validation, which names
an unknown field, so a parameter the file leaves at its default can be swept too.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from beltgrip import toml_text
from beltgrip.eval.report import rates
from beltgrip.hand import ConfigError, load_hand
from beltgrip.pipeline import load_pipeline, parse_pipeline

HAND_PREFIX = "hand."


class SweepError(ValueError):
    """A --set that cannot be swept: its form, its path or a value; the text says which."""


@dataclass(frozen=True)
class Setting:
    """One `--set PATH=V1,V2,...`: the parameter and its values, in the order given."""

    path: str
    values: tuple[Any, ...]


def _value(text: str) -> Any:
    """A value as TOML reads it (1.1, 24, true, "x"); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_setting(text: str) -> Setting:
    path, eq, values = text.partition("=")
    path = path.strip()
    if not eq or not path or not values.strip():
        raise SweepError(f"--set {text!r}: expected PATH=V1,V2,...")
    vals = tuple(_value(v.strip()) for v in values.split(",") if v.strip())
    if len(set(map(repr, vals))) != len(vals):
        raise SweepError(f"--set {text!r}: a value is given twice")
    return Setting(path, vals)


def points(settings: list[Setting]) -> list[dict[str, Any]]:
    """Every combination of the settings' values, the first parameter varying slowest."""
    names = [s.path for s in settings]
    if len(set(names)) != len(names):
        raise SweepError(f"a parameter is swept twice: {names}")
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(
        *(s.values for s in settings))]  # fmt: skip


def folder_name(point: dict[str, Any]) -> str:
    return ",".join(f"{k}={v}" for k, v in point.items())


def _set(tree: dict[str, Any], dotted: str, value: Any, where: str, must_exist: bool) -> None:
    keys = dotted.split(".")
    node = tree
    for i, k in enumerate(keys[:-1]):
        nxt = node.get(k)
        if nxt is None and not must_exist:
            nxt = node[k] = {}
        if not isinstance(nxt, dict):
            raise SweepError(f"{where}: {'.'.join(keys[: i + 1])} is not a table")
        node = nxt
    if must_exist and keys[-1] not in node:
        raise SweepError(f"{where}: no {dotted} (names: {', '.join(sorted(node))})")
    node[keys[-1]] = value


def write_point(pipeline: str, point: dict[str, Any], folder: Path) -> Path:
    """The pipeline (pipeline.json) and hand file (hand.toml) of one point, in `folder`,
    validated as `beltgrip eval` will load them; returns the pipeline file."""
    base = load_pipeline(pipeline)
    doc = json.loads(base.path.read_text()) if base.path.suffix == ".json" else (
        tomllib.loads(base.path.read_text()))  # fmt: skip
    hand = tomllib.loads(base.hand_path().read_text())
    for path, value in point.items():
        if path.startswith(HAND_PREFIX):
            _set(hand, path[len(HAND_PREFIX) :], value, str(base.hand_path()), True)
        else:
            _set(doc, path, value, str(base.path), False)
    folder.mkdir(parents=True, exist_ok=True)
    hand_file = folder / "hand.toml"
    try:
        hand_file.write_text(toml_text.tables(hand))
    except (ValueError, TypeError) as exc:  # a nan or inf asked for: named, not a traceback
        raise SweepError(f"{folder_name(point)}: {exc}") from None
    doc["hand"] = str(hand_file.resolve())
    for node in doc.get("nodes", {}).values():  # files the pipeline names stay its own
        params = node.get("params", {})
        if params.get("shapes_file"):
            params["shapes_file"] = str((base.dir / params["shapes_file"]).resolve())
    out = folder / "pipeline.json"
    out.write_text(json.dumps(doc, indent=2))
    try:
        parse_pipeline(doc, out)
        load_hand(hand_file)
    except ConfigError as exc:
        raise SweepError(f"{folder_name(point)}: {exc}") from None
    return out


def summary_row(point: dict[str, Any], records: list[dict[str, Any]]) -> dict[str, Any]:
    """One point's line of the side-by-side table: its values and the total rates."""
    r = rates(records)
    return {
        "point": point,
        "folder": folder_name(point),
        "trials": len(records),
        "success_pct": r["success"].get("total", {}),
        "drop_pct": r["drop"].get("total", {}),
        "stall_pct": r["stall"].get("total", {}),
    }


def table_md(rows: list[dict[str, Any]], methods: list[str]) -> str:
    params = list(rows[0]["point"]) if rows else []

    def pct(d: dict[str, float], m: str) -> str:
        return f"{d[m]:.1f}" if m in d else "-"

    head = params + [f"success {m}" for m in methods] + [f"drop {m}" for m in methods]
    out = "| " + " | ".join(head) + " | trials |\n|" + "---|" * (len(head) + 1) + "\n"
    for row in rows:
        cells = [str(row["point"][p]) for p in params]
        cells += [pct(row["success_pct"], m) for m in methods]
        cells += [pct(row["drop_pct"], m) for m in methods]
        out += "| " + " | ".join(cells) + f" | {row['trials']} |\n"
    return out


def plot(rows: list[dict[str, Any]], methods: list[str], path: Path) -> None:
    """Success and dropping rates (% of the trials) against the first parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = list(rows[0]["point"])[0]
    xs = [row["point"][first] for row in rows]
    numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in xs)
    pos = xs if numeric else list(range(len(xs)))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharex=True)
    for ax, key, title in ((axes[0], "success_pct", "success"), (axes[1], "drop_pct", "drop")):
        for m in methods:
            ys = [row[key].get(m, math.nan) for row in rows]
            ax.plot(pos, ys, marker="o", label=m)
        ax.set_title(f"{title}, % of the trials")
        ax.set_xlabel(first)
        ax.set_ylim(-5, 105)
        if not numeric:
            ax.set_xticks(pos, [str(x) for x in xs])
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
