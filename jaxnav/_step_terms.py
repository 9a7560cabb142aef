"""Structured step terms: one step's displacement and its structured linearisation.

For pieces ``(v, ω, fraction)`` driven from a heading, :func:`terms` gives :class:`Terms`: the
displacement ``(DX, DY, turn)``, the entries of ``G = ∂x⁺/∂w`` (``F = ∂x⁺/∂x`` is the identity
but for ``-DY``, ``DX`` in its last column) and the new heading's (cos, sin). They are shared by
``jaxnav.dynamics`` (``step``, ``jacobians``) and ``jaxnav.belief`` (closed-form covariance
propagation in ``predict``, ``predict_within`` and ``rollout``). A private module with public
names: ``jaxnav.dynamics`` is the public API and re-exports the checks, the model names and
:func:`noise_gains` defined here (the terms need them).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "MODELS",
    "NOISE_MODELS",
    "SINC_SERIES_BELOW",
    "Carry",
    "Control",
    "Terms",
    "Trig",
    "advance",
    "as_pieces",
    "chain",
    "check_choice",
    "check_dt",
    "check_model",
    "check_noise",
    "control",
    "finish",
    "mean_after",
    "noise_gains",
    "sinc_parts",
    "state_dtype",
    "terms",
    "terms_at",
    "trig",
]

MODELS = ("arc", "euler")

NOISE_MODELS = ("additive", "proportional")
"""How the velocity error ``w ~ N(0, Q)`` of a step enters each piece's twist (``noise_gains``)."""

# |t| below which sinc(t) and sinc'(t) use their Maclaurin series. At 0.1 the dropped terms
# are < 3e-18 (relative), and the closed forms above it lose at most ~3 eps / t² ≈ 7e-14
# (float64) to cancellation in sinc'; both branches agree to rounding at the switch.
SINC_SERIES_BELOW = 0.1


def check_choice(name: str, what: str, value, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name}: unknown {what} {value!r}; choose one of {allowed}")
    return value


def check_model(model: str) -> str:
    """Raise ``ValueError`` unless ``model`` is one of ``MODELS``; return it.

    >>> check_model("arc")
    'arc'
    """
    return check_choice("model", "step model", model, MODELS)


def check_noise(noise: str) -> str:
    """Raise ``ValueError`` unless ``noise`` is one of ``NOISE_MODELS``; return it.

    >>> check_noise("proportional")
    'proportional'
    """
    return check_choice("noise", "noise model", noise, NOISE_MODELS)


def noise_gains(pieces: Float[ArrayLike, "... P 3"], noise: str = "additive") -> Array:
    """Per-piece gains ``(g_v, g_ω)`` (..., P, 2): piece i drives ``(v + g_v w_v, ω + g_ω w_ω)``.

    * ``"additive"`` (the paper's eq. 6): the error is added to every piece that is commanded
      to move, ``g = (1, 1)``; a piece with zero commanded twist is a braked vehicle, ``g = 0``.
    * ``"proportional"``: the error is relative to the command, ``g = (|v|, |ω|)`` (``Q`` is
      then dimensionless: ``actuator_std = [0.1, 0.1]`` means 10 % of each velocity).

    In both a zero command holds the pose exactly, and at ``|v| = |ω| = 1`` they agree.

    >>> import jax.numpy as jnp
    >>> noise_gains(jnp.array([[1.0, 0.0, 0.5], [0.0, 0.0, 0.5]])).tolist()
    [[1.0, 1.0], [0.0, 0.0]]
    >>> noise_gains(jnp.array([[-2.0, 0.5, 1.0]]), "proportional").tolist()
    [[2.0, 0.5]]
    """
    check_noise(noise)
    pieces = jnp.asarray(pieces)
    v, w = pieces[..., 0], pieces[..., 1]
    if noise == "proportional":
        return jnp.stack([jnp.abs(v), jnp.abs(w)], axis=-1)
    moving = ((v != 0) | (w != 0)).astype(pieces.dtype)
    return jnp.stack([moving, moving], axis=-1)


def check_dt(dt, name: str = "dt") -> float:
    """Validate a time step [s]: a finite real scalar > 0; return it as a Python float.

    Plain Python/NumPy on concrete values: never call it on tracers (``step``,
    ``jacobians`` and the belief functions call it only on concrete ``dt``).

    >>> check_dt(0.5)
    0.5
    >>> check_dt(0.0)
    Traceback (most recent call last):
    ...
    ValueError: dt: must be > 0 s, got 0.0
    """
    if isinstance(dt, jax.core.Tracer):
        raise TypeError(f"{name}: validation needs a concrete value and got a JAX tracer")
    try:
        arr = np.asarray(dt)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot be read as an array ({exc})") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    if arr.shape != ():
        raise ValueError(f"{name}: expected a scalar time step, got shape {arr.shape}")
    value = float(arr)
    if not np.isfinite(value):
        raise ValueError(f"{name}: must be finite, got {value}")
    if value <= 0:
        raise ValueError(f"{name}: must be > 0 s, got {value}")
    return value


def sinc_parts(t: Array, sin_t: Array, cos_t: Array) -> tuple[Array, Array]:
    """``sinc(t) = sin t / t`` and ``sinc'(t) = (t cos t - sin t) / t²`` from given sin, cos.

    Near 0 both switch to their Maclaurin series; the closed forms divide by a ``t`` that is
    replaced by 1 there, so neither branch of ``jnp.where`` produces inf/NaN (which would
    poison gradients) and all derivatives are finite at t = 0.
    """
    small = jnp.abs(t) < SINC_SERIES_BELOW
    ts = jnp.where(small, jnp.ones_like(t), t)
    t2 = t * t
    s_series = 1.0 + t2 * (-1.0 / 6 + t2 * (1.0 / 120 + t2 * (-1.0 / 5040 + t2 / 362880)))
    d_series = t * (
        -1.0 / 3 + t2 * (1.0 / 30 + t2 * (-1.0 / 840 + t2 * (1.0 / 45360 - t2 / 3991680)))
    )
    s = jnp.where(small, s_series, sin_t / ts)
    d = jnp.where(small, d_series, (ts * cos_t - sin_t) / (ts * ts))
    return s, d


class Control(NamedTuple):
    """Control-only terms of each piece (leading axes: steps, pieces), state-free.

    A piece turns the heading by ``pre`` = (cos, sin) (arc: half its turn h = ωτ/2;
    euler: nothing, ``None``), moves ``L`` along it, then turns by ``post`` (arc: h again;
    euler: the whole ωτ). ``k = g_v ∂L/∂v``; for the arc ``m = g_ω ∂L/∂ω``, and the chord
    direction turns by τ/2 per unit ω; ``tau`` is the duration times ``g_ω``. (g_v, g_ω) are
    the noise gains of :func:`noise_gains`, so every error column of G is scaled by them;
    ``tau`` is used for nothing else. Built by ``control`` from ``Trig`` with
    multiply-adds only, so that ``belief.rollout`` can do all trigonometry before its scan.
    """

    pre_c: Array | None
    pre_s: Array | None
    post_c: Array
    post_s: Array
    L: Array
    k: Array
    m: Array | None
    tau: Array
    turn: Array


class Trig(NamedTuple):
    """The only trigonometry of a piece: (sin, cos) of its half-turn h = ωτ/2 (arc) or of
    its turn ωτ (euler), with the speed v, duration τ, ``angle`` (h or ωτ) and the noise
    gains ``gv``, ``gw`` of :func:`noise_gains`."""

    v: Array
    tau: Array
    angle: Array
    sin: Array
    cos: Array
    gv: Array
    gw: Array


def trig(pieces: Array, dt: Array, model: str, noise: str = "additive") -> Trig:
    """``Trig`` of pieces (..., P, 3) = (v, ω, fraction) for a step of ``dt``."""
    v, w, tau = pieces[..., 0], pieces[..., 1], pieces[..., 2] * dt
    angle = w * tau if model == "euler" else 0.5 * (w * tau)
    gains = noise_gains(pieces, noise)
    return Trig(v, tau, angle, jnp.sin(angle), jnp.cos(angle), gains[..., 0], gains[..., 1])


def control(tr: Trig, model: str) -> Control:
    """``Control`` from the pieces' trigonometry (multiply-adds and one division only)."""
    v, tau = tr.v, tr.tau
    if model == "arc":
        s, ds = sinc_parts(tr.angle, tr.sin, tr.cos)
        k = tau * s  # chord length L = v τ sinc(h)
        m = 0.5 * v * tau * tau * ds
        return Control(
            tr.cos, tr.sin, tr.cos, tr.sin, v * k, tr.gv * k, tr.gw * m, tr.gw * tau, 2 * tr.angle
        )
    return Control(None, None, tr.cos, tr.sin, v * tau, tr.gv * tau, None, tr.gw * tau, tr.angle)


class Terms(NamedTuple):
    """One step's displacement and structured linearisation (shared with belief).

    ``x⁺ = x + (DX, DY, turn)``, ``F = [[1, 0, -DY], [0, 1, DX], [0, 0, 1]]``,
    ``G = [[g00, g01], [g10, g11], [0, g21]]``; ``cos``, ``sin`` of the new heading.
    """

    DX: Array
    DY: Array
    turn: Array
    g00: Array
    g01: Array
    g10: Array
    g11: Array
    g21: Array
    cos: Array
    sin: Array


class Carry(NamedTuple):
    """Running sums of ``advance`` after some pieces (see there); floats start at 0.0."""

    c: Array
    sn: Array
    DX: Array | float = 0.0
    DY: Array | float = 0.0
    turn: Array | float = 0.0
    g00: Array | float = 0.0
    g10: Array | float = 0.0
    g01: Array | float = 0.0
    g11: Array | float = 0.0
    T: Array | float = 0.0
    tX: Array | float = 0.0
    tY: Array | float = 0.0


def chain(a: Carry, ctl: Control, i, downstream: bool = True) -> Carry:
    """``a`` after piece ``i`` of ``ctl`` (an index into its last axis, or ``...`` when the
    fields hold one piece). ``downstream=False`` skips the Σ τ_i X_i sums (one piece)."""
    c, sn = a.c, a.sn
    if ctl.pre_c is None:  # euler: move along the current heading
        ca, sa = c, sn
    else:  # arc: along the chord, at heading θ + h
        pc, ps = ctl.pre_c[..., i], ctl.pre_s[..., i]
        ca, sa = c * pc - sn * ps, sn * pc + c * ps
    L, k, tau = ctl.L[..., i], ctl.k[..., i], ctl.tau[..., i]
    dx, dy = L * ca, L * sa
    g01, g11 = a.g01, a.g11
    if ctl.m is not None:
        m = ctl.m[..., i]
        g01 = g01 + (m * ca - 0.5 * tau * dy)
        g11 = g11 + (m * sa + 0.5 * tau * dx)
    qc, qs = ctl.post_c[..., i], ctl.post_s[..., i]
    DX, DY = a.DX + dx, a.DY + dy
    tX, tY = (a.tX + tau * DX, a.tY + tau * DY) if downstream else (a.tX, a.tY)
    return Carry(
        ca * qc - sa * qs,
        sa * qc + ca * qs,
        DX,
        DY,
        a.turn + ctl.turn[..., i],
        a.g00 + k * ca,
        a.g10 + k * sa,
        g01,
        g11,
        a.T + tau,
        tX,
        tY,
    )


def finish(a: Carry, downstream: bool = True) -> Terms:
    """``Terms`` from the sums: the ω columns carried to the step's end (``advance``)."""
    g01, g11 = a.g01, a.g11
    if downstream:  # with one piece nothing lies downstream (the sums would cancel exactly)
        g01 = g01 - (a.T * a.DY - a.tY)
        g11 = g11 + (a.T * a.DX - a.tX)
    if isinstance(g01, float):  # euler, one piece: G's ω column is (0, 0, τ)
        g01 = g11 = jnp.zeros_like(a.DX)
    return Terms(a.DX, a.DY, a.turn, a.g00, g01, a.g10, g11, a.T, a.c, a.sn)


def advance(c: Array, sn: Array, ctl: Control) -> Terms:
    """Chain the pieces (last axis of ``ctl``, static length) from heading (cos, sin).

    Sums over pieces: displacement (DX, DY), G's v column, the local ω columns, duration
    T = Σ τ_i, and Σ τ_i X_i, Σ τ_i Y_i with (X_i, Y_i) the displacement after piece i.
    G_i's ω column (third entry τ_i) carried to the step's end by F_P⋯F_{i+1} gains
    τ_i·(-(DY - Y_i), DX - X_i), which sums to (-(T·DY - Σ τ_i Y_i), T·DX - Σ τ_i X_i).
    One piece is chained directly (its sums start at Python 0.0: exact, no dtype
    promotion); more go through one ``lax.scan`` over the pieces (:func:`_chained`).
    """
    n = ctl.tau.shape[-1]
    if n == 1:
        return finish(chain(Carry(c, sn), ctl, 0, downstream=False), downstream=False)
    return finish(_chained(c, sn, ctl)[0])


def _chained(c: Array, sn: Array, ctl: Control) -> tuple[Carry, Carry]:
    """``Carry`` after all pieces of ``ctl`` (last axis), and the ``Carry`` before each
    (stacked on a leading axis): one ``lax.scan`` over the pieces, whose body is one piece.

    Unrolled, every piece's sums appeared again in each fusion that read them (XLA:CPU
    recomputes a fusion's inputs per output): 29 % of a default decision's optimised
    program, which the scan makes 20 % smaller (``experiments/bench.py compile``: the plan
    compiles in a fifth less time, ``simulate`` in a third less; decisions run as fast).
    The sums then start at zeros of ``c``'s dtype rather than Python 0.0, and their last
    bits may differ from the unrolled chain's (XLA fuses the loop differently)."""
    zero = jnp.zeros_like(c)
    init = Carry(c, sn, *(zero for _ in Carry._fields[2:]))
    pieces = jax.tree.map(lambda a: jnp.moveaxis(a, -1, 0)[..., None], ctl)
    return lax.scan(_chain_piece, init, pieces)


def _chain_piece(a: Carry, piece: Control) -> tuple[Carry, Carry]:
    """The scan body of :func:`_chained`; one function for every call, so that JAX caches
    the eager scan's program (a closure compiled it again at every eager call)."""
    return chain(a, piece, 0), a


def terms_at(
    c: Array, sn: Array, pieces: Array, dt: Array, levels: Array, model: str, noise: str
) -> Terms:
    """``Terms`` of one step's pieces (P, 3) truncated at each fraction of ``levels`` (K,).

    The same as ``advance`` of ``dynamics.truncate(pieces, s)`` for each ``s``, but the pieces
    wholly before ``s`` are chained once for all levels; only the piece that ``s`` falls in
    is evaluated per level (one sin/cos each instead of P + 1).
    """
    ctl = control(trig(pieces, dt, model, noise), model)
    fracs = pieces[:, 2]
    ends = jnp.cumsum(fracs)
    count = pieces.shape[0]
    index = jnp.minimum(jnp.sum(ends[None, :] <= levels[:, None], axis=1), count - 1)
    # select by one-hot sums (multiply-adds vectorise on CPU; gathers under vmap do not)
    hot = (index[:, None] == jnp.arange(count)[None, :]).astype(pieces.dtype)  # (K, P)
    part = jnp.clip(levels - hot @ (ends - fracs), 0.0, hot @ fracs)
    partial = jnp.stack([hot @ pieces[:, 0], hot @ pieces[:, 1], part], axis=1)
    ctl_k = control(trig(partial, dt, model, noise), model)
    before = jax.tree.map(lambda a: hot @ a, _chained(c, sn, ctl)[1])
    return finish(chain(before, ctl_k, slice(None)))


def as_pieces(u: ArrayLike, dtype) -> Array:
    """A control (2,) as the (1, 3) piece (v, ω, 1); pieces (P, 3) as they are."""
    u = jnp.asarray(u, dtype=dtype)
    if u.shape == (2,):
        return jnp.concatenate([u, jnp.ones((1,), dtype)]).reshape(1, 3)
    if u.ndim == 2 and u.shape[1] == 3 and u.shape[0] >= 1:
        return u
    raise ValueError(
        f"u: expected a control (2,) = (v, ω) or pieces (P, 3) = (v, ω, fraction) rows, "
        f"got shape {u.shape}"
    )


def state_dtype(x: Array):
    return x.dtype if jnp.issubdtype(x.dtype, jnp.floating) else jnp.result_type(float)


def terms(
    x: ArrayLike, u: ArrayLike, dt: ArrayLike, model: str, noise: str = "additive"
) -> tuple[Array, Terms]:
    """Validated shapes, then (x as an array of its float dtype, the step's ``Terms``)."""
    check_model(model)
    check_noise(noise)
    x = jnp.asarray(x)
    dtype = state_dtype(x)
    x = x.astype(dtype)
    if x.shape != (3,):
        raise ValueError(f"x: expected a state of shape (3,) = (x, y, θ), got {x.shape}")
    pieces = as_pieces(u, dtype)
    if not isinstance(dt, jax.core.Tracer):
        check_dt(dt)
    dt = jnp.asarray(dt, dtype=dtype)
    if dt.shape != ():
        raise ValueError(f"dt: expected a scalar time step, got shape {dt.shape}")
    ctl = control(trig(pieces, dt, model, noise), model)
    return x, advance(jnp.cos(x[2]), jnp.sin(x[2]), ctl)


def mean_after(x: Array, t: Terms) -> Array:
    return x + jnp.stack([t.DX, t.DY, t.turn])
