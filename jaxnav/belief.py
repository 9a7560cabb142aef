"""Gaussian belief of the vehicle and its EKF prediction and update (``docs/method.md`` §3.1).

A belief is ``Belief(mean, cov)``: the state estimate ``x̂ = (x [m], y [m], θ [rad])`` and its
covariance ``P`` (3, 3) in the matching units. Batched beliefs just have leading axes.

* ``predict`` (eqs. 7–8): ``x̂⁻ = f(x̂, u, 0)``, ``P⁻ = F P Fᵀ + G Q Gᵀ`` with the closed-form
  Jacobians of ``jaxnav.dynamics`` (``"arc"`` or the paper's ``"euler"`` step).
* ``update`` (eqs. 10–11): ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹`` by a Cholesky solve,
  ``x̂ = x̂⁻ + K (z − H x̂⁻)``, ``P = (I − K H) P (I − K H)ᵀ + K R Kᵀ`` (Joseph form).
* ``rollout`` (eq. 12, read open loop: ``docs/method.md`` §3.2a): N predictions with no
  update, by ``lax.scan``.

These three are written for ONE belief (batch with ``jax.vmap``), are jit-safe, and run in
the belief's dtype (``mean.dtype``): controls, ``dt``, ``Q``, ``z``, ``R``, ``H`` are cast to
it, so float32 stays float32 and float64 stays float64. They check what is known while
tracing (that ``b`` is a ``Belief``, every shape, the model, and ``dt`` when it is a concrete
number) but not the values of arrays (they run under ``jit``); validate user input at the
boundary with ``make_belief``, ``check_covariance``, ``check_dt`` and ``check_controls``:
plain NumPy checks on concrete values that raise ``ValueError`` naming the field, and that
must not be called on tracers (they raise ``TypeError`` there).

The covariance prediction is written out entry by entry: ``F = [[1, 0, a], [0, 1, b],
[0, 0, 1]]`` for both models and their piecewise compositions, and ``G``'s last row is
``(0, dt)``, so ``F P Fᵀ + G Q Gᵀ`` needs a few dozen multiply-adds and no tiny matmuls,
which on CPU is several times faster under ``vmap``.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.linalg import cho_factor, cho_solve
from jaxtyping import Array, ArrayLike, Float

from jaxnav import _step_terms as st
from jaxnav import dynamics
from jaxnav.dynamics import check_dt

__all__ = [
    "Belief",
    "check_belief",
    "check_controls",
    "check_covariance",
    "check_dt",
    "make_belief",
    "predict",
    "predict_mover",
    "predict_within",
    "rollout",
    "rollout_means",
    "rollout_pair",
    "update",
    "update_mover",
]


class Belief(NamedTuple):
    """Gaussian belief over the state: ``N(mean, cov)``.

    Attributes:
        mean: state estimate (3,) = (x [m], y [m], θ [rad]).
        cov: covariance (3, 3), symmetric positive definite, units of ``mean`` squared.

    Batched beliefs have leading axes on both fields (``mean`` (..., 3), ``cov``
    (..., 3, 3)). Build validated beliefs from user input with ``make_belief``.
    """

    mean: Float[Array, "3"]
    cov: Float[Array, "3 3"]


# ---------------------------------------------------------------------------------------
# Validation (plain NumPy, concrete values only)


def _concrete(name: str, value) -> np.ndarray:
    if isinstance(value, jax.core.Tracer):
        raise TypeError(
            f"{name}: validation needs a concrete value and got a JAX tracer; validate "
            "user input before jit/vmap, not inside traced code"
        )
    try:
        arr = np.asarray(value)
    except Exception as exc:
        raise ValueError(f"{name}: cannot be read as an array ({exc})") from exc
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    return arr


def _finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values (NaN or inf)")


def check_covariance(
    name: str,
    M: ArrayLike,
    dim: int,
    *,
    sym_rtol: float | None = None,
    allow_singular: bool = False,
) -> np.ndarray:
    """Validate a covariance matrix given by the user; return it as a NumPy array.

    Checks, in order: shape ``(dim, dim)``, finite entries, symmetry
    ``|M − Mᵀ| ≤ sym_rtol · max|M|``, and positive definiteness (a Cholesky factorisation
    in float64; with ``allow_singular`` only semi-definiteness, eigenvalues ≥
    ``−sym_rtol · max|M|``). Plain NumPy on concrete values: never call it on tracers.

    Args:
        name: the field's name, used in error messages (e.g. ``"Q"``, ``"initial_cov"``).
        M: the matrix.
        dim: the expected size.
        sym_rtol: relative symmetry tolerance; default ``max(1e-6, 1000·eps)`` of M's dtype
            (1e-6 for float64, 1.2e-4 for float32).
        allow_singular: accept positive semi-definite matrices (e.g. a zero covariance
            for a noise-free component).

    Returns:
        ``M`` as a NumPy array of its own floating dtype (integers become float64).

    Raises:
        ValueError: naming ``name`` and what is wrong.
        TypeError: if ``M`` is a JAX tracer.

    >>> check_covariance("Q", [[0.04, 0.0], [0.0, 0.01]], 2).shape
    (2, 2)
    >>> check_covariance("Q", [[1.0, 2.0], [2.0, 1.0]], 2)
    Traceback (most recent call last):
    ...
    ValueError: Q: not positive definite ...
    """
    arr = _concrete(name, M)
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
    if arr.shape != (dim, dim):
        raise ValueError(f"{name}: expected shape ({dim}, {dim}), got {arr.shape}")
    _finite(name, arr)
    if sym_rtol is None:
        sym_rtol = max(1e-6, 1000 * float(np.finfo(arr.dtype).eps))
    m64 = arr.astype(np.float64)
    scale = float(np.max(np.abs(m64))) if m64.size else 0.0
    asym = float(np.max(np.abs(m64 - m64.T))) if m64.size else 0.0
    if asym > sym_rtol * scale:
        raise ValueError(
            f"{name}: not symmetric (max |M - Mᵀ| = {asym:.3g} > {sym_rtol:.1g} · max |M|)"
        )
    sym = 0.5 * (m64 + m64.T)
    if allow_singular:
        lo = float(np.min(np.linalg.eigvalsh(sym))) if m64.size else 0.0
        if lo < -sym_rtol * scale:
            raise ValueError(f"{name}: not positive semi-definite (min eigenvalue {lo:.3g})")
    else:
        try:
            np.linalg.cholesky(sym)
        except np.linalg.LinAlgError:
            lo = float(np.min(np.linalg.eigvalsh(sym)))
            raise ValueError(
                f"{name}: not positive definite (Cholesky failed; min eigenvalue {lo:.3g})"
            ) from None
    return arr


def check_controls(
    us: ArrayLike, name: str = "us", *, steps: bool = True, frac_atol: float = 1e-6
) -> np.ndarray:
    """Validate controls given by the user; return them as a NumPy array.

    With ``steps=True`` (a control sequence, as ``rollout`` takes): shape (N, 2) of rows
    (v [m/s], ω [rad/s]) or (N, P, 3) of pieces (v, ω, fraction), N ≥ 1, P ≥ 1. With
    ``steps=False`` (one step, as ``predict`` takes): (2,) or (P, 3). Entries must be
    finite; piece fractions must be ≥ 0 and sum to 1 within ``frac_atol`` in every step.
    Plain NumPy on concrete values: never call it on tracers.

    >>> check_controls([[1.0, 0.5], [1.0, -0.5]]).shape
    (2, 2)
    >>> check_controls([[[1.0, 0.0, 0.5], [1.0, 1.0, 0.4]]])
    Traceback (most recent call last):
    ...
    ValueError: us: piece fractions must sum to 1 in every step ...
    """
    arr = _concrete(name, us)
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
    lead = 1 if steps else 0
    plain = arr.ndim == lead + 1 and arr.shape[-1] == 2
    pieces = arr.ndim == lead + 2 and arr.shape[-1] == 3 and arr.shape[-2] >= 1
    if not (plain or pieces) or (steps and arr.shape[0] < 1):
        want = "(N, 2) or (N, P, 3) with N, P ≥ 1" if steps else "(2,) or (P, 3) with P ≥ 1"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    _finite(name, arr)
    if pieces:
        frac = arr[..., 2]
        if np.any(frac < 0):
            raise ValueError(f"{name}: piece fractions must be ≥ 0, got min {frac.min():.3g}")
        err = float(np.max(np.abs(frac.sum(axis=-1) - 1.0)))
        if err > frac_atol:
            raise ValueError(
                f"{name}: piece fractions must sum to 1 in every step (max error {err:.3g})"
            )
    return arr


def check_belief(mean: ArrayLike, cov: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate a belief given by the user; return ``(mean, cov)`` as NumPy arrays.

    ``mean`` must be a finite (3,) vector and ``cov`` a symmetric positive definite (3, 3)
    matrix (:func:`check_covariance`). Plain NumPy on concrete values, building no JAX
    array: the check of a public entry point that converts on its own.

    Raises:
        ValueError: naming ``mean`` or ``cov`` and what is wrong.

    >>> check_belief([7.0, 13.0, 0.0], 0.01 * np.eye(3))[0].dtype
    dtype('float64')
    >>> check_belief([7.0, 13.0, 0.0], [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0, 0, 1.0]])
    Traceback (most recent call last):
    ...
    ValueError: cov: not positive definite (Cholesky failed; min eigenvalue -1)
    """
    m = _concrete("mean", mean)
    if m.shape != (3,):
        raise ValueError(f"mean: expected shape (3,), got {m.shape}")
    _finite("mean", m)
    return m, check_covariance("cov", cov, 3)


def make_belief(mean: ArrayLike, cov: ArrayLike, dtype=None) -> Belief:
    """Validated ``Belief`` from user input (the constructor for the boundary).

    Checks that ``mean`` is a finite (3,) vector and ``cov`` a symmetric positive definite
    (3, 3) matrix (``check_covariance``). Plain NumPy on concrete values: never call it on
    tracers (inside traced code build ``Belief(mean, cov)`` directly).

    Args:
        mean: (x [m], y [m], θ [rad]).
        cov: (3, 3) covariance.
        dtype: floating dtype of the result; default: the inputs' common floating dtype
            (Python lists and integers give JAX's default float), canonicalised by JAX
            (float64 needs ``jax_enable_x64``).

    Returns:
        ``Belief`` of JAX arrays.

    Raises:
        ValueError: naming ``mean`` or ``cov`` and what is wrong.

    >>> b = make_belief([7.0, 13.0, 0.0], [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]])
    >>> b.mean.shape, b.cov.shape
    ((3,), (3, 3))
    >>> make_belief([7.0, 13.0], [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]])
    Traceback (most recent call last):
    ...
    ValueError: mean: expected shape (3,), got (2,)
    """
    m, c = check_belief(mean, cov)
    if dtype is None:
        arrays = all(isinstance(a, (np.ndarray, jax.Array)) for a in (mean, cov))
        floating = np.issubdtype(m.dtype, np.floating) and np.issubdtype(c.dtype, np.floating)
        dtype = np.result_type(m, c) if (arrays and floating) else jnp.result_type(float)
    dtype = jax.dtypes.canonicalize_dtype(dtype)
    return Belief(jnp.asarray(m, dtype=dtype), jnp.asarray(c, dtype=dtype))


# ---------------------------------------------------------------------------------------
# EKF


def _dtype(b: Belief):
    if not isinstance(b, Belief):
        raise ValueError(f"b: expected a Belief(mean, cov), got {type(b).__name__}")
    mean = jnp.asarray(b.mean)
    return mean.dtype if jnp.issubdtype(mean.dtype, jnp.floating) else jnp.result_type(float)


def predict(
    b: Belief,
    u: Float[ArrayLike, "2"] | Float[ArrayLike, "P 3"],
    dt: float | Float[ArrayLike, ""],
    Q: Float[ArrayLike, "2 2"],
    model: str = "arc",
    noise: str = "additive",
) -> Belief:
    """EKF prediction of one step (paper eqs. 7–8).

    ``x̂⁻ = f(x̂, u, 0)`` and ``P⁻ = F P Fᵀ + G Q Gᵀ``, with ``F = ∂f/∂x`` and ``G = ∂f/∂w``
    the closed-form Jacobians of ``jaxnav.dynamics.jacobians`` (``w`` the velocity error,
    drawn once per step and added to every piece's twist). The result is symmetric by
    construction (its six distinct entries are computed once each).

    Args:
        b: belief before the step.
        u: control (2,) = (v [m/s], ω [rad/s]) for the whole step, or pieces (P, 3) of
            (v, ω, fraction) rows, fractions summing to 1.
        dt: time step [s].
        Q: (2, 2) covariance of the velocity error (w_v [m/s], w_ω [rad/s]).
        model: ``"arc"`` (exact, default) or ``"euler"`` (the paper's). Static.
        noise: how ``w`` enters each piece, :data:`jaxnav.dynamics.NOISE_MODELS`
            (default ``"additive"``; a braked piece, zero twist, adds no noise). Static.

    Returns:
        The predicted belief, in ``b.mean``'s dtype.

    >>> import jax.numpy as jnp, numpy as np
    >>> b = Belief(jnp.zeros(3), 0.01 * jnp.eye(3))
    >>> b1 = predict(b, jnp.array([1.0, 0.0]), 1.0, 0.04 * jnp.eye(2))
    >>> print(np.asarray(b1.mean, float).round(4) + 0.0)
    [1. 0. 0.]
    >>> print(np.asarray(b1.cov, float).round(4) + 0.0)
    [[0.05 0.   0.  ]
     [0.   0.03 0.03]
     [0.   0.03 0.05]]
    """
    dtype = _dtype(b)
    if jnp.shape(b.mean) != (3,):
        raise ValueError(f"mean: expected shape (3,) (vmap for batches), got {jnp.shape(b.mean)}")
    x, t = st.terms(jnp.asarray(b.mean, dtype), u, dt, model, noise)
    P = _cov_entries(jnp.asarray(b.cov, dtype))
    n00, n01, n02, n11, n12, n22 = _cov_step(P, t, _q_entries(jnp.asarray(Q, dtype)))
    cov = jnp.stack([n00, n01, n02, n01, n11, n12, n02, n12, n22]).reshape(3, 3)
    return Belief(st.mean_after(x, t), cov)


def predict_within(
    b: Belief,
    pieces: Float[ArrayLike, "P 3"],
    levels: Float[ArrayLike, " K"],
    dt: float | Float[ArrayLike, ""],
    Q: Float[ArrayLike, "2 2"],
    model: str = "arc",
    noise: str = "additive",
    jacobians: bool = False,
) -> Belief | tuple[Belief, Array, Array]:
    """The predicted beliefs at fractions ``levels`` of one step (K,), batched.

    Equal to :func:`predict` of ``jaxnav.dynamics.truncate(pieces, s)`` for each ``s`` in
    ``levels`` (drive up to ``s · dt``, then brake), computed with one sin/cos per level:
    the pieces before ``s`` are chained once for all levels.

    ``jacobians=True`` (static) also returns each level's ``F`` (K, 3, 3) and ``G``
    (K, 3, 2): the pose error there is ``F e + G w`` for the start's error ``e`` and the
    step's velocity error ``w``, so two levels' joint covariance is ``F_i P F_jᵀ + G_i Q G_jᵀ``.

    >>> import jax.numpy as jnp, numpy as np
    >>> b = Belief(jnp.zeros(3), 0.01 * jnp.eye(3))
    >>> bs = predict_within(b, jnp.array([[1.0, 0.0, 1.0]]), jnp.array([0.5, 1.0]), 1.0,
    ...                     0.04 * jnp.eye(2))
    >>> print(np.asarray(bs.mean[:, 0], float).round(4), np.asarray(bs.cov[:, 0, 0]).round(4))
    [0.5 1. ] [0.02 0.05]
    """
    dtype = _dtype(b)
    pieces = jnp.asarray(pieces, dtype)
    if pieces.ndim != 2 or pieces.shape[1] != 3:
        raise ValueError(f"pieces: expected shape (P, 3), got {pieces.shape}")
    if not isinstance(jacobians, bool):
        raise ValueError(f"jacobians: expected a bool (static), got {jacobians!r}")
    mean = jnp.asarray(b.mean, dtype)
    dt = jnp.asarray(dt, dtype)
    t = st.terms_at(
        jnp.cos(mean[2]), jnp.sin(mean[2]), pieces, dt, jnp.asarray(levels, dtype), model, noise
    )
    P = _cov_entries(jnp.asarray(b.cov, dtype))
    n00, n01, n02, n11, n12, n22 = _cov_step(P, t, _q_entries(jnp.asarray(Q, dtype)))
    cov = jnp.stack([n00, n01, n02, n01, n11, n12, n02, n12, n22], axis=-1)
    means = mean[None, :] + jnp.stack([t.DX, t.DY, t.turn], axis=-1)
    within = Belief(means, cov.reshape(-1, 3, 3))
    if not jacobians:
        return within
    one, zero = jnp.ones_like(t.DX), jnp.zeros_like(t.DX)
    F = jnp.stack([one, zero, -t.DY, zero, one, t.DX, zero, zero, one], axis=-1)
    G = jnp.stack([t.g00, t.g01, t.g10, t.g11, zero, t.g21], axis=-1)
    return within, F.reshape(-1, 3, 3), G.reshape(-1, 3, 2)


def _cov_entries(P: Array) -> tuple[Array, ...]:
    """(p00, p01, p02, p11, p12, p22) of a (3, 3) covariance (off-diagonals averaged)."""
    if P.shape != (3, 3):
        raise ValueError(f"cov: expected shape (3, 3), got {P.shape}")
    return (
        P[0, 0],
        0.5 * (P[0, 1] + P[1, 0]),
        0.5 * (P[0, 2] + P[2, 0]),
        P[1, 1],
        0.5 * (P[1, 2] + P[2, 1]),
        P[2, 2],
    )


def _q_entries(Q: Array) -> tuple[Array, Array, Array]:
    if Q.shape != (2, 2):
        raise ValueError(f"Q: expected shape (2, 2), got {Q.shape}")
    return Q[0, 0], 0.5 * (Q[0, 1] + Q[1, 0]), Q[1, 1]


def _cov_step(P: tuple, t: st.Terms, q: tuple) -> tuple[Array, ...]:
    """``F P Fᵀ + G Q Gᵀ`` on the six distinct entries, F and G as in ``_step_terms.Terms``."""
    p00, p01, p02, p11, p12, p22 = P
    q00, q01, q11 = q
    a, b = -t.DY, t.DX
    # F P Fᵀ with F = [[1, 0, a], [0, 1, b], [0, 0, 1]]
    e02 = p02 + a * p22
    e12 = p12 + b * p22
    e00 = p00 + a * (p02 + e02)
    e11 = p11 + b * (p12 + e12)
    e01 = p01 + a * p12 + b * e02
    # G Q Gᵀ with G rows r0 = (g00, g01), r1 = (g10, g11), r2 = (0, g21)
    qr0x = q00 * t.g00 + q01 * t.g01  # Q r0
    qr0y = q01 * t.g00 + q11 * t.g01
    qr1x = q00 * t.g10 + q01 * t.g11  # Q r1
    qr1y = q01 * t.g10 + q11 * t.g11
    return (
        e00 + (t.g00 * qr0x + t.g01 * qr0y),
        e01 + (t.g10 * qr0x + t.g11 * qr0y),
        e02 + t.g21 * qr0y,
        e11 + (t.g10 * qr1x + t.g11 * qr1y),
        e12 + t.g21 * qr1y,
        p22 + t.g21 * t.g21 * q11,
    )


def update(
    b: Belief,
    z: Float[ArrayLike, " m"],
    R: Float[ArrayLike, "m m"],
    H: Float[ArrayLike, "m 3"] | None = None,
) -> Belief:
    """EKF measurement update (paper eqs. 10–11) for a linear observation ``z = H x + v_z``.

    ``S = H P Hᵀ + R``; ``K = P Hᵀ S⁻¹`` by a Cholesky solve (no inverse);
    ``x̂ = x̂⁻ + K (z − H x̂⁻)``; ``P = (I − K H) P (I − K H)ᵀ + K R Kᵀ`` (Joseph form, PD for
    any gain), symmetrised. A component of ``z − H x̂⁻`` whose row of ``H`` is ``(0, 0, 1)``
    (a direct heading reading) is wrapped into [−π, π], so that a measured heading may be
    given in any turn (unchanged when it is already within π of the estimate).

    Args:
        b: predicted belief.
        z: measurement (m,) (m = 3 for the paper's absolute localisation).
        R: (m, m) measurement noise covariance.
        H: (m, 3) observation matrix; default ``I₃`` as the paper (``H = J = I``).

    Returns:
        The updated belief, in ``b.mean``'s dtype.

    >>> import jax.numpy as jnp, numpy as np
    >>> b = Belief(jnp.zeros(3), 0.04 * jnp.eye(3))
    >>> b1 = update(b, jnp.array([1.0, 0.0, 0.0]), 0.04 * jnp.eye(3))
    >>> print(np.asarray(b1.mean, float).round(4) + 0.0, round(float(b1.cov[0, 0]), 4))
    [0.5 0.  0. ] 0.02
    """
    dtype = _dtype(b)
    m = jnp.asarray(b.mean, dtype)
    P = jnp.asarray(b.cov, dtype)
    if m.shape != (3,) or P.shape != (3, 3):
        raise ValueError(
            f"mean, cov: expected shapes (3,), (3, 3) (vmap for batches), got {m.shape}, {P.shape}"
        )
    z = jnp.asarray(z, dtype)
    R = jnp.asarray(R, dtype)
    eye3 = jnp.eye(3, dtype=dtype)
    H = eye3 if H is None else jnp.asarray(H, dtype)
    if H.ndim != 2 or H.shape[1] != 3:
        raise ValueError(f"H: expected shape (m, 3), got {H.shape}")
    dim = H.shape[0]
    if z.shape != (dim,):
        raise ValueError(f"z: expected shape ({dim},), got {z.shape}")
    if R.shape != (dim, dim):
        raise ValueError(f"R: expected shape ({dim}, {dim}), got {R.shape}")
    PHt = P @ H.T  # (3, m)
    S = H @ PHt + R
    S = _symmetric(S)
    K = cho_solve(cho_factor(S, lower=True), PHt.T).T  # S symmetric: K = (S⁻¹ H P)ᵀ
    innovation = z - H @ m
    heading = (H[:, 0] == 0) & (H[:, 1] == 0) & (H[:, 2] == 1)
    turns = jnp.round(innovation / (2 * np.pi))  # 0 within π: then exactly unchanged
    mean = m + K @ jnp.where(heading, innovation - 2 * np.pi * turns, innovation)
    IKH = eye3 - K @ H
    cov = IKH @ P @ IKH.T + K @ R @ K.T
    return Belief(mean, _symmetric(cov))


def predict_mover(
    mean: Float[ArrayLike, " 4"], cov: Float[ArrayLike, "4 4"], t
) -> tuple[Array, Array]:
    """A moving obstacle's state (x, y, vx, vy) ``t`` seconds on, at constant velocity:
    ``F = [[I, t I], [0, I]]``, ``(F m, F P Fᵀ)``, so the position's covariance is
    ``P_pp + t (P_pv + P_vp) + t² P_vv``.

    >>> import jax.numpy as jnp
    >>> P0 = jnp.diag(jnp.array([0.0, 0.0, 0.01, 0.01]))
    >>> m, P = predict_mover(jnp.array([0.0, 0.0, 1.0, 0.0]), P0, 2.0)
    >>> m.tolist(), round(float(P[0, 0]), 4)
    ([2.0, 0.0, 1.0, 0.0], 0.04)
    """
    mean, cov = _mover_arrays(mean, cov)
    if jnp.ndim(t) != 0:
        raise ValueError(f"t: expected a scalar time (vmap for more), got shape {jnp.shape(t)}")
    t = jnp.asarray(t, mean.dtype)
    eye = jnp.eye(2, dtype=mean.dtype)
    F = jnp.block([[eye, t * eye], [jnp.zeros_like(eye), eye]])
    return F @ mean, _symmetric(F @ cov @ F.T)


def _mover_arrays(mean, cov):
    """A mover's state (4,) and covariance (4, 4) as arrays of one float dtype, else ValueError."""
    mean, cov = jnp.asarray(mean), jnp.asarray(cov)
    if mean.shape != (4,) or cov.shape != (4, 4):
        raise ValueError(
            f"mean, cov: expected a mover's (x, y, vx, vy) (4,) and (4, 4) (vmap for more), "
            f"got {mean.shape}, {cov.shape}"
        )
    dtype = jnp.result_type(mean, cov, float)
    return mean.astype(dtype), cov.astype(dtype)


def update_mover(
    mean: Float[ArrayLike, " 4"],
    cov: Float[ArrayLike, "4 4"],
    z: Float[ArrayLike, " 2"],
    R: Float[ArrayLike, "2 2"],
) -> tuple[Array, Array]:
    """Kalman update of a mover's state by a measurement ``z = (x, y) + v``, ``v ~ N(0, R)``
    (Joseph form, symmetrised)."""
    mean, cov = _mover_arrays(mean, cov)
    if jnp.shape(z) != (2,) or jnp.shape(R) != (2, 2):
        raise ValueError(f"z, R: expected shapes (2,), (2, 2), got {jnp.shape(z)}, {jnp.shape(R)}")
    H = jnp.eye(2, 4, dtype=mean.dtype)
    S = _symmetric(H @ cov @ H.T + R)
    K = cho_solve(cho_factor(S, lower=True), H @ cov).T
    IKH = jnp.eye(4, dtype=mean.dtype) - K @ H
    return mean + K @ (z - H @ mean), _symmetric(IKH @ cov @ IKH.T + K @ R @ K.T)


def _symmetric(M: Array) -> Array:
    """``(M + Mᵀ) / 2``: the symmetric part, against rounding's asymmetry."""
    return 0.5 * (M + M.T)


def _solve_spd3(S: Array, B: Array) -> Array:
    """``S⁻¹ B`` for a symmetric positive definite 3 × 3 ``S``: a Cholesky solve written out
    in scalars. Batched over thousands of candidates, LAPACK's per-matrix call dominated the
    rollout (9x slower than without the update); these are elementwise operations."""
    l00 = jnp.sqrt(S[0, 0])
    l10, l20 = S[1, 0] / l00, S[2, 0] / l00
    l11 = jnp.sqrt(S[1, 1] - l10 * l10)
    l21 = (S[2, 1] - l20 * l10) / l11
    l22 = jnp.sqrt(S[2, 2] - l20 * l20 - l21 * l21)
    y0 = B[0] / l00  # L y = B, row by row
    y1 = (B[1] - l10 * y0) / l11
    y2 = (B[2] - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22  # Lᵀ x = y
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return jnp.stack([x0, x1, x2])


def _expected_update(P: tuple, R: Array) -> tuple[Array, ...]:
    """Covariance entries after an update by ``z = x + v``, ``v ~ N(0, R)`` (Joseph form)."""
    p00, p01, p02, p11, p12, p22 = P
    M = jnp.stack(
        [jnp.stack([p00, p01, p02]), jnp.stack([p01, p11, p12]), jnp.stack([p02, p12, p22])]
    )
    S = _symmetric(M + R)
    K = _solve_spd3(S, M).T  # P S⁻¹ (M, S symmetric)
    IK = jnp.eye(3, dtype=M.dtype) - K
    C = IK @ M @ IK.T + K @ R @ K.T
    C = _symmetric(C)
    return C[0, 0], C[0, 1], C[0, 2], C[1, 1], C[1, 2], C[2, 2]


def rollout(
    b: Belief,
    us: Float[ArrayLike, "N 2"] | Float[ArrayLike, "N P 3"],
    dt: float | Float[ArrayLike, ""],
    Q: Float[ArrayLike, "2 2"],
    model: str = "arc",
    noise: str = "additive",
    R: Float[ArrayLike, "3 3"] | None = None,
) -> Belief:
    """N-step belief prediction (eq. 12 read open loop, ``docs/method.md`` §3.2a): no update.

    With ``R``, each step instead ends with the *expected* update of an absolute pose
    sensor of noise ``R`` (the measurement equal to the predicted mean, so the means are
    those of the prediction and the covariances the EKF posteriors the vehicle will have).

    Args:
        b: belief at step k.
        us: controls for steps k … k+N−1: (N, 2) rows (v [m/s], ω [rad/s]) or (N, P, 3)
            pieces (v, ω, fraction) per step.
        dt: time step [s].
        Q: (2, 2) velocity-error covariance, the same each step.
        model: ``"arc"`` or ``"euler"``. Static.
        noise: :data:`jaxnav.dynamics.NOISE_MODELS`, as for :func:`predict`. Static.
        R: (3, 3) sensor noise covariance of the expected updates, or a function of the
            position (2,) that gives it (evaluated at each predicted mean:
            :meth:`jaxnav.scenarios.Scenario.sensor_cov`); None (default): none, as the
            paper.

    Returns:
        The predicted beliefs of steps k+1 … k+N, stacked: ``mean`` (N, 3), ``cov``
        (N, 3, 3), in ``b.mean``'s dtype.

    >>> import jax.numpy as jnp, numpy as np
    >>> b = Belief(jnp.zeros(3), 0.01 * jnp.eye(3))
    >>> bs = rollout(b, jnp.array([[1.0, 0.0]] * 3), 1.0, 0.04 * jnp.eye(2))
    >>> print(np.asarray(bs.mean[:, 0], float).round(4))
    [1. 2. 3.]
    >>> print(np.asarray(bs.cov[:, 1, 1], float).round(4))
    [0.03 0.15 0.45]
    """
    means, (cov,) = _rollout(b, us, dt, Q, model, noise, (R,))
    return Belief(means, cov)


def rollout_means(
    b: Belief,
    us: Float[ArrayLike, "N 2"] | Float[ArrayLike, "N P 3"],
    dt: float | Float[ArrayLike, ""],
    model: str = "arc",
) -> Float[Array, "N 3"]:
    """The means of :func:`rollout` alone, bit for bit (the same arithmetic, no covariance):
    where a decision needs every candidate's end pose but the covariances of only a few.

    >>> import jax.numpy as jnp
    >>> b = Belief(jnp.zeros(3), 0.01 * jnp.eye(3))
    >>> rollout_means(b, jnp.array([[1.0, 0.0]] * 3), 1.0)[:, 0].tolist()
    [1.0, 2.0, 3.0]
    """
    return _rollout(b, us, dt, jnp.zeros((2, 2)), model, "additive", ())[0]


def rollout_pair(
    b: Belief,
    us: Float[ArrayLike, "N 2"] | Float[ArrayLike, "N P 3"],
    dt: float | Float[ArrayLike, ""],
    Q: Float[ArrayLike, "2 2"],
    model: str,
    noise: str,
    R: Float[ArrayLike, "3 3"],
) -> tuple[Belief, Belief]:
    """``(rollout(b, us, …), rollout(b, us, …, R=R))`` from one scan: the open-loop beliefs
    and those with the expected updates share their means and every Jacobian, so both cost
    little more than one (the planner needs both: reward on the first, risk on the second).

    >>> import jax.numpy as jnp
    >>> b = Belief(jnp.zeros(3), 0.01 * jnp.eye(3))
    >>> us = jnp.array([[1.0, 0.0]] * 3)
    >>> bs, ups = rollout_pair(b, us, 1.0, 0.04 * jnp.eye(2), "arc", "additive", 0.01 * jnp.eye(3))
    >>> bool((bs.mean == ups.mean).all()), bool((ups.cov[-1, 1, 1] < bs.cov[-1, 1, 1]))
    (True, True)
    """
    if R is None:
        raise ValueError("R: rollout_pair needs the sensor noise covariance (3, 3), got None")
    means, (cov, updated) = _rollout(b, us, dt, Q, model, noise, (None, R))
    return Belief(means, cov), Belief(means, updated)


def _rollout(b: Belief, us, dt, Q, model: str, noise: str, Rs: tuple):
    """The rollout of :func:`rollout` with one covariance track per entry of ``Rs`` (None: no
    update; a (3, 3) R: the expected update each step), validated: the means (N, 3) and a
    tuple of covariances (N, 3, 3), one per track."""
    dtype = _dtype(b)
    dynamics.check_model(model)
    dynamics.check_noise(noise)
    if not isinstance(dt, jax.core.Tracer):
        check_dt(dt)
    us = jnp.asarray(us, dtype)
    plain = us.ndim == 2 and us.shape[1] == 2
    if plain:
        pieces = jnp.concatenate([us, jnp.ones((us.shape[0], 1), dtype)], axis=1)
        pieces = pieces.reshape(us.shape[0], 1, 3)
    elif us.ndim == 3 and us.shape[2] == 3 and us.shape[1] >= 1:
        pieces = us
    else:
        raise ValueError(f"us: expected shape (N, 2) or (N, P, 3), got {us.shape}")
    if us.shape[0] < 1:
        raise ValueError(f"us: expected at least one step, got shape {us.shape}")
    mean = jnp.asarray(b.mean, dtype)
    if mean.shape != (3,):
        raise ValueError(f"mean: expected shape (3,) (vmap for batches), got {mean.shape}")
    P = _cov_entries(jnp.asarray(b.cov, dtype))
    q = _q_entries(jnp.asarray(Q, dtype))
    dt = jnp.asarray(dt, dtype)
    Rs = tuple(R if R is None or callable(R) else jnp.asarray(R, dtype) for R in Rs)
    for R in (R for R in Rs if R is not None):
        shape = jax.eval_shape(R, mean[:2]).shape if callable(R) else jnp.shape(R)
        if shape != (3, 3):
            raise ValueError(f"R: expected shape (3, 3), got {shape}")
    # Performance on XLA:CPU (where each output of a loop fusion recomputes everything it
    # uses, and a while loop's body runs on one thread): all trigonometry depends on the
    # controls only and is done for every step at once, before the scan, as its inputs. The
    # loop carries the state as scalars (x, y, cos θ, sin θ and six covariance entries) and
    # is multiply-adds (and the sinc division): the heading's (cos, sin) is rotated by each
    # step's turn rather than recomputed; θ itself is a cumulative sum after the loop. With
    # (N, 2) controls every piece lasts dt, which the loop takes as a constant. Measured
    # (experiments/bench.py belief): each of these choices gained 20 % or more.
    # Pieces enter as P separate (N,) arrays (contiguous per piece once batched), restacked
    # in the body.
    trig = st.trig(pieces, dt, model, noise)  # fields (N, P)
    if plain:
        xs = trig._replace(tau=None)
    else:
        xs = tuple(jax.tree.map(lambda a, i=i: a[:, i], trig) for i in range(pieces.shape[1]))

    def body(carry, tr):
        x, y, cs, sn, Ps = carry
        if plain:
            tr = tr._replace(tau=jnp.broadcast_to(dt, tr.v.shape))
        else:
            tr = jax.tree.map(lambda *a: jnp.stack(a, axis=-1), *tr)
        t = st.advance(cs, sn, st.control(tr, model))
        Ps = tuple(_cov_step(P, t, q) for P in Ps)
        x, y = x + t.DX, y + t.DY

        def sensor(R):  # a position-dependent R: at the predicted mean
            return jnp.asarray(R(jnp.stack([x, y])), dtype) if callable(R) else R

        Ps = tuple(
            P if R is None else _expected_update(P, sensor(R)) for P, R in zip(Ps, Rs, strict=True)
        )
        return (x, y, t.cos, t.sin, Ps), jnp.stack([x, y, *(p for P in Ps for p in P)])

    init = (mean[0], mean[1], jnp.cos(mean[2]), jnp.sin(mean[2]), (P,) * len(Rs))
    _, out = lax.scan(body, init, xs)  # (N, 2 + 6 T): x, y, then p00 … p22 per track
    turn = jnp.sum(pieces[:, :, 1] * (pieces[:, :, 2] * dt), axis=1)
    means = jnp.concatenate([out[:, :2], (mean[2] + jnp.cumsum(turn))[:, None]], axis=1)
    entries = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])
    return means, tuple(
        out[:, 2 + 6 * i + entries].reshape(us.shape[0], 3, 3) for i in range(len(Rs))
    )
