r"""Reeds-Shepp paths: all 48 words, exact, batched.

A Reeds-Shepp car drives forward and backward at unit speed with turning radius ``r``; its
shortest paths (Reeds & Shepp 1990) are sequences of at most five circular arcs (``C``) of
radius ``r`` and straight segments (``S``), with direction changes (cusps, ``|``) between them.
There are 48 candidate *words* in 9 families. This module evaluates every word for one
(start, goal, turning radius) with fixed shapes, so the functions jit once and vmap over
thousands of pairs.

Conventions
-----------
* Poses are ``(x, y, yaw)``: world units and radians; yaw may take any value (it is wrapped
  internally). A returned pose carries the *unwrapped* yaw ``start_yaw + Σ Δyaw``.
* A path is ``steer`` (S,) ints (+1 left arc, 0 straight, -1 right arc) and ``lengths`` (S,)
  signed world-unit lengths (negative = reverse, 0 = unused). A segment with steer ``κ`` and
  length ``ℓ`` turns the heading by ``κ ℓ / r``: a reverse left arc ``L-`` drives backward
  with the wheel turned left, so its heading *decreases*.
* Word names spell every segment with its direction: ``"L+S+L+"``, ``"L+R-L+"``,
  ``"L+R-S-L-R+"``; a cusp is wherever the sign changes. The ``π/2`` arcs of the families
  ``C|CSC``, ``CSC|C`` and ``C|CSC|C`` and the equal arcs ``u`` of ``CC|CC`` and ``C|CC|C``
  are implied by the family.

Families, in the order of :data:`WORDS` (``C_u``: two arcs of equal length ``u``;
``C_{π/2}``: an arc of a quarter turn):

====  ==========  =================================  =====
 #    family      structure                          words
====  ==========  =================================  =====
0     ``CSC``     C S C                              8
1     ``C|C|C``   C|C|C                              4
2     ``C|CC``    C|C C                              4
3     ``CC|C``    C C|C                              4
4     ``CC|CC``   C C_u|C_u C                        4
5     ``C|CC|C``  C|C_u C_u|C                        4
6     ``C|CSC``   C|C_{π/2} S C                      8
7     ``CSC|C``   C S C_{π/2}|C                      8
8     ``C|CSC|C`` C|C_{π/2} S C_{π/2}|C              4
====  ==========  =================================  =====

Method. The goal is expressed in the start frame and divided by ``r`` (``x, y, φ``). The
base formulas of Reeds & Shepp (``L+S+L+``, ``L+S+R+``, ``L+R-L±``, ``L+R+L-R-``,
``L+R-L-R+``, ``L+R-S-L-``, ``L+R-S-R-``, ``L+R-S-L-R+``) are evaluated on the goal, its
time-flip ``(-x, y, -φ)`` (lengths negated), reflection ``(x, -y, -φ)`` (L and R swapped),
both ``(-x, -y, φ)``, and for ``CCC`` and ``CCSC`` on the backward path ``(x cos φ + y sin φ,
x sin φ - y cos φ, φ)`` (segments reversed): 52 evaluation *rows*, one per word plus the
second solution of each ``C|C|C`` word. Every row needs only the polar coordinates of one of
four vectors between the start's and the goal's turning-circle centres (``LL``, ``LR``,
``RR``, ``RL``), mirrored or seen from the goal, and a few terms of its length: 4 + 12
``atan2`` per (start, goal) in all. ``distance`` runs the rows on scalars and takes their
elementwise minimum (one fused vectorised loop when batched); ``all_paths`` evaluates each
base formula once, on the stack of the rows that use it; ``shortest`` finds the shortest
row, then evaluates it alone.
``atan2``, ``sin`` and ``cos`` are written in plain arithmetic (XLA's CPU versions are scalar
library calls, and XLA recomputes them in every fusion that reads them), within 2 ulp.

Degenerate goals are handled with explicit tolerances, in units ``ε = 64·eps(dtype)``,
relative to the problem scale ``σ = 1 + (|x| + |y|)/r``:

* the first arc ``t`` of a row is taken as 0 when it comes out within ``ε (4 + σ/ρ)`` below 0
  (or 2π), where ``ρ`` is the length of the centre vector that sets it: ``ρ`` is the lever
  arm of ``t``, so the end moves by at most ``ε (4ρ + σ)``. The last arc is computed from the
  rounded first arc, so the heading always closes; a last arc within that same tolerance of
  0 is set to 0 and the first arc takes up the difference. So an arc of the optimum that
  rounds to ``-1e-14`` never rejects its word (OMPL 2.0.1 rejects every CSC word then, and
  returns paths up to 1 + √2 times too long);
* a centre vector shorter than ``ε σ`` has no direction: it is taken as 0;
* the bounds of the square roots and inverse sines (``ρ ≥ 2``, ``ρ ≤ 4`` …) are widened by
  ``ε σ`` and their arguments clamped; ``ρ² - 4`` is expanded so that it stays accurate for
  short paths.

Accuracy. A returned path reaches its goal to about ``1e3 ε σ r`` (position) in float64, and
``ε σ`` is ``8e-6 σ`` in float32. Goals that differ from the start (or from a short path) by
a small *sideways* shift ``δ`` are ill-conditioned in any precision (the distance grows like
``√δ`` there, and the lengths of tiny arcs like ``δ / ℓ``), so a rounding error ``ε σ`` of
the goal moves the distance by up to about ``√(ε σ) r``: ``1e-7 r`` in float64, ``3e-3 r``
in float32. On generic goals, float32 distances are within 1e-5 relative of float64.

Derivatives of ``distance`` and of ``shortest``'s lengths (with respect to start, goal and
``r``) are exact, by the implicit function theorem on the optimal word's free lengths; they
are 0 where undefined (start = goal, a vanishing segment). Differentiating ``all_paths``
works but compiles slowly; prefer those two.

Which functions validate: the public wrappers (:func:`all_paths`, :func:`shortest`,
:func:`distance`, :func:`integrate`, :func:`pose_at`, :func:`sample`, :func:`controls`,
:func:`length`) raise ``ValueError`` naming the field for concrete inputs of the wrong shape,
bools or other non-real values, non-finite values, ``turning_radius ≤ 0``, ``v_max ≤ 0``,
``dt ≤ 0``, ``horizon < 1``, or a goal so many turning radii away that the formulas would
overflow (``sqrt(finfo.max) / 16``).
Traced inputs (inside ``jit``/``vmap``/``grad``) skip validation. All functions keep the
floating dtype of the poses / lengths they are given.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from fractions import Fraction
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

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
]

_PI = math.pi
_HALF_PI = 0.5 * math.pi
_TWO_PI = 2.0 * math.pi
_ULPS = 64.0  # tolerance unit, in machine epsilons of the working dtype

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
_SPEC: list[tuple[str, str, tuple[str, ...]]] = [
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
    for fam, base, trs in _SPEC:
        steer, signs = _transform_word(base, trs[0])
        for tr in trs[1:]:  # every source of a word is the same word
            assert _transform_word(base, tr) == (steer, signs)
        words.append(_name(steer, signs))
        fams.append(FAMILIES.index(fam))
        steers.append(tuple(steer) + (0,) * (NUM_SEGMENTS - len(steer)))
    assert len(set(words)) == 48
    return tuple(words), tuple(fams), np.asarray(steers, dtype=np.int32)


WORDS, WORD_FAMILY, _WORD_STEER_NP = _build_table()
WORDS: tuple[str, ...]
"""The 48 word names, grouped by family (see the module docstring), e.g. ``WORDS[0] ==
"L+S+L+"``. Each letter is a segment (``L``/``R`` arc, ``S`` straight), each sign its
direction of travel."""
WORD_FAMILY: tuple[int, ...]
"""``WORD_FAMILY[w]`` is the index into :data:`FAMILIES` of word ``w``."""
WORD_STEER = _WORD_STEER_NP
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


# --------------------------------------------------------------------------------------
# Small numerically safe helpers (finite values and finite gradients everywhere)
# --------------------------------------------------------------------------------------


# XLA may evaluate one expression in several fusions, not always bit for bit alike (FMA
# contraction differs between them), so no result below depends on two evaluations of the
# same near-tie comparison agreeing: every decision is taken once and its consequences are
# computed from its outcome.


@jax.custom_jvp
def _safe_sqrt(a):
    """sqrt(max(a, 0)), with a finite (zero) derivative at and below 0."""
    return jnp.sqrt(jnp.maximum(a, 0))


@_safe_sqrt.defjvp
def _safe_sqrt_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    root = _safe_sqrt(a)
    return root, jnp.where(root > 0, 0.5 / jnp.where(root > 0, root, 1), 0) * da


# atan2 in plain arithmetic (XLA's CPU atan2 is a scalar library call; this one vectorises and
# is 5-9x faster). atan(z) = atan(c_k) + atan((z - c_k) / (1 + z c_k)) with c_k = tan(kπ/16)
# reduces |z| <= 1 to |z'| <= tan(π/32) ≈ 0.0985, where the Taylor series
# z' - z'^3/3 + z'^5/5 - ... converges to 1 ulp with 8 terms (float64) or 4 (float32).
_ATAN_CUTS = tuple(math.tan((2 * k + 1) * math.pi / 32) for k in range(4))
_ATAN_STEPS = tuple(math.tan(k * math.pi / 16) for k in range(5))


def _atan2(y, x):
    """``arctan2(y, x)`` in (-π, π] (within 2 ulp); (0, 0) gives 0."""
    dtype = jnp.result_type(y, x)
    return _atan2_core(jnp.asarray(y, dtype), jnp.asarray(x, dtype))


@jax.custom_jvp
def _atan2_core(y, x):
    terms = 8 if jnp.finfo(y.dtype).bits > 32 else 4
    ax, ay = jnp.abs(x), jnp.abs(y)
    num, den = jnp.minimum(ax, ay), jnp.maximum(ax, ay)
    above = [num > c * den for c in _ATAN_CUTS]
    k = sum(a.astype(y.dtype) for a in above)
    s = _ATAN_STEPS
    c = jnp.where(
        above[1],
        jnp.where(above[2], jnp.where(above[3], s[4], s[3]), s[2]),
        jnp.where(above[0], s[1], s[0]),
    )
    d = den + c * num
    z = (num - c * den) / jnp.where(d > 0, d, 1)
    z2 = z * z
    p = (-1) ** (terms - 1) / (2 * terms - 1)
    for i in range(terms - 2, 0, -1):
        p = (-1) ** i / (2 * i + 1) + z2 * p
    a = k * (_PI / 16) + (z + z * z2 * p)
    a = jnp.where(ay > ax, _HALF_PI - a, a)
    a = jnp.where(x < 0, _PI - a, a)
    return jnp.where(y < 0, -a, a)


@_atan2_core.defjvp
def _atan2_jvp(primals, tangents):
    y, x = primals
    dy, dx = tangents
    n2 = x * x + y * y
    inv = 1 / jnp.where(n2 > 0, n2, 1)
    return _atan2_core(y, x), (x * dy - y * dx) * inv


# sin and cos in plain arithmetic, for the same reason (XLA would recompute its library sin
# and cos inside every fusion that reads them). Cody-Waite reduction x = n π/2 + r with π/2
# split into parts whose products with n are exact (|n| < 2^20 in float64, 2^12 in float32),
# then Taylor series on |r| <= π/4 (9 terms: below 1 ulp in float64; 5 in float32).
_HALF_PI_EXACT = Fraction("1.57079632679489661923132169163975144209858469968755291048747229615")


def _split(value: Fraction, bits: int, parts: int) -> tuple[float, ...]:
    out = []
    for _ in range(parts - 1):
        m, e = math.frexp(float(value))
        piece = math.ldexp(math.floor(m * 2.0**bits) / 2.0**bits, e)
        out.append(piece)
        value -= Fraction(piece)
    return (*out, float(value))


_HALF_PI_PARTS = {64: _split(_HALF_PI_EXACT, 33, 3), 32: _split(_HALF_PI_EXACT, 12, 3)}


def _sincos(x):
    """(sin x, cos x), within 1-2 ulp for |x| up to about 1e6 (float64) or 6e3 (float32)."""
    bits = 64 if jnp.finfo(x.dtype).bits > 32 else 32
    terms = 9 if bits == 64 else 5
    p1, p2, p3 = _HALF_PI_PARTS[bits]
    n = jnp.round(x * (2 / _PI))
    r = ((x - n * p1) - n * p2) - n * p3
    r2 = r * r
    ps = (-1) ** terms / math.factorial(2 * terms + 1)
    pc = (-1) ** terms / math.factorial(2 * terms)
    for i in range(terms - 1, 0, -1):
        ps = (-1) ** i / math.factorial(2 * i + 1) + r2 * ps
        pc = (-1) ** i / math.factorial(2 * i) + r2 * pc
    sin_r = r + r * r2 * ps
    cos_r = 1 + r2 * pc
    q = jnp.mod(n, 4)
    sin_x = jnp.where(q < 2, 1, -1) * jnp.where((q == 0) | (q == 2), sin_r, cos_r)
    cos_x = jnp.where((q == 0) | (q == 3), 1, -1) * jnp.where((q == 0) | (q == 2), cos_r, sin_r)
    return sin_x, cos_x


def _materialised(g, r=None):
    """``g`` (a pytree of arrays, by default a :class:`_Goal`) with every leaf divided by a
    runtime 1 (made from the turning radius ``r``, by default ``g.r``).

    A division is an "expensive" op to XLA: it computes it once and stores it, instead of
    recomputing the whole chain behind a value wherever it is broadcast or reused (without
    this, evaluating all rows at once is 10-100x slower when batched).
    """
    r = g.r if r is None else r
    one = jnp.where(r > 0, 1, 2).astype(r.dtype)

    def keep(a):
        return a / one if a.dtype != bool else (a.astype(one.dtype) / one) > 0.5

    return jax.tree_util.tree_map(keep, g)


def _pos(a, tol):
    """``a`` modulo 2π in ``[0, 2π)``; values within ``tol`` below a multiple of 2π give 0."""
    m = a - _TWO_PI * jnp.floor((a + tol) * (1 / _TWO_PI))
    return jnp.maximum(m, 0)


def _neg(a, tol):
    """``a`` modulo 2π in ``(-2π, 0]``; values within ``tol`` above a multiple of 2π give 0."""
    return -_pos(-a, tol)


def _float_dtype(*xs):
    dt = jnp.result_type(*xs)
    if not jnp.issubdtype(dt, jnp.floating):
        dt = jnp.result_type(float)
    return dt


# --------------------------------------------------------------------------------------
# Core: every word for one (start, goal, radius)
# --------------------------------------------------------------------------------------


class _Vec(NamedTuple):
    """Polar data of one centre-to-centre vector (normalised units)."""

    rho: Array
    theta: Array  # direction; 0 where rho is below tolerance (direction undefined)
    small: Array
    tol_t: Array  # tolerance of a first arc that this vector sets (its lever arm is rho)


class _Goal(NamedTuple):
    """Everything the formulas need about one (start, goal, radius), computed once."""

    phi: Array  # goal heading relative to the start, wrapped to [-π, π]
    r: Array  # turning radius (working dtype)
    tol_a: Array  # tolerance of arcs that set the heading
    vec: dict  # "LL", "LR", "RR", "RL" -> _Vec
    per: dict  # same keys -> terms that depend on |vector| only


_VECTORS = ("LL", "LR", "RR", "RL")
_FORMULAS = ("LSL", "LSR", "LRL+", "LRL-", "LRLRu", "LRLRuu", "LRSL", "LRSR", "LRSLR")
_A_TYPE = frozenset({"LSL", "LRL+", "LRL-", "LRSL"})
# The vector a formula type sees, per (type, backward, mirrored). A-type formulas end on the
# circle of the side they start on and use LL; B-type formulas use LR. Mirroring swaps L and
# R; the backward path sees the same circles from the goal (direction φ - θ), with LR and
# RL exchanged.
_SOURCE = {
    ("A", False, False): "LL",
    ("A", False, True): "RR",
    ("A", True, False): "LL",
    ("A", True, True): "RR",
    ("B", False, False): "LR",
    ("B", False, True): "RL",
    ("B", True, False): "RL",
    ("B", True, True): "LR",
}


def _prepare(start, goal, turning_radius) -> _Goal:
    dtype = _float_dtype(start, goal)
    start = jnp.asarray(start, dtype)
    goal = jnp.asarray(goal, dtype)
    r = jnp.asarray(turning_radius, dtype)
    eps = _ULPS * jnp.finfo(dtype).eps

    # Goal in the start frame, in units of the turning radius.
    phi = goal[..., 2] - start[..., 2]
    phi = phi - _TWO_PI * jnp.round(phi * (1 / _TWO_PI))  # wrapped to [-π, π]
    s0, c0 = _sincos(start[..., 2])
    sh, ch = _sincos(0.5 * phi)
    dx, dy = goal[..., 0] - start[..., 0], goal[..., 1] - start[..., 1]
    x = (c0 * dx + s0 * dy) / r
    y = (c0 * dy - s0 * dx) / r
    s = 2 * sh * ch
    omc, opc = 2 * sh * sh, 2 * ch * ch  # 1 - cos φ, 1 + cos φ (accurate for small φ)
    scale = 1 + jnp.abs(x) + jnp.abs(y)
    tol_rho = eps * scale

    def polar(vx, vy):
        rho = _safe_sqrt(vx * vx + vy * vy)
        small = rho <= tol_rho
        theta = _atan2(jnp.where(small, 0, vy), jnp.where(small, 1, vx))
        return _Vec(rho, theta, small, eps * (4 + scale / jnp.maximum(rho, tol_rho)))

    # Centre vectors from the start circles (left (0, 1), right (0, -1)) to the goal circles
    # (left (x - sin φ, y + cos φ), right (x + sin φ, y - cos φ)).
    vec = {
        "LL": polar(x - s, y - omc),
        "LR": polar(x + s, y - opc),
        "RR": polar(x + s, y + omc),
        "RL": polar(x - s, y + opc),
    }
    # Terms that depend on |vector| only, computed once for all transforms.
    per: dict[str, dict[str, Array]] = {}
    for key in ("LL", "RR"):  # A-type
        rho = vec[key].rho
        q = jnp.minimum(0.25 * rho, 1)
        rr = _safe_sqrt((rho - 2) * (rho + 2))
        per[key] = dict(
            ccc_ok=rho <= 4 + tol_rho,
            ccc_u=-2 * _atan2(q, _safe_sqrt(1 - q * q)),  # -2 asin(ρ/4)
            lrsl_ok=rr >= 2 - tol_rho,
            lrsl_u=jnp.minimum(2 - rr, 0),
            lrsl_off=_PI - _atan2(rr, 2),
        )
    # ρ² - 4 for LR / RL, expanded so that it is accurate near ρ = 2 (short paths).
    xx = x * x + y * y - 4 * sh * sh
    xs, ych = 2 * x * s, 4 * y * ch * ch
    rr2 = {"LR": xx + xs - ych, "RL": xx - xs + ych}
    for key in ("LR", "RL"):  # B-type
        rho = vec[key].rho
        rr = _safe_sqrt(rr2[key])
        alpha = _atan2(rr, 2)
        cu1 = jnp.minimum(0.25 * (2 + rho), 1)  # CC|CC: cos u = (2 + ρ) / 4
        cu2 = jnp.clip(1 - rr2[key] * (1 / 16), 0, 1)  # C|CC|C: cos u = (20 - ρ²) / 16
        su2 = -_safe_sqrt(1 - cu2 * cu2)
        lsr_ok = rr2[key] >= -4 * tol_rho
        per[key] = dict(
            lsr_ok=lsr_ok,
            lsr_u=rr,
            lsr_off=_HALF_PI - alpha,
            lrsr_u=jnp.minimum(2 - rho, 0),
            lrslr_ok=lsr_ok & (rr >= 4 - tol_rho),
            lrslr_u=jnp.minimum(4 - rr, 0),
            lrslr_off=_PI - alpha,
            u1_ok=rho <= 2 + tol_rho,
            u1=_atan2(_safe_sqrt(1 - cu1 * cu1), cu1),  # acos
            u2_ok=lsr_ok & (rho <= math.sqrt(20) + tol_rho),
            u2=_atan2(su2, cu2),  # -acos, in [-π/2, 0]
            u2_psi=_atan2(cu2 - 2, su2),
        )
    return _Goal(phi, r, 4 * eps, vec, per)


def _arcs(t_raw, g, k, tol_t, tol_a, mode):
    """First arc ``t`` and last arc ``g t + k`` (mod 2π) of one formula.

    A last arc within ``tol_t`` of 0 (mod 2π) is set to 0 and the first arc takes up its
    share of the heading (moving the end by at most ``ρ · tol_t``), so the heading always
    closes and a near-zero last arc never rejects the word. The corrected first arc is
    rounded to 0 only within ``tol_a`` (it sets the heading now).
    """
    t = _pos(t_raw, tol_t)
    w = g * t + k
    wr = w - _TWO_PI * jnp.round(w * (1 / _TWO_PI))
    t = jnp.where(jnp.abs(wr) <= tol_t, _pos(t - g * wr, tol_a), t)
    return t, mode(g * t + k, tol_a)


def _formula(name, th, ph, v: _Vec, p, tol_a):
    """Segment lengths (base frame, units of r) and feasibility of one base formula.

    ``th`` is the direction of the centre vector and ``ph`` the goal heading, both in the
    transformed frame; ``v`` and ``p`` hold that vector's polar data and |vector| terms.
    Elementwise: works on one evaluation or on a stack of them.
    """
    hp = jnp.full_like(th, -_HALF_PI)
    if name == "LSL":  # L+ S+ L+: φ = t + v
        t, last = _arcs(th, -1, ph, v.tol_t, tol_a, _pos)
        return [t, v.rho, last], jnp.ones_like(v.small)
    if name == "LSR":  # L+ S+ R+, u = sqrt(ρ² - 4): φ = t - v
        t, last = _arcs(th + p["lsr_off"], 1, -ph, v.tol_t, tol_a, _pos)
        return [t, p["lsr_u"], last], p["lsr_ok"]
    if name in ("LRL+", "LRL-"):  # L+ R- L±, u = -2 asin(ρ/4): φ = t - u + v
        u = p["ccc_u"]
        mode = _pos if name == "LRL+" else _neg
        t, last = _arcs(th + 0.5 * u + _PI, -1, ph + u, v.tol_t, tol_a, mode)
        return [t, u, last], p["ccc_ok"]
    if name == "LRLRu":  # L+ R+ L- R-, cos u = (2 + ρ) / 4: φ = t - 2u - v
        u = p["u1"]
        t, last = _arcs(th + u + _HALF_PI, 1, -2 * u - ph, v.tol_t, tol_a, _neg)
        return [t, u, -u, last], p["u1_ok"]
    if name == "LRLRuu":  # L+ R- L- R+, cos u = (20 - ρ²) / 16: φ = t - v
        u = p["u2"]
        t, last = _arcs(th - p["u2_psi"], 1, -ph, v.tol_t, tol_a, _pos)
        return [t, u, u, last], p["u2_ok"]
    if name == "LRSL":  # L+ R-(π/2) S- L-, u = 2 - sqrt(ρ² - 4): φ = t + π/2 + v
        t, last = _arcs(th + p["lrsl_off"], -1, ph - _HALF_PI, v.tol_t, tol_a, _neg)
        return [t, hp, p["lrsl_u"], last], p["lrsl_ok"]
    if name == "LRSR":  # L+ R-(π/2) S- R-, u = 2 - ρ: φ = t + π/2 - v
        t, last = _arcs(th + _HALF_PI, 1, _HALF_PI - ph, v.tol_t, tol_a, _neg)
        return [t, hp, p["lrsr_u"], last], p["lsr_ok"]
    if name == "LRSLR":  # L+ R-(π/2) S- L-(π/2) R+, u = 4 - sqrt(ρ² - 4): φ = t - v
        t, last = _arcs(th + p["lrslr_off"], 1, -ph, v.tol_t, tol_a, _pos)
        return [t, hp, p["lrslr_u"], hp, last], p["lrslr_ok"]
    raise AssertionError(name)


def _transform(tr: str):
    """Static description of a transform: (backward, length sign, θ sign, θ offset, φ sign)."""
    back, flip, mirror = "B" in tr, "F" in tr, "M" in tr
    th_sign = -1.0 if flip != mirror else 1.0
    return back, (-1.0 if flip else 1.0), th_sign, (_PI if flip else 0.0), th_sign


def _frame(g: _Goal, kind: str, tr: str):
    """(vector direction, φ, vector, |vector| terms) seen by a ``kind`` formula under ``tr``."""
    back, _, th_sign, th_off, ph_sign = _transform(tr)
    key = _SOURCE[(kind, back, "M" in tr)]
    v = g.vec[key]
    th0 = g.phi - v.theta if back else v.theta
    th = jnp.where(v.small, 0, th_sign * th0 + th_off)
    return th, ph_sign * g.phi, v, g.per[key]


# Evaluation rows: one per word (its first transform), then the backward solutions of the
# four C|C|C words. A row is one formula under one transform.
_ROWS = [(name, trs[0]) for _f, name, trs in _SPEC] + [
    (name, trs[1]) for _f, name, trs in _SPEC if len(trs) > 1
]
_ROW_WORD = np.asarray(
    list(range(NUM_WORDS)) + [w for w, (_f, _n, trs) in enumerate(_SPEC) if len(trs) > 1]
)


def _row_table() -> dict[str, np.ndarray]:
    """Static columns per row: formula index, vector index and the transform's terms."""
    rows = []
    for name, tr in _ROWS:
        back, sign, th_sign, th_off, ph_sign = _transform(tr)
        kind = "A" if name in _A_TYPE else "B"
        vector = _VECTORS.index(_SOURCE[(kind, back, "M" in tr)])
        rows.append((_FORMULAS.index(name), vector, back, sign, th_sign, th_off, ph_sign))
    keys = ("formula", "vector", "back", "sign", "th_sign", "th_off", "ph_sign")
    return {k: np.asarray(col) for k, col in zip(keys, zip(*rows, strict=True), strict=True)}


_ROW = _row_table()


def _col(values, like):
    """A static per-row column ``values`` (n,), shaped to broadcast against (n, *like.shape)
    and, unless boolean, of ``like``'s dtype (a float64 column would promote float32 work)."""
    col = np.asarray(values).reshape((-1,) + (1,) * jnp.ndim(like))
    return col if col.dtype == bool else col.astype(like.dtype)


# Rows grouped by base formula, in the order of _FORMULAS, and where each lands in _ROWS.
_GROUPS = [(name, [k for k, row in enumerate(_ROWS) if row[0] == name]) for name in _FORMULAS]
_ROW_ORDER = np.argsort(np.concatenate([rows for _n, rows in _GROUPS]))


def _group(g: _Goal, name: str, rows: list[int]):
    """One base formula on the stack of its rows (n, *batch): lengths (n, 5) and totals.

    ``lengths`` are signed and in the word's own order (backward rows reversed), in units of
    r, 0-padded; ``totals`` sum the row's |lengths| (+inf where infeasible).
    """
    kind = "A" if name in _A_TYPE else "B"
    back, sign, th_sign, th_off, ph_sign = zip(
        *(_transform(_ROWS[k][1]) for k in rows), strict=True
    )
    keys = [_SOURCE[(kind, b, "M" in _ROWS[k][1])] for b, k in zip(back, rows, strict=True)]
    v = _Vec(*(jnp.stack([getattr(g.vec[key], f) for key in keys]) for f in _Vec._fields))
    p = {f: jnp.stack([g.per[key][f] for key in keys]) for f in g.per[keys[0]]}
    back = _col(back, g.phi)
    th0 = jnp.where(back, g.phi - v.theta, v.theta)
    th = jnp.where(v.small, 0, _col(th_sign, g.phi) * th0 + _col(th_off, g.phi))
    lens, ok = _formula(name, th, _col(ph_sign, g.phi) * g.phi, v, p, g.tol_a)
    totals = jnp.where(ok, sum(jnp.abs(a) for a in lens), jnp.inf)
    forward = jnp.stack(lens, axis=1)
    ordered = jnp.where(back[:, None], forward[:, ::-1], forward) * _col(sign, g.phi)[:, None]
    pad = [(0, 0), (0, NUM_SEGMENTS - len(lens))] + [(0, 0)] * jnp.ndim(g.phi)
    return jnp.pad(ordered, pad), totals


def _rows(g: _Goal):
    """Every row (52): signed lengths (52, 5, *batch) in units of r, and totals (52, *batch).

    Each base formula is evaluated once, on the stack of its rows: 9 formula evaluations
    in the program instead of 52 (a vmap of one row over all rows would evaluate all 9
    formulas on every row: 25x slower when batched).
    """
    lengths, totals = zip(*(_group(g, name, rows) for name, rows in _GROUPS), strict=True)
    order = jnp.asarray(_ROW_ORDER)
    return jnp.concatenate(lengths)[order], jnp.concatenate(totals)[order]


def _min_total(g: _Goal):
    """Shortest total over all rows, in units of r, row by row on scalars.

    Every intermediate is one value per instance and the rows are combined by elementwise
    minima, so the batched graph is a few same-shape elementwise fusions: fast, and quick to
    compile. (A stack of the rows, as in :func:`_row_totals`, compiles to one fusion per row.)
    """
    best = None
    for name, tr in _ROWS:
        kind = "A" if name in _A_TYPE else "B"
        lens, ok = _formula(name, *_frame(g, kind, tr), g.tol_a)
        tot = jnp.where(ok, sum(jnp.abs(a) for a in lens), jnp.inf)
        best = tot if best is None else jnp.minimum(best, tot)
    return best


def _row_totals(g: _Goal):
    """Total of every row (52,), in units of r (+inf where infeasible)."""
    totals = []
    for name, tr in _ROWS:
        kind = "A" if name in _A_TYPE else "B"
        lens, ok = _formula(name, *_frame(g, kind, tr), g.tol_a)
        totals.append(jnp.where(ok, sum(jnp.abs(a) for a in lens), jnp.inf))
    return jnp.stack(totals)


def _row_path(g: _Goal, k):
    """Signed segment lengths (5,) in units of r and feasibility of row ``k`` (traced int).

    The row's vector data and transform are selected by ``k``; every base formula runs on
    them and the row's own is kept.
    """
    dtype = g.r.dtype
    tb = {f: jnp.asarray(col)[k] for f, col in _ROW.items()}

    def pick(values):
        out = values[-1]
        for i in range(len(values) - 2, -1, -1):
            out = jnp.where(tb["vector"] == i, values[i], out)
        return out

    zero = jnp.zeros_like(g.phi)
    v = _Vec(*(pick([getattr(g.vec[key], f) for key in _VECTORS]) for f in _Vec._fields))
    fields = sorted({f for key in _VECTORS for f in g.per[key]})
    p = {f: pick([g.per[key].get(f, zero) for key in _VECTORS]) for f in fields}
    p = {f: a.astype(bool) if f.endswith("_ok") else a for f, a in p.items()}
    th0 = jnp.where(tb["back"], g.phi - v.theta, v.theta)
    th = jnp.where(v.small, 0, tb["th_sign"].astype(dtype) * th0 + tb["th_off"].astype(dtype))
    ph = tb["ph_sign"].astype(dtype) * g.phi
    lengths = [zero] * NUM_SEGMENTS
    feasible = jnp.zeros(jnp.shape(zero), bool)
    one = jnp.where(g.r > 0, 1, 2).astype(dtype)  # see _materialised
    for i, name in enumerate(_FORMULAS):
        lens, ok = _formula(name, th, ph, v, p, g.tol_a)
        lens = [a / one for a in lens]
        pad = [zero] * (NUM_SEGMENTS - len(lens))
        mine = tb["formula"] == i
        lengths = [
            jnp.where(mine, jnp.where(tb["back"], b, f), cur)
            for f, b, cur in zip(lens + pad, lens[::-1] + pad, lengths, strict=True)
        ]
        feasible = jnp.where(mine, ok, feasible)
    return jnp.stack(lengths) * tb["sign"].astype(dtype), feasible


def _word_paths(start, goal, turning_radius):
    """All 48 words: ``(lengths (48, 5) world units, totals (48,))``."""
    g = _materialised(_prepare(start, goal, turning_radius))
    lengths, row_totals = _rows(g)
    totals = jnp.where(row_totals < jnp.inf, jnp.sum(jnp.abs(lengths), axis=1), jnp.inf)
    # C|C|C: the shorter of the direct and the backward solution.
    d, b = _ROW_WORD[NUM_WORDS:], np.arange(NUM_WORDS, len(_ROWS))
    better = totals[b] < totals[d]
    lengths = lengths.at[d].set(jnp.where(better[:, None], lengths[b], lengths[d]))
    totals = totals.at[d].set(jnp.minimum(totals[b], totals[d]))[:NUM_WORDS] * g.r
    lengths = jnp.where((totals < jnp.inf)[:, None], lengths[:NUM_WORDS] * g.r, 0)
    return lengths, totals


# --------------------------------------------------------------------------------------
# Derivatives by the implicit function theorem
# --------------------------------------------------------------------------------------


# A row's lengths are an affine function ℓ = M p + c r of its 3 free lengths p (t, u, v; the
# others are fixed π/2 arcs or ±u), and the optimal p solves end(p, start, r) = goal. So
# δp = J⁻¹ (δgoal - ∂end/∂start δstart - ∂end/∂r δr) with J = ∂end/∂p (3x3, by forward mode
# through the closed-form integration), δℓ = M δp + c δr and δd = Σ sign_i δℓ_i. Exact, and
# far cheaper to compile than differentiating through the 52 rows and their minimum (about
# 1.5 minutes to compile, batched). Where J is singular (start = goal, a vanishing
# segment) the derivative is not defined and 0 is returned.


def _affine_rows():
    base = {
        3: ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], [0, 0, 0]),
        "LRLRu": ([[1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], [0, 0, 0, 0]),
        "LRLRuu": ([[1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1]], [0, 0, 0, 0]),
        "LRSx": ([[1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 1]], [0, -_HALF_PI, 0, 0]),
        "LRSLR": (
            [[1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 1]],
            [0, -_HALF_PI, 0, -_HALF_PI, 0],
        ),
    }
    ms, cs, pinvs, signs = [], [], [], []
    for (name, tr), word in zip(_ROWS, _ROW_WORD, strict=True):
        key = name if name in base else ("LRSx" if name in ("LRSL", "LRSR") else 3)
        m, c = (np.asarray(a, float) for a in base[key])
        sign = _transform(tr)[1]
        m, c = m * sign, c * sign
        if "B" in tr:
            m, c = m[::-1], c[::-1]
        pad = NUM_SEGMENTS - len(c)
        m, c = np.pad(m, ((0, pad), (0, 0))), np.pad(c, (0, pad))
        ms.append(m)
        cs.append(c)
        pinvs.append(np.linalg.pinv(m))
        g = [1.0 if ch == "+" else -1.0 for ch in WORDS[word][1::2]]
        signs.append(np.pad(g, (0, NUM_SEGMENTS - len(g))))
    return np.stack(ms), np.stack(cs), np.stack(pinvs), np.stack(signs)


_ROW_M, _ROW_C, _ROW_PINV, _ROW_SIGNS = _affine_rows()


def _solve3(a, b):
    """``a⁻¹ b`` for a 3x3 ``a`` by Cramer's rule; 0 where ``a`` is (nearly) singular."""
    c0, c1, c2 = a[:, 0], a[:, 1], a[:, 2]

    def det(u, v, w):
        return (
            u[0] * (v[1] * w[2] - v[2] * w[1])
            - u[1] * (v[0] * w[2] - v[2] * w[0])
            + u[2] * (v[0] * w[1] - v[1] * w[0])
        )

    d = det(c0, c1, c2)
    size = jnp.sqrt(jnp.sum(c0 * c0) * jnp.sum(c1 * c1) * jnp.sum(c2 * c2))
    ok = jnp.abs(d) > 1e3 * jnp.finfo(a.dtype).eps * size
    inv = jnp.where(ok, 1 / jnp.where(ok, d, 1), 0)
    return jnp.stack([det(b, c1, c2), det(c0, b, c2), det(c0, c1, b)]) * inv


def _length_tangent(primals, tangents, lengths, k):
    """δℓ (5,) of row ``k``'s lengths for the input tangents (see the comment above)."""
    start, _, r = primals
    d_start, d_goal, d_r = tangents
    dtype = lengths.dtype
    m = jnp.asarray(_ROW_M, dtype)[k]
    c = jnp.asarray(_ROW_C, dtype)[k]
    steer = jnp.asarray(_WORD_STEER_NP, dtype)[jnp.asarray(_ROW_WORD)[k]]
    p = jnp.asarray(_ROW_PINV, dtype)[k] @ (lengths - c * r)

    def end(p, s, rr):
        return _integrate_core(s, steer, m @ p + c * rr, rr)

    jac = jax.jacfwd(end)(p, start, r)
    _, moved = jax.jvp(lambda s, rr: end(p, s, rr), (start, r), (d_start, d_r))
    return m @ _solve3(jac, d_goal - moved) + c * d_r


def _shortest_row(start, goal, turning_radius):
    """(lengths (5,) world units, row) of the shortest row."""
    g = _materialised(_prepare(start, goal, turning_radius))
    k = jnp.argmin(_row_totals(g)).astype(jnp.int32)  # a reduction: computed once
    lengths, feasible = _row_path(g, k)
    return _materialised(jnp.where(feasible, lengths * g.r, 0), g.r), k


@jax.custom_jvp
def _distance_core(start, goal, turning_radius):
    g = _prepare(start, goal, turning_radius)
    return _min_total(g) * g.r


@_distance_core.defjvp
def _distance_jvp(primals, tangents):
    lengths, k = _shortest_row(*primals)
    d_lengths = _length_tangent(primals, tangents, lengths, k)
    signs = jnp.asarray(_ROW_SIGNS, lengths.dtype)[k]
    return _distance_core(*primals), jnp.sum(signs * d_lengths)


@jax.custom_jvp
def _shortest_core(start, goal, turning_radius):
    return _shortest_row(start, goal, turning_radius)


@_shortest_core.defjvp
def _shortest_jvp(primals, tangents):
    lengths, k = _shortest_row(*primals)
    d_lengths = _length_tangent(primals, tangents, lengths, k)
    return (lengths, k), (d_lengths, np.zeros(k.shape, jax.dtypes.float0))


# --------------------------------------------------------------------------------------
# Jitted entry points (the public wrappers below validate, then call these)
# --------------------------------------------------------------------------------------


def _as_float(start, goal, turning_radius):
    dtype = _float_dtype(start, goal)
    return (
        jnp.asarray(start, dtype),
        jnp.asarray(goal, dtype),
        jnp.asarray(turning_radius, dtype),
    )


@jax.jit
def _all_paths(start, goal, turning_radius):
    lengths, totals = _word_paths(start, goal, turning_radius)
    steer = jnp.asarray(_WORD_STEER_NP)
    return Path(steer, lengths, jnp.arange(NUM_WORDS, dtype=jnp.int32)), totals


@jax.jit
def _shortest(start, goal, turning_radius):
    lengths, k = _shortest_core(*_as_float(start, goal, turning_radius))
    w = jnp.asarray(_ROW_WORD, jnp.int32)[k]
    return Path(jnp.asarray(_WORD_STEER_NP)[w], lengths, w)


@jax.jit
def _distance(start, goal, turning_radius):
    return _distance_core(*_as_float(start, goal, turning_radius))


# --------------------------------------------------------------------------------------
# Validation (concrete inputs only)
# --------------------------------------------------------------------------------------


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_array(name, x, shape=None, ndim=None):
    if not _concrete(x):
        return None
    try:
        a = np.asarray(x)
    except Exception as err:  # pragma: no cover - exotic inputs
        raise ValueError(f"{name} must be an array, got {type(x).__name__}") from err
    if a.dtype.kind not in "iuf":  # bools, text, objects, complex
        raise ValueError(f"{name} must be real numbers, got dtype {a.dtype}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return a


def _check_pose(name, p):
    _check_array(name, p, shape=(3,))


def _check_positive(name, v):
    a = _check_array(name, v, shape=())
    if a is not None and not a > 0:
        raise ValueError(f"{name} must be > 0, got {a}")


def _check_scale(start, goal, turning_radius):
    """Refuse goals so far away (in turning radii) that the word formulas would overflow.

    The formulas square the goal's coordinates in the start frame divided by ``r``; beyond
    ``sqrt(finfo.max) / 16`` (8e152 in float64, 1e18 in float32) they return NaN.
    """
    if not all(_concrete(a) for a in (start, goal, turning_radius)):
        return
    dtype = _float_dtype(start, goal)
    shift = np.abs(np.asarray(goal, np.float64)[:2] - np.asarray(start, np.float64)[:2])
    with np.errstate(over="ignore", divide="ignore"):
        scale = float(np.sum(shift) / np.float64(turning_radius))
    limit = math.sqrt(float(jnp.finfo(dtype).max)) / 16
    if not scale <= limit:
        raise ValueError(
            f"turning_radius too small for the distance: |goal - start| / turning_radius = "
            f"{scale:.3g} exceeds {limit:.3g}, the limit of {np.dtype(dtype).name}"
        )


def _check_path(path):
    if not isinstance(path, Sequence) or len(path) < 2:
        raise ValueError("path must be a Path or a (steer, lengths) pair")
    steer, lengths = path[0], path[1]
    s = _check_array("path.steer", steer, ndim=1)
    ln = _check_array("path.lengths", lengths, ndim=1)
    if s is not None and ln is not None and s.shape != ln.shape:
        raise ValueError(f"path.steer {s.shape} and path.lengths {ln.shape} must match")
    if s is not None and not np.all(np.isin(s, (-1, 0, 1))):
        raise ValueError(f"path.steer must be -1, 0 or +1, got {s}")
    return jnp.asarray(steer), jnp.asarray(lengths)


def _check_int(name, n, minimum):
    if isinstance(n, bool) or not isinstance(n, int | np.integer):
        raise ValueError(f"{name} must be a Python int, got {n!r}")
    if n < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {n}")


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
    >>> paths, totals = all_paths(jnp.zeros(3), jnp.array([2.0, 0.0, 0.0]), 1.0)
    >>> [(WORDS[w], round(float(totals[w]), 4)) for w in range(2)]
    [('L+S+L+', 2.0), ('L-S-L-', 8.2832)]
    """
    _check_pose("start", start)
    _check_pose("goal", goal)
    _check_positive("turning_radius", turning_radius)
    _check_scale(start, goal, turning_radius)
    return _all_paths(start, goal, turning_radius)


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
    >>> p = shortest(jnp.zeros(3), jnp.array([-1.0, 0.0, 0.0]), 1.0)
    >>> WORDS[int(p.word)], [round(float(a), 4) + 0.0 for a in p.lengths]
    ('L-S-L-', [0.0, -1.0, 0.0, 0.0, 0.0])
    """
    _check_pose("start", start)
    _check_pose("goal", goal)
    _check_positive("turning_radius", turning_radius)
    _check_scale(start, goal, turning_radius)
    return _shortest(start, goal, turning_radius)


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
    _check_pose("start", start)
    _check_pose("goal", goal)
    _check_positive("turning_radius", turning_radius)
    _check_scale(start, goal, turning_radius)
    return _distance(start, goal, turning_radius)


# --------------------------------------------------------------------------------------
# Public API: following a path
# --------------------------------------------------------------------------------------


def _advance(pose, steer, ell, r):
    """Exact end pose after a segment of signed length ``ell`` and curvature ``steer / r``.

    With half-turn ``h = κ ℓ / 2``: displacement ``ℓ · sinc(h) · (cos(θ+h), sin(θ+h))``
    (the chord of the arc; a straight line for ``h = 0``) and heading ``θ + 2h``.
    """
    x, y, th = pose
    h = 0.5 * steer * ell / r
    chord = ell * jnp.sinc(h * (1 / _PI))
    mid = th + h
    return (x + chord * jnp.cos(mid), y + chord * jnp.sin(mid), th + 2 * h)


def _prep(start, path, turning_radius):
    steer, lengths = path[0], path[1]
    dtype = _float_dtype(start, lengths)
    start = jnp.asarray(start, dtype)
    lengths = jnp.asarray(lengths, dtype)
    steer = jnp.asarray(steer).astype(dtype)
    return start, steer, lengths, jnp.asarray(turning_radius, dtype)


def _integrate_core(start, steer, lengths, r):
    pose = (start[0], start[1], start[2])
    for i in range(lengths.shape[-1]):
        pose = _advance(pose, steer[i], lengths[i], r)
    return jnp.stack(pose)


@jax.jit
def _integrate(start, path, turning_radius):
    return _integrate_core(*_prep(start, path, turning_radius))


def _pose_at_core(start, steer, lengths, r, s):
    mag = jnp.abs(lengths)
    before = jnp.cumsum(mag) - mag
    part = jnp.clip(s - before, 0, mag) * jnp.sign(lengths)
    return _integrate_core(start, steer, part, r)


@jax.jit
def _pose_at(start, path, turning_radius, s):
    start, steer, lengths, r = _prep(start, path, turning_radius)
    return _pose_at_core(start, steer, lengths, r, jnp.asarray(s, lengths.dtype))


def integrate(
    start: Float[ArrayLike, " 3"],
    path: Path | tuple[Int[ArrayLike, " S"], Float[ArrayLike, " S"]],
    turning_radius: Float[ArrayLike, ""],
) -> Float[Array, " 3"]:
    """End pose of ``path`` driven from ``start``, in closed form.

    Segment ``i`` with curvature ``κ = steer_i / r`` and signed length ``ℓ_i`` maps
    ``(x, y, θ)`` to ``(x + ℓ sinc(κℓ/2) cos(θ + κℓ/2), y + ℓ sinc(κℓ/2) sin(θ + κℓ/2),
    θ + κℓ)``; segments are composed in order.

    Args:
        start: start pose (x, y, yaw).
        path: a :class:`Path` or a ``(steer, lengths)`` pair of any number ``S`` of segments.
        turning_radius: r > 0, world units.

    Returns:
        End pose (3,); its yaw is unwrapped (``start_yaw + Σ κ_i ℓ_i``).

    >>> import jax.numpy as jnp
    >>> end = integrate(jnp.zeros(3), (jnp.array([1, 0]), jnp.array([jnp.pi / 2, 1.0])), 1.0)
    >>> [round(float(a), 6) for a in end]
    [1.0, 2.0, 1.570796]
    """
    _check_pose("start", start)
    path = _check_path(path)
    _check_positive("turning_radius", turning_radius)
    return _integrate(start, path, turning_radius)


def pose_at(
    start: Float[ArrayLike, " 3"],
    path: Path | tuple[Int[ArrayLike, " S"], Float[ArrayLike, " S"]],
    turning_radius: Float[ArrayLike, ""],
    s: Float[ArrayLike, ""],
) -> Float[Array, " 3"]:
    """Pose after driving arc length ``s`` (world units, clipped to ``[0, length(path)]``).

    Segment ``i`` is driven for ``clip(s - Σ_{j<i} |ℓ_j|, 0, |ℓ_i|)``, in its direction.

    Args:
        start: start pose (x, y, yaw).
        path: a :class:`Path` or a ``(steer, lengths)`` pair of ``S`` segments.
        turning_radius: r > 0, world units.
        s: arc length driven so far (a scalar; vmap for many).

    Returns:
        Pose (3,), unwrapped yaw.

    >>> import jax.numpy as jnp
    >>> p = (jnp.array([0, 1]), jnp.array([-1.0, jnp.pi]))
    >>> [round(float(a), 6) for a in pose_at(jnp.zeros(3), p, 1.0, 0.5)]
    [-0.5, 0.0, 0.0]
    """
    _check_pose("start", start)
    path = _check_path(path)
    _check_positive("turning_radius", turning_radius)
    _check_array("s", s, shape=())
    return _pose_at(start, path, turning_radius, s)


def sample(
    start: Float[ArrayLike, " 3"],
    path: Path | tuple[Int[ArrayLike, " S"], Float[ArrayLike, " S"]],
    turning_radius: Float[ArrayLike, ""],
    num: int,
) -> Float[Array, " num 3"]:
    """``num`` poses at equally spaced arc length along ``path``, both ends included.

    Args:
        start: start pose (x, y, yaw).
        path: a :class:`Path` or a ``(steer, lengths)`` pair of ``S`` segments.
        turning_radius: r > 0, world units.
        num: number of poses (static Python int >= 1; 1 gives the start).

    Returns:
        (num, 3) poses, unwrapped yaw (for plotting).

    >>> import jax.numpy as jnp
    >>> xs = sample(jnp.zeros(3), (jnp.array([0]), jnp.array([2.0])), 1.0, 3)
    >>> [round(float(a), 6) for a in xs[:, 0]]
    [0.0, 1.0, 2.0]
    """
    _check_pose("start", start)
    path = _check_path(path)
    _check_positive("turning_radius", turning_radius)
    _check_int("num", num, 1)
    return _sample(start, path, turning_radius, num)


@functools.partial(jax.jit, static_argnums=3)
def _sample(start, path, turning_radius, num):
    start, steer, lengths, r = _prep(start, path, turning_radius)
    total = jnp.sum(jnp.abs(lengths))
    ss = jnp.linspace(0, 1, num, dtype=lengths.dtype) * total
    return jax.vmap(lambda s: _pose_at_core(start, steer, lengths, r, s))(ss)


def length(path: Path | tuple[Int[ArrayLike, " S"], Float[ArrayLike, " S"]]) -> Float[Array, ""]:
    """Total length ``Σ_i |ℓ_i|`` of a path, world units.

    >>> import jax.numpy as jnp
    >>> float(length((jnp.array([1, 0]), jnp.array([-1.5, 2.0]))))
    3.5
    """
    return jnp.sum(jnp.abs(_check_path(path)[1]), axis=-1)


@functools.partial(jax.jit, static_argnums=4)
def _controls(path, turning_radius, v_max, dt, horizon):
    steer, lengths = path[0], path[1]
    dtype = _float_dtype(lengths)
    lengths = jnp.asarray(lengths, dtype)
    steer = jnp.asarray(steer).astype(dtype)
    r = jnp.asarray(turning_radius, dtype)
    v_max = jnp.asarray(v_max, dtype)
    dt = jnp.asarray(dt, dtype)
    num_seg = lengths.shape[-1]
    # Segment boundaries in units of time steps: segment i spans [tau[i], tau[i + 1]].
    tau = jnp.concatenate([jnp.zeros(1, dtype), jnp.cumsum(jnp.abs(lengths))]) / (v_max * dt)
    k = jnp.arange(horizon, dtype=dtype)[:, None]
    frac = jnp.clip(jnp.minimum(k + 1, tau[None, 1:]) - jnp.maximum(k, tau[None, :-1]), 0, 1)
    idle = jnp.clip(1 - jnp.sum(frac, axis=1, keepdims=True), 0, 1)
    v = jnp.sign(lengths) * v_max
    omega = steer * v / r
    v_all = jnp.concatenate([v, jnp.zeros(1, dtype)])
    w_all = jnp.concatenate([omega, jnp.zeros(1, dtype)])
    f_all = jnp.concatenate([frac, idle], axis=1)
    shape = (horizon, num_seg + 1)
    return jnp.stack(
        [jnp.broadcast_to(v_all[None, :], shape), jnp.broadcast_to(w_all[None, :], shape), f_all],
        axis=-1,
    )


def controls(
    path: Path | tuple[Int[ArrayLike, " S"], Float[ArrayLike, " S"]],
    turning_radius: Float[ArrayLike, ""],
    v_max: Float[ArrayLike, ""],
    dt: Float[ArrayLike, ""],
    horizon: int,
) -> Float[Array, " horizon S+1 3"]:
    """Piecewise-constant controls that drive ``path`` at speed ``v_max`` over ``horizon`` steps.

    Step ``k`` covers the time ``[k dt, (k+1) dt]``. It is split into ``S + 1`` *pieces*
    ``(v, ω, fraction)``, driven in order for ``fraction · dt`` seconds each: piece ``i`` is
    segment ``i``'s overlap with the step, ``v = sign(ℓ_i) v_max`` and
    ``ω = steer_i · v / r`` (so ``|ω| = ω_max = v_max / r``; ``L-`` has ``v < 0, ω < 0``);
    the last piece is idle (``v = ω = 0``) for the rest of the step once the path is
    finished. Fractions are in ``[0, 1]`` and sum to 1. Composing exact constant-twist arc
    steps over the pieces (``jaxnav.belief.rollout`` with ``Q = 0``) reaches, at the end of
    step ``k``, ``pose_at(start, path, r, min((k + 1) dt v_max, length(path)))``.

    Args:
        path: a :class:`Path` or a ``(steer, lengths)`` pair of ``S`` segments.
        turning_radius: r > 0, world units.
        v_max: speed > 0, world units per second.
        dt: step duration > 0, seconds.
        horizon: number of steps (static Python int >= 1).

    Returns:
        (horizon, S + 1, 3) array of ``(v, ω, fraction)``, dtype of ``path.lengths``.

    >>> import jax.numpy as jnp
    >>> us = controls((jnp.array([1, 0]), jnp.array([-0.5, 1.0])), 1.0, 1.0, 1.0, 2)
    >>> us[0].round(3).tolist()
    [[-1.0, -1.0, 0.5], [1.0, 0.0, 0.5], [0.0, 0.0, 0.0]]
    >>> us[1, :, 2].round(3).tolist()
    [0.0, 0.5, 0.5]
    """
    path = _check_path(path)
    _check_positive("turning_radius", turning_radius)
    _check_positive("v_max", v_max)
    _check_positive("dt", dt)
    _check_int("horizon", horizon, 1)
    return _controls(path, turning_radius, v_max, dt, horizon)
