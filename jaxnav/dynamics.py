"""Motion model of the car-like vehicle: the paper's Euler step and the exact arc step.

State ``x = (x, y, θ)`` (metres, metres, radians), control ``u = (v, ω)`` (m/s, rad/s),
time step ``dt`` (seconds). The velocity error ``w = (w_v, w_ω)`` of paper eq. (6) is added
to the control and held constant over a step.

Two step models (``MODELS``), selected by the static keyword ``model``:

* ``"euler"`` (paper eq. 6, noise-free)::

      x⁺ = x + dt · [v cos θ, v sin θ, ω]

* ``"arc"`` (default): the exact solution for a constant twist, a circular arc of curvature
  ω/v, a straight line when ω = 0. With ``φ = ω dt`` the chord has length
  ``L = v dt · sinc(φ/2)`` (``sinc(t) = sin t / t``) and direction ``α = θ + φ/2``::

      x⁺ = x + [L cos α, L sin α, φ]

  ``sinc`` and its derivative switch to their Maclaurin series near 0 (``jnp.where``-safe),
  so the step, its Jacobians and their derivatives are finite and smooth at ω = 0.

Piecewise steps: instead of one twist ``u`` (2,), a step may take ``pieces`` (P, 3) with rows
``(v, ω, fraction)`` driven in order, fractions ≥ 0 summing to 1, piece i lasting
``fraction_i · dt`` (a Reeds-Shepp segment boundary inside a time step stays exact; rows with
fraction 0 are no-ops). The error ``w`` is drawn once per step and added to every piece's
twist, so the step map is the composition ``f = f_P ∘ … ∘ f_1`` with Jacobians
``F = F_P⋯F_1`` and ``G = Σ_i (F_P⋯F_{i+1}) G_i``. A (2,) control is exactly the (1, 3)
piece ``(v, ω, 1)``.

For both models ``F = ∂x⁺/∂x = [[1, 0, -Δy], [0, 1, Δx], [0, 0, 1]]`` with ``(Δx, Δy)`` the
step's displacement (also for compositions: these matrices add their corner entries), and
the last row of ``G = ∂x⁺/∂w`` is ``(0, dt)``. The belief code uses this structure to
propagate covariances in closed form; both compute it with the private ``jaxnav._step_terms``
(where the checks, ``MODELS``, ``NOISE_MODELS`` and ``noise_gains`` re-exported here live).

Every function here works on ONE instance (batch with ``jax.vmap``), is jit-safe, and keeps
the state's dtype: ``u`` and ``dt`` are cast to ``x``'s dtype.
"""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxnav import _step_terms as st
from jaxnav._step_terms import (
    MODELS,
    NOISE_MODELS,
    check_dt,
    check_model,
    check_noise,
    noise_gains,
)

__all__ = [
    "MODELS",
    "NOISE_MODELS",
    "arc_jacobians",
    "arc_step",
    "check_dt",
    "check_model",
    "check_noise",
    "euler_jacobians",
    "euler_step",
    "jacobians",
    "noise_gains",
    "step",
    "truncate",
]


def truncate(pieces: Float[ArrayLike, "P 3"], s: Float[ArrayLike, ""]) -> Array:
    """The pieces (P, 3) driven up to fraction ``s`` of the step, then braked: (P + 1, 3).

    The last row is a zero-twist piece for the rest of the step (``1 - s`` when the pieces'
    fractions sum to 1), so stepping the result gives the pose, and with ``jaxnav.belief``
    the belief, at time ``s · dt`` (a braked piece adds no error, :func:`noise_gains`).

    >>> import jax.numpy as jnp
    >>> truncate(jnp.array([[1.0, 0.0, 0.5], [1.0, 1.0, 0.5]]), 0.75).tolist()
    [[1.0, 0.0, 0.5], [1.0, 1.0, 0.25], [0.0, 0.0, 0.25]]
    """
    pieces = jnp.asarray(pieces)
    s = jnp.asarray(s, pieces.dtype)
    fracs = pieces[:, 2]
    part = jnp.clip(s - (jnp.cumsum(fracs) - fracs), 0, fracs)
    rest = jnp.stack([jnp.zeros_like(s), jnp.zeros_like(s), 1 - jnp.sum(part)])
    return jnp.concatenate([pieces.at[:, 2].set(part), rest[None]])


def _matrices(t: st.Terms) -> tuple[Array, Array]:
    zero, one = jnp.zeros_like(t.DX), jnp.ones_like(t.DX)
    F = jnp.stack([one, zero, -t.DY, zero, one, t.DX, zero, zero, one]).reshape(3, 3)
    G = jnp.stack([t.g00, t.g01, t.g10, t.g11, zero, t.g21]).reshape(3, 2)
    return F, G


def step(
    x: Float[ArrayLike, "3"],
    u: Float[ArrayLike, "2"] | Float[ArrayLike, "P 3"],
    dt: float | Float[ArrayLike, ""],
    model: str = "arc",
) -> Float[Array, "3"]:
    """Noise-free step ``x⁺ = f(x, u, 0)`` of the chosen model (paper eq. 6 or the arc).

    Args:
        x: state (3,) = (x [m], y [m], θ [rad]).
        u: control (2,) = (v [m/s], ω [rad/s]) held for ``dt``, or pieces (P, 3) of rows
            (v, ω, fraction) driven in order for ``fraction·dt`` each (fractions sum to 1).
        dt: time step [s].
        model: ``"arc"`` (exact constant twist) or ``"euler"`` (paper eq. 6). Static.

    Returns:
        The next state (3,), in ``x``'s dtype. Headings are not wrapped.

    Raises:
        ValueError: unknown ``model``, wrong shapes, or a concrete ``dt`` that is not a
            finite scalar > 0.

    >>> import jax.numpy as jnp, numpy as np
    >>> x = jnp.array([0.0, 0.0, 0.0])
    >>> x1 = step(x, jnp.array([1.0, jnp.pi / 2]), 1.0)  # quarter circle of radius 2/π
    >>> print(np.asarray(x1, float).round(4) + 0.0)
    [0.6366 0.6366 1.5708]
    >>> x2 = step(x, jnp.array([[1.0, 0.0, 0.5], [-1.0, 0.0, 0.5]]), 2.0)  # 1 m out and back
    >>> print(np.asarray(x2, float).round(4) + 0.0)
    [0. 0. 0.]
    """
    return st.mean_after(*st.terms(x, u, dt, model))


def jacobians(
    x: Float[ArrayLike, "3"],
    u: Float[ArrayLike, "2"] | Float[ArrayLike, "P 3"],
    dt: float | Float[ArrayLike, ""],
    model: str = "arc",
    noise: str = "additive",
) -> tuple[Float[Array, "3 3"], Float[Array, "3 2"]]:
    """Closed-form Jacobians ``F = ∂x⁺/∂x`` (3, 3) and ``G = ∂x⁺/∂w`` (3, 2) of ``step``.

    ``w = (w_v [m/s], w_ω [rad/s])`` is the velocity error added to the control (to every
    piece's twist), evaluated at ``w = 0``. ``F = [[1, 0, -Δy], [0, 1, Δx], [0, 0, 1]]``
    with ``(Δx, Δy)`` the step's displacement; ``G``'s last row is ``(0, dt)``. For pieces
    ``F = F_P⋯F_1`` and ``G = Σ_i (F_P⋯F_{i+1}) G_i``.

    Args:
        x, u, dt, model: as for ``step``.
        noise: how ``w`` enters each piece (:func:`noise_gains`); G's columns of piece i
            are scaled by its gains, so a braked piece (zero twist) adds nothing. Static.

    Returns:
        ``(F, G)`` in ``x``'s dtype.

    >>> import jax.numpy as jnp, numpy as np
    >>> F, G = jacobians(jnp.array([0.0, 0.0, 0.0]), jnp.array([1.0, 0.0]), 2.0)
    >>> print(np.asarray(F, float).round(4) + 0.0)
    [[1. 0. 0.]
     [0. 1. 2.]
     [0. 0. 1.]]
    >>> print(np.asarray(G, float).round(4) + 0.0)
    [[2. 0.]
     [0. 2.]
     [0. 2.]]
    """
    return _matrices(st.terms(x, u, dt, model, noise)[1])


def arc_step(
    x: Float[ArrayLike, "3"],
    u: Float[ArrayLike, "2"] | Float[ArrayLike, "P 3"],
    dt: float | Float[ArrayLike, ""],
) -> Float[Array, "3"]:
    """Exact constant-twist step: ``x⁺ = x + [L cos α, L sin α, ω dt]``.

    ``L = v dt · sinc(ω dt / 2)`` is the chord of the circular arc (the straight segment
    ``v dt`` when ω = 0) and ``α = θ + ω dt / 2`` its direction. Safe and differentiable at
    ω = 0. Accepts a control (2,) or pieces (P, 3) as ``step``.

    >>> import jax.numpy as jnp, numpy as np
    >>> x1 = arc_step(jnp.array([1.0, 2.0, 0.0]), jnp.array([2.0, 0.0]), 0.5)
    >>> print(np.asarray(x1, float).round(4) + 0.0)
    [2. 2. 0.]
    """
    return step(x, u, dt, model="arc")


def euler_step(
    x: Float[ArrayLike, "3"],
    u: Float[ArrayLike, "2"] | Float[ArrayLike, "P 3"],
    dt: float | Float[ArrayLike, ""],
) -> Float[Array, "3"]:
    """The paper's Euler step (eq. 6, noise-free): ``x⁺ = x + dt·[v cos θ, v sin θ, ω]``.

    Accepts a control (2,) or pieces (P, 3) as ``step`` (each piece an Euler step).

    >>> import jax.numpy as jnp, numpy as np
    >>> x1 = euler_step(jnp.array([0.0, 0.0, 0.0]), jnp.array([1.0, 1.0]), 1.0)
    >>> print(np.asarray(x1, float).round(4) + 0.0)
    [1. 0. 1.]
    """
    return step(x, u, dt, model="euler")


def arc_jacobians(
    x: Float[ArrayLike, "3"],
    u: Float[ArrayLike, "2"] | Float[ArrayLike, "P 3"],
    dt: float | Float[ArrayLike, ""],
) -> tuple[Float[Array, "3 3"], Float[Array, "3 2"]]:
    """``(F, G)`` of ``arc_step``, closed form (see ``jacobians``).

    With ``s = sinc(ω dt/2)``, ``s'`` its derivative, ``L = v dt s``, ``α = θ + ω dt/2``,
    ``(Δx, Δy) = L (cos α, sin α)``::

        F = [[1, 0, -Δy], [0, 1, Δx], [0, 0, 1]]
        G = [[dt s cos α, (dt/2)(v dt s' cos α - Δy)],
             [dt s sin α, (dt/2)(v dt s' sin α + Δx)],
             [0,          dt                        ]]

    >>> import jax.numpy as jnp, numpy as np
    >>> F, G = arc_jacobians(jnp.array([0.0, 0.0, 0.0]), jnp.array([1.0, 0.0]), 1.0)
    >>> print(np.asarray(G, float).round(4) + 0.0)
    [[1.  0. ]
     [0.  0.5]
     [0.  1. ]]
    """
    return jacobians(x, u, dt, model="arc")


def euler_jacobians(
    x: Float[ArrayLike, "3"],
    u: Float[ArrayLike, "2"] | Float[ArrayLike, "P 3"],
    dt: float | Float[ArrayLike, ""],
) -> tuple[Float[Array, "3 3"], Float[Array, "3 2"]]:
    """``(F, G)`` of ``euler_step``: the paper's matrices of eqs. (7)–(8)::

        F = [[1, 0, -v dt sin θ], [0, 1, v dt cos θ], [0, 0, 1]]
        G = [[dt cos θ, 0], [dt sin θ, 0], [0, dt]]

    >>> import jax.numpy as jnp, numpy as np
    >>> F, G = euler_jacobians(jnp.array([0.0, 0.0, 0.0]), jnp.array([1.0, 0.0]), 1.0)
    >>> print(np.asarray(G, float).round(4) + 0.0)
    [[1. 0.]
     [0. 0.]
     [0. 1.]]
    """
    return jacobians(x, u, dt, model="euler")
