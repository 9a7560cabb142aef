"""The public solver: every word (:func:`all_paths`), the shortest path (:func:`shortest`) and
its length (:func:`distance`), each a validating wrapper around one jitted function."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxnav.reeds_shepp._checks import check_array, check_pose, check_positive, check_scale
from jaxnav.reeds_shepp._derivatives import distance_core, shortest_core
from jaxnav.reeds_shepp._formulas import ROW_WORD, paths_and_best_rows, word_paths
from jaxnav.reeds_shepp._numerics import float_dtype
from jaxnav.reeds_shepp._words import NUM_WORDS, WORD_STEER, Path

# --------------------------------------------------------------------------------------
# Jitted entry points (the public wrappers below validate, then call these)
# --------------------------------------------------------------------------------------


def _as_float(start, goal, turning_radius):
    dtype = float_dtype(start, goal)
    return (
        jnp.asarray(start, dtype),
        jnp.asarray(goal, dtype),
        jnp.asarray(turning_radius, dtype),
    )


def _check_problem(start, goal, turning_radius) -> None:
    """The public solvers' arguments: two poses, a radius > 0, a goal the formulas reach."""
    check_pose("start", start)
    check_pose("goal", goal)
    check_positive("turning_radius", turning_radius)
    check_scale(start, goal, turning_radius)


def _all_words(lengths) -> Path:
    """The 48 words as one :class:`Path` batch, from their lengths (48, 5)."""
    return Path(jnp.asarray(WORD_STEER), lengths, jnp.arange(NUM_WORDS, dtype=jnp.int32))


def _row_path(lengths, row) -> Path:
    """The :class:`Path` of evaluation row ``row`` (its word's steer) with ``lengths``."""
    word = jnp.asarray(ROW_WORD, jnp.int32)[row]
    return Path(jnp.asarray(WORD_STEER)[word], lengths, word)


@jax.jit
def all_paths_jit(start, goal, turning_radius):
    lengths, totals = word_paths(start, goal, turning_radius)
    return _all_words(lengths), totals


@jax.jit
def words_and_shortest_jit(start, others, goal, turning_radius):
    (lengths, totals), best = paths_and_best_rows(start, others, goal, turning_radius)
    return (_all_words(lengths), totals), _row_path(*best)


@jax.jit
def shortest_jit(start, goal, turning_radius):
    return _row_path(*shortest_core(*_as_float(start, goal, turning_radius)))


@jax.jit
def distance_jit(start, goal, turning_radius):
    return distance_core(*_as_float(start, goal, turning_radius))


# --------------------------------------------------------------------------------------
# Public API: words
# --------------------------------------------------------------------------------------


def all_paths(
    start: Float[ArrayLike, " 3"],
    goal: Float[ArrayLike, " 3"],
    turning_radius: Float[ArrayLike, ""],
) -> tuple[Path, Float[Array, " 48"]]:
    """Every Reeds-Shepp word from ``start`` to ``goal``.

    Each word's shortest solution is returned (a ``C|C|C`` word has two, the shorter is
    kept). For a feasible word ``w``, integrating ``Path(steer[w], lengths[w])`` from
    ``start`` reaches ``goal`` and ``totals[w] = Σ_i |lengths[w, i]|``. Infeasible words have
    ``lengths[w] = 0`` and ``totals[w] = +inf``. ``L+S+L+`` is always feasible.

    Args:
        start: start pose (x, y, yaw), world units / radians.
        goal: goal pose (x, y, yaw).
        turning_radius: minimum turning radius r > 0, world units.

    Returns:
        ``(paths, totals)``: ``paths.steer`` int32 (48, 5), ``paths.lengths`` (48, 5) signed
        world units, ``paths.word`` = ``arange(48)``, and ``totals`` (48,) path lengths.

    >>> import jax.numpy as jnp
    >>> from jaxnav.reeds_shepp import WORDS
    >>> paths, totals = all_paths(jnp.zeros(3), jnp.array([2.0, 0.0, 0.0]), 1.0)
    >>> [(WORDS[w], round(float(totals[w]), 4)) for w in range(2)]
    [('L+S+L+', 2.0), ('L-S-L-', 8.2832)]
    """
    _check_problem(start, goal, turning_radius)
    return all_paths_jit(start, goal, turning_radius)


def words_and_shortest(
    start: Float[ArrayLike, " 3"],
    others: Float[ArrayLike, "B 3"],
    goal: Float[ArrayLike, " 3"],
    turning_radius: Float[ArrayLike, ""],
) -> tuple[tuple[Path, Float[Array, " 48"]], Path]:
    """:func:`all_paths` from ``start`` and :func:`shortest` from each of ``others``, to one
    goal, in one evaluation of the formulas over all B + 1 poses (a program about a third
    the size of the two apart, with the same values bit for bit).

    Args:
        start: start pose (x, y, yaw) of :func:`all_paths`.
        others: (B, 3) start poses of :func:`shortest`, B ≥ 1.
        goal: goal pose (x, y, yaw) of all of them.
        turning_radius: minimum turning radius r > 0, world units.

    Returns:
        ``((paths, totals), shortest)``: as :func:`all_paths`, and a :class:`Path` batched
        over B (``steer`` (B, 5), ``lengths`` (B, 5), ``word`` (B,)).

    >>> import jax.numpy as jnp
    >>> goal, others = jnp.array([2.0, 0.0, 0.0]), jnp.array([[-1.0, 0.0, 0.0]])
    >>> (paths, totals), best = words_and_shortest(jnp.zeros(3), others, goal, 1.0)
    >>> float(totals.min()), [round(float(a), 4) + 0.0 for a in best.lengths[0]]
    (2.0, [0.0, 3.0, 0.0, 0.0, 0.0])
    """
    _check_problem(start, goal, turning_radius)
    a = check_array("others", others, ndim=2)
    if a is not None and (a.shape[0] < 1 or a.shape[1] != 3):
        raise ValueError(f"others must have shape (B, 3) with B >= 1, got {a.shape}")
    if a is not None:
        for pose in a:
            check_scale(pose, goal, turning_radius)
    return words_and_shortest_jit(start, others, goal, turning_radius)


def shortest(
    start: Float[ArrayLike, " 3"],
    goal: Float[ArrayLike, " 3"],
    turning_radius: Float[ArrayLike, ""],
) -> Path:
    """The shortest Reeds-Shepp path from ``start`` to ``goal``.

    Args:
        start: start pose (x, y, yaw), world units / radians.
        goal: goal pose (x, y, yaw).
        turning_radius: minimum turning radius r > 0, world units.

    Returns:
        :class:`Path` with ``steer`` int32 (5,), signed ``lengths`` (5,) in world units and
        ``word``, the index into :data:`WORDS` (on ties, the first in evaluation order:
        the words in order, then the second solutions of the ``C|C|C`` words).

    >>> import jax.numpy as jnp
    >>> from jaxnav.reeds_shepp import WORDS
    >>> p = shortest(jnp.zeros(3), jnp.array([-1.0, 0.0, 0.0]), 1.0)
    >>> WORDS[int(p.word)], [round(float(a), 4) + 0.0 for a in p.lengths]
    ('L-S-L-', [0.0, -1.0, 0.0, 0.0, 0.0])
    """
    _check_problem(start, goal, turning_radius)
    return shortest_jit(start, goal, turning_radius)


def distance(
    start: Float[ArrayLike, " 3"],
    goal: Float[ArrayLike, " 3"],
    turning_radius: Float[ArrayLike, ""],
) -> Float[Array, ""]:
    """Length of the shortest Reeds-Shepp path, in world units.

    Symmetric, invariant under rigid motions of both poses, and scales as
    ``distance(a, b, r) = r · distance(a / r, b / r, 1)`` (positions divided).

    Args:
        start: start pose (x, y, yaw), world units / radians.
        goal: goal pose (x, y, yaw).
        turning_radius: minimum turning radius r > 0, world units.

    Returns:
        Scalar, dtype of the poses.

    >>> import jax.numpy as jnp
    >>> round(float(distance(jnp.zeros(3), jnp.array([0.0, 2.0, jnp.pi]), 1.0)), 6)  # L+ π
    3.141593
    """
    _check_problem(start, goal, turning_radius)
    return distance_jit(start, goal, turning_radius)
