"""The XLA:CPU flags the test suite compiles with: ``tests/conftest.py`` sets them, and
``experiments/bench.py compile`` times a default ``plan`` with and without them.

The suite is mostly compilation, and both flags make XLA:CPU compile faster with the same
results; jaxnav does not set them for its users, whose programs run more than they compile:

* ``--xla_cpu_use_fusion_emitters=false``: the classic emitters. The new fusion emitters
  take about 40 % of a plan or simulate program's compile time; the classic ones run a
  batched reward-rule simulate 3 times slower (100 leaves of plan and simulate outputs
  compared: identical but one float64 leaf, off by 1e-18).
* ``--xla_backend_extra_options=xla_cpu_disable_loop_unrolling``: kernels' loops are not
  unrolled, so LLVM has less code to optimise; the results are the same bit for bit
  (``tests/test_navigation.py`` and ``tests/test_chance.py`` with cold caches, four
  alternating pairs: 14 % less wall time).
"""

from __future__ import annotations

SUITE_FLAGS = {
    "--xla_cpu_use_fusion_emitters": "false",
    "--xla_backend_extra_options": "xla_cpu_disable_loop_unrolling",
}


def with_suite_flags(xla_flags: str) -> str:
    """An ``XLA_FLAGS`` value with each suite flag added, unless it sets that flag already.

    >>> flags = with_suite_flags("--xla_cpu_use_fusion_emitters=true").split()
    >>> flags[0], flags[1].split("=")[0], len(flags)
    ('--xla_cpu_use_fusion_emitters=true', '--xla_backend_extra_options', 2)
    """
    for name, value in SUITE_FLAGS.items():
        if name not in xla_flags:
            xla_flags = f"{xla_flags} {name}={value}".strip()
    return xla_flags
