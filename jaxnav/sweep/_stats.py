"""Sweep statistics: per-cell rates with Wilson 95 % intervals, means with normal ones."""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from jaxnav.sweep._store import SUMMARY_CSV, SUMMARY_TXT, atomic_write, csv_line

# ---------------------------------------------------------------------------------------
# summary

Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (95 % by default).

    >>> [round(x, 4) for x in wilson_interval(0, 10)]
    [0.0, 0.2775]
    """
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # the bounds at k = 0 and k = n are exactly 0 and 1 (centre = half there, to rounding)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def mean_interval(values: Sequence[float], z: float = Z95) -> tuple[float | None, float | None]:
    """Mean and the half-width of its normal 95 % interval (None where undefined)."""
    if not values:
        return None, None
    mean = float(np.mean(values))
    if len(values) < 2:
        return mean, None
    return mean, z * float(np.std(values, ddof=1)) / math.sqrt(len(values))


SUMMARY_COLUMNS = (
    "scenario",
    "variant",
    "sigma",
    "episodes",
    *(f"{r}{s}" for r in ("success", "collision") for s in ("", "_lo", "_hi")),
    "no_feasible",
    "step_limit",
    *(f"{m}{s}" for m in ("time", "path_length", "cusps") for s in ("", "_ci")),
)
"""Per cell: rates (Wilson 95 % bounds ``_lo``/``_hi``) and, over the successful episodes,
the mean time, path length and cusps (``_ci``: half-width of the normal 95 % interval;
empty where no episode succeeded or only one did)."""


def summarize(rows: Iterable[Mapping]) -> list[dict]:
    """One summary row (:data:`SUMMARY_COLUMNS`) per (scenario, variant, σ), in row order."""
    cells: dict[tuple, list] = {}
    for r in rows:
        cells.setdefault((r["scenario"], r["variant"], r["sigma"]), []).append(r)
    table = []
    for (s, v, sigma), group in cells.items():
        n = len(group)
        entry = {"scenario": s, "variant": v, "sigma": sigma, "episodes": n}
        for rate in ("success", "collision"):
            k = sum(bool(r[rate]) for r in group)
            entry[rate] = k / n
            entry[f"{rate}_lo"], entry[f"{rate}_hi"] = wilson_interval(k, n)
        for outcome in ("no_feasible", "step_limit"):
            entry[outcome] = sum(r["outcome"] == outcome for r in group) / n
        successes = [r for r in group if r["success"]]
        for metric in ("time", "path_length", "cusps"):
            entry[metric], entry[f"{metric}_ci"] = mean_interval([r[metric] for r in successes])
        table.append(entry)
    return table


def _cell(value) -> str:
    if value is None:
        return ""
    return repr(float(value)) if isinstance(value, float) else str(value)


def summary_csv(table: Sequence[Mapping]) -> str:
    """The summary as CSV (empty cells where undefined)."""
    return csv_line(SUMMARY_COLUMNS) + "".join(
        csv_line([_cell(e[c]) for c in SUMMARY_COLUMNS]) for e in table
    )


def summary_text(table: Sequence[Mapping]) -> str:
    """The summary as an aligned text table (rates with 95 % intervals, means ± 95 %)."""

    def rate(e, name):
        return f"{e[name]:.2f} [{e[name + '_lo']:.2f}, {e[name + '_hi']:.2f}]"

    def mean(e, name):
        if e[name] is None:
            return "–"
        return f"{e[name]:.2f}" + ("" if e[name + "_ci"] is None else f" ± {e[name + '_ci']:.2f}")

    header = ("scenario", "variant", "σ", "n", "success", "collision", "no feas.")
    header += ("time*", "length*", "cusps*")
    body = [
        (
            e["scenario"],
            e["variant"],
            f"{e['sigma']:g}",
            str(e["episodes"]),
            rate(e, "success"),
            rate(e, "collision"),
            f"{e['no_feasible']:.2f}",
            mean(e, "time"),
            mean(e, "path_length"),
            mean(e, "cusps"),
        )
        for e in table
    ]
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in [header, *body]]
    note = "rates: Wilson 95 % intervals; * mean over successful episodes ± 95 % interval"
    return "\n".join([*lines, note]) + "\n"


def write_summary(out: str | os.PathLike, rows: Iterable[Mapping]) -> list[dict]:
    """Summarise ``rows`` into ``OUT/summary.csv`` and ``OUT/summary.txt`` (atomically)."""
    out = Path(out)
    table = summarize(rows)
    atomic_write(out / SUMMARY_CSV, summary_csv(table).encode())
    atomic_write(out / SUMMARY_TXT, summary_text(table).encode())
    return table
