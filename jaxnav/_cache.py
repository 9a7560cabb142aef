"""A persistent compilation cache per user, so that programs compile once per machine.

On import, jaxnav points JAX's persistent compilation cache at a folder in the user's
cache directory, unless JAX has one configured already (``JAX_COMPILATION_CACHE_DIR`` or
``jax.config``, which win). ``JAXNAV_CACHE_DIR`` names another folder; set to ``off`` (or
empty) it leaves the cache off. A program is written there after its first compilation
(if that took over a second) and read back by later processes: the command line, notebook
kernels, sweep workers. Tracing still happens in every process; only XLA's compilation is
saved.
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


def enable() -> None:
    """Point JAX's compilation cache at :func:`cache_dir`."""
    path = cache_dir(os.environ, jax.config.jax_compilation_cache_dir)
    if path is not None:
        jax.config.update("jax_compilation_cache_dir", path)


# On import, before jaxnav compiles anything: JAX decides at its first compilation whether a
# process uses the cache.
enable()
