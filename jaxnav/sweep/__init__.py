r"""Uncertainty sweeps: closed-loop episodes over a grid, written durably as they finish.

Presets and the grid (:mod:`._presets`), the folder's durable storage format
(:mod:`._store`), the resumable runner (:mod:`._runner`), which runs chunks here or on
any executor, Dask's included (:mod:`._dask`), and the summary statistics with Wilson 95 %
intervals (:mod:`._stats`); every public name is re-exported here.

>>> import tempfile, jaxnav
>>> out = tempfile.mkdtemp()
>>> rows = run(out, ["paper-fig5"], {"tiny": jaxnav.PlannerConfig(rule="sequential",
...     num_durations=8)}, sigmas=[0.1], seeds=2, chunk=2, max_steps=8, progress=False)
>>> [(r["sigma"], r["seed"]) for r in rows]
[(0.1, 0), (0.1, 1)]
"""

from jaxnav.sweep._dask import CONNECT_TIMEOUT, dask_executor, local_cluster
from jaxnav.sweep._presets import (
    DEFAULT_SCENARIOS,
    DEFAULT_SIGMAS,
    DEFAULT_VARIANTS,
    VARIANTS,
    check_sigmas,
    resolve_scenarios,
    resolve_variants,
)
from jaxnav.sweep._runner import (
    chunk_keys,
    chunk_rows,
    episode_rows,
    run,
    run_chunk,
    sample_paths,
)
from jaxnav.sweep._stats import (
    SUMMARY_COLUMNS,
    Z95,
    mean_interval,
    summarize,
    summary_csv,
    summary_text,
    wilson_interval,
    write_summary,
)
from jaxnav.sweep._store import (
    COLUMNS,
    EPISODES,
    FORMAT,
    KEY_COLUMNS,
    MANIFEST,
    METRIC_COLUMNS,
    SUMMARY_CSV,
    SUMMARY_TXT,
    atomic_write,
    canonical_order,
    format_row,
    manifest,
    merge_manifest,
    open_folder,
    parse_row,
    read_rows,
    row_key,
    write_rows,
)

__all__ = [
    "COLUMNS",
    "CONNECT_TIMEOUT",
    "DEFAULT_SCENARIOS",
    "DEFAULT_SIGMAS",
    "DEFAULT_VARIANTS",
    "EPISODES",
    "FORMAT",
    "KEY_COLUMNS",
    "MANIFEST",
    "METRIC_COLUMNS",
    "SUMMARY_COLUMNS",
    "SUMMARY_CSV",
    "SUMMARY_TXT",
    "VARIANTS",
    "Z95",
    "atomic_write",
    "canonical_order",
    "check_sigmas",
    "chunk_keys",
    "chunk_rows",
    "dask_executor",
    "episode_rows",
    "format_row",
    "local_cluster",
    "manifest",
    "mean_interval",
    "merge_manifest",
    "open_folder",
    "parse_row",
    "read_rows",
    "resolve_scenarios",
    "resolve_variants",
    "row_key",
    "run",
    "run_chunk",
    "sample_paths",
    "summarize",
    "summary_csv",
    "summary_text",
    "wilson_interval",
    "write_rows",
    "write_summary",
]
