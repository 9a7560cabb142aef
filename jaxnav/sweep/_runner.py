"""Running a sweep: chunks of seeds through :func:`jaxnav.simulate_many`, resumable.

The grid is scenarios × planner variants (a :class:`jaxnav.PlannerConfig`, or an
:class:`jaxnav.mppi.MPPIConfig` for the sampling baseline) × uncertainty levels σ × Monte
Carlo seeds. At
level σ the scenario's initial, actuator and sensor standard deviations are all σ
(:meth:`jaxnav.Scenario.with_uncertainty`, the paper's sweep). Episode ``seed`` runs with
``jax.random.key(seed)`` in every cell, so cells share their random numbers (paired
comparisons across σ and variants).

Episodes run in chunks of ``chunk`` consecutive seeds (one :func:`jaxnav.simulate_many`
call, always a full chunk, so every row is computed by the same program whatever was
done before). A chunk is a task: :func:`chunk_rows` is a pure function of its grid values,
so it may run in this process or on any :class:`concurrent.futures.Executor` (a Dask
cluster: :func:`jaxnav.sweep.dask_executor`), in any order. Only this process writes: a
finished chunk's rows are appended in one write and flushed to disk; a re-run reads the
rows present and runs only the missing ones. A kill (even SIGKILL) loses at most the
chunks in flight: a torn last line is cut off, never read as a row. When the grid is done
the file is put in its canonical order (:func:`jaxnav.sweep.canonical_order`), so a
resumed, a distributed and an uninterrupted in-process sweep end with the same bytes. A
file that is not a sweep of this kind, or is corrupt, is refused and left untouched.
"""

from __future__ import annotations

import concurrent.futures
import math
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav import closed_loop
from jaxnav.closed_loop import Episode
from jaxnav.mppi import MPPIConfig
from jaxnav.planner import PlannerConfig
from jaxnav.scenarios import Scenario
from jaxnav.status import Outcome
from jaxnav.sweep._presets import (
    DEFAULT_SCENARIOS,
    DEFAULT_SIGMAS,
    DEFAULT_VARIANTS,
    check_count,
    check_sigmas,
    resolve_scenarios,
    resolve_variants,
)
from jaxnav.sweep._store import (
    EPISODES,
    METRIC_COLUMNS,
    append_lines,
    canonical_order,
    format_row,
    manifest,
    open_folder,
    row_key,
    write_rows,
)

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
    check_count("count", count, 1)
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
        row["outcome"] = Outcome(row["outcome"]).label
        rows.append(row)
    return rows


def chunk_rows(
    scenario_name: str,
    variant_name: str,
    scenario: Scenario,
    config: PlannerConfig | MPPIConfig,
    sigma: float,
    index: int,
    chunk: int,
    max_steps: int,
    x64: bool,
) -> list[dict]:
    """The rows of chunk ``index`` of a cell: a pure function of its arguments.

    This is the task an executor runs, so it carries everything, the float width included
    (``x64``: a worker process does not share the caller's ``jax_enable_x64``).
    """
    with jax.enable_x64(x64):
        episodes = run_chunk(scenario, config, sigma, index, chunk, max_steps)
        return episode_rows(scenario_name, variant_name, sigma, index * chunk, episodes.metrics)


def _portable(tree):
    """``tree`` with its JAX arrays as NumPy arrays: a worker process unpickles a JAX array
    in its own default dtype (float32 unless it enables x64), a NumPy array as it is."""
    return jax.tree.map(lambda x: np.asarray(x) if isinstance(x, jax.Array) else x, tree)


def _finished_chunks(
    tasks: list[tuple], executor: concurrent.futures.Executor | None
) -> Iterator[list[dict]]:
    """The rows of each task as it finishes: in order here, or as completed on ``executor``.

    On an executor a failed chunk does not stop the others: their rows still come, and the
    first error is raised at the end. If the caller stops early (an interrupt), the tasks
    not yet started are cancelled.
    """
    if executor is None:
        for task in tasks:
            yield chunk_rows(*task)
        return
    futures = [executor.submit(chunk_rows, *task) for task in tasks]
    failed = []
    try:
        for future in concurrent.futures.as_completed(futures):
            if future.exception() is None:
                yield future.result()
            else:
                failed.append(future.exception())
    finally:
        for future in futures:
            future.cancel()
    if failed:
        failed[0].add_note(
            f"{len(failed)} of {len(tasks)} chunks failed; the rows of the others are written "
            f"and a re-run computes only the missing ones"
        )
        raise failed[0]


def run(
    out: str | os.PathLike,
    scenario_items: Iterable[str | Scenario] = DEFAULT_SCENARIOS,
    variant_items: Iterable[str] | Mapping[str, PlannerConfig | MPPIConfig] = DEFAULT_VARIANTS,
    *,
    sigmas: Iterable[float] = DEFAULT_SIGMAS,
    seeds: int = 20,
    chunk: int = 10,
    max_steps: int = closed_loop.DEFAULT_MAX_STEPS,
    progress: bool = True,
    executor: concurrent.futures.Executor | None = None,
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
        executor: where the chunks run: ``None`` (this process, one after another) or any
            :class:`concurrent.futures.Executor`, e.g. :func:`dask_executor`'s. The rows
            do not depend on it.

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
    check_count("seeds", seeds, 1)
    check_count("chunk", chunk, 1)
    check_count("max_steps", max_steps, 1)
    if executor is not None and not isinstance(executor, concurrent.futures.Executor):
        raise ValueError(
            f"executor must be a concurrent.futures.Executor or None, got {type(executor).__name__}"
        )
    out = Path(out)
    wanted = manifest(scenario_map, variant_map, chunk, max_steps)
    rows, known = open_folder(out, wanted)
    done = {row_key(r): r for r in rows}
    cells = [(s, v, sigma) for s in scenario_map for v in variant_map for sigma in levels]
    x64 = bool(jax.config.jax_enable_x64)
    scenario_args = {s: _portable(x) for s, x in scenario_map.items()}
    variant_args = {v: _portable(c) for v, c in variant_map.items()}
    tasks = [
        (s, v, scenario_args[s], variant_args[v], sigma, index, chunk, max_steps, x64)
        for s, v, sigma in cells
        for index in range(math.ceil(seeds / chunk))
        if any((s, v, sigma, k) not in done for k in _chunk_seeds(index, chunk, seeds))
    ]
    missing = sum((s, v, sigma, k) not in done for s, v, sigma in cells for k in range(seeds))
    with tqdm(total=missing, unit="episode", disable=not progress, desc="sweep") as bar:
        for finished in _finished_chunks(tasks, executor):
            new = [r for r in finished if r["seed"] < seeds and row_key(r) not in done]
            append_lines(out / EPISODES, [format_row(r) for r in new])
            done.update((row_key(r), r) for r in new)
            bar.set_postfix_str(f"{new[0]['scenario']} {new[0]['variant']} σ={new[0]['sigma']:g}")
            bar.update(len(new))
    ordered = canonical_order(done.values(), known)
    if [row_key(r) for r in ordered] != list(done):
        write_rows(out / EPISODES, ordered)
    return [done[(s, v, sigma, k)] for s, v, sigma in cells for k in range(seeds)]


def _chunk_seeds(index: int, chunk: int, seeds: int) -> range:
    """The seeds of chunk ``index`` that a sweep of ``seeds`` episodes per cell keeps."""
    return range(index * chunk, min((index + 1) * chunk, seeds))
