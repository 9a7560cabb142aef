"""The per-user persistent compilation cache: where it goes, when it stays off, that JAX uses it."""

import os
import subprocess
import sys

import pytest

from jaxnav import _cache


@pytest.mark.parametrize(
    "environ, configured, want",
    [
        ({"HOME": "/h"}, None, "/h/.cache/jaxnav/xla"),
        ({"HOME": "/h", "XDG_CACHE_HOME": "/x"}, None, "/x/jaxnav/xla"),
        ({"HOME": "/h", "XDG_CACHE_HOME": ""}, None, "/h/.cache/jaxnav/xla"),
        ({"JAXNAV_CACHE_DIR": "/c", "XDG_CACHE_HOME": "/x"}, None, "/c"),
        ({"JAXNAV_CACHE_DIR": "/c"}, "/user/own", None),  # JAX's own setting wins
        ({"HOME": "/h"}, "/user/own", None),
        ({"JAXNAV_CACHE_DIR": "off"}, None, None),
        ({"JAXNAV_CACHE_DIR": " OFF "}, None, None),
        ({"JAXNAV_CACHE_DIR": ""}, None, None),
        ({"JAXNAV_CACHE_DIR": "0"}, None, None),
    ],
)
def test_cache_dir_follows_the_environment(environ, configured, want, monkeypatch):
    monkeypatch.setenv("HOME", environ.get("HOME", "/h"))  # expanduser reads the real one
    assert _cache.cache_dir(environ, configured) == want


def test_cache_dir_expands_a_home_relative_folder(monkeypatch):
    monkeypatch.setenv("HOME", "/home/u")
    assert _cache.cache_dir({"JAXNAV_CACHE_DIR": "~/jx"}, None) == "/home/u/jx"


SCRIPT = """
import jax, jax.numpy as jnp
import jaxnav
print(jax.config.jax_compilation_cache_dir)
jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((3, 3))).block_until_ready()
"""


def _run(env_changes):
    """The script's output in a fresh process, with none of the caller's cache settings
    (a developer's own ``JAXNAV_CACHE_DIR`` would otherwise decide where it writes)."""
    ours = ("JAX_COMPILATION_CACHE", "JAXNAV_CACHE_DIR")
    env = {k: v for k, v in os.environ.items() if not k.startswith(ours)}
    env.update(env_changes, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_importing_jaxnav_makes_jax_write_programs_to_the_user_cache(tmp_path):
    assert _run({"XDG_CACHE_HOME": str(tmp_path)}) == str(tmp_path / "jaxnav" / "xla")
    assert any(name.startswith("jit_") for name in os.listdir(tmp_path / "jaxnav" / "xla"))
    assert _run({"XDG_CACHE_HOME": str(tmp_path / "b"), "JAXNAV_CACHE_DIR": "off"}) == "None"
    assert not (tmp_path / "b").exists()
