r"""Collision probability of a candidate over its whole swept path: an upper bound.

:func:`collision_bound` bounds the probability that the vehicle disk touches an obstacle
(a disk, a wall or a polygon) at any time of the horizon: the predicted belief at window
midpoints inside each step, a Gaussian-against-obstacle bound per window and obstacle (the
smaller of a half-plane and a density bound), and a union over windows that counts a near
pass once per entry into it rather than once per window (consecutive windows' joint
Gaussian). Written for ONE candidate; jit- and vmap-safe, never NaN.

The method, with its derivation: ``docs/risk.md``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.scipy.special import log_ndtr, ndtr
from jaxtyping import Array, Float

from jaxnav import belief as belief_lib
from jaxnav import dynamics, geometry
from jaxnav.belief import Belief

__all__ = ["SUBSTEPS", "collision_bound", "collision_bound_core", "disk_bound", "window_beliefs"]

SUBSTEPS = 4
"""Default windows per step (:func:`collision_bound`)."""

_SPEED_SIGMAS = 3.0  # speed-error tail covered by the window inflation


def disk_bound(
    mean: Float[Array, 2],
    cov: Float[Array, "2 2"],
    centre: Float[Array, 2],
    radius: Float[Array, ""],
) -> Float[Array, ""]:
    r"""Upper bound on ``P(‖p − centre‖ ≤ radius)`` for ``p ~ N(mean, cov)`` (module doc, 2).

    >>> import jax.numpy as jnp
    >>> b = disk_bound(jnp.zeros(2), jnp.eye(2), jnp.array([3.0, 0.0]), jnp.asarray(1.0))
    >>> 0.0205 < float(b) < 0.0228  # Monte Carlo: 0.0205; the half-plane x ≥ 2: 0.02275
    True
    """
    dtype = jnp.result_type(mean, cov, float)
    mean, cov = jnp.asarray(mean, dtype), jnp.asarray(cov, dtype)
    dx, dy = jnp.asarray(centre, dtype)[0] - mean[0], jnp.asarray(centre, dtype)[1] - mean[1]
    rho = jnp.asarray(radius, dtype)
    sxx, syy, sxy = cov[0, 0], cov[1, 1], 0.5 * (cov[0, 1] + cov[1, 0])
    return _pair_bound(dx, dy, *_inverse_parts(sxx, sxy, syy), rho)


def _inverse_parts(sxx, sxy, syy):
    """``(syy, sxy, sxx, √det, det)``: the adjugate entries of S and its determinant.

    ``S + eps² I`` in place of S (eps the dtype's, in world units²): a zero covariance then
    acts as the point mass it is (bound 0 outside the disk, 1 inside) instead of 0/0.
    """
    floor = jnp.finfo(jnp.result_type(sxx, float)).eps ** 2
    sxx, syy = sxx + floor, syy + floor
    det = jnp.maximum(sxx * syy - sxy * sxy, 0.0)
    return syy, sxy, sxx, jnp.sqrt(det), det


def _half_planes(dx, dy, ayy, axy, axx, sqrt_det, rho):
    """``(t, inside, (ux, uy))`` of the half-plane normal to ``S⁻¹d`` through the disk's near
    side (module doc, 2): ``g = uᵀ(p − mean)`` is a standard normal and the disk lies in
    ``g ≥ t``; ``inside`` where the mean's own half-plane reaches the disk (t ≤ 0)."""
    tiny = jnp.finfo(jnp.result_type(dx, float)).tiny
    ax = ayy * dx - axy * dy
    ay = axx * dy - axy * dx
    m2 = jnp.maximum(dx * ax + dy * ay, 0.0)  # det · (Mahalanobis distance)²
    num = m2 - rho * jnp.sqrt(ax * ax + ay * ay)
    den = jnp.where(sqrt_det * jnp.sqrt(m2) > tiny, sqrt_det * jnp.sqrt(m2), tiny)
    return num / den, num <= 0, (ax / den, ay / den)


def _pair_bound(dx, dy, ayy, axy, axx, sqrt_det, det, rho, length=None, density=True):
    """The bound of :func:`disk_bound` from offsets and the adjugate of S (broadcasting).

    With ``a = adj(S) d = det(S) S⁻¹ d`` every quantity is scaled by det(S), so nothing
    overflows for tiny covariances: ``t = (dᵀa − ρ‖a‖) / (√det · √(dᵀa))``.

    For a wall of ``length`` (a capsule of half-thickness ρ), ``d`` must point to its
    Mahalanobis-closest point: its half-plane then holds the whole capsule, whose area
    ``πρ² + 2ρ·length`` enters the density bound. ``density=False`` keeps the half-plane
    bound alone (polygon edges, whose union must cover the polygon's inside).
    """
    t, inside, _ = _half_planes(dx, dy, ayy, axy, axx, sqrt_det, rho)
    return _window_terms(t, inside, sqrt_det, rho, length, density)


def _window_terms(t, inside, sqrt_det, rho, length=None, density=True):
    """:func:`_pair_bound` from the half-plane distances: the half-plane's probability
    ``Φ̄(t)`` (1 where it holds the mean), or the density bound where that is smaller."""
    tiny = jnp.finfo(jnp.result_type(t, float)).tiny
    bound = jnp.where(inside, 1.0, ndtr(-t))
    if density:
        area = rho * rho if length is None else rho * (rho + (2 / math.pi) * length)
        peak = area / (2.0 * jnp.where(sqrt_det > tiny, sqrt_det, tiny))
        # a point mass (det = 0) outside the disk has t = +inf: exp gives exactly 0
        bound = jnp.minimum(bound, peak * jnp.exp(-0.5 * jnp.square(jnp.where(inside, 0.0, t))))
    return bound


def _entry_bound(t, t_prev, r):
    """Upper bound on ``P(g ≥ t, g' < t_prev)`` for standard normals ``g, g'`` of
    correlation ``r`` (broadcasting): the chance that a window's half-plane is entered
    though the window before's was not (module doc, 3).

    With ``g = r g' + s e`` (``s = √(1 − r²)``, ``e`` independent) the probability is
    ``∫_{y < t'} φ(y) Φ̄((t − r y)/s) dy``; bounding ``φ(t' − a) ≤ φ(t') e^{t' a}`` (for
    ``t' > 0``) integrates in closed form to ``φ(t')/t' · (e^{λ²/2 − λc} Φ̄(c − λ) − Φ̄(c))``
    with ``λ = t' s / r`` and ``c = (t − r t')/s``. Where ``t' ≤ 0`` or ``r ≤ 0`` it is
    ``Φ̄(t)`` (Boole's). ``s`` is floored at a few √eps, which only lowers ``r`` (the
    probability falls with r): it covers the rounding of ``r`` near 1.
    """
    dtype = jnp.result_type(t, float)
    eps = jnp.finfo(dtype).eps
    alone = ndtr(-t)
    ok = jnp.isfinite(t) & jnp.isfinite(t_prev) & (t_prev > 0) & (r > 0)
    tp = jnp.where(ok, t_prev, 1.0)
    tt = jnp.where(ok, t, 1.0)
    rr = jnp.where(ok, jnp.minimum(r, 1.0), 0.5)
    s = jnp.maximum(jnp.sqrt((1 - rr) * (1 + rr)), 4 * jnp.sqrt(eps))
    rr = jnp.sqrt((1 - s) * (1 + s))  # the correlation that the floored s stands for
    lam = tp * s / rr
    c = (tt - rr * tp) / s
    log_phi = -0.5 * tp * tp - 0.5 * math.log(2 * math.pi)
    shifted = jnp.exp(log_phi + lam * (0.5 * lam - c) + log_ndtr(lam - c))
    entry = (shifted * (1 + 8 * eps) - jnp.exp(log_phi + log_ndtr(-c))) / tp
    return jnp.where(ok, jnp.clip(entry, 0.0, alone), alone)


def _entries(t, inside, u, counts, cross):
    """Per obstacle (M,), ``Σ_i P(window i's half-plane entered, not window i−1's)`` over the
    counted windows: ``t`` (N K, M) thresholds, ``inside`` (N K, M), ``u`` the directions
    ``((N K, M), (N K, M))``, ``counts`` (N K,) and ``cross`` (N K, 2, 2)."""
    t = jnp.where(inside, -jnp.inf, t)
    ux, uy = u
    # r_i = u_iᵀ Cov(p_i, p_{i−1}) u_{i−1}
    c = cross[1:]
    r = ux[1:] * (c[:, 0, 0, None] * ux[:-1] + c[:, 0, 1, None] * uy[:-1]) + uy[1:] * (
        c[:, 1, 0, None] * ux[:-1] + c[:, 1, 1, None] * uy[:-1]
    )
    follows = (counts[1:] > 0) & (counts[:-1] > 0)
    later = jnp.where(follows[:, None], _entry_bound(t[1:], t[:-1], r), ndtr(-t[1:]))
    terms = jnp.concatenate([ndtr(-t[:1]), later]) * counts[:, None]
    return jnp.sum(terms, axis=0)


def window_beliefs(
    us: Float[Array, "N P 3"],
    starts: Belief,
    dt,
    Q: Float[Array, "2 2"],
    model: str = "arc",
    noise: str = "additive",
    substeps: int = SUBSTEPS,
) -> tuple[Belief, Float[Array, " NK"]]:
    """Beliefs at the window midpoints and how far the vehicle can get from them.

    Args:
        us: the candidate's pieces per step.
        starts: the beliefs at the start of each step, ``(N,)`` batched.
        dt, Q, model, noise: as for :func:`jaxnav.belief.predict`.
        substeps: K, windows per step (static).

    Returns:
        ``(beliefs (N K,), reach (N K,))`` in step-major order: ``reach`` bounds the
        distance driven between the midpoint and either end of its window, with each
        piece's speed bounded by its commanded |v| plus three standard deviations of its
        speed error (a braked piece: 0), so 0 for a window braked throughout.
    """
    return _windows(us, starts, dt, Q, model, noise, substeps)[:2]


def _inverse3(S):
    """Inverses of symmetric 3 × 3 matrices (…, 3, 3) by the adjugate, 0 where singular: a
    gain of 0 makes the windows it joins uncorrelated, which can only raise the bound."""
    a, b, c = S[..., 0, 0], S[..., 0, 1], S[..., 0, 2]
    d, e, f = S[..., 1, 1], S[..., 1, 2], S[..., 2, 2]
    adj = jnp.stack(
        [
            d * f - e * e,
            c * e - b * f,
            b * e - c * d,
            c * e - b * f,
            a * f - c * c,
            b * c - a * e,
            b * e - c * d,
            b * c - a * e,
            a * d - b * b,
        ],
        axis=-1,
    ).reshape(S.shape)
    det = a * adj[..., 0, 0] + b * adj[..., 1, 0] + c * adj[..., 2, 0]
    scale = jnp.sum(jnp.square(S), axis=(-1, -2)) ** 1.5  # the determinant's own size
    ok = det > 64 * jnp.finfo(S.dtype).eps * scale
    return adj * jnp.where(ok, 1 / jnp.where(ok, det, 1), 0)[..., None, None]


def _windows(us, starts: Belief, dt, Q, model: str, noise: str, substeps: int):
    """:func:`window_beliefs` and ``cross`` (N K, 2, 2): ``Cov(p_i, p_{i−1})`` of the
    positions at consecutive midpoints (0 for the first), from the linearised motion.

    In a step, the pose error at fraction s is ``A(s) z`` with ``z`` the start's error and
    the step's velocity error (covariance ``blockdiag(P, Q)``), so two midpoints of one step
    have ``A_i Σ A_jᵀ``; across a step's end the first midpoint's ``F`` carries the step
    end's cross-covariance with the last midpoint before it.
    """
    k = substeps
    dtype = us.dtype
    dt = jnp.asarray(dt, dtype)
    Q = jnp.asarray(Q, dtype)
    edges = jnp.arange(2 * k + 1, dtype=dtype) / (2 * k)  # window ends and midpoints
    mids = edges[1::2]
    sd_v = jnp.sqrt(Q[0, 0])

    def one_step(start: Belief, pieces):
        fracs = pieces[:, 2]
        before = jnp.cumsum(fracs) - fracs
        gains = dynamics.noise_gains(pieces, noise)
        speed = jnp.abs(pieces[:, 0]) + _SPEED_SIGMAS * sd_v * gains[:, 0]  # (P,)
        # time each piece spends in each half-window, (2K, P)
        lo, hi = edges[:-1, None], edges[1:, None]
        inside = jnp.clip(
            jnp.minimum(hi, (before + fracs)[None, :]) - jnp.maximum(lo, before[None, :]), 0.0
        )
        halves = (inside @ speed).reshape(k, 2)
        reach = dt * jnp.max(halves, axis=1)
        at = jnp.append(mids, jnp.ones((), dtype))  # the midpoints, then the step's end
        within, F, G = belief_lib.predict_within(
            start, pieces, at, dt, Q, model, noise, jacobians=True
        )
        A = jnp.concatenate([F, G], axis=-1)  # (K + 1, 3, 5)
        sigma = jnp.zeros((5, 5), dtype).at[:3, :3].set(start.cov).at[3:, 3:].set(Q)
        AS = A @ sigma
        inner = AS[1:k] @ jnp.swapaxes(A[: k - 1], -1, -2)  # Cov(x_j, x_{j−1}), (K − 1, 3, 3)
        tail = AS[k] @ A[k - 1].T  # Cov(step end, last midpoint)
        mid = jax.tree.map(lambda a: a[:k], within)
        return mid, reach, inner, tail, F[0], within.cov[k]

    bs, reach, inner, tail, first_f, prior = jax.vmap(one_step)(starts, us)
    # Cov(first midpoint of step n, last of step n − 1). A step may start from the expected
    # update of the step end before (``starts`` posterior, not ``prior``): its error is then
    # (I − K) times the prior one (plus sensor noise), with I − K = P⁺ (P⁻)⁻¹.
    gain = starts.cov[1:] @ _inverse3(prior[:-1])
    across = first_f[1:] @ gain @ tail[:-1]
    first = jnp.concatenate([jnp.zeros((1, 3, 3), dtype), across])
    cross = jnp.concatenate([first[:, None], inner], axis=1)[..., :2, :2]
    flat = jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), bs)
    return flat, reach.reshape(-1), cross.reshape(-1, 2, 2)


def _check_shapes(b: Belief, us, substeps) -> None:
    """Shapes and the static ``substeps``, known while tracing: a ValueError naming them."""
    if not isinstance(b, Belief):
        raise ValueError(f"b: expected a Belief(mean, cov), got {type(b).__name__}")
    if jnp.shape(b.mean) != (3,) or jnp.shape(b.cov) != (3, 3):
        raise ValueError(
            f"b: expected mean (3,) and cov (3, 3) (vmap for batches), got "
            f"{jnp.shape(b.mean)} and {jnp.shape(b.cov)}"
        )
    shape = jnp.shape(us)
    if len(shape) != 3 or shape[0] < 1 or shape[1] < 1 or shape[2] != 3:
        raise ValueError(f"us: expected pieces (N, P, 3) = (v, ω, fraction), got {shape}")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps: expected an int >= 1, got {substeps!r}")


def collision_bound(
    b: Belief,
    us: Float[Array, "N P 3"],
    dt,
    scenario,
    model: str = "arc",
    substeps: int = SUBSTEPS,
    beliefs: Belief | None = None,
) -> Float[Array, ""]:
    r"""Upper bound on the probability of touching an obstacle at any time of the horizon.

    Args:
        b: the belief at the start of the horizon.
        us: the candidate's controls ``(N, P, 3)`` (pieces per step, as ``plan`` returns).
        dt: seconds per step.
        scenario: the world (obstacles, radii, vehicle radius, ``Q`` and its noise model).
        model: the prediction's motion model, ``"arc"`` or ``"euler"`` (static).
        substeps: K, windows per step (static); finer windows inflate the disks less
            (by at most ``v̄ dt / 2K``), at the cost of more windows to bound.
        beliefs: the N predicted step-end beliefs of ``us`` if already computed
            (:func:`jaxnav.belief.rollout`), else they are computed here.

    Jit-compiled once per shape, ``model`` and ``substeps`` (and usable inside a jit of your
    own); :func:`collision_bound_core` is the same without the checks before tracing or the jit.

    Returns:
        A probability in [0, 1] (the dtype of ``b.mean``); 0 without obstacles.

    Raises:
        ValueError: ``b`` is no single Belief, ``us`` is not (N, P, 3), ``substeps`` is
            not an int >= 1, or ``model`` is unknown (before compiling).

    >>> import jax.numpy as jnp, jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> d = jaxnav.plan(s.belief, s, jaxnav.PlannerConfig(num_durations=32))
    >>> 0.0 <= float(collision_bound(s.belief, d.controls, 1.0, s)) <= 1.0
    True
    """
    _check_shapes(b, us, substeps)
    dynamics.check_model(model)
    b = Belief(jnp.asarray(b.mean), jnp.asarray(b.cov))
    return _collision_bound_jit(b, jnp.asarray(us), dt, scenario, model, substeps, beliefs)


def collision_bound_core(
    b: Belief,
    us: Float[Array, "N P 3"],
    dt,
    scenario,
    model: str = "arc",
    substeps: int = SUBSTEPS,
    beliefs: Belief | None = None,
) -> Float[Array, ""]:
    """:func:`collision_bound` without its validation before tracing or its jit (for use
    inside traced code; the shapes and ``substeps`` are still checked while tracing)."""
    _check_shapes(b, us, substeps)
    dtype = jnp.asarray(b.mean).dtype
    us = jnp.asarray(us, dtype)
    movers = scenario.movers.shape[0]
    if scenario.obstacles.shape[0] == 0 and not scenario.has_walls and not movers:
        return jnp.zeros((), dtype)
    Q = jnp.asarray(scenario.Q, dtype)
    if beliefs is None:
        beliefs = belief_lib.rollout(b, us, dt, Q, model, scenario.noise_model)
    starts = jax.tree.map(lambda s0, s: jnp.concatenate([s0[None], s[:-1]]), b, beliefs)
    bs, reach, cross = _windows(us, starts, dt, Q, model, scenario.noise_model, substeps)
    # the first window always counts (the current pose); a braked window adds nothing new
    counts = (reach > 0).astype(dtype).at[0].set(1.0)
    inflation = reach[:, None]
    cov = bs.cov
    parts = _inverse_parts(cov[:, 0, 0], 0.5 * (cov[:, 0, 1] + cov[:, 1, 0]), cov[:, 1, 1])
    parts = tuple(p[:, None] for p in parts)
    vehicle = jnp.asarray(scenario.vehicle_radius, dtype)
    x, y = bs.mean[:, 0:1], bs.mean[:, 1:2]

    def per_obstacle(dx, dy, rho, length=None, density=True):  # (N K, M) -> (M,)
        # the smaller of two bounds on the union over windows: the sum of the windows'
        # bounds, and the first window's half-plane plus each later entry (module doc, 3)
        t, inside, u = _half_planes(dx, dy, *parts[:4], rho)
        windows = _window_terms(t, inside, parts[3], rho, length, density)
        return jnp.minimum(
            jnp.sum(counts[:, None] * windows, axis=0), _entries(t, inside, u, counts, cross)
        )

    terms = []  # (M,) per kind of obstacle
    if scenario.obstacles.shape[0]:
        obs = jnp.asarray(scenario.obstacles, dtype)
        rho = jnp.asarray(scenario.obstacle_radii, dtype)[None, :] + vehicle + inflation
        terms.append(per_obstacle(obs[None, :, 0] - x, obs[None, :, 1] - y, rho))
    metric = (parts[0], -parts[1], parts[2])  # adj(S), ∝ S⁻¹: Mahalanobis-closest points
    if scenario.segments.shape[0]:
        segs = jnp.asarray(scenario.segments, dtype)
        dx, dy = geometry.segment_offsets(x, y, segs, metric)
        rho = jnp.asarray(scenario.segment_radii, dtype)[None, :] + vehicle + inflation
        length = jnp.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])[None, :]
        terms.append(per_obstacle(dx, dy, rho, length))
    if scenario.polygons.shape[0]:
        polygons = jnp.asarray(scenario.polygons, dtype)
        edges = geometry.polygon_edges(polygons).reshape(-1, 4)
        dx, dy = geometry.segment_offsets(x, y, edges, metric)
        per_edge = per_obstacle(dx, dy, vehicle + inflation, density=False)
        # the edges' half-planes cover the inside only for a mean outside the polygon
        inside = geometry.inside_polygons(x[:, 0], y[:, 0], polygons) & (counts[:, None] > 0)
        polygon_terms = jnp.sum(per_edge.reshape(polygons.shape[:2]), axis=1)
        terms.append(jnp.where(jnp.any(inside, axis=0), 1.0, polygon_terms))
    total = jnp.zeros((), dtype)
    for term in terms:
        total = total + jnp.sum(term)
    if movers:  # every window counts: a mover moves while the vehicle is braked
        n = us.shape[0]
        total = total + jnp.sum(_mover_pairs(bs, reach, n, substeps, dt, scenario))
        # and past the horizon, braked at its end for as long again: a plan must not end
        # where a mover is about to be (no decision after it could then get away)
        end = jax.tree.map(lambda a: jnp.broadcast_to(a[-1], (n * substeps, *a.shape[1:])), beliefs)
        braked = jnp.zeros_like(reach)
        after = n * jnp.asarray(dt, dtype)
        total = total + jnp.sum(_mover_pairs(end, braked, n, substeps, dt, scenario, after))
    return jnp.minimum(total, 1.0)


def _mover_pairs(bs: Belief, reach, n: int, k: int, dt, scenario, after=0.0):
    """The bound per (window, mover): the relative position's Gaussian (vehicle and mover
    independent, covariances summed) against the summed radii, inflated by how far either
    can move within the window (the mover: its speed plus three standard deviations); the
    windows of the horizon, ``after`` seconds later. (NK, K)."""
    dtype = bs.mean.dtype
    dt = jnp.asarray(dt, dtype)
    times = after + dt * (
        jnp.arange(n, dtype=dtype)[:, None]
        + ((2 * jnp.arange(k, dtype=dtype) + 1) / (2 * k))[None, :]
    )
    states = jnp.asarray(scenario.movers, dtype)
    covs = jnp.asarray(scenario.mover_covs, dtype)
    means, mcovs = jax.vmap(jax.vmap(belief_lib.predict_mover, (0, 0, None)), (None, None, 0))(
        states, covs, times.reshape(-1)
    )  # (NK, K, 4), (NK, K, 4, 4)
    speed = jnp.linalg.norm(states[:, 2:], axis=-1) + _SPEED_SIGMAS * jnp.sqrt(
        covs[:, 2, 2] + covs[:, 3, 3]
    )
    rho = (
        jnp.asarray(scenario.mover_radii, dtype)[None, :]
        + jnp.asarray(scenario.vehicle_radius, dtype)
        + reach[:, None]
        + (0.5 * dt / k) * speed[None, :]
    )
    cov = bs.cov[:, None, :2, :2] + mcovs[..., :2, :2]
    parts = _inverse_parts(cov[..., 0, 0], 0.5 * (cov[..., 0, 1] + cov[..., 1, 0]), cov[..., 1, 1])
    dx = means[..., 0] - bs.mean[:, 0:1]
    dy = means[..., 1] - bs.mean[:, 1:2]
    return _pair_bound(dx, dy, *parts, rho)


_collision_bound_jit = jax.jit(collision_bound_core, static_argnames=("model", "substeps"))
