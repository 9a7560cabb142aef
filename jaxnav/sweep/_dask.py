"""Dask distributed as the sweep's engine: a local cluster, or one that is already running.

The sweep hands each chunk to a :class:`concurrent.futures.Executor`; this module only
makes one that runs on Dask. Nothing else in the sweep knows about Dask, so another engine
(Ray, an MPI pool) plugs in the same way: anything with ``submit`` and futures.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from concurrent.futures import Executor

from jaxnav._checks import check_number
from jaxnav.sweep._presets import check_count

CONNECT_TIMEOUT = 5.0
"""Seconds to wait for a scheduler to answer before giving up."""


def _distributed():
    """The ``distributed`` package, or an ImportError saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise ImportError(
            "sweeps on Dask need the dask extra: pip install 'jaxnav[dask]'"
        ) from None
    return distributed


@contextlib.contextmanager
def dask_executor(
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    connect_timeout: float = CONNECT_TIMEOUT,
) -> Iterator[Executor]:
    """An executor on Dask for :func:`jaxnav.sweep.run`; the cluster lives as long as the block.

    Give exactly one of:

    Args:
        workers: start a local cluster of this many worker processes (one thread each,
            started by spawn, no dashboard, on 127.0.0.1). A worker compiles each program
            once, or loads it from the persistent compilation cache.
        scheduler: the address of a running scheduler (``tcp://HOST:PORT``, as printed by
            ``dask scheduler``), whose workers have jaxnav installed.
        connect_timeout: seconds to wait for ``scheduler`` to answer.

    Raises:
        ValueError: both or neither of ``workers`` and ``scheduler``, or a bad count.
        ConnectionError: no scheduler answers at ``scheduler`` within ``connect_timeout``.
        ImportError: the ``dask`` extra is not installed.

    >>> import jaxnav
    >>> with dask_executor(workers=1) as executor:  # doctest: +SKIP
    ...     rows = jaxnav.sweep.run("out", ["paper-fig5"], ["algorithm1"], executor=executor)
    """
    if (workers is None) == (scheduler is None):
        raise ValueError("give either workers (a local cluster) or scheduler (an address)")
    connect_timeout = check_number("dask_executor", "connect_timeout", connect_timeout, True)
    distributed = _distributed()
    with contextlib.ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(local_cluster(workers))
            client = stack.enter_context(distributed.Client(cluster))
        else:
            client = stack.enter_context(_connect(distributed, scheduler, connect_timeout))
        # pure=False: tasks are keyed by a fresh id, not by hashing their arguments
        yield stack.enter_context(client.get_executor(pure=False))


def local_cluster(workers: int):
    """A Dask cluster of ``workers`` processes on 127.0.0.1: one thread each, started by
    spawn (the default), quiet, with no dashboard and its HTTP server on a free port (not
    8787, so that several can run side by side)."""
    check_count("workers", workers, 1)
    return _distributed().LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        silence_logs=logging.ERROR,
    )


def _connect(distributed, address: str, timeout: float):
    """A client of the scheduler at ``address``; one ConnectionError line if none answers."""
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)  # the failed tries are logged at length; we say it once
    try:
        return distributed.Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as e:
        raise ConnectionError(
            f"no Dask scheduler answers at {address} within {timeout:g} s ({type(e).__name__})"
        ) from None
    finally:
        quiet.setLevel(level)
