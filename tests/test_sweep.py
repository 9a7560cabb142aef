"""Sweeps: rows as the closed loop computes them, durable and resumable, refusing others' files."""

import concurrent.futures
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest

import jaxnav
from jaxnav import cli, closed_loop, sweep
from jaxnav.status import Outcome

# One tiny planner and grid for the whole file: every test reuses the same compilation.
TINY = {"tiny": jaxnav.PlannerConfig(rule="sequential", num_durations=8)}
GRID = dict(sigmas=[0.1, 0.3], seeds=5, chunk=2, max_steps=8, progress=False)
SCENARIOS = ["paper-fig5"]


def run_tiny(out, **changes):
    return sweep.run(out, SCENARIOS, TINY, **{**GRID, **changes})


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted sweep: its folder, rows and the bytes of its episodes file."""
    out = tmp_path_factory.mktemp("reference")
    rows = run_tiny(out)
    return out, rows, (out / sweep.EPISODES).read_bytes()


def test_rows_are_the_closed_loop_metrics_of_each_seed(reference):
    _, rows, _ = reference
    assert [(r["sigma"], r["seed"]) for r in rows] == [(s, k) for s in (0.1, 0.3) for k in range(5)]
    # chunk 1 holds seeds 2 and 3, run with jax.random.key(seed) at the scaled uncertainty
    keys = sweep.chunk_keys(1, 2)
    want = jax.vmap(jax.random.key)(np.array([2, 3]))
    assert np.array_equal(jax.random.key_data(keys), jax.random.key_data(want))
    s = jaxnav.scenarios.load("paper-fig5")
    eps = closed_loop.simulate_many(want, s.with_uncertainty(0.3), TINY["tiny"], max_steps=8)
    for i, row in enumerate(rows[5 + 2 : 5 + 4]):
        for field in closed_loop.Metrics._fields:
            value = np.asarray(getattr(eps.metrics, field))[i].item()
            if field == "outcome":
                value = Outcome(value).label
            assert row[field] == value, field


def test_rows_round_trip_exactly_through_the_file(reference):
    out, rows, _ = reference
    manifest = json.loads((out / sweep.MANIFEST).read_text())
    assert sweep.read_rows(out / sweep.EPISODES, manifest) == rows
    assert manifest["chunk"] == 2 and manifest["max_steps"] == 8
    assert manifest["variants"]["tiny"]["num_durations"] == 8


def test_rerun_runs_nothing_and_changes_nothing(reference, monkeypatch):
    out, rows, data = reference
    monkeypatch.setattr(sweep._runner, "run_chunk", lambda *a: pytest.fail("recomputed a chunk"))
    assert run_tiny(out) == rows
    assert (out / sweep.EPISODES).read_bytes() == data


@pytest.mark.parametrize("where", ["header", "mid-line", "line-end-inside-chunk", "one-row"])
def test_resume_from_any_cut_gives_the_uninterrupted_file(reference, tmp_path, where):
    out, rows, data = reference
    ends = [i + 1 for i, b in enumerate(data) if b == ord("\n")]
    cut = {
        "header": ends[0],
        "mid-line": ends[4] + 7,  # a torn append: part of the 5th row
        "line-end-inside-chunk": ends[4],  # the 1st row of a chunk of 2 written
        "one-row": ends[1],
    }[where]
    for name in (sweep.MANIFEST,):
        (tmp_path / name).write_bytes((out / name).read_bytes())
    (tmp_path / sweep.EPISODES).write_bytes(data[:cut])
    assert run_tiny(tmp_path) == rows
    assert (tmp_path / sweep.EPISODES).read_bytes() == data


def test_a_larger_grid_extends_the_folder_keeping_every_row(reference, tmp_path):
    out, rows, data = reference
    for name in (sweep.MANIFEST, sweep.EPISODES):
        (tmp_path / name).write_bytes((out / name).read_bytes())
    more = run_tiny(tmp_path, seeds=7, sigmas=[0.1, 0.2, 0.3])
    old = {sweep.row_key(r): r for r in rows}
    assert all(old[sweep.row_key(r)] == r for r in more if sweep.row_key(r) in old)
    assert len(more) == 21 and len({sweep.row_key(r) for r in more}) == 21
    # seeds 5 and 6 equal an uninterrupted 7-seed sweep's (padded chunks: same program),
    # and the extended file is the fresh one, byte for byte (canonical order)
    fresh = run_tiny(tmp_path / "fresh", seeds=7, sigmas=[0.1, 0.2, 0.3])
    assert fresh == more
    fresh_data = (tmp_path / "fresh" / sweep.EPISODES).read_bytes()
    assert (tmp_path / sweep.EPISODES).read_bytes() == fresh_data != data


def test_sigkill_mid_sweep_then_resume_gives_the_same_rows(reference, tmp_path):
    _, rows, data = reference
    script = textwrap.dedent(
        f"""
        import time, jax
        jax.config.update("jax_enable_x64", True)
        import jaxnav
        from jaxnav import sweep
        append = sweep._runner.append_lines
        def slow(path, lines):  # room to be killed between chunks
            append(path, lines)
            time.sleep(0.5)
        sweep._runner.append_lines = slow
        sweep.run({str(tmp_path)!r}, {SCENARIOS!r},
                  {{"tiny": jaxnav.PlannerConfig(rule="sequential", num_durations=8)}},
                  **{GRID!r})
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE)
    episodes = tmp_path / sweep.EPISODES
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if episodes.exists() and episodes.read_bytes().count(b"\n") >= 4:  # 3 rows or more
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.stderr.read().decode()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = episodes.read_bytes()
    assert 3 <= partial.count(b"\n") - 1 < len(rows)  # killed with work done and left
    assert run_tiny(tmp_path) == rows
    assert episodes.read_bytes() == data


def test_same_keys_give_bit_identical_rows_in_a_fresh_folder(reference, tmp_path):
    _, _, data = reference
    run_tiny(tmp_path)
    assert (tmp_path / sweep.EPISODES).read_bytes() == data


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize(
    "files, match",
    [
        ({sweep.EPISODES: b"a,b\n1,2\n"}, "without a sweep.json"),
        ({sweep.MANIFEST: b"not json"}, "is not JSON"),
        ({sweep.MANIFEST: b'{"format": "other"}'}, "is not a jaxnav-sweep/1 manifest"),
    ],
    ids=["foreign-csv", "manifest-not-json", "foreign-manifest"],
)
def test_foreign_folders_are_refused_and_left_untouched(tmp_path, files, match):
    for name, content in files.items():
        (tmp_path / name).write_bytes(content)
    before = _snapshot(tmp_path)
    with pytest.raises(ValueError, match=match):
        run_tiny(tmp_path)
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda lines: [*lines[:3], b"garbage", *lines[3:]], "line 4 is corrupt: 1 fields"),
        (lambda lines: [*lines, lines[2]], "repeats the grid point"),
        (lambda lines: [b"scenario,variant", *lines[1:]], "does not start with the jaxnav"),
        (lambda lines: [*lines[:2], lines[2].replace(b"tiny", b"other")], "not in the manifest"),
        (lambda lines: [*lines[:2], lines[2].replace(b",0.1,", b",nan,")], "sigma is not finite"),
    ],
    ids=["garbage-line", "duplicate-row", "foreign-header", "unknown-variant", "nan"],
)
def test_corrupt_rows_are_refused_and_left_untouched(reference, tmp_path, edit, match):
    out, _, data = reference
    (tmp_path / sweep.MANIFEST).write_bytes((out / sweep.MANIFEST).read_bytes())
    lines = data.split(b"\n")[:-1]
    (tmp_path / sweep.EPISODES).write_bytes(b"\n".join(edit(lines)) + b"\n")
    before = _snapshot(tmp_path)
    with pytest.raises(ValueError, match=match):
        run_tiny(tmp_path)
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"chunk": 3}, "chunk=2"),
        ({"max_steps": 9}, "max_steps=8"),
        (
            {"variants": {"tiny": jaxnav.PlannerConfig(rule="sequential", num_durations=10)}},
            "variant 'tiny' is defined differently",
        ),
    ],
    ids=["chunk", "max-steps", "variant-redefined"],
)
def test_a_folder_computed_otherwise_is_refused(reference, tmp_path, changes, match):
    out, _, _ = reference
    for name in (sweep.MANIFEST, sweep.EPISODES):
        (tmp_path / name).write_bytes((out / name).read_bytes())
    before = _snapshot(tmp_path)
    variants = changes.pop("variants", TINY)
    with pytest.raises(ValueError, match=match):
        sweep.run(tmp_path, SCENARIOS, variants, **{**GRID, **changes})
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sigmas": []}, "at least one level"),
        ({"sigmas": [0.1, -0.2]}, "finite and > 0, got -0.2"),
        ({"sigmas": [0.1, 0.1]}, "must not repeat"),
        ({"sigmas": ["a"]}, "must be numbers"),
        ({"seeds": 0}, "seeds must be an int >= 1"),
        ({"chunk": True}, "chunk must be an int >= 1"),
        ({"max_steps": 0}, "max_steps must be an int >= 1"),
        ({"executor": 2}, "executor must be a concurrent.futures.Executor or None, got int"),
        ({"variant_items": ["nope"]}, "unknown variant 'nope'"),
        ({"variant_items": {"x": "algorithm1"}}, "must map a name to a PlannerConfig"),
        ({"scenario_items": []}, "at least one scenario"),
        ({"scenario_items": ["paper-fig5", "paper-fig5"]}, "two scenarios are named"),
        ({"scenario_items": ["no-such-scenario"]}, "no-such-scenario"),
    ],
)
def test_bad_arguments_are_refused_before_anything_is_written(tmp_path, kwargs, match):
    args = {"scenario_items": SCENARIOS, "variant_items": TINY, **GRID, **kwargs}
    with pytest.raises(ValueError, match=match):
        sweep.run(tmp_path / "out", **args)
    assert not (tmp_path / "out").exists()


def test_wilson_interval_closed_form_values_and_invariants():
    # hand-computed: 5/10 -> (0.5 ± 1.96·sqrt(0.025 + 0.0096) / 1.3842)
    np.testing.assert_allclose(sweep.wilson_interval(5, 10), (0.236593, 0.763407), atol=1e-6)
    np.testing.assert_allclose(sweep.wilson_interval(0, 10), (0.0, 0.277533), atol=1e-6)
    for n in (1, 7, 100):
        for k in range(n + 1):
            lo, hi = sweep.wilson_interval(k, n)
            assert 0 <= lo <= k / n <= hi <= 1
    assert np.diff(sweep.wilson_interval(50, 100)) < np.diff(sweep.wilson_interval(5, 10))


def _row(seed, outcome, **metrics):
    base = dict(time=1.0, path_length=1.0, cusps=0)
    return {
        "scenario": "s",
        "variant": "v",
        "sigma": 0.1,
        "seed": seed,
        "outcome": outcome,
        "success": outcome == "goal",
        "collision": outcome == "collision",
        **base,
        **metrics,
    }


def test_summary_rates_and_means_over_successes():
    rows = [
        _row(0, "goal", time=4.0, path_length=3.0, cusps=1),
        _row(1, "goal", time=6.0, path_length=5.0, cusps=3),
        _row(2, "collision", time=99.0),
        _row(3, "no_feasible"),
    ]
    (entry,) = sweep.summarize(rows)
    assert entry["episodes"] == 4
    assert (entry["success"], entry["collision"], entry["no_feasible"]) == (0.5, 0.25, 0.25)
    assert (entry["success_lo"], entry["success_hi"]) == sweep.wilson_interval(2, 4)
    assert entry["time"] == 5.0 and entry["path_length"] == 4.0 and entry["cusps"] == 2.0
    np.testing.assert_allclose(entry["time_ci"], sweep.Z95 * np.std([4, 6], ddof=1) / np.sqrt(2))


def test_summary_without_successes_has_empty_cells_not_nan():
    (entry,) = sweep.summarize([_row(0, "collision"), _row(1, "no_feasible")])
    assert entry["time"] is None and entry["time_ci"] is None
    csv_text = sweep.summary_csv([entry])
    assert "nan" not in csv_text.lower()
    header, line = csv_text.splitlines()
    cells = dict(zip(header.split(","), line.split(","), strict=True))
    assert cells["time"] == "" and cells["success"] == "0.0"
    assert "–" in sweep.summary_text([entry])


def test_write_summary_files(reference, tmp_path):
    _, rows, _ = reference
    table = sweep.write_summary(tmp_path, rows)
    assert [e["sigma"] for e in table] == [0.1, 0.3]
    assert (tmp_path / sweep.SUMMARY_CSV).read_text() == sweep.summary_csv(table)
    text = (tmp_path / sweep.SUMMARY_TXT).read_text()
    assert text.count("paper-fig5") == 2 and not any(
        p.name.startswith(".") for p in tmp_path.iterdir()
    )


def test_sample_paths_are_the_episodes_behind_the_rows(reference):
    _, rows, _ = reference
    s = jaxnav.scenarios.load("paper-fig5")
    paths = sweep.sample_paths(s, TINY["tiny"], [0.3], 3, GRID["chunk"], GRID["max_steps"])
    steps = np.asarray(paths[0.3].metrics.steps)
    assert steps.tolist() == [r["steps"] for r in rows[5:8]]


def test_atomic_write_leaves_no_temporary_file(tmp_path):
    target = tmp_path / "x.txt"
    target.write_text("old")
    sweep.atomic_write(target, b"new")
    assert target.read_bytes() == b"new" and os.listdir(tmp_path) == ["x.txt"]


# ---------------------------------------------------------------------------------------
# executors: the rows do not depend on where or in what order chunks ran


class Rerouted(concurrent.futures.Executor):
    """An executor that runs ``task`` (called as ``task(*chunk_args)``) in place of the
    sweep's function, on ``inner``."""

    def __init__(self, inner, task):
        self.inner, self.task = inner, task

    def submit(self, fn, /, *args, **kwargs):
        assert fn is sweep.chunk_rows
        return self.inner.submit(self.task, *args, **kwargs)


def test_rows_out_of_order_are_put_in_canonical_order_computing_nothing(reference, tmp_path):
    out, rows, data = reference
    (tmp_path / sweep.MANIFEST).write_bytes((out / sweep.MANIFEST).read_bytes())
    header, *lines = data.splitlines(keepends=True)
    (tmp_path / sweep.EPISODES).write_bytes(header + b"".join(reversed(lines)))
    refusing = Rerouted(None, None)
    assert sweep.run(tmp_path, SCENARIOS, TINY, **GRID, executor=refusing) == rows
    assert (tmp_path / sweep.EPISODES).read_bytes() == data


def test_a_thread_pool_gives_the_in_process_file(reference, tmp_path):
    _, rows, data = reference
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        assert run_tiny(tmp_path, executor=pool) == rows
    assert (tmp_path / sweep.EPISODES).read_bytes() == data


def test_a_failed_chunk_keeps_the_others_and_a_rerun_computes_only_it(reference, tmp_path):
    _, rows, data = reference
    ran, failures = [], [RuntimeError("worker lost")]

    def fail_once(*task):
        ran.append(task[4:6])  # σ, chunk index
        if task[4:6] == (0.1, 1) and failures:
            raise failures.pop()
        return sweep.chunk_rows(*task)

    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        with pytest.raises(RuntimeError, match="worker lost") as error:
            run_tiny(tmp_path, executor=Rerouted(pool, fail_once))
        assert "1 of 6 chunks failed" in "".join(error.value.__notes__)
        assert len(ran) == 6  # the chunks after the failed one ran all the same
        manifest = json.loads((tmp_path / sweep.MANIFEST).read_text())
        kept = {sweep.row_key(r) for r in sweep.read_rows(tmp_path / sweep.EPISODES, manifest)}
        lost = {("paper-fig5", "tiny", 0.1, 2), ("paper-fig5", "tiny", 0.1, 3)}
        assert kept == {sweep.row_key(r) for r in rows} - lost
        ran.clear()
        assert run_tiny(tmp_path, executor=Rerouted(pool, fail_once)) == rows
    assert ran == [(0.1, 1)]
    assert (tmp_path / sweep.EPISODES).read_bytes() == data


@pytest.fixture(scope="module")
def dask_client():
    """A client of a local 2-worker Dask cluster on 127.0.0.1 (skipped without the extra)."""
    distributed = pytest.importorskip("distributed")
    with sweep.local_cluster(2) as cluster, distributed.Client(cluster) as client:
        yield client


def test_a_two_worker_dask_cluster_gives_the_in_process_file(reference, dask_client, tmp_path):
    _, rows, data = reference
    log = tmp_path / "pids"

    def on_worker(*task):
        with open(log, "a") as f:
            f.write(f"{os.getpid()}\n")
        return sweep.chunk_rows(*task)

    with dask_client.get_executor(pure=False) as executor:
        assert run_tiny(tmp_path / "out", executor=Rerouted(executor, on_worker)) == rows
    assert (tmp_path / "out" / sweep.EPISODES).read_bytes() == data
    pids = log.read_text().split()
    assert len(pids) == 6 and len(set(pids)) == 2 and str(os.getpid()) not in pids


def _cli_sweep(out, *engine):
    args = ["sweep", "--out", str(out), "--scenarios", *SCENARIOS, "--variants", "tiny"]
    args += ["--sigmas", "0.1", "0.3", "--seeds", "5", "--chunk", "2", "--max-steps", "8"]
    return cli.main([*args, "--no-plots", "--quiet", *engine])


def test_cli_workers_and_scheduler_give_the_in_process_file(
    reference, dask_client, tmp_path, monkeypatch
):
    """Both engine options of ``jaxnav sweep``. ``--workers N`` asks ``local_cluster`` for
    N workers; the spy answers with the fixture's cluster (whose workers have compiled the
    tiny program already) instead of starting processes that would compile it again:
    ``local_cluster`` itself is the fixture's, tested above."""
    _, _, data = reference
    monkeypatch.setitem(sweep.VARIANTS, "tiny", TINY["tiny"])
    assert _cli_sweep(tmp_path / "a", "--scheduler", dask_client.scheduler.address) == 0
    assert (tmp_path / "a" / sweep.EPISODES).read_bytes() == data
    asked = []

    @contextlib.contextmanager
    def the_fixtures_cluster(workers):
        asked.append(workers)
        yield dask_client.cluster

    monkeypatch.setattr(sweep._dask, "local_cluster", the_fixtures_cluster)
    assert _cli_sweep(tmp_path / "b", "--workers", "3") == 0
    assert asked == [3]
    assert (tmp_path / "b" / sweep.EPISODES).read_bytes() == data
    assert dask_client.status == "running"  # the CLI's own client closed, not the cluster


def test_a_worker_killed_mid_chunk_loses_no_row(reference, dask_client, tmp_path):
    _, rows, data = reference
    marker = tmp_path / "killed"
    before = set(dask_client.run(os.getpid).values())

    def die_once_in_the_last_chunk(*task):
        if task[4:6] == (0.3, 2):  # σ, chunk index
            try:
                os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
            except FileExistsError:
                pass
            else:
                os.kill(os.getpid(), signal.SIGKILL)
        return sweep.chunk_rows(*task)

    with dask_client.get_executor(pure=False) as executor:
        out = tmp_path / "out"
        assert run_tiny(out, executor=Rerouted(executor, die_once_in_the_last_chunk)) == rows
    assert marker.exists()  # a worker died in the middle of a chunk ...
    dask_client.wait_for_workers(2, timeout=60)
    assert len(before - set(dask_client.run(os.getpid).values())) == 1  # ... and was replaced
    assert (out / sweep.EPISODES).read_bytes() == data


def test_a_scheduler_that_does_not_answer_is_one_error_line_within_seconds(
    tmp_path, capfd, monkeypatch
):
    pytest.importorskip("distributed")
    monkeypatch.setitem(sweep.VARIANTS, "tiny", TINY["tiny"])
    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    assert _cli_sweep(tmp_path / "out", "--scheduler", f"tcp://127.0.0.1:{port}") == 2
    assert time.monotonic() - start < sweep.CONNECT_TIMEOUT + 5
    lines = capfd.readouterr().err.strip().splitlines()
    assert lines == [
        f"jaxnav: error: no Dask scheduler answers at tcp://127.0.0.1:{port} within 5 s (OSError)"
    ]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({}, "either workers"),
        ({"workers": 2, "scheduler": "tcp://127.0.0.1:1"}, "either workers"),
        ({"workers": 0}, "workers must be an int >= 1"),
        ({"scheduler": "tcp://x:1", "connect_timeout": 0}, "connect_timeout must be finite"),
    ],
)
def test_dask_executor_refuses_bad_arguments(kwargs, match):
    pytest.importorskip("distributed")
    with pytest.raises(ValueError, match=match), sweep.dask_executor(**kwargs):
        pass
