"""The word table (static, built at import): the 48 Reeds-Shepp words, their families and
steers, and the :class:`Path` type."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

NUM_SEGMENTS = 5
"""Segments of a Reeds-Shepp :class:`Path` (shorter words are padded with zero lengths)."""


# --------------------------------------------------------------------------------------
# The word table (static, built at import)
# --------------------------------------------------------------------------------------

FAMILIES: tuple[str, ...] = (
    "CSC",
    "C|C|C",
    "C|CC",
    "CC|C",
    "CC|CC",
    "C|CC|C",
    "C|CSC",
    "CSC|C",
    "C|CSC|C",
)
"""The 9 families, in the order in which their words appear in :data:`WORDS`."""

# Base formulas: steer per segment and direction sign per segment in the base frame.
_BASE: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "LSL": ((1, 0, 1), (1, 1, 1)),
    "LSR": ((1, 0, -1), (1, 1, 1)),
    "LRL+": ((1, -1, 1), (1, -1, 1)),  # C|C|C
    "LRL-": ((1, -1, 1), (1, -1, -1)),  # C|CC (and CC|C read backwards)
    "LRLRu": ((1, -1, 1, -1), (1, 1, -1, -1)),  # CC|CC, arcs (t, u, -u, v)
    "LRLRuu": ((1, -1, 1, -1), (1, -1, -1, 1)),  # C|CC|C, arcs (t, u, u, v)
    "LRSL": ((1, -1, 0, 1), (1, -1, -1, -1)),  # C|CSC, (t, -π/2, u, v)
    "LRSR": ((1, -1, 0, -1), (1, -1, -1, -1)),
    "LRSLR": ((1, -1, 0, 1, -1), (1, -1, -1, -1, 1)),  # C|CSC|C, (t, -π/2, u, -π/2, v)
}

_T4 = ("", "F", "M", "FM")  # identity, time-flip, reflection (mirror), both
_TB = ("B", "BF", "BM", "BFM")  # the same applied to the backward path

# (family, base formula, transforms): one word per transform. A C|C|C word has two
# solutions (direct and backward), both are evaluated and the shorter is kept.
SPEC: list[tuple[str, str, tuple[str, ...]]] = [
    *[("CSC", "LSL", (t,)) for t in _T4],
    *[("CSC", "LSR", (t,)) for t in _T4],
    *[("C|C|C", "LRL+", (t, "B" + t)) for t in _T4],
    *[("C|CC", "LRL-", (t,)) for t in _T4],
    *[("CC|C", "LRL-", (t,)) for t in _TB],
    *[("CC|CC", "LRLRu", (t,)) for t in _T4],
    *[("C|CC|C", "LRLRuu", (t,)) for t in _T4],
    *[("C|CSC", "LRSL", (t,)) for t in _T4],
    *[("C|CSC", "LRSR", (t,)) for t in _T4],
    *[("CSC|C", "LRSL", (t,)) for t in _TB],
    *[("CSC|C", "LRSR", (t,)) for t in _TB],
    *[("C|CSC|C", "LRSLR", (t,)) for t in _T4],
]


def _transform_word(base: str, tr: str) -> tuple[tuple[int, ...], tuple[int, ...]]:
    steer, signs = _BASE[base]
    if "F" in tr:
        signs = tuple(-g for g in signs)
    if "M" in tr:
        steer = tuple(-k for k in steer)
    if "B" in tr:
        steer, signs = steer[::-1], signs[::-1]
    return steer, signs


def _name(steer: Sequence[int], signs: Sequence[int]) -> str:
    letter = {1: "L", 0: "S", -1: "R"}
    return "".join(letter[k] + ("+" if g > 0 else "-") for k, g in zip(steer, signs, strict=True))


def _build_table():
    words, fams, steers = [], [], []
    for fam, base, trs in SPEC:
        steer, signs = _transform_word(base, trs[0])
        for tr in trs[1:]:  # every source of a word is the same word
            assert _transform_word(base, tr) == (steer, signs)
        words.append(_name(steer, signs))
        fams.append(FAMILIES.index(fam))
        steers.append(tuple(steer) + (0,) * (NUM_SEGMENTS - len(steer)))
    assert len(set(words)) == 48
    return tuple(words), tuple(fams), np.asarray(steers, dtype=np.int32)


WORDS, WORD_FAMILY, WORD_STEER = _build_table()
WORDS: tuple[str, ...]
"""The 48 word names, grouped by family (see docs/reeds_shepp.md), e.g. ``WORDS[0] ==
"L+S+L+"``. Each letter is a segment (``L``/``R`` arc, ``S`` straight), each sign its
direction of travel."""
WORD_FAMILY: tuple[int, ...]
"""``WORD_FAMILY[w]`` is the index into :data:`FAMILIES` of word ``w``."""
WORD_STEER: np.ndarray
"""int32 array (48, 5): the steer of every segment of every word (0-padded)."""
NUM_WORDS = len(WORDS)


def word_family(word: int | Int[ArrayLike, ""]) -> Int[Array, ""]:
    """Family index (into :data:`FAMILIES`) of a word index; works on traced ints.

    >>> FAMILIES[int(word_family(WORDS.index("L+R-S-L-R+")))]
    'C|CSC|C'
    """
    return jnp.asarray(WORD_FAMILY, dtype=jnp.int32)[word]


class Path(NamedTuple):
    """A path of ``S`` segments (``S = 5`` for a Reeds-Shepp word).

    Attributes:
        steer: +1 left arc, 0 straight, -1 right arc, per segment.
        lengths: signed length per segment in world units (negative = reverse, 0 = unused).
        word: index into :data:`WORDS` (for paths built by hand, any int).
    """

    steer: Int[Array, "*batch S"]
    lengths: Float[Array, "*batch S"]
    word: Int[Array, "*batch"]
