"""Exact derivatives of ``distance`` and of ``shortest``'s lengths, by the implicit function
theorem on the optimal row's free lengths (custom JVP rules)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.reeds_shepp._follow import integrate_core
from jaxnav.reeds_shepp._formulas import (
    ROW_WORD,
    ROWS,
    materialised,
    min_total,
    prepare,
    rows,
    transform,
)
from jaxnav.reeds_shepp._numerics import HALF_PI
from jaxnav.reeds_shepp._words import NUM_SEGMENTS, WORD_STEER, WORDS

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
        "LRSx": ([[1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 1]], [0, -HALF_PI, 0, 0]),
        "LRSLR": (
            [[1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 1]],
            [0, -HALF_PI, 0, -HALF_PI, 0],
        ),
    }
    ms, cs, pinvs, signs = [], [], [], []
    for (name, tr), word in zip(ROWS, ROW_WORD, strict=True):
        key = name if name in base else ("LRSx" if name in ("LRSL", "LRSR") else 3)
        m, c = (np.asarray(a, float) for a in base[key])
        sign = transform(tr)[1]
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
    steer = jnp.asarray(WORD_STEER, dtype)[jnp.asarray(ROW_WORD)[k]]
    p = jnp.asarray(_ROW_PINV, dtype)[k] @ (lengths - c * r)

    def end(p, s, rr):
        return integrate_core(s, steer, m @ p + c * rr, rr)

    jac = jax.jacfwd(end)(p, start, r)
    _, moved = jax.jvp(lambda s, rr: end(p, s, rr), (start, r), (d_start, d_r))
    return m @ _solve3(jac, d_goal - moved) + c * d_r


def _shortest_row(start, goal, turning_radius):
    """(lengths (5,) world units, row) of the shortest row."""
    g = materialised(prepare(start, goal, turning_radius))
    lengths, totals = rows(g)
    k = jnp.argmin(totals).astype(jnp.int32)
    return materialised(jnp.where(totals[k] < jnp.inf, lengths[k] * g.r, 0)), k


@jax.custom_jvp
def distance_core(start, goal, turning_radius):
    g = prepare(start, goal, turning_radius)
    return min_total(g) * g.r


@distance_core.defjvp
def _distance_jvp(primals, tangents):
    lengths, k = _shortest_row(*primals)
    d_lengths = _length_tangent(primals, tangents, lengths, k)
    signs = jnp.asarray(_ROW_SIGNS, lengths.dtype)[k]
    return distance_core(*primals), jnp.sum(signs * d_lengths)


@jax.custom_jvp
def shortest_core(start, goal, turning_radius):
    return _shortest_row(start, goal, turning_radius)


@shortest_core.defjvp
def _shortest_jvp(primals, tangents):
    lengths, k = _shortest_row(*primals)
    d_lengths = _length_tangent(primals, tangents, lengths, k)
    return (lengths, k), (d_lengths, np.zeros(k.shape, jax.dtypes.float0))
