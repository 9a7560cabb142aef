"""Numerically safe helpers: ``sqrt``, ``atan2`` and ``sin``/``cos`` in plain arithmetic,
with finite values and finite gradients everywhere, and the dtype rule of the package."""

from __future__ import annotations

import math
from fractions import Fraction

import jax
import jax.numpy as jnp

PI = math.pi
HALF_PI = 0.5 * math.pi
TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------
# Small numerically safe helpers (finite values and finite gradients everywhere)
# --------------------------------------------------------------------------------------


@jax.custom_jvp
def safe_sqrt(a):
    """sqrt(max(a, 0)), with a finite (zero) derivative at and below 0."""
    return jnp.sqrt(jnp.maximum(a, 0))


@safe_sqrt.defjvp
def _safe_sqrt_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    root = safe_sqrt(a)
    return root, jnp.where(root > 0, 0.5 / jnp.where(root > 0, root, 1), 0) * da


# atan2 in plain arithmetic (XLA's CPU atan2 is a scalar library call; this one vectorises and
# is 5-9x faster). atan(z) = atan(c_k) + atan((z - c_k) / (1 + z c_k)) with c_k = tan(kπ/16)
# reduces |z| <= 1 to |z'| <= tan(π/32) ≈ 0.0985, where the Taylor series
# z' - z'^3/3 + z'^5/5 - ... converges to 1 ulp with 8 terms (float64) or 4 (float32).
_ATAN_CUTS = tuple(math.tan((2 * k + 1) * math.pi / 32) for k in range(4))
_ATAN_STEPS = tuple(math.tan(k * math.pi / 16) for k in range(5))


def atan2(y, x):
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
    a = k * (PI / 16) + (z + z * z2 * p)
    a = jnp.where(ay > ax, HALF_PI - a, a)
    a = jnp.where(x < 0, PI - a, a)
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


def sincos(x):
    """(sin x, cos x), within 1-2 ulp for |x| up to about 1e6 (float64) or 6e3 (float32)."""
    bits = 64 if jnp.finfo(x.dtype).bits > 32 else 32
    terms = 9 if bits == 64 else 5
    p1, p2, p3 = _HALF_PI_PARTS[bits]
    n = jnp.round(x * (2 / PI))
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


def float_dtype(*xs):
    dt = jnp.result_type(*xs)
    if not jnp.issubdtype(dt, jnp.floating):
        dt = jnp.result_type(float)
    return dt
