"""Durable storage of a sweep: its manifest, its rows file, atomic writes, row parsing.

An output folder holds

``sweep.json``
    the manifest: the format tag, the dtype, the step limit, the chunk size and the
    definition of every scenario and variant in the folder. A re-run must agree with it.
``episodes.csv``
    one row per episode: the grid values (:data:`KEY_COLUMNS`) and every field of
    :class:`jaxnav.Metrics` (:data:`METRIC_COLUMNS`), floats written exactly (``repr``).
    Rows are appended as chunks finish; a finished sweep leaves them in
    :func:`canonical_order`, so the bytes do not depend on where or when chunks ran.
``summary.csv``, ``summary.txt``
    rates with Wilson 95 % intervals and means with normal 95 % intervals per cell.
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

import jax.numpy as jnp
import numpy as np

from jaxnav import scenarios
from jaxnav.closed_loop import Metrics
from jaxnav.mppi import MPPIConfig
from jaxnav.planner import PlannerConfig
from jaxnav.scenarios import Scenario
from jaxnav.status import Outcome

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


def csv_line(values: Sequence) -> str:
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

    return csv_line([cell(row[c]) for c in COLUMNS])


_INT_COLUMNS = ("seed", "success", "collision", "steps", "cusps")


def parse_row(cells: Sequence[str], known: Mapping) -> dict:
    """A row from its CSV cells (the inverse of :func:`format_row`); ValueError if bad."""
    if len(cells) != len(COLUMNS):
        raise ValueError(f"{len(cells)} fields, expected {len(COLUMNS)}")
    row: dict = dict(zip(COLUMNS, cells, strict=True))
    for table, column in (("scenarios", "scenario"), ("variants", "variant")):
        if row[column] not in known[table]:
            raise ValueError(f"{column} {row[column]!r} is not in the manifest")
    if row["outcome"] not in Outcome.labels()[1:]:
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
    if not lines or lines[0] != csv_line(COLUMNS).rstrip("\n"):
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


def canonical_order(rows: Iterable[Mapping], known: Mapping) -> list:
    """``rows`` ordered by scenario and variant as the manifest ``known`` lists them, then by
    σ and seed (a fresh in-process sweep with rising σ appends them in this order)."""
    scenario_rank = {name: i for i, name in enumerate(known["scenarios"])}
    variant_rank = {name: i for i, name in enumerate(known["variants"])}
    return sorted(
        rows,
        key=lambda r: (
            scenario_rank[r["scenario"]],
            variant_rank[r["variant"]],
            r["sigma"],
            r["seed"],
        ),
    )


def write_rows(path: Path, rows: Iterable[Mapping]) -> None:
    """Replace ``path`` by the header and ``rows``, atomically."""
    lines = [csv_line(COLUMNS), *(format_row(r) for r in rows)]
    atomic_write(path, "".join(lines).encode())


def append_lines(path: Path, lines: Sequence[str]) -> None:
    """Append whole lines in one write, then flush them to disk."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, "".join(lines).encode())
        os.fsync(fd)
    finally:
        os.close(fd)


def open_folder(out: Path, wanted: dict) -> tuple[list[dict], dict]:
    """Check or create the folder's manifest and rows file.

    Returns:
        The rows already there, and the folder's manifest (``wanted`` merged into it).
    """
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
        write_rows(episodes_path, [])
    return rows, merged
