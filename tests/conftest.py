"""Test-wide settings: the XLA flags of ``xla_flags.py``, JAX with float64 available and no
silent rank promotion (as diffrax), a persistent compilation cache, and hypothesis profiles.

Hypothesis profile, chosen with the environment variable ``HYPOTHESIS_PROFILE``:

* ``ci`` (default): few examples, no deadline (the first example of a test compiles), the
  same examples every run (``derandomize``) and no example database, so CI is reproducible;
* ``long``: 2000 random examples per test, for a local hunt (``HYPOTHESIS_PROFILE=long
  pytest tests/test_fuzz.py``); failures are kept in the local example database.
"""

import gc
import os
import tempfile

import pytest
from hypothesis import settings
from xla_flags import with_suite_flags

# XLA:CPU flags that compile faster with the same results (tests/xla_flags.py says which and
# why). Set before JAX starts its backend; the environment carries them to the suite's
# subprocesses (CLI, notebooks, Dask workers), whose programs then match the persistent
# cache's. A flag the caller set is kept.
os.environ["XLA_FLAGS"] = with_suite_flags(os.environ.get("XLA_FLAGS", ""))

import jax  # after XLA_FLAGS, which JAX reads when its backend starts

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# A persistent compilation cache: modules free their programs (below) and the CLI tests and
# notebooks run in subprocesses, so the same programs are otherwise compiled again and
# again. The environment variable carries it to the subprocesses; a set one is kept.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", os.path.join(tempfile.gettempdir(), "jaxnav-test-jax-cache")
)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True, database=None)
settings.register_profile("long", max_examples=2000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Free each test module's compiled programs when it ends. XLA:CPU maps memory for every
    program, and the few hundred that the suite compiles in one process pass Linux's default
    limit of 65,530 memory maps (the compilation that crosses it aborts the process)."""
    yield
    jax.clear_caches()
    gc.collect()


def pytest_collection_finish(session):
    """Start executing the notebooks in the background when their tests are collected.

    Every pytest-xdist worker collects every test; only the first starts the run, into the
    folder that this run's id names, where whichever worker runs test_notebooks.py finds it.
    """
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if any(item.path.name == "test_notebooks.py" for item in session.items):
        import notebook_runner

        out = notebook_runner.run_folder(os.environ.get("PYTEST_XDIST_TESTRUNUID"))
        if worker in (None, "gw0"):
            notebook_runner.start(out)
        session.config.notebook_run = out
