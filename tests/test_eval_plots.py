"""rates.png and angles.png beside the paper (issue 19, 2): on a subset of shapes the
paper's figures are of that subset or absent, never its totals; the legend names only
the methods that ran."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from beltgrip.eval.paper import TABLE6
from beltgrip.eval.report import paper_rates_comparable, plot_angles, plot_rates, rates_bars


def _rec(obj: str, size: str, method: str, outcome: str, deg: float) -> dict[str, Any]:
    return {
        "object": obj,
        "size": size,
        "method": method,
        "trial": 0,
        "outcome": outcome,
        "final_angle_deg": deg,
    }


def test_a_subset_has_no_paper_rate_bars_a_full_size_has() -> None:
    subset = [_rec("square", "large", "A", "success", 359.0)]
    assert not paper_rates_comparable(subset, "large")
    assert all(paper is None for bars in rates_bars(subset).values() for _, _, paper in bars)
    full = [_rec(o, s, "A", "success", 359.0) for o, s in TABLE6 if s == "large"]
    assert paper_rates_comparable(full, "large")
    assert rates_bars(full)["success"] == [("A\nlarge", 100.0, 50.0)]  # Table 5, A large


def test_the_angle_legend_lists_the_methods_run_and_the_same_samples_paper(
    tmp_path: Path,
) -> None:
    recs = [_rec("square", "large", "A", "success", 359.0), _rec("pear", "small", "A", "stall", 90)]
    assert sorted(plot_angles(recs, tmp_path / "angles.png")) == ["A", "paper (Table 6)"]
    plot_rates(recs, tmp_path / "rates.png")
    assert (tmp_path / "angles.png").stat().st_size > 0 and (tmp_path / "rates.png").exists()
