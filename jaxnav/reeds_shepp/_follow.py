"""Following a path: its end pose and intermediate poses in closed form, sampled poses,
its length, and the piecewise-constant controls that drive it."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from jaxnav.reeds_shepp._checks import (
    check_array,
    check_int,
    check_path,
    check_pose,
    check_positive,
)
from jaxnav.reeds_shepp._numerics import PI, float_dtype
from jaxnav.reeds_shepp._words import Path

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
    chord = ell * jnp.sinc(h * (1 / PI))
    mid = th + h
    return (x + chord * jnp.cos(mid), y + chord * jnp.sin(mid), th + 2 * h)


def _prep(start, path, turning_radius):
    steer, lengths = path[0], path[1]
    dtype = float_dtype(start, lengths)
    start = jnp.asarray(start, dtype)
    lengths = jnp.asarray(lengths, dtype)
    steer = jnp.asarray(steer).astype(dtype)
    return start, steer, lengths, jnp.asarray(turning_radius, dtype)


def integrate_core(start, steer, lengths, r):
    pose = (start[0], start[1], start[2])
    for i in range(lengths.shape[-1]):
        pose = _advance(pose, steer[i], lengths[i], r)
    return jnp.stack(pose)


@jax.jit
def _integrate(start, path, turning_radius):
    return integrate_core(*_prep(start, path, turning_radius))


def _pose_at_core(start, steer, lengths, r, s):
    mag = jnp.abs(lengths)
    before = jnp.cumsum(mag) - mag
    part = jnp.clip(s - before, 0, mag) * jnp.sign(lengths)
    return integrate_core(start, steer, part, r)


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
    check_pose("start", start)
    path = check_path(path)
    check_positive("turning_radius", turning_radius)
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
    check_pose("start", start)
    path = check_path(path)
    check_positive("turning_radius", turning_radius)
    check_array("s", s, shape=())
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
    check_pose("start", start)
    path = check_path(path)
    check_positive("turning_radius", turning_radius)
    check_int("num", num, 1)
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
    return jnp.sum(jnp.abs(check_path(path)[1]), axis=-1)


@functools.partial(jax.jit, static_argnums=4)
def _controls(path, turning_radius, v_max, dt, horizon):
    steer, lengths = path[0], path[1]
    dtype = float_dtype(lengths)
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
    path = check_path(path)
    check_positive("turning_radius", turning_radius)
    check_positive("v_max", v_max)
    check_positive("dt", dt)
    check_int("horizon", horizon, 1)
    return _controls(path, turning_radius, v_max, dt, horizon)
