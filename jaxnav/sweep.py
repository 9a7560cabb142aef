r"""Uncertainty sweeps: closed-loop episodes over a grid, written durably as they finish.

The grid is scenarios × planner variants (a :class:`jaxnav.PlannerConfig`, or an
:class:`jaxnav.mppi.MPPIConfig` for the sampling baseline) × uncertainty levels σ × Monte
Carlo seeds. At
level σ the scenario's initial, actuator and sensor standard deviations are all σ
(:meth:`jaxnav.Scenario.with_uncertainty`, the paper's sweep). Episode ``seed`` runs with
``jax.random.key(seed)`` in every cell, so cells share their random numbers (paired
comparisons across σ and variants).

An output folder holds

``sweep.json``
    the manifest: the format tag, the dtype, the step limit, the chunk size and the
    definition of every scenario and variant in the folder. A re-run must agree with it.
``episodes.csv``
    one row per episode: the grid values (:data:`KEY_COLUMNS`) and every field of
    :class:`jaxnav.Metrics` (:data:`METRIC_COLUMNS`), floats written exactly (``repr``).
``summary.csv``, ``summary.txt``
    rates with Wilson 95 % intervals and means with normal 95 % intervals per cell.

Episodes run in chunks of ``chunk`` consecutive seeds (one :func:`jaxnav.simulate_many`
call, always a full chunk, so every row is computed by the same program whatever was
done before). A finished chunk's rows are appended in one write and flushed to disk; a
re-run reads the rows present and runs only the missing ones. A kill (even SIGKILL) loses
at most the chunks in flight: a torn last line is cut off, never read as a row, and a
resumed sweep ends with the same rows, in the same order, as an uninterrupted one. A file
that is not a sweep of this kind, or is corrupt, is refused and left untouched.

>>> import tempfile, jaxnav
>>> out = tempfile.mkdtemp()
>>> rows = run(out, ["paper-fig5"], {"tiny": jaxnav.PlannerConfig(rule="sequential",
...     num_durations=8)}, sigmas=[0.1], seeds=2, chunk=2, max_steps=8, progress=False)
>>> [(r["sigma"], r["seed"]) for r in rows]
[(0.1, 0), (0.1, 1)]
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav import closed_loop, scenarios
from jaxnav.closed_loop import OUTCOME_NAMES, Episode, Metrics
from jaxnav.mppi import MPPIConfig
from jaxnav.planner import PlannerConfig
from jaxnav.scenarios import Scenario

FORMAT = "jaxnav-sweep/1"
MANIFEST, EPISODES, SUMMARY_CSV, SUMMARY_TXT = (
    "sweep.json",
    "episodes.csv",
    "summary.csv",
    "summary.txt",
)
KEY_COLUMNS = ("scenario", "variant", "sigma", "seed")
METRIC_COLUMNS = Metrics._fields
COLUMNS = KEY_COLUMNS + METRIC_COLUMNS

VARIANTS: dict[str, PlannerConfig | MPPIConfig] = {
    "algorithm1": PlannerConfig(rule="sequential", num_durations=1024),
    "mahalanobis": PlannerConfig(rule="sequential", num_durations=1024, ellipse="full"),
    "refined": PlannerConfig(rule="sequential", num_durations=1024, refine=True, refine_steps=20),
    "paper-rule": PlannerConfig(rule="paper", num_durations=64),
    "risk": PlannerConfig(rule="risk", num_durations=64),
    "default": PlannerConfig(),
    "mppi": MPPIConfig(),
}
"""Named planner variants: the paper's Algorithm 1 (``rule="sequential"``, G = 1024), the
same with the full Mahalanobis ellipse, the same with the optax refinement, the ``paper``
and ``risk`` rules over all candidate families (G = 64), the default config, and the MPPI
baseline (:mod:`jaxnav.mppi`, its defaults)."""

DEFAULT_SCENARIOS = ("paper-fig4a", "paper-fig5")
DEFAULT_VARIANTS = ("algorithm1", "mahalanobis")
DEFAULT_SIGMAS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)


# ---------------------------------------------------------------------------------------
# the grid


def resolve_scenarios(items: Iterable[str | Scenario]) -> dict[str, Scenario]:
    """Scenarios by label from built-in names, TOML paths or :class:`Scenario` objects."""
    out: dict[str, Scenario] = {}
    for item in items:
        s = item if isinstance(item, Scenario) else scenarios.load(item)
        if s.name in out:
            raise ValueError(f"scenarios: two scenarios are named {s.name!r}")
        out[s.name] = s
    if not out:
        raise ValueError("scenarios: give at least one scenario")
    return out


def resolve_variants(items: Iterable[str] | Mapping[str, PlannerConfig | MPPIConfig]) -> dict:
    """Planner configs by name: a mapping name -> config, or names from :data:`VARIANTS`."""
    if isinstance(items, Mapping):
        out = dict(items)
        for name, config in out.items():
            if (
                not isinstance(name, str)
                or not name
                or not isinstance(config, PlannerConfig | MPPIConfig)
            ):
                raise ValueError(
                    f"variants: {name!r} must map a name to a PlannerConfig or an MPPIConfig"
                )
    else:
        out = {}
        for name in items:
            if name not in VARIANTS:
                raise ValueError(f"variants: unknown variant {name!r}; known: {sorted(VARIANTS)}")
            out[name] = VARIANTS[name]
    if not out:
        raise ValueError("variants: give at least one variant")
    return out


def check_sigmas(sigmas: Iterable[float]) -> tuple[float, ...]:
    """The σ levels as floats, each finite and > 0, without repeats."""
    try:
        values = tuple(float(s) for s in sigmas)
    except (TypeError, ValueError):
        raise ValueError(f"sigmas must be numbers, got {sigmas!r}") from None
    if not values:
        raise ValueError("sigmas: give at least one level")
    for s in values:
        if not math.isfinite(s) or s <= 0:
            raise ValueError(f"sigmas must be finite and > 0, got {s}")
    if len(set(values)) != len(values):
        raise ValueError(f"sigmas must not repeat, got {list(values)}")
    return values


def _check_count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value


# ---------------------------------------------------------------------------------------
# rows and files


def _json_normal(x):
    """``x`` as JSON would read it back (tuples become lists), for comparing manifests."""
    return json.loads(json.dumps(x))


def _definition(config: PlannerConfig | MPPIConfig) -> dict:
    """A variant's fields as the manifest records them (an MPPIConfig tagged as such)."""
    fields = dataclasses.asdict(config)
    return {"controller": "mppi", **fields} if isinstance(config, MPPIConfig) else fields


def manifest(
    scenario_map: Mapping[str, Scenario],
    variant_map: Mapping[str, PlannerConfig | MPPIConfig],
    chunk: int,
    max_steps: int,
) -> dict:
    """The manifest of a sweep: what every row in its folder was computed with."""
    dtype = jnp.zeros(()).dtype.name  # float64 under jax_enable_x64, else float32
    return _json_normal(
        {
            "format": FORMAT,
            "dtype": dtype,
            "chunk": chunk,
            "max_steps": max_steps,
            "scenarios": {k: scenarios.to_dict(s) for k, s in scenario_map.items()},
            "variants": {k: _definition(c) for k, c in variant_map.items()},
        }
    )


def merge_manifest(old: dict, new: dict, where: Path) -> dict:
    """``old`` extended by ``new``'s scenarios and variants; a conflict is a ValueError."""
    if not isinstance(old, dict) or old.get("format") != FORMAT:
        raise ValueError(f"{where} is not a {FORMAT} manifest; refusing to use this folder")
    for field in ("dtype", "chunk", "max_steps"):
        if old.get(field) != new[field]:
            raise ValueError(
                f"{where}: the folder's rows were computed with {field}={old.get(field)!r}, "
                f"this sweep uses {new[field]!r}; use another output folder"
            )
    merged = dict(old)
    for table in ("scenarios", "variants"):
        known = dict(old.get(table, {}))
        for name, definition in new[table].items():
            if name in known and known[name] != definition:
                raise ValueError(
                    f"{where}: {table[:-1]} {name!r} is defined differently in this folder; "
                    f"rename it or use another output folder"
                )
            known[name] = definition
        merged[table] = known
    return merged


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` all or nothing: a synced temporary file, then a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _csv_line(values: Sequence) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(values)
    return buffer.getvalue()


def format_row(row: Mapping) -> str:
    """One CSV line of a row; floats in ``repr`` (shortest exact), booleans as 0/1."""

    def cell(value):
        if isinstance(value, bool | np.bool_):
            return str(int(value))
        if isinstance(value, float | np.floating):
            return repr(float(value))
        return str(value)

    return _csv_line([cell(row[c]) for c in COLUMNS])


_INT_COLUMNS = ("seed", "success", "collision", "steps", "cusps")


def parse_row(cells: Sequence[str], known: Mapping) -> dict:
    """A row from its CSV cells (the inverse of :func:`format_row`); ValueError if bad."""
    if len(cells) != len(COLUMNS):
        raise ValueError(f"{len(cells)} fields, expected {len(COLUMNS)}")
    row: dict = dict(zip(COLUMNS, cells, strict=True))
    for table, column in (("scenarios", "scenario"), ("variants", "variant")):
        if row[column] not in known[table]:
            raise ValueError(f"{column} {row[column]!r} is not in the manifest")
    if row["outcome"] not in OUTCOME_NAMES[1:]:
        raise ValueError(f"unknown outcome {row['outcome']!r}")
    for column in COLUMNS[2:]:
        if column == "outcome":
            continue
        value = int(row[column]) if column in _INT_COLUMNS else float(row[column])
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{column} is not finite")
        row[column] = value
    for column in ("success", "collision"):
        if row[column] not in (0, 1):
            raise ValueError(f"{column} must be 0 or 1")
        row[column] = bool(row[column])
    return row


def row_key(row: Mapping) -> tuple:
    """The grid point of a row: (scenario, variant, σ, seed)."""
    return tuple(row[c] for c in KEY_COLUMNS)


def read_rows(path: Path, known: Mapping) -> list[dict]:
    """The rows of ``episodes.csv``; a torn last line (an interrupted append) is cut off.

    Raises:
        ValueError: the file is not a sweep file, or a complete line is not a valid row or
            repeats a grid point; the file is left as it is.
    """
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    try:
        text = data[:end].decode()
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a text file; refusing to overwrite it") from None
    lines = text.splitlines()
    if not lines or lines[0] != _csv_line(COLUMNS).rstrip("\n"):
        raise ValueError(
            f"{path} does not start with the jaxnav sweep header; refusing to overwrite it "
            f"(use another output folder)"
        )
    rows, seen = [], set()
    for number, cells in enumerate(csv.reader(lines[1:]), start=2):
        try:
            row = parse_row(cells, known)
        except ValueError as e:
            raise ValueError(f"{path} line {number} is corrupt: {e}") from None
        if row_key(row) in seen:
            raise ValueError(f"{path} line {number} repeats the grid point {row_key(row)}")
        seen.add(row_key(row))
        rows.append(row)
    if end < len(data):
        with open(path, "r+b") as f:  # drop the torn tail of an interrupted append
            f.truncate(end)
    return rows


def _append(path: Path, lines: Sequence[str]) -> None:
    """Append whole lines in one write, then flush them to disk."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, "".join(lines).encode())
        os.fsync(fd)
    finally:
        os.close(fd)


def open_folder(out: Path, wanted: dict) -> list[dict]:
    """Check or create the folder's manifest and rows file; the rows already there."""
    out.mkdir(parents=True, exist_ok=True)
    manifest_path, episodes_path = out / MANIFEST, out / EPISODES
    old, merged = None, wanted
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise ValueError(f"{manifest_path} is not JSON; refusing to use this folder") from None
        merged = merge_manifest(old, wanted, manifest_path)
    elif episodes_path.exists():
        raise ValueError(
            f"{episodes_path} exists without a {MANIFEST}: not a jaxnav sweep folder; "
            f"refusing to overwrite it"
        )
    rows = read_rows(episodes_path, merged) if episodes_path.exists() else []
    if merged != old:
        atomic_write(manifest_path, (json.dumps(merged, indent=1) + "\n").encode())
    if not episodes_path.exists():
        atomic_write(episodes_path, _csv_line(COLUMNS).encode())
    return rows


# ---------------------------------------------------------------------------------------
# running


def chunk_keys(index: int, chunk: int):
    """PRNG keys of chunk ``index``: ``jax.random.key(seed)`` for its ``chunk`` seeds."""
    seeds = jnp.arange(index * chunk, (index + 1) * chunk)
    return jax.vmap(jax.random.key)(seeds)


def run_chunk(
    scenario: Scenario,
    config: PlannerConfig | MPPIConfig,
    sigma: float,
    index: int,
    chunk: int,
    max_steps,
) -> Episode:
    """The episodes of chunk ``index`` at level σ (a full chunk, leading axis = seeds)."""
    s = scenario.with_uncertainty(sigma)
    return closed_loop.simulate_many(chunk_keys(index, chunk), s, config, max_steps=max_steps)


def sample_paths(
    scenario: Scenario,
    config: PlannerConfig | MPPIConfig,
    sigmas,
    count: int,
    chunk: int,
    max_steps: int,
) -> dict[float, Episode]:
    """The first ``count`` episodes (seeds 0 ..) at every σ, as the sweep computed them.

    They are recomputed chunk by chunk with the sweep's own program, so they are the
    episodes behind the rows of ``episodes.csv`` (for drawing their paths).
    """
    _check_count("count", count, 1)
    out = {}
    for sigma in check_sigmas(sigmas):
        batches = [
            run_chunk(scenario, config, sigma, index, chunk, max_steps)
            for index in range(math.ceil(count / chunk))
        ]
        out[sigma] = jax.tree.map(lambda *a: jnp.concatenate(a)[:count], *batches)
    return out


def episode_rows(scenario: str, variant: str, sigma: float, first_seed: int, metrics) -> list:
    """Rows of a batch of :class:`Metrics` (leading axis = seeds from ``first_seed``)."""
    m = jax.device_get(metrics)
    rows = []
    for i in range(np.shape(m.outcome)[0]):
        row = {"scenario": scenario, "variant": variant, "sigma": sigma, "seed": first_seed + i}
        for field in METRIC_COLUMNS:
            value = getattr(m, field)[i]
            row[field] = value.item()
        row["outcome"] = OUTCOME_NAMES[row["outcome"]]
        rows.append(row)
    return rows


def run(
    out: str | os.PathLike,
    scenario_items: Iterable[str | Scenario] = DEFAULT_SCENARIOS,
    variant_items: Iterable[str] | Mapping[str, PlannerConfig | MPPIConfig] = DEFAULT_VARIANTS,
    *,
    sigmas: Iterable[float] = DEFAULT_SIGMAS,
    seeds: int = 20,
    chunk: int = 10,
    max_steps: int = 60,
    progress: bool = True,
) -> list[dict]:
    """Run (or resume) a sweep into folder ``out``; the rows of this grid, in grid order.

    Args:
        out: output folder (created; an existing sweep folder is resumed).
        scenario_items: built-in names, TOML paths or :class:`Scenario` objects.
        variant_items: names from :data:`VARIANTS` or a mapping name -> PlannerConfig or
            MPPIConfig.
        sigmas: uncertainty levels (all standard deviations of the scenario).
        seeds: Monte Carlo episodes per cell (seeds 0 .. seeds-1).
        chunk: episodes per batched call and per durable write.
        max_steps: step limit of every episode.
        progress: show a progress bar (tqdm, on stderr).

    Returns:
        The rows (dicts over :data:`COLUMNS`) of every grid point of this call, ordered by
        scenario, variant, σ, seed. Rows of other grid points in the folder are kept.

    Raises:
        ValueError: bad arguments, or a folder holding something else (left untouched).
    """
    from tqdm.auto import tqdm

    scenario_map = resolve_scenarios(scenario_items)
    variant_map = resolve_variants(variant_items)
    levels = check_sigmas(sigmas)
    _check_count("seeds", seeds, 1)
    _check_count("chunk", chunk, 1)
    _check_count("max_steps", max_steps, 1)
    out = Path(out)
    wanted = manifest(scenario_map, variant_map, chunk, max_steps)
    rows = open_folder(out, wanted)
    done = {row_key(r): r for r in rows}
    cells = [(s, v, sigma) for s in scenario_map for v in variant_map for sigma in levels]
    missing = sum((s, v, sigma, k) not in done for s, v, sigma in cells for k in range(seeds))
    bar = tqdm(total=missing, unit="episode", disable=not progress, desc="sweep")
    for s, v, sigma in cells:
        for index in range(math.ceil(seeds / chunk)):
            wanted_seeds = range(index * chunk, min((index + 1) * chunk, seeds))
            if all((s, v, sigma, k) in done for k in wanted_seeds):
                continue
            bar.set_postfix_str(f"{s} {v} σ={sigma:g}")
            episodes = run_chunk(scenario_map[s], variant_map[v], sigma, index, chunk, max_steps)
            new = [
                r
                for r in episode_rows(s, v, sigma, index * chunk, episodes.metrics)
                if r["seed"] in wanted_seeds and row_key(r) not in done
            ]
            _append(out / EPISODES, [format_row(r) for r in new])
            done.update((row_key(r), r) for r in new)
            bar.update(len(new))
    bar.close()
    return [done[(s, v, sigma, k)] for s, v, sigma in cells for k in range(seeds)]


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
    return _csv_line(SUMMARY_COLUMNS) + "".join(
        _csv_line([_cell(e[c]) for c in SUMMARY_COLUMNS]) for e in table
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
