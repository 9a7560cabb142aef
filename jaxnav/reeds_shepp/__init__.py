"""Reeds-Shepp paths: all 48 words, exact, batched.

Every word for one (start, goal, turning radius) is evaluated with fixed shapes, so the
functions jit once and vmap over thousands of pairs. Conventions, the word families, the
method, the tolerances, accuracy, derivatives and validation: see docs/reeds_shepp.md.

Parts (private submodules): ``_numerics`` (plain-arithmetic ``atan2``, ``sin``/``cos``, safe
``sqrt``), ``_words`` (the word table and :class:`Path`), ``_formulas`` (the base formulas
on every evaluation row), ``_derivatives`` (implicit-function-theorem JVPs), ``_solver``
(:func:`all_paths`, :func:`shortest`, :func:`distance`, :func:`words_and_shortest`),
``_checks`` (input validation) and ``_follow`` (:func:`integrate`, :func:`pose_at`,
:func:`sample`, :func:`length`, :func:`controls`).
"""

from jaxnav.reeds_shepp._follow import controls as controls
from jaxnav.reeds_shepp._follow import integrate as integrate
from jaxnav.reeds_shepp._follow import length as length
from jaxnav.reeds_shepp._follow import pose_at as pose_at
from jaxnav.reeds_shepp._follow import sample as sample
from jaxnav.reeds_shepp._solver import all_paths as all_paths
from jaxnav.reeds_shepp._solver import all_paths_jit as all_paths_jit
from jaxnav.reeds_shepp._solver import distance as distance
from jaxnav.reeds_shepp._solver import distance_jit as distance_jit
from jaxnav.reeds_shepp._solver import shortest as shortest
from jaxnav.reeds_shepp._solver import shortest_jit as shortest_jit
from jaxnav.reeds_shepp._solver import words_and_shortest as words_and_shortest
from jaxnav.reeds_shepp._words import FAMILIES as FAMILIES
from jaxnav.reeds_shepp._words import NUM_SEGMENTS as NUM_SEGMENTS
from jaxnav.reeds_shepp._words import NUM_WORDS as NUM_WORDS
from jaxnav.reeds_shepp._words import WORD_FAMILY as WORD_FAMILY
from jaxnav.reeds_shepp._words import WORD_STEER as WORD_STEER
from jaxnav.reeds_shepp._words import WORDS as WORDS
from jaxnav.reeds_shepp._words import Path as Path
from jaxnav.reeds_shepp._words import word_family as word_family

__all__ = [
    "FAMILIES",
    "NUM_SEGMENTS",
    "NUM_WORDS",
    "WORDS",
    "WORD_FAMILY",
    "WORD_STEER",
    "Path",
    "all_paths",
    "controls",
    "distance",
    "integrate",
    "length",
    "pose_at",
    "sample",
    "shortest",
    "word_family",
    "words_and_shortest",
]
