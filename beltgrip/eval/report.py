"""Reports of an experiment: results.json, Tables 5 and 6 beside the paper's, plots.

An errored trial (outcome "error": the trial did not run to an outcome, e.g. its
pipeline failed) is no result: `split_errors` takes it out of every rate, angle, table
cell, plot and summary figure here, and `errors_md` lists it apart with its message.
"""

from __future__ import annotations

import json
import statistics
from collections import defaultdict
from pathlib import Path
from typing import Any

from beltgrip.eval.paper import METHODS, TABLE5, TABLE6, TABLE6_TOTAL
from beltgrip.eval.trial import record_key

CASES = (("success", "Success"), ("stall", "Failure to rotate"), ("drop", "Dropping"))
ERROR = "error"  # the outcome of a trial that did not run to an outcome (experiment.py)
SIZES = ("large", "small", "custom")  # the order of the tables' rows


def split_errors(
    records: list[dict[str, Any]],
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(trials that ran to an outcome, errored trials): the one place that tells them
    apart, so that no report counts an error as a failure or its missing angle as 0."""
    ran = [r for r in records if r["outcome"] != ERROR]
    return ran, [r for r in records if r["outcome"] == ERROR]


def _sizes(records: list[dict[str, Any]]) -> list[str]:
    """The sizes the records have, in table order, then "total"."""
    have = {r["size"] for r in records}
    return [s for s in SIZES if s in have] + ["total"]


def rates(records: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """{case: {size|total: {method: % of the trials that ran}}}; timeouts ("other") count
    in none of the paper's three cases and are reported apart; errored trials are in no
    rate (a method/size whose trials all errored has none)."""
    ran, _ = split_errors(records)
    out: dict[str, dict[str, dict[str, float]]] = {c: {} for c, _ in CASES}
    out["other"] = {}
    for size in _sizes(ran):
        for m in METHODS:
            rs = [r for r in ran if r["method"] == m and size in ("total", r["size"])]
            if not rs:
                continue
            for case in out:
                n = sum(
                    1
                    for r in rs
                    if (r["outcome"] == case)
                    or (case == "other" and r["outcome"] not in ("success", "stall", "drop"))
                )
                out[case].setdefault(size, {})[m] = 100.0 * n / len(rs)
    return out


def angles(records: list[dict[str, Any]]) -> dict[tuple[str, str], dict[str, tuple[float, float]]]:
    """{(object, size): {method: (mean, std) of the final angle}} of the trials that ran."""
    groups: dict[tuple[str, str, str], list[float]] = defaultdict(list)
    for r in split_errors(records)[0]:
        groups[(r["object"], r["size"], r["method"])].append(r["final_angle_deg"])
    out: dict[tuple[str, str], dict[str, tuple[float, float]]] = defaultdict(dict)
    for (o, s, m), v in groups.items():
        out[(o, s)][m] = (statistics.fmean(v), statistics.pstdev(v) if len(v) > 1 else 0.0)
    return out


def _fmt(x: float | None, nd: int = 1) -> str:
    return "—" if x is None else f"{x:.{nd}f}"


def _counts(records: list[dict[str, Any]]) -> str:
    ran, errors = split_errors(records)
    if not errors:
        return f"{len(records)} trials."
    return (
        f"{len(records)} trials: {len(ran)} ran, {len(errors)} errored "
        "(in no figure here; listed below)."
    )


def errors_md(records: list[dict[str, Any]]) -> str:
    """The errored trials, one line each with its message (first line; the full one is
    in results.json), or "" if none errored."""
    errors = split_errors(records)[1]
    if not errors:
        return ""
    lines = ["", f"## Errored trials ({len(errors)}): no result, in no table or rate", ""]
    for r in errors:
        msg = (str(r.get("detail") or "no message").splitlines() or ["no message"])[0]
        lines.append(f"- {record_key(r)}: {msg}")
    return "\n".join(lines) + "\n"


def table5_md(records: list[dict[str, Any]]) -> str:
    r = rates(records)
    methods = [m for m in METHODS if any(m in v for v in r["success"].values())]
    head = "| Case | Size | " + " | ".join(f"{m} (ours) | {m} (paper)" for m in methods) + " |"
    lines = [
        "# Table 5: success, failure to rotate, dropping (% of the trials that ran)",
        "",
        f"{_counts(records)} Ours: this simulator; paper: the real hand (its Table 5).",
        "",
        head,
        "|" + "---|" * (2 + 2 * len(methods)),
    ]
    sizes = _sizes(split_errors(records)[0])
    custom = "custom" in sizes  # the paper's totals are of its samples, not of these
    for case, label in CASES:
        for size in sizes:
            cells = []
            for m in methods:
                paper = None if custom and size == "total" else TABLE5[case].get(size, {}).get(m)
                cells += [_fmt(r[case].get(size, {}).get(m)), _fmt(paper)]
            lines.append(f"| {label} | {size} | " + " | ".join(cells) + " |")
    other = r["other"].get("total", {})
    if any(v > 0 for v in other.values()):
        lines += [
            "",
            "Timeouts (in none of the paper's cases), % of the trials that ran: "
            + ", ".join(f"{m} {_fmt(v)}" for m, v in other.items()),
        ]
    return "\n".join(lines) + "\n" + errors_md(records)


def table6_md(records: list[dict[str, Any]]) -> str:
    a = angles(records)
    methods = [m for m in METHODS if any(m in v for v in a.values())]
    lines = [
        "# Table 6: rotation angle (deg), mean ± std. dev. over trials",
        "",
        "**Bold**: every trial of that sample reached the goal. Paper: its Table 6.",
        "",
        _counts(records),
        "",
        "| Shape | Size | " + " | ".join(f"{m} (ours) | {m} (paper)" for m in methods) + " |",
        "|" + "---|" * (2 + 2 * len(methods)),
    ]
    ok: dict[tuple[str, str, str], bool] = defaultdict(lambda: True)
    n_err: dict[tuple[str, str, str], int] = defaultdict(int)
    for r in records:
        ok[(r["object"], r["size"], r["method"])] &= r["outcome"] == "success"
        n_err[(r["object"], r["size"], r["method"])] += r["outcome"] == ERROR
    seen = list(dict.fromkeys((r["object"], r["size"]) for r in records))
    for o, s in seen:
        cells = []
        for m in methods:
            mean_std = a.get((o, s), {}).get(m)
            txt = "—" if mean_std is None else f"{mean_std[0]:.1f} ± {mean_std[1]:.1f}"
            if mean_std is not None and ok[(o, s, m)]:
                txt = f"**{txt}**"
            if n_err[(o, s, m)]:  # the mean is of the others only, or there is none
                txt = f"{txt} ({n_err[(o, s, m)]} errored)" if mean_std else "errored"
            p = TABLE6.get((o, s), {}).get(m)
            cells += [txt, "—" if p is None else f"{p[0]:.1f} ± {p[1]:.1f}"]
        lines.append(f"| {o} | {s} | " + " | ".join(cells) + " |")
    for s in _sizes(split_errors(records)[0])[:-1] or ["large", "small"]:
        cells = []
        for m in methods:
            v = [x[m][0] for (o, sz), x in a.items() if sz == s and m in x]
            paper = TABLE6_TOTAL.get(s, {}).get(m)
            ours = statistics.fmean(v) if v else None
            cells += [_fmt(ours), _fmt(None if paper is None else paper[0])]
        lines.append(f"| Total | {s} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# A sample's class in Table 6 (issue 17): what a reader compares before the degrees.
# (not the tables' bold, which marks every trial reaching the goal within 1 deg)
TURNED_MEAN_DEG = 355.0  # a full revolution on average ...
TURNED_SD_DEG = 5.0  # ... with near-zero spread
PARTIAL_MEAN_DEG = 180.0  # past a half turn on average, but not every time


def table6_class(mean_deg: float, sd_deg: float) -> str:
    """turned (mean >= 355 deg and sd < 5 deg), partial (mean >= 180 deg) or stopped."""
    if mean_deg >= TURNED_MEAN_DEG and sd_deg < TURNED_SD_DEG:
        return "turned"
    return "partial" if mean_deg >= PARTIAL_MEAN_DEG else "stopped"


def table6_agreement(records: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per method: on how many samples our class (table6_class of the trials' mean and sd)
    is the paper's, of how many samples both have, and which differ."""
    a = angles(records)
    out: dict[str, dict[str, Any]] = {}
    for m in METHODS:
        same, differ = 0, []
        for (o, s), by_method in a.items():
            ours, paper = by_method.get(m), TABLE6.get((o, s), {}).get(m)
            if ours is None or paper is None:
                continue
            c_ours, c_paper = table6_class(*ours), table6_class(*paper)
            if c_ours == c_paper:
                same += 1
            else:
                differ.append(f"{o}/{s}: {c_ours} (paper {c_paper})")
        if same or differ:
            out[m] = {"same": same, "samples": same + len(differ), "differ": differ}
    return out


def table6_agreement_md(records: list[dict[str, Any]]) -> str:
    agree = table6_agreement(records)
    lines = [
        "## Agreement with the paper's Table 6, per sample",
        "",
        f"Each sample's class: turned (mean >= {TURNED_MEAN_DEG:g} deg and sd < "
        f"{TURNED_SD_DEG:g} deg), partial (mean >= {PARTIAL_MEAN_DEG:g} deg) or stopped.",
        "",
        "| method | same class as the paper | samples that differ |",
        "|---|---|---|",
    ]
    for m, v in agree.items():
        lines.append(f"| {m} | {v['same']} of {v['samples']} | {'; '.join(v['differ']) or '—'} |")
    return "\n".join(lines) + "\n"


def paper_rates_comparable(records: list[dict[str, Any]], size: str) -> bool:
    """Whether the paper's Table 5 rates of `size` compare with ours: they are over all of
    its shapes of that size, so only a run of every one of them (or more) is comparable.
    On a subset (`eval --objects ...`) the paper's totals would be another population, and
    the paper gives no per-shape rates to take the same subset of."""
    paper = {o for o, s in TABLE6 if s == size}
    ours = {r["object"] for r in records if r["size"] == size}
    return bool(paper) and paper <= ours


def rates_bars(
    records: list[dict[str, Any]],
) -> dict[str, list[tuple[str, float, float | None]]]:
    """{case: [(tick label, ours %, paper % or None)]}: the bars of rates.png, a bar for
    each method and size that ran; the paper's only where it is comparable
    (paper_rates_comparable)."""
    r = rates(records)
    out: dict[str, list[tuple[str, float, float | None]]] = {}
    for case, _ in CASES:
        bars: list[tuple[str, float, float | None]] = []
        for m in METHODS:
            for s in ("large", "small", "custom"):
                if m not in r[case].get(s, {}):
                    continue
                comparable = paper_rates_comparable(records, s)
                paper = TABLE5[case].get(s, {}).get(m) if comparable else None
                bars.append((f"{m}\n{s}", r[case][s][m], paper))
        out[case] = bars
    return out


def plot_rates(records: list[dict[str, Any]], path: Path) -> None:
    """Success, failure-to-rotate and drop rates per method and size beside the paper's
    Table 5, which is drawn only for a size run on all of the paper's shapes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bars = rates_bars(records)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
    for ax, (case, label) in zip(axes, CASES, strict=True):
        idx = range(len(bars[case]))
        paper = [(i, b[2]) for i, b in zip(idx, bars[case], strict=True) if b[2] is not None]
        dx = 0.2 if paper else 0.0  # ours centred on its tick when no paper bar is beside
        ax.bar([i - dx for i in idx], [b[1] for b in bars[case]], 0.4, label="ours (sim)")
        if paper:
            ax.bar(
                [i + 0.2 for i, _ in paper],
                [p for _, p in paper],
                0.4,
                label="paper (real hand, Table 5)",
                alpha=0.6,
            )
        ax.set_xticks(list(idx), [b[0] for b in bars[case]], fontsize=8)
        ax.set_title(label)
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("% of trials")
    axes[0].legend(fontsize=8)
    if any(b[2] is None for bs in bars.values() for b in bs):
        fig.text(
            0.5,
            0.01,
            "no paper bar where only some of the paper's shapes ran: its Table 5 is over all "
            "of them (angles.png has the paper's per-shape Table 6)",
            ha="center",
            fontsize=8,
        )
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_angles(records: list[dict[str, Any]], path: Path) -> list[str]:
    """Final angle per sample and method (mean, sd), with the paper's Table 6 value of the
    same sample and method as a mark on each bar: the same subset, whatever ran. Returns
    the legend's labels: the methods that ran, and the paper's mark if any was drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = angles(records)
    keys = list(a)  # the samples with a trial that ran: an errored one has no angle
    methods = [m for m in METHODS if any(m in a[k] for k in keys)]
    fig, ax = plt.subplots(figsize=(max(6, 0.45 * len(keys)), 4))
    width = 0.8 / max(len(methods), 1)
    paper_x: list[float] = []
    paper_y: list[float] = []
    for j, m in enumerate(methods):
        xs = [i + (j - (len(methods) - 1) / 2) * width for i in range(len(keys))]
        ys = [a[k].get(m, (float("nan"), 0.0))[0] for k in keys]
        es = [a[k].get(m, (0.0, 0.0))[1] for k in keys]
        ax.bar(xs, ys, width, yerr=es, label=m)
        for x, k in zip(xs, keys, strict=True):
            paper = TABLE6.get(k, {}).get(m)
            if m in a[k] and paper is not None:
                paper_x.append(x)
                paper_y.append(paper[0])
    if paper_x:
        ax.plot(paper_x, paper_y, "_", c="crimson", ms=14, mew=2.5, label="paper (Table 6)")
    ax.axhline(360, color="k", lw=0.8, ls="--")
    ax.set_xticks(range(len(keys)), [f"{o}\n{s}" for o, s in keys], rotation=90, fontsize=7)
    ax.set_ylabel("final angle (deg)")
    labels: list[str] = []
    if methods:
        leg = ax.legend(fontsize=8)
        labels = [t.get_text() for t in leg.get_texts()]
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return labels


def write_reports(records: list[dict[str, Any]], out: Path, meta: dict[str, Any]) -> None:
    ran, errors = split_errors(records)
    summary = {
        "trials": len(records),
        "ran": len(ran),
        "errored": [{"trial": record_key(r), "detail": r.get("detail", "")} for r in errors],
        "rates": rates(records),
        "angles": {f"{o}/{s}": v for (o, s), v in angles(records).items()},
        "table6_agreement": table6_agreement(records),
        **meta,
    }
    (out / "results.json").write_text(json.dumps({"summary": summary, "trials": records}, indent=1))
    (out / "table5.md").write_text(table5_md(records))
    (out / "table6.md").write_text(
        table6_md(records) + "\n" + table6_agreement_md(records) + errors_md(records)
    )
    plot_rates(records, out / "rates.png")
    plot_angles(records, out / "angles.png")


def load_records(folder: Path) -> list[dict[str, Any]]:
    """The trials of an earlier `beltgrip eval --out folder`: results.json, or the
    trials.jsonl of a run that has not finished. ValueError names what is missing."""
    res, log = folder / "results.json", folder / "trials.jsonl"
    try:
        if res.exists():
            return list(json.loads(res.read_text())["trials"])
        if log.exists():
            return [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{folder}: not an eval result ({type(exc).__name__}: {exc})") from exc
    raise ValueError(f"{folder}: no results.json or trials.jsonl")


def outcome_text(r: dict[str, Any]) -> str:
    """A trial's outcome and final angle, or "error" alone (an errored trial has no
    angle; an old record's 0.0 there is no measurement)."""
    if r["outcome"] == ERROR:
        return ERROR
    return f"{r['outcome']} {r['final_angle_deg']:.1f}"


def compare(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> dict[str, Any]:
    """Two runs on the trials they share (same method, object, size, trial number): how
    many end with the same outcome, how many identically (final angle and frame count),
    the rates of each run over those trials, and the trials that end differently."""
    ka = {record_key(r): r for r in a}
    kb = {record_key(r): r for r in b}
    keys = sorted(ka.keys() & kb.keys())
    common_a, common_b = [ka[k] for k in keys], [kb[k] for k in keys]
    differ = [
        {"trial": k, "a": outcome_text(ka[k]), "b": outcome_text(kb[k])}
        for k in keys
        if ka[k]["outcome"] != kb[k]["outcome"]
    ]
    identical = sum(
        ERROR not in (ka[k]["outcome"], kb[k]["outcome"])
        and ka[k]["final_angle_deg"] == kb[k]["final_angle_deg"]
        and ka[k]["frames"] == kb[k]["frames"]
        for k in keys
    )
    return {
        "common": len(keys),
        "only_a": len(ka) - len(keys),
        "only_b": len(kb) - len(keys),
        "same_outcome": len(keys) - len(differ),
        "identical": identical,
        "errored_a": len(split_errors(common_a)[1]),
        "errored_b": len(split_errors(common_b)[1]),
        "rates_a": rates(common_a) if keys else {},
        "rates_b": rates(common_b) if keys else {},
        "differ": differ,
    }


def compare_md(c: dict[str, Any], name_a: str, name_b: str) -> str:
    """compare()'s result as text: the agreement, the success / dropping rates side by
    side, and every trial that ends differently."""
    lines = [
        f"{c['common']} common trials ({c['only_a']} only in {name_a}, {c['only_b']} only in "
        f"{name_b}): {c['same_outcome']} with the same outcome, {c['identical']} identical "
        "(final angle and frames)",
        "",
    ]
    if c.get("errored_a") or c.get("errored_b"):
        lines[-1:-1] = [
            f"errored (in no rate): {c['errored_a']} in {name_a}, {c['errored_b']} in {name_b}"
        ]
    if c["common"]:
        lines += [f"| % of common trials | {name_a} | {name_b} |", "|---|---|---|"]
        for case, label in (*CASES, ("other", "Timeout")):
            for m in METHODS:
                ra = c["rates_a"][case].get("total", {}).get(m)
                rb = c["rates_b"][case].get("total", {}).get(m)
                if ra is not None or rb is not None:
                    lines.append(f"| {label}, {m} | {_fmt(ra)} | {_fmt(rb)} |")
        lines.append("")
    for d in c["differ"]:
        lines.append(f"- {d['trial']}: {d['a']} -> {d['b']}")
    return "\n".join(lines) + "\n"
