"""The solver core: the base formulas of Reeds & Shepp, evaluated on every row (one word
under one transform) for one (start, goal, radius); see docs/reeds_shepp.md for the method."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxnav.reeds_shepp._numerics import HALF_PI, PI, TWO_PI, atan2, float_dtype, safe_sqrt, sincos
from jaxnav.reeds_shepp._words import NUM_SEGMENTS, NUM_WORDS, SPEC

_ULPS = 64.0  # tolerance unit, in machine epsilons of the working dtype


# XLA may evaluate one expression in several fusions, not always bit for bit alike (FMA
# contraction differs between them), so no result below depends on two evaluations of the
# same near-tie comparison agreeing: every decision is taken once and its consequences are
# computed from its outcome.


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


def materialised(g):
    """``g`` (a pytree of arrays, such as a :class:`_Goal`) with every leaf divided by a
    runtime 1 made from the leaf itself (2 where a float leaf is NaN, which stays NaN):
    the same values, bit for bit.

    A division is an "expensive" op to XLA: it computes it once and stores it, instead of
    recomputing the whole chain behind a value wherever it is broadcast or reused (without
    this, evaluating all rows at once is 10-100x slower when batched). The 1 depends on
    the leaf, so that it is not folded away when the inputs are constants (a literal
    turning radius, which left every chain duplicated: 6,300 fused ops for 860 distinct).
    """

    def keep(a):
        if a.dtype == bool:
            return (a.astype(jnp.float32) / jnp.where(a, 1, 2).astype(jnp.float32)) > 0.5
        return a / jnp.where(a == a, 1, 2).astype(a.dtype)

    return jax.tree_util.tree_map(keep, g)


def _pos(a, tol):
    """``a`` modulo 2π in ``[0, 2π)``; values within ``tol`` below a multiple of 2π give 0."""
    m = a - TWO_PI * jnp.floor((a + tol) * (1 / TWO_PI))
    return jnp.maximum(m, 0)


def _neg(a, tol):
    """``a`` modulo 2π in ``(-2π, 0]``; values within ``tol`` above a multiple of 2π give 0."""
    return -_pos(-a, tol)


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


def prepare(start, goal, turning_radius) -> _Goal:
    dtype = float_dtype(start, goal)
    start = jnp.asarray(start, dtype)
    goal = jnp.asarray(goal, dtype)
    r = jnp.asarray(turning_radius, dtype)
    eps = _ULPS * jnp.finfo(dtype).eps

    # Goal in the start frame, in units of the turning radius.
    phi = goal[..., 2] - start[..., 2]
    phi = phi - TWO_PI * jnp.round(phi * (1 / TWO_PI))  # wrapped to [-π, π]
    # stored once: every formula reads them (recomputed per fusion, they were 15x over)
    s0, c0, sh, ch = materialised((*sincos(start[..., 2]), *sincos(0.5 * phi)))
    dx, dy = goal[..., 0] - start[..., 0], goal[..., 1] - start[..., 1]
    x = (c0 * dx + s0 * dy) / r
    y = (c0 * dy - s0 * dx) / r
    s = 2 * sh * ch
    omc, opc = 2 * sh * sh, 2 * ch * ch  # 1 - cos φ, 1 + cos φ (accurate for small φ)
    scale = 1 + jnp.abs(x) + jnp.abs(y)
    tol_rho = eps * scale

    def polar(vx, vy):
        rho = safe_sqrt(vx * vx + vy * vy)
        small = rho <= tol_rho
        theta = atan2(jnp.where(small, 0, vy), jnp.where(small, 1, vx))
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
        rr = safe_sqrt((rho - 2) * (rho + 2))
        per[key] = dict(
            ccc_ok=rho <= 4 + tol_rho,
            ccc_u=-2 * atan2(q, safe_sqrt(1 - q * q)),  # -2 asin(ρ/4)
            lrsl_ok=rr >= 2 - tol_rho,
            lrsl_u=jnp.minimum(2 - rr, 0),
            lrsl_off=PI - atan2(rr, 2),
        )
    # ρ² - 4 for LR / RL, expanded so that it is accurate near ρ = 2 (short paths).
    xx = x * x + y * y - 4 * sh * sh
    xs, ych = 2 * x * s, 4 * y * ch * ch
    rr2 = {"LR": xx + xs - ych, "RL": xx - xs + ych}
    for key in ("LR", "RL"):  # B-type
        rho = vec[key].rho
        rr = safe_sqrt(rr2[key])
        alpha = atan2(rr, 2)
        cu1 = jnp.minimum(0.25 * (2 + rho), 1)  # CC|CC: cos u = (2 + ρ) / 4
        cu2 = jnp.clip(1 - rr2[key] * (1 / 16), 0, 1)  # C|CC|C: cos u = (20 - ρ²) / 16
        su2 = -safe_sqrt(1 - cu2 * cu2)
        lsr_ok = rr2[key] >= -4 * tol_rho
        per[key] = dict(
            lsr_ok=lsr_ok,
            lsr_u=rr,
            lsr_off=HALF_PI - alpha,
            lrsr_u=jnp.minimum(2 - rho, 0),
            lrslr_ok=lsr_ok & (rr >= 4 - tol_rho),
            lrslr_u=jnp.minimum(4 - rr, 0),
            lrslr_off=PI - alpha,
            u1_ok=rho <= 2 + tol_rho,
            u1=atan2(safe_sqrt(1 - cu1 * cu1), cu1),  # acos
            u2_ok=lsr_ok & (rho <= math.sqrt(20) + tol_rho),
            u2=atan2(su2, cu2),  # -acos, in [-π/2, 0]
            u2_psi=atan2(cu2 - 2, su2),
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
    wr = w - TWO_PI * jnp.round(w * (1 / TWO_PI))
    t = jnp.where(jnp.abs(wr) <= tol_t, _pos(t - g * wr, tol_a), t)
    return t, mode(g * t + k, tol_a)


def _formula(name, th, ph, v: _Vec, p, tol_a):
    """Segment lengths (base frame, units of r) and feasibility of one base formula.

    ``th`` is the direction of the centre vector and ``ph`` the goal heading, both in the
    transformed frame; ``v`` and ``p`` hold that vector's polar data and |vector| terms.
    Elementwise: works on one evaluation or on a stack of them.
    """
    hp = jnp.full_like(th, -HALF_PI)
    if name == "LSL":  # L+ S+ L+: φ = t + v
        t, last = _arcs(th, -1, ph, v.tol_t, tol_a, _pos)
        return [t, v.rho, last], jnp.ones_like(v.small)
    if name == "LSR":  # L+ S+ R+, u = sqrt(ρ² - 4): φ = t - v
        t, last = _arcs(th + p["lsr_off"], 1, -ph, v.tol_t, tol_a, _pos)
        return [t, p["lsr_u"], last], p["lsr_ok"]
    if name in ("LRL+", "LRL-"):  # L+ R- L±, u = -2 asin(ρ/4): φ = t - u + v
        u = p["ccc_u"]
        mode = _pos if name == "LRL+" else _neg
        t, last = _arcs(th + 0.5 * u + PI, -1, ph + u, v.tol_t, tol_a, mode)
        return [t, u, last], p["ccc_ok"]
    if name == "LRLRu":  # L+ R+ L- R-, cos u = (2 + ρ) / 4: φ = t - 2u - v
        u = p["u1"]
        t, last = _arcs(th + u + HALF_PI, 1, -2 * u - ph, v.tol_t, tol_a, _neg)
        return [t, u, -u, last], p["u1_ok"]
    if name == "LRLRuu":  # L+ R- L- R+, cos u = (20 - ρ²) / 16: φ = t - v
        u = p["u2"]
        t, last = _arcs(th - p["u2_psi"], 1, -ph, v.tol_t, tol_a, _pos)
        return [t, u, u, last], p["u2_ok"]
    if name == "LRSL":  # L+ R-(π/2) S- L-, u = 2 - sqrt(ρ² - 4): φ = t + π/2 + v
        t, last = _arcs(th + p["lrsl_off"], -1, ph - HALF_PI, v.tol_t, tol_a, _neg)
        return [t, hp, p["lrsl_u"], last], p["lrsl_ok"]
    if name == "LRSR":  # L+ R-(π/2) S- R-, u = 2 - ρ: φ = t + π/2 - v
        t, last = _arcs(th + HALF_PI, 1, HALF_PI - ph, v.tol_t, tol_a, _neg)
        return [t, hp, p["lrsr_u"], last], p["lsr_ok"]
    if name == "LRSLR":  # L+ R-(π/2) S- L-(π/2) R+, u = 4 - sqrt(ρ² - 4): φ = t - v
        t, last = _arcs(th + p["lrslr_off"], 1, -ph, v.tol_t, tol_a, _pos)
        return [t, hp, p["lrslr_u"], hp, last], p["lrslr_ok"]
    raise AssertionError(name)


def transform(tr: str):
    """Static description of a transform: (backward, length sign, θ sign, θ offset, φ sign)."""
    back, flip, mirror = "B" in tr, "F" in tr, "M" in tr
    th_sign = -1.0 if flip != mirror else 1.0
    return back, (-1.0 if flip else 1.0), th_sign, (PI if flip else 0.0), th_sign


def _frame(g: _Goal, kind: str, tr: str):
    """(vector direction, φ, vector, |vector| terms) seen by a ``kind`` formula under ``tr``."""
    back, _, th_sign, th_off, ph_sign = transform(tr)
    key = _SOURCE[(kind, back, "M" in tr)]
    v = g.vec[key]
    th0 = g.phi - v.theta if back else v.theta
    th = jnp.where(v.small, 0, th_sign * th0 + th_off)
    return th, ph_sign * g.phi, v, g.per[key]


# Evaluation rows: one per word (its first transform), then the backward solutions of the
# four C|C|C words. A row is one formula under one transform.
ROWS = [(name, trs[0]) for _f, name, trs in SPEC] + [
    (name, trs[1]) for _f, name, trs in SPEC if len(trs) > 1
]
ROW_WORD = np.asarray(
    list(range(NUM_WORDS)) + [w for w, (_f, _n, trs) in enumerate(SPEC) if len(trs) > 1]
)


def _col(values, like):
    """A static per-row column ``values`` (n,), shaped to broadcast against (n, *like.shape)
    and, unless boolean, of ``like``'s dtype (a float64 column would promote float32 work)."""
    col = np.asarray(values).reshape((-1,) + (1,) * jnp.ndim(like))
    return col if col.dtype == bool else col.astype(like.dtype)


# Rows grouped by base formula, in the order of _FORMULAS, and where each lands in ROWS.
_GROUPS = [(name, [k for k, row in enumerate(ROWS) if row[0] == name]) for name in _FORMULAS]
_ROW_ORDER = np.argsort(np.concatenate([rows for _n, rows in _GROUPS]))


def _group(g: _Goal, name: str, rows: list[int]):
    """One base formula on the stack of its rows (n, *batch): lengths (n, 5) and totals.

    ``lengths`` are signed and in the word's own order (backward rows reversed), in units of
    r, 0-padded; ``totals`` sum the row's |lengths| (+inf where infeasible).
    """
    kind = "A" if name in _A_TYPE else "B"
    back, sign, th_sign, th_off, ph_sign = zip(*(transform(ROWS[k][1]) for k in rows), strict=True)
    keys = [_SOURCE[(kind, b, "M" in ROWS[k][1])] for b, k in zip(back, rows, strict=True)]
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


def rows(g: _Goal):
    """Every row (52): signed lengths (52, 5, *batch) in units of r, and totals (52, *batch).

    Each base formula is evaluated once, on the stack of its rows: 9 formula evaluations
    in the program instead of 52 (a vmap of one row over all rows would evaluate all 9
    formulas on every row: 25x slower when batched).
    """
    lengths, totals = zip(*(_group(g, name, members) for name, members in _GROUPS), strict=True)
    order = jnp.asarray(_ROW_ORDER)
    return jnp.concatenate(lengths)[order], jnp.concatenate(totals)[order]


def min_total(g: _Goal):
    """Shortest total over all rows, in units of r, row by row on scalars.

    Every intermediate is one value per instance and the rows are combined by elementwise
    minima, so the batched graph is a few same-shape elementwise fusions: fast, and quick to
    compile. (The stack of :func:`rows` is 5x slower here, where only the minimum is needed.)
    """
    best = None
    for name, tr in ROWS:
        kind = "A" if name in _A_TYPE else "B"
        lens, ok = _formula(name, *_frame(g, kind, tr), g.tol_a)
        tot = jnp.where(ok, sum(jnp.abs(a) for a in lens), jnp.inf)
        best = tot if best is None else jnp.minimum(best, tot)
    return best


def _words(lengths, row_totals, r):
    """All 48 words from one start's rows (units of r): ``(lengths (48, 5), totals (48,))``
    in world units."""
    totals = jnp.where(row_totals < jnp.inf, jnp.sum(jnp.abs(lengths), axis=1), jnp.inf)
    # C|C|C: the shorter of the direct and the backward solution.
    d, b = ROW_WORD[NUM_WORDS:], np.arange(NUM_WORDS, len(ROWS))
    better = totals[b] < totals[d]
    lengths = lengths.at[d].set(jnp.where(better[:, None], lengths[b], lengths[d]))
    totals = totals.at[d].set(jnp.minimum(totals[b], totals[d]))[:NUM_WORDS] * r
    lengths = jnp.where((totals < jnp.inf)[:, None], lengths[:NUM_WORDS] * r, 0)
    return lengths, totals


def word_paths(start, goal, turning_radius):
    """All 48 words: ``(lengths (48, 5) world units, totals (48,))``."""
    g = materialised(prepare(start, goal, turning_radius))
    return _words(*rows(g), g.r)


def paths_and_best_rows(start, others, goal, turning_radius):
    """:func:`word_paths` from ``start`` and, from each of ``others`` (B, 3), the shortest
    row: ``(lengths (B, 5) world units, row (B,))``, from one evaluation of the rows over all
    B + 1 starts (the same values, bit for bit, as either alone)."""
    starts = jnp.concatenate([jnp.asarray(start)[None], jnp.asarray(others)])
    g = jax.vmap(lambda s: materialised(prepare(s, goal, turning_radius)))(starts)
    lengths, row_totals = jax.vmap(rows)(g)  # (B + 1, 52, 5), (B + 1, 52)
    r = g.r[0]
    words = _words(lengths[0], row_totals[0], r)
    row = jnp.argmin(row_totals[1:], axis=1).astype(jnp.int32)  # first on ties
    best = jnp.take_along_axis(lengths[1:], row[:, None, None], axis=1)[:, 0]
    return words, (best * r, row)
