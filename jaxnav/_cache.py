"""Compilation settings: a persistent cache per user, so that programs compile once per
machine, and XLA:CPU's classic fusion emitters, so that they compile twice as fast.

On import, jaxnav points JAX's persistent compilation cache at a folder in the user's
cache directory, unless JAX has one configured already (``JAX_COMPILATION_CACHE_DIR`` or
``jax.config``, which win). ``JAXNAV_CACHE_DIR`` names another folder; set to ``off`` (or
empty) it leaves the cache off. A program is written there after its first compilation
(if that took over a second) and read back by later processes: the command line, notebook
kernels, sweep workers. Tracing still happens in every process; only XLA's compilation is
saved.

Unless ``XLA_FLAGS`` names the flag already, jaxnav also adds
``--xla_cpu_use_fusion_emitters=false`` to it before JAX starts its backend: XLA:CPU's
newer emitters take about half the compile time of a ``plan`` or ``simulate`` program, and
the classic ones compute the same results at the same run time
(``experiments/bench.py compile``). ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=true`` keeps
the newer ones.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import jax

OFF = ("", "off", "0", "false", "no")
"""Values of ``JAXNAV_CACHE_DIR`` that leave the cache off."""


def cache_dir(environ: Mapping[str, str], configured: str | None) -> str | None:
    """The folder jaxnav should give JAX's compilation cache, or None to leave it alone.

    Args:
        environ: the environment (``JAXNAV_CACHE_DIR``, ``XDG_CACHE_HOME``, ``HOME``).
        configured: JAX's current ``jax_compilation_cache_dir``.
    """
    if configured:
        return None
    chosen = environ.get("JAXNAV_CACHE_DIR")
    if chosen is not None:
        return None if chosen.strip().lower() in OFF else os.path.expanduser(chosen)
    home = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(home, "jaxnav", "xla")


EMITTERS = "--xla_cpu_use_fusion_emitters"


def xla_flags(flags: str) -> str:
    """``XLA_FLAGS`` with the classic emitters chosen, unless ``flags`` chooses already.

    >>> xla_flags("--xla_force_host_platform_device_count=2")
    '--xla_force_host_platform_device_count=2 --xla_cpu_use_fusion_emitters=false'
    >>> xla_flags("--xla_cpu_use_fusion_emitters=true")
    '--xla_cpu_use_fusion_emitters=true'
    """
    return flags if EMITTERS in flags else f"{flags} {EMITTERS}=false".strip()


def enable() -> None:
    """Point JAX's compilation cache at :func:`cache_dir`; choose the emitters in the
    environment (:func:`xla_flags`), which JAX's backend reads when it starts (a backend
    started before jaxnav was imported keeps its emitters) and subprocesses inherit."""
    path = cache_dir(os.environ, jax.config.jax_compilation_cache_dir)
    if path is not None:
        jax.config.update("jax_compilation_cache_dir", path)
    os.environ["XLA_FLAGS"] = xla_flags(os.environ.get("XLA_FLAGS", ""))


# On import, before jaxnav compiles anything: JAX decides at its first compilation whether a
# process uses the cache.
enable()
