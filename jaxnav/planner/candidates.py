r"""Candidate paths for one decision: the paper's first-arc search, made exhaustive.

The paper modifies the duration of the *first steering arc* of the Reeds-Shepp optimum,
one step at a time, until the predicted beliefs are collision-free. Here every duration of a
grid is built at once, for two families of paths:

* ``"words"`` (family 0): every feasible Reeds-Shepp word from the current mean to the goal,
  with its first arc lasting ``τ₀ + k δ`` for ``k = -G/2 … G/2 - 1`` (``τ₀`` the word's own
  duration, ``δ`` the grid step, durations < 0 masked out). ``k = 0`` is the word itself;
  the other paths keep the word's remaining segments and so miss the goal, as in the paper.
* ``"arc"`` (family 1): a first arc of steering ∈ {left, straight, right} and gear ∈
  {forward, reverse} lasting ``j δ`` (``j = 0 … G - 1``), followed by the Reeds-Shepp optimum
  from the end of that arc to the goal: every one of these reaches the goal.
* ``"lattice"`` (family 2): the same first arcs, followed by the cost-to-go's own greedy
  path (:func:`jaxnav.costtogo.greedy`) over the rest of the horizon, merged into at most
  five segments: the way round the obstacles, where every Reeds-Shepp tail crosses them.
  It needs a :class:`jaxnav.costtogo.CostToGo` table.

The grid step is ``δ = span / (ω_max G)`` seconds, so the family-0 offsets turn the heading
by up to ``±span / 2`` and the family-1 arcs by up to ``span`` (default ``2π``: a full turn).
Paths are padded to :data:`NUM_SEGMENTS` = 6 segments so that both families stack.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxnav import costtogo as ctg
from jaxnav import reeds_shepp as rs

__all__ = [
    "FAMILIES",
    "NUM_SEGMENTS",
    "Candidates",
    "arc_then_shortest",
    "concat",
    "first_arcs",
    "generate",
    "grid_step",
    "lattice_tails",
    "shortest_of",
    "word_variants",
]

FAMILIES = ("words", "arc", "lattice")
"""Candidate families, by index (``Candidates.family``)."""

NUM_SEGMENTS = rs.NUM_SEGMENTS + 1
"""Segments of a candidate path: an extra first arc before a Reeds-Shepp word."""

# Direction of travel (+1 forward, -1 reverse) of every word's first segment, from its name.
_FIRST_GEAR = np.array([1 if name[1] == "+" else -1 for name in rs.WORDS], dtype=np.int32)
# (steer, gear) of the six first arcs of family "arc".
_ARC_STEER = np.array([1, 0, -1, 1, 0, -1], dtype=np.int32)
_ARC_GEAR = np.array([1, 1, 1, -1, -1, -1], dtype=np.int32)


class Candidates(NamedTuple):
    """A batch of C candidate paths (C = 48 G for "words", 6 G for "arc").

    Attributes:
        path: ``steer`` (C, 6), signed ``lengths`` (C, 6) in world units, and ``word`` (C,),
            the Reeds-Shepp word of the path (family "arc": of its tail).
        family: index into :data:`FAMILIES` (C,).
        first_arc: duration of the first arc, seconds (C,).
        offset: grid index (C,): ``k`` (family "words", 0 = the word's own duration) or
            ``j`` (family "arc").
        valid: the path exists (feasible word, duration ≥ 0) (C,).
    """

    path: rs.Path
    family: Int[Array, " C"]
    first_arc: Float[Array, " C"]
    offset: Int[Array, " C"]
    valid: Bool[Array, " C"]

    @property
    def reaches_goal(self) -> Bool[Array, " C"]:
        """Paths that end at the goal: all of family "arc", and each word's own duration."""
        return self.valid & ((self.family == 1) | ((self.family == 0) & (self.offset == 0)))


def grid_step(omega_max, num_durations: int, span: float):
    """Duration step ``δ = span / (ω_max G)`` of the first-arc grid, seconds."""
    return span / (omega_max * num_durations)


def _pad(steer, lengths):
    """Append one unused segment (zero length) to Reeds-Shepp paths (..., 5)."""
    pad = [(0, 0)] * (steer.ndim - 1) + [(0, 1)]
    return jnp.pad(steer, pad), jnp.pad(lengths, pad)


def shortest_of(paths: rs.Path, totals: Float[Array, " 48"]) -> rs.Path:
    """The shortest word of an :func:`jaxnav.reeds_shepp.all_paths` result (first on ties)."""
    w = jnp.argmin(totals).astype(jnp.int32)
    return rs.Path(paths.steer[w], paths.lengths[w], w)


def word_variants(
    paths: rs.Path,
    totals: Float[Array, " 48"],
    v_max,
    num_durations: int,
    step,
    words: Int[Array, " W"] | None = None,
) -> Candidates:
    """Family "words": each word's first arc lasting ``τ₀ + k δ``, ``k = -G/2 … G/2 - 1``.

    Args:
        paths, totals: :func:`jaxnav.reeds_shepp.all_paths` from the current pose to the goal.
        v_max: speed on every segment, units/s.
        num_durations: G, the grid size (static).
        step: δ, seconds.
        words: which word indices to vary (default all 48; static length W).

    Returns:
        W·G candidates, word-major (candidate ``w G + k + G/2`` is word ``w``, offset ``k``).

    >>> import jax.numpy as jnp
    >>> paths, totals = rs.all_paths(jnp.zeros(3), jnp.array([2.0, 1.0, 0.0]), 1.0)
    >>> c = word_variants(paths, totals, 1.0, 4, 0.25)
    >>> c.path.lengths.shape, c.offset[:4].tolist()
    ((192, 6), [-2, -1, 0, 1])
    """
    words = jnp.arange(rs.NUM_WORDS) if words is None else jnp.asarray(words)
    steer, lengths = paths.steer[words], paths.lengths[words]
    feasible = jnp.isfinite(totals[words])
    dtype = lengths.dtype
    offsets = jnp.arange(num_durations) - num_durations // 2
    tau0 = jnp.abs(lengths[:, 0]) / v_max
    tau = tau0[:, None] + offsets[None, :].astype(dtype) * step  # (W, G)
    gear = jnp.asarray(_FIRST_GEAR)[words].astype(dtype)
    first = gear[:, None] * v_max * jnp.maximum(tau, 0)
    lengths_g = jnp.broadcast_to(lengths[:, None, :], (*tau.shape, rs.NUM_SEGMENTS))
    lengths_g = lengths_g.at[:, :, 0].set(first)
    steer_g = jnp.broadcast_to(steer[:, None, :], lengths_g.shape)
    valid = feasible[:, None] & (tau >= 0)
    steer_g, lengths_g = _pad(steer_g.reshape(-1, 5), lengths_g.reshape(-1, 5))
    count = words.shape[0] * num_durations
    return Candidates(
        path=rs.Path(steer_g, lengths_g, jnp.repeat(words, num_durations)),
        family=jnp.zeros(count, jnp.int32),
        first_arc=jnp.maximum(tau, 0).reshape(-1),
        offset=jnp.tile(offsets, words.shape[0]),
        valid=valid.reshape(-1),
    )


def first_arcs(start: Float[Array, 3], turning_radius, v_max, num_durations: int, step):
    """The 6·G first arcs of family "arc" and their end poses.

    Returns:
        ``(steer (6G,), lengths (6G,), durations (6G,), ends (6G, 3))``, arc-major in the
        order (L+, S+, R+, L-, S-, R-), durations ``j δ`` for ``j = 0 … G - 1``.
    """
    dtype = jnp.asarray(start).dtype
    tau = jnp.arange(num_durations).astype(dtype) * step
    steer = jnp.repeat(jnp.asarray(_ARC_STEER), num_durations)
    lengths = (jnp.asarray(_ARC_GEAR).astype(dtype)[:, None] * v_max * tau[None, :]).reshape(-1)
    ends = jax.vmap(lambda k, ell: rs.integrate(start, (k[None], ell[None]), turning_radius))(
        steer, lengths
    )
    return steer, lengths, jnp.tile(tau, 6), ends


def arc_then_shortest(
    steer: Int[Array, " A"],
    lengths: Float[Array, " A"],
    durations: Float[Array, " A"],
    tails: rs.Path,
    num_durations: int,
) -> Candidates:
    """Family "arc": each first arc of :func:`first_arcs` followed by its RS optimum ``tails``.

    >>> import jax, jax.numpy as jnp
    >>> goal = jnp.array([2.0, 1.0, 0.0])
    >>> steer, ell, tau, ends = first_arcs(jnp.zeros(3), 1.0, 1.0, 4, 0.25)
    >>> tails = jax.vmap(lambda e: rs.shortest(e, goal, 1.0))(ends)
    >>> c = arc_then_shortest(steer, ell, tau, tails, 4)
    >>> bool(c.valid.all()), c.path.lengths.shape
    (True, (24, 6))
    """
    count = steer.shape[0]
    return Candidates(
        path=rs.Path(
            jnp.concatenate([steer[:, None], tails.steer], axis=1),
            jnp.concatenate([lengths[:, None], tails.lengths], axis=1),
            tails.word,
        ),
        family=jnp.ones(count, jnp.int32),
        first_arc=durations,
        offset=jnp.tile(jnp.arange(num_durations), 6),
        valid=jnp.ones(count, bool),
    )


def concat(*batches: Candidates) -> Candidates:
    """Stack candidate batches along the candidate axis."""
    return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=0), *batches)


def lattice_tails(
    steer: Int[Array, " A"],
    lengths: Float[Array, " A"],
    durations: Float[Array, " A"],
    ends: Float[Array, "A 3"],
    table: ctg.CostToGo,
    horizon_time: float,
    num_durations: int,
) -> Candidates:
    """Family "lattice": each first arc of :func:`first_arcs`, then the table's greedy path.

    The greedy path from the arc's end covers the horizon (``horizon_time`` seconds, static)
    in five moves (Reeds-Shepp's five segments), each a primitive repeated so that five
    suffice: one move per segment, whatever the path does.
    """
    repeat = max(1, math.ceil(horizon_time / (rs.NUM_SEGMENTS * table.tau) - 1e-9))
    moves, _ = jax.vmap(lambda e: ctg.greedy(table, e, rs.NUM_SEGMENTS, repeat))(ends)
    tail_steer, tail_lengths = jax.vmap(lambda m: ctg.segments(table, m, rs.NUM_SEGMENTS, repeat))(
        moves
    )
    count = steer.shape[0]
    return Candidates(
        path=rs.Path(
            jnp.concatenate([steer[:, None], tail_steer], axis=1),
            jnp.concatenate([lengths[:, None], tail_lengths.astype(lengths.dtype)], axis=1),
            jnp.zeros(count, jnp.int32),
        ),
        family=jnp.full(count, 2, jnp.int32),
        first_arc=durations,
        offset=jnp.tile(jnp.arange(num_durations), 6),
        valid=jnp.ones(count, bool),
    )


def generate(
    start: Float[Array, 3],
    goal: Float[Array, 3],
    turning_radius,
    v_max,
    num_durations: int,
    step,
    families: tuple[str, ...] = ("words", "arc"),
    table: ctg.CostToGo | None = None,
    horizon_time: float | None = None,
) -> tuple[Candidates, rs.Path]:
    """All candidates of the named families (static), and the Reeds-Shepp optimum.

    All 48 words are evaluated from ``start`` (family "words" and the reference) and the
    optimum from each first arc's end (the tails of family "arc") in one evaluation of the
    Reeds-Shepp formulas (:func:`jaxnav.reeds_shepp.words_and_shortest`). Family
    "lattice" needs the cost-to-go ``table`` and the horizon's duration ``horizon_time``
    (seconds, static).

    Returns:
        ``(candidates, reference)``: candidates concatenated in :data:`FAMILIES` order, and
        the shortest path from ``start`` to ``goal`` (the paper's planner path).

    >>> import jax.numpy as jnp
    >>> c, ref = generate(jnp.zeros(3), jnp.array([2.0, 1.0, 0.0]), 1.0, 1.0, 4, 0.25)
    >>> c.valid.shape, ref.lengths.shape
    ((216,), (5,))
    """
    unknown = set(families) - set(FAMILIES)
    if unknown or not families:
        raise ValueError(f"families must be a non-empty subset of {FAMILIES}, got {families}")
    if "lattice" in families and (table is None or horizon_time is None):
        raise ValueError('family "lattice" needs a cost-to-go table and the horizon_time')
    parts = []
    if "arc" in families or "lattice" in families:
        arcs = first_arcs(start, turning_radius, v_max, num_durations, step)
    if "arc" in families:
        here, tails = rs.words_and_shortest(start, arcs[3], goal, turning_radius)
        parts.append(arc_then_shortest(*arcs[:3], tails, num_durations))
    else:
        here = rs.all_paths(start, goal, turning_radius)
    if "words" in families:
        parts.insert(0, word_variants(*here, v_max, num_durations, step))
    if "lattice" in families:
        parts.append(lattice_tails(*arcs, table, horizon_time, num_durations))
    return concat(*parts), shortest_of(*here)
