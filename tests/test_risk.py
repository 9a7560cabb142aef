"""jaxnav.planner.risk against an independent NumPy Monte Carlo of the true (nonlinear) system.

The true system: start pose x0 ~ N(b.mean, b.cov); each step draws ONE actuator error
w ~ N(0, Q), added to every piece's twist with the gains of the noise model; exact arc motion;
a collision is a vehicle centre closer to an obstacle centre than the summed radii (to a
wall: than its half-thickness plus the vehicle radius; or inside a polygon, or closer to its
edges than the vehicle radius) at any of ``PER_STEP`` instants per step (t = 0 included).
Everything on the reference side is NumPy written here, not jaxnav code.
"""

import dataclasses
import functools
import math
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import FAR, PADDED_OBSTACLES

import jaxnav
from jaxnav import planner, scenarios
from jaxnav.belief import Belief
from jaxnav.planner import risk

DT = 1.0
M_OBS = PADDED_OBSTACLES  # every world padded to this: test_chance's count, so programs are shared
POINTS = 38  # most real obstacles of a random world, and the points of a wall (paper-fig4's count)
PER_STEP = 32  # checked instants per step in the Monte Carlo
N_MC = 5000
BATCH = 4  # candidates per world
CONFIG = jaxnav.PlannerConfig(num_durations=16, rule="paper")  # its Reeds-Shepp candidates
MC_FLOOR = 0.002  # ratios bound / MC are collected for MC >= this


# ---------------------------------------------------------------------------------------
# NumPy reference


def np_gains(pieces, noise):
    """Noise gains (g_v, g_ω) of pieces (..., P, 3), written from the model's definition."""
    v, w = pieces[..., 0], pieces[..., 1]
    if noise == "proportional":
        return np.abs(v), np.abs(w)
    moving = ((v != 0) | (w != 0)).astype(float)
    return moving, moving


def np_arc(x, y, th, v, w, tau):
    """Exact constant-twist motion for a duration ``tau`` (all broadcasting).

    ``x += v/ω (sin(θ + ωτ) − sin θ)``, ``y += v/ω (cos θ − cos(θ + ωτ))``, written with
    sin a − sin b = 2 cos((a+b)/2) sin((a−b)/2) (and the cosine twin) so that nothing cancels
    for small ωτ; a straight line when ωτ is (numerically) zero.
    """
    phi = w * tau
    straight = np.abs(phi) < 1e-12
    sh, ch = np.sin(0.5 * phi), np.cos(0.5 * phi)
    chord = np.where(straight, v * tau, 2 * v * sh / np.where(straight, 1.0, w))
    s0, c0 = np.sin(th), np.cos(th)
    return x + chord * (c0 * ch - s0 * sh), y + chord * (s0 * ch + c0 * sh), th + phi


def np_sqrtm(cov):
    """A square root of a symmetric PSD matrix (eigen-decomposition: singular ones too)."""
    lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
    return vec * np.sqrt(np.maximum(lam, 0.0))


def sweep_many(x0, us, w, noise, per_step=PER_STEP, dt=DT):
    """Yield positions (X, Y), each (n, K), of the true motion: first t = 0, then per step.

    Every sample has its own controls: ``us`` (n, N, P, 3), errors ``w`` (N, n, 2). Each
    instant is reached by driving every piece for its part of the time up to it.
    """
    x, y, th = x0[:, 0:1], x0[:, 1:2], x0[:, 2:3]
    yield x, y
    n = x0.shape[0]
    s = np.arange(1, per_step + 1) / per_step
    gv, gw = np_gains(us, noise)  # (n, N, P)
    for k in range(us.shape[1]):
        pieces = us[:, k]  # (n, P, 3)
        fracs = pieces[..., 2]
        before = np.cumsum(fracs, axis=-1) - fracs
        X, Y, TH = (np.broadcast_to(a, (n, per_step)) for a in (x, y, th))
        for i in range(pieces.shape[1]):
            v = pieces[:, i, 0:1] + gv[:, k, i : i + 1] * w[k, :, 0:1]
            om = pieces[:, i, 1:2] + gw[:, k, i : i + 1] * w[k, :, 1:2]
            tau = np.clip(s[None, :] - before[:, i : i + 1], 0.0, fracs[:, i : i + 1]) * dt
            X, Y, TH = np_arc(X, Y, TH, v, om, tau)
        yield X, Y
        x, y, th = X[:, -1:], Y[:, -1:], TH[:, -1:]


def sweep(x0, us, w, noise, per_step=PER_STEP, dt=DT):
    """As :func:`sweep_many` for controls (N, P, 3) shared by all samples, faster.

    Each instant is reached from the start of the piece it lies in (the pose at each piece
    end is carried), so every instant costs one arc.
    """
    x, y, th = x0[:, 0], x0[:, 1], x0[:, 2]
    yield x[:, None], y[:, None]
    n = x0.shape[0]
    s = np.arange(1, per_step + 1) / per_step
    gv, gw = np_gains(us, noise)  # (N, P)
    for k in range(us.shape[0]):
        X, Y = np.empty((n, per_step)), np.empty((n, per_step))
        active = np.flatnonzero(us[k, :, 2] > 0)
        start = 0.0
        for i in active:
            v, om, f = us[k, i]
            # the last moving piece takes every instant left (fractions sum to 1 ± rounding)
            cols = (s > start) & ((s <= start + f) | (i == active[-1]))
            vv = v + gv[k, i] * w[k, :, 0]
            oo = om + gw[k, i] * w[k, :, 1]
            tau = (s[cols] - start) * dt
            X[:, cols], Y[:, cols], _ = np_arc(
                x[:, None], y[:, None], th[:, None], vv[:, None], oo[:, None], tau[None, :]
            )
            x, y, th = np_arc(x, y, th, vv, oo, f * dt)
            start += f
        yield X, Y


def real_obstacles(scenario):
    """(points (M, 2), summed radii (M,)) of a scenario without its padding."""
    obs = np.asarray(scenario.obstacles, float)
    rho = np.asarray(scenario.obstacle_radii, float) + float(scenario.vehicle_radius)
    keep = np.linalg.norm(obs, axis=1) < FAR / 2
    return obs[keep], rho[keep]


def position_jacobians(mean, us, noise, per_step=PER_STEP, h=1e-6):
    """Yield ``(X, Y, JX, JY)`` per block of :func:`sweep`: the noise-free positions (1, K)
    and their Jacobians (D, K) in z = (start-pose offset, each step's error), D = 3 + 2N,
    by central differences of step ``h``."""
    dim = 3 + 2 * us.shape[0]
    dz = np.concatenate([np.zeros((1, dim)), h * np.eye(dim), -h * np.eye(dim)])
    w = dz[:, 3:].reshape(-1, us.shape[0], 2).transpose(1, 0, 2)
    for X, Y in sweep(mean + dz[:, :3], us, w, noise, per_step):
        jx = (X[1 : dim + 1] - X[dim + 1 :]) / (2 * h)
        jy = (Y[1 : dim + 1] - Y[dim + 1 :]) / (2 * h)
        yield X[:1], Y[:1], jx, jy


def linearised(x0, us, w, noise, mean, per_step=PER_STEP):
    """Positions as :func:`sweep`, of the true motion linearised about the noise-free one.

    Its Gaussian marginals at every instant are those the EKF predicts (checked in
    ``test_reference_motion_matches_dynamics``): the bound's own model, which it must
    dominate whatever the nonlinearity of the true system.
    """
    z = np.concatenate([x0 - mean, w.transpose(1, 0, 2).reshape(len(x0), -1)], axis=1)
    for X, Y, jx, jy in position_jacobians(mean, us, noise, per_step):
        yield X + z @ jx, Y + z @ jy


def touched(X, Y, obs, rho):
    """Whether each row of positions (n, K) comes closer than ``rho`` to an obstacle."""
    hit = np.zeros(len(X), bool)
    xlo, xhi, ylo, yhi = X.min(axis=1), X.max(axis=1), Y.min(axis=1), Y.max(axis=1)
    for (ox, oy), r in zip(obs, rho, strict=True):
        rows = np.flatnonzero((xlo < ox + r) & (xhi > ox - r) & (ylo < oy + r) & (yhi > oy - r))
        if rows.size:
            d2 = (X[rows] - ox) ** 2 + (Y[rows] - oy) ** 2
            hit[rows] |= np.any(d2 < r * r, axis=1)
    return hit


def segment_distance(X, Y, seg):
    """Distance of positions (n, K) to the segment ``(x0, y0, x1, y1)`` (closed form)."""
    a, e = np.asarray(seg[:2], float), np.asarray(seg[2:], float) - np.asarray(seg[:2], float)
    ee = float(e @ e)
    t = np.clip(((X - a[0]) * e[0] + (Y - a[1]) * e[1]) / ee, 0, 1) if ee > 0 else 0.0
    return np.hypot(X - a[0] - t * e[0], Y - a[1] - t * e[1])


def touched_walls(X, Y, scenario):
    """Whether each row of positions (n, K) touches a wall or a polygon of ``scenario``."""
    from matplotlib.path import Path as MplPath

    rv = float(scenario.vehicle_radius)
    hit = np.zeros(len(X), bool)
    for seg, r in zip(
        np.asarray(scenario.segments), np.asarray(scenario.segment_radii), strict=True
    ):
        hit |= np.any(segment_distance(X, Y, seg) < r + rv, axis=1)
    for polygon in np.asarray(scenario.polygons, float):
        inside = MplPath(polygon).contains_points(np.stack([X.ravel(), Y.ravel()], 1))
        hit |= np.any(inside.reshape(X.shape), axis=1)
        for k in range(len(polygon)):
            edge = np.concatenate([polygon[k], polygon[(k + 1) % len(polygon)]])
            hit |= np.any(segment_distance(X, Y, edge) < rv, axis=1)
    return hit


def mc_collision(b, us, scenario, n=N_MC, seed=0, per_step=PER_STEP, linear=False):
    """Monte Carlo collision probability of controls ``us`` (N, P, 3) from belief ``b``.

    ``linear=True``: of the linearised system (:func:`linearised`) instead, on the same draws.
    """
    rng = np.random.default_rng(seed)
    mean, cov = np.asarray(b.mean, float), np.asarray(b.cov, float)
    us = np.asarray(us, float)
    x0 = mean + rng.standard_normal((n, 3)) @ np_sqrtm(cov).T
    w = rng.standard_normal((us.shape[0], n, 2)) @ np_sqrtm(np.asarray(scenario.Q, float)).T
    obs, rho = real_obstacles(scenario)
    hit = np.zeros(n, bool)
    if linear:
        positions = linearised(x0, us, w, scenario.noise_model, mean, per_step)
    else:
        positions = sweep(x0, us, w, scenario.noise_model, per_step)
    for X, Y in positions:
        hit |= touched(X, Y, obs, rho)
        if scenario.has_walls:
            hit |= touched_walls(X, Y, scenario)
    return float(hit.mean())


def clearance(b, us, scenario):
    """Noise-free clearance (distance − summed radii) of each candidate (C, N, P, 3)."""
    us = np.asarray(us, float)
    c = us.shape[0]
    x0 = np.broadcast_to(np.asarray(b.mean, float), (c, 3))
    w = np.zeros((us.shape[1], c, 2))
    obs, rho = real_obstacles(scenario)
    out = np.full(c, np.inf)
    for X, Y in sweep_many(x0, us, w, "additive"):
        d = np.hypot(X[:, :, None] - obs[:, 0], Y[:, :, None] - obs[:, 1]) - rho
        out = np.minimum(out, d.min(axis=(1, 2)))
    return out


# ---------------------------------------------------------------------------------------
# Worlds, beliefs and candidates


def padded(scenario, count=M_OBS):
    """The scenario with its obstacles padded to ``count`` by far-away zero-radius points."""
    obs = np.asarray(scenario.obstacles, float).reshape(-1, 2)
    radii = np.asarray(scenario.obstacle_radii, float)
    far = np.broadcast_to([FAR, -FAR], (count - len(obs), 2))
    dtype = scenario.start.dtype
    return dataclasses.replace(
        scenario,
        obstacles=jnp.asarray(np.concatenate([obs, far]), dtype),
        obstacle_radii=jnp.asarray(np.concatenate([radii, np.zeros(len(far))]), dtype),
    ).traced()


def random_cov(rng, lo=0.05, hi=0.3):
    """A random full 3×3 covariance with standard deviations in [lo, hi]."""
    std = rng.uniform(lo, hi, 3)
    a = rng.standard_normal((3, 3)) + 2 * np.eye(3)
    c = a @ a.T
    corr = c / np.sqrt(np.outer(np.diag(c), np.diag(c)))
    return corr * np.outer(std, std)


def random_belief(rng, scenario):
    mean = np.asarray(scenario.start, float) + rng.normal(0, [0.2, 0.2, 0.1])
    return Belief(jnp.asarray(mean), jnp.asarray(random_cov(rng)))


def random_world(rng):
    """A random point-obstacle world (make_scenario), obstacles between start and goal."""
    start = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
    heading = rng.uniform(-np.pi, np.pi)
    dist = rng.uniform(2.0, 4.0)
    goal = np.array([dist * np.cos(heading), dist * np.sin(heading), rng.uniform(-np.pi, np.pi)])
    m = int(rng.integers(5, POINTS + 1))
    t = rng.uniform(0.2, 0.9, m)
    points = t[:, None] * goal[None, :2] + rng.normal(0, 0.8, (m, 2))
    points = points[np.linalg.norm(points, axis=1) > 0.8]
    return scenarios.make_scenario(
        start,
        goal,
        start_std=[0.1] * 3,
        actuator_std=rng.uniform(0.05, 0.3, 2),
        sensor_std=[0.1] * 3,
        obstacles=points,
        obstacle_radii=rng.uniform(0.0, 0.3, len(points)),
        vehicle_radius=rng.uniform(0.0, 0.3),
        omega_max=rng.uniform(0.7, 1.5),
    )


def paper_worlds(rng):
    worlds = [scenarios.load(n) for n in ("paper-fig4a", "paper-fig4b", "paper-fig5")]
    for name in ("paper-fig4a", "paper-fig4b", "paper-fig5"):
        worlds.append(scenarios.load(name).with_uncertainty(rng.uniform(0.05, 0.3)))
    return worlds


@functools.cache
def cases():
    """Fixed-seed cases ``(belief, padded scenario, controls (BATCH, N, P, 3))``.

    Candidates are real ones from ``planner.evaluate`` (6 paper worlds, 10 random ones, each
    from a random belief). Per world one candidate is drawn from each band of noise-free
    clearance (distance − radii) in units of the start's largest position std, [0, 1),
    [1, 2), [2, 3.5), and one from all valid candidates: near passes, not only hits.
    """
    warm = warm_up()  # the bound's programs compile meanwhile, on the other core
    rng = np.random.default_rng(20240611)
    worlds = paper_worlds(rng) + [random_world(rng) for _ in range(10)]
    out = []
    for world in worlds:
        s = padded(world)
        b = random_belief(rng, s)
        cs, scores = planner.evaluate(b, s, CONFIG)
        valid = np.flatnonzero(np.asarray(cs.valid))
        controls = np.asarray(scores.controls)[valid]
        sigma = np.sqrt(np.linalg.eigvalsh(np.asarray(b.cov)[:2, :2])[-1])
        c = clearance(b, controls, s) / sigma
        pick = []
        for lo, hi in ((0.0, 1.0), (1.0, 2.0), (2.0, 3.5), (-np.inf, np.inf)):
            bin_ = [i for i in np.flatnonzero((c >= lo) & (c < hi)) if i not in pick]
            pick += [int(rng.choice(bin_))] if bin_ else []
        rest = [i for i in rng.permutation(len(valid)) if i not in pick]
        pick += rest[: BATCH - len(pick)]
        out.append((b, s, controls[np.array(pick)]))
    warm.result()
    return out


# ---------------------------------------------------------------------------------------
# Compiled bounds (one program per shape and noise model: N = 3, P = 7, M_OBS obstacles)


def _bound(b, us, s):
    return risk.collision_bound(b, us, DT, s)


single_bound = jax.jit(_bound)
batched_bound = jax.jit(jax.vmap(_bound, in_axes=(None, 0, None)))
disk_bounds = jax.jit(jax.vmap(risk.disk_bound))


def test_the_public_bound_compiles_once_per_shape_and_refuses_bad_static_arguments():
    """``risk.collision_bound`` is jitted: a second call of the same shapes compiles
    nothing, its value is the core's under a jit of one's own, bit for bit, and bad static
    arguments (unhashable ones too) are ValueErrors before anything is compiled."""
    s = world([[1.5, 0.3]])
    us = np.zeros((3, 7, 3))
    us[..., 0], us[..., 2] = 1.0, 1 / 7  # straight ahead past the obstacle
    first = risk.collision_bound(s.belief, us, DT, s)
    core = jax.jit(risk.collision_bound_core)(s.belief, jnp.asarray(us), DT, s)
    np.testing.assert_array_equal(np.asarray(first), np.asarray(core))
    size = risk._collision_bound_jit._cache_size()
    slower = risk.collision_bound(s.belief, us * [0.5, 1.0, 1.0], DT, s)
    assert risk._collision_bound_jit._cache_size() == size
    assert 0 < float(slower) < float(first) < 1
    for bad, match in [
        ({"substeps": [4]}, "substeps"),
        ({"substeps": 2.5}, "substeps"),
        ({"model": ["arc"]}, "model"),
        ({"model": "exact"}, "model"),
    ]:
        with pytest.raises(ValueError, match=match):
            risk.collision_bound(s.belief, us, DT, s, **bad)
    assert risk._collision_bound_jit._cache_size() == size


def with_noise(scenario, noise):
    return dataclasses.replace(scenario, noise_model=noise)


@functools.cache
def warm_up():
    """Compile (by calling) every program of the bound these tests use, in a background
    thread: XLA compiles on one core, so this overlaps with ``planner.evaluate``'s."""
    s = world([[5.0, 5.0]])
    us = np.zeros((BATCH, 3, 7, 3))
    b32 = Belief(s.belief.mean.astype(np.float32), s.belief.cov.astype(np.float32))

    def run():
        batched_bound(s.belief, us, s).block_until_ready()
        batched_bound(s.belief, us, with_noise(s, "proportional")).block_until_ready()
        batched_bound(b32, jnp.asarray(us, np.float32), s.astype(np.float32)).block_until_ready()
        single_bound(s.belief, us[0], s).block_until_ready()

    return ThreadPoolExecutor(1).submit(run)


def pieces(*steps):
    """Controls (3, 7, 3): the given steps (lists of pieces), then braked steps."""
    us = np.zeros((3, 7, 3))
    us[:, 0, 2] = 1.0
    for k, step in enumerate(steps):
        us[k] = 0.0
        us[k, : len(step)] = step
    return us


def world(points, radii=None, std=0.01, noise="additive", **kw):
    """A make_scenario world around the origin, padded to ``M_OBS`` obstacles."""
    s = scenarios.make_scenario(
        [0.0, 0.0, 0.0],
        [3.0, 0.0, 0.0],
        start_std=[std] * 3,
        actuator_std=[std] * 2,
        sensor_std=[std] * 3,
        obstacles=points,
        obstacle_radii=radii,
        noise_model=noise,
        **kw,
    )
    return padded(s)


@functools.cache
def measured(noise):
    """``(bounds, true MC, linearised MC)`` over all :func:`cases` for one noise model."""
    bounds, jobs = [], []
    for j, (b, s, us) in enumerate(cases()):
        s = with_noise(s, noise)
        bounds.extend(np.asarray(batched_bound(b, us, s)).tolist())
        jobs += [(b, u, s, 1000 * j + i) for i, u in enumerate(us)]
    with ThreadPoolExecutor(2) as pool:  # NumPy releases the GIL: both cores
        mc = list(pool.map(lambda a: mc_collision(*a[:3], seed=a[3]), jobs))
        lin = list(pool.map(lambda a: mc_collision(*a[:3], seed=a[3], linear=True), jobs))
    return np.array(bounds), np.array(mc), np.array(lin)


def band(p, n=N_MC):
    """Three binomial standard deviations of a Monte Carlo estimate ``p`` from ``n`` draws."""
    return 3 * np.sqrt(p * (1 - p) / n)


# ---------------------------------------------------------------------------------------
# The reference itself


@pytest.mark.parametrize("noise", ["additive", "proportional"])
def test_reference_motion_matches_dynamics(noise):
    """The NumPy reference is the true system: its positions at every checked instant equal
    ``dynamics.step`` of the truncated noisy pieces; the fast and the per-sample sweeps agree;
    and the covariance of its linearisation is the EKF's (``belief.rollout``)."""
    b, s, us = cases()[0]
    u = np.asarray(us[0])
    rng = np.random.default_rng(3)
    x0 = np.asarray(b.mean) + rng.normal(0, 0.2, (4, 3))
    w = rng.normal(0, 0.2, (3, 4, 2))
    fast = list(sweep(x0, u, w, noise))
    many = list(sweep_many(x0, u[None], w, noise))
    for (x1, y1), (x2, y2) in zip(fast, many, strict=True):
        np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(y1, y2, rtol=0, atol=1e-12)

    instants = np.arange(1, PER_STEP + 1) / PER_STEP
    at = jax.jit(
        jax.vmap(
            lambda x, p, t: jaxnav.dynamics.step(x, jaxnav.dynamics.truncate(p, t), DT),
            in_axes=(None, None, 0),
        )
    )
    gv, gw = np_gains(u, noise)
    for j in range(len(x0)):
        x = x0[j]
        for k in range(3):
            noisy = u[k].copy()
            noisy[:, 0] += gv[k] * w[k, j, 0]
            noisy[:, 1] += gw[k] * w[k, j, 1]
            poses = np.asarray(at(jnp.asarray(x), jnp.asarray(noisy), jnp.asarray(instants)))
            np.testing.assert_allclose(fast[k + 1][0][j], poses[:, 0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(fast[k + 1][1][j], poses[:, 1], rtol=0, atol=1e-9)
            x = poses[-1]

    # the linearisation's covariance at each step end is the EKF's
    z_cov = np.zeros((9, 9))
    z_cov[:3, :3] = np.asarray(b.cov)
    for k in range(3):
        z_cov[3 + 2 * k : 5 + 2 * k, 3 + 2 * k : 5 + 2 * k] = np.asarray(s.Q)
    ekf = jaxnav.belief.rollout(b, jnp.asarray(u), DT, s.Q, "arc", noise)
    blocks = list(position_jacobians(np.asarray(b.mean), u, noise))
    for k in range(3):
        _, _, jx, jy = blocks[k + 1]
        jac = np.stack([jx[:, -1], jy[:, -1]])
        np.testing.assert_allclose(jac @ z_cov @ jac.T, ekf.cov[k, :2, :2], rtol=0, atol=1e-7)


# ---------------------------------------------------------------------------------------
# 1, 7: the bound against the Monte Carlo on realistic cases, both noise models


@pytest.mark.parametrize("noise", ["additive", "proportional"])
def test_bound_dominates_monte_carlo(noise):
    """On real planner candidates from random beliefs, the bound is ≥ the collision
    probability of its own model (the linearised system, whose marginals are the EKF's) and
    of the true nonlinear system, each up to a one-sided 3σ binomial band."""
    bounds, mc, lin = measured(noise)
    assert np.all(np.isfinite(bounds)) and np.all((bounds >= 0) & (bounds <= 1))
    for name, ref in (("linearised", lin), ("true", mc)):
        bad = np.flatnonzero(bounds < ref - band(ref))
        assert bad.size == 0, [(name, int(i), bounds[i], ref[i]) for i in bad]
    assert np.sum(mc >= MC_FLOOR) >= 30  # enough cases with something to bound
    assert np.sum((mc >= MC_FLOOR) & (mc < 0.1)) >= 10  # ... and not only near-certain hits


def ratio_summary(bounds, ref):
    sel = ref >= MC_FLOOR
    ratio = bounds[sel] / ref[sel]
    within = bounds[sel] <= 10 * ref[sel] + 0.01
    q50, q90 = np.quantile(ratio, [0.5, 0.9])
    text = (
        f"{sel.sum()} cases: bound/MC median {q50:.1f}, 90% {q90:.1f}, max {ratio.max():.1f}, "
        f"min {ratio.min():.2f}; within 10·MC + 0.01: {within.mean():.0%}"
    )
    return text, within.mean()


@pytest.mark.parametrize("noise", ["additive", "proportional"])
def test_bound_is_within_ten_times_monte_carlo(noise):
    """On realistic cases the bound is not vacuous: for ≥ 80 % of those with MC ≥ 0.002 it
    is ≤ 10·MC + 0.01 (the ratios are printed with ``-s``; measured at the default
    risk.SUBSTEPS = 4: 82 % for both noise models, 78 % before the union over windows
    counted entries instead of every window)."""
    bounds, mc, lin = measured(noise)
    text, within = ratio_summary(bounds, mc)
    print(f"\n[{noise}] true system, {text}")
    print(f"[{noise}] linearised system, {ratio_summary(bounds, lin)[0]}")
    small = (mc >= MC_FLOOR) & (mc < 0.1)
    print(f"[{noise}] MC in [{MC_FLOOR}, 0.1): {ratio_summary(bounds[small], mc[small])[0]}")
    assert within >= 0.8


@pytest.mark.xfail(
    strict=True,
    reason="the bound is computed from the EKF Gaussian: with a 0.3 rad heading std and an S "
    "curve the true collision probability is 1.5e-3 (1e6 draws: 1.46e-3 ± 4e-5; the instant "
    "t = 3 s alone has 1.1e-3) while the bound is 1.5e-9",
)
def test_bound_covers_the_nonlinear_heading_tail():
    """The bound covers the true system's heading tail. Fails today (a minimal case): a large
    heading std bends the reachable set into a banana whose tail the EKF's Gaussian misses,
    so no bound built from the EKF belief alone can dominate the true probability there."""
    s = world([[-1.25, -1.75]], [0.2], vehicle_radius=0.1)
    s = dataclasses.replace(s, Q=jnp.diag(jnp.array([0.1, 0.2]) ** 2))
    b = Belief(jnp.zeros(3), jnp.diag(jnp.array([0.1, 0.1, 0.3]) ** 2))
    us = pieces([(-1.0, -1.0, 1.0)], [(-1.0, 1.0, 1.0)], [(-1.0, 1.0, 1.0)])
    bound = float(single_bound(b, us, s))
    mc = mc_collision(b, us, s, n=20000, seed=5)
    assert mc > 5e-4  # the reference does see the tail
    assert bound >= mc - band(mc, 20000)


def bivariate_entry(t, t_prev, r):
    """``P(g ≥ t, g' < t')`` for standard normals of correlation r, by quadrature of
    ``∫_{y < t'} φ(y) Φ̄((t − r y)/√(1 − r²)) dy`` (SciPy's adaptive quad, its own error
    estimate ≤ 1e-13; the integrand in plain floats, ``Φ̄`` from ``math.erfc``)."""
    from scipy import integrate

    scale = 1 / math.sqrt(2 * (1 - r * r))

    def integrand(y):
        return math.exp(-0.5 * y * y) * math.erfc((t - r * y) * scale)

    value, err = integrate.quad(integrand, -np.inf, t_prev, epsabs=1e-15, epsrel=1e-10, limit=200)
    value, err = value / (2 * math.sqrt(2 * math.pi)), err / (2 * math.sqrt(2 * math.pi))
    assert err <= 1e-13 + 1e-9 * value
    return value


@functools.cache
def entry_cases():
    """300 random ``(t, t', r)`` with correlations from 0.3 to 1 − 1e-6, and their exact
    probabilities (:func:`bivariate_entry`), shared by both dtypes' tests."""
    rng = np.random.default_rng(4)
    t_prev = rng.uniform(0.05, 5.0, 300)
    t = t_prev + rng.normal(0, 0.3, 300)
    r = 1 - 10.0 ** rng.uniform(-6, np.log10(0.7), 300)
    exact = np.array([bivariate_entry(*a) for a in zip(t, t_prev, r, strict=True)])
    return t, t_prev, r, exact


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_entry_bound_dominates_the_bivariate_normal(dtype):
    """The closed-form bound on entering a window's half-plane without having been in the
    previous one is ≥ the exact probability (quadrature) for correlations from 0.3 to
    1 − 1e-6, and near it where windows are alike: within 1.1× once r ≥ 0.99 and the
    thresholds are 1 to 4 apart by at most 0.2; ``Φ̄(t)`` (Boole's) where it does not apply."""
    t, t_prev, r, exact = entry_cases()
    got = np.asarray(
        jax.jit(risk._entry_bound)(*(jnp.asarray(a, dtype) for a in (t, t_prev, r))), float
    )
    slack = 1e-12 if dtype == np.float64 else 1e-6 * np.maximum(exact, 1e-30) + 1e-12
    assert np.all(got >= exact - slack), np.flatnonzero(got < exact - slack)
    assert np.all(got <= stats_sf(t) * (1 + 1e-5) + 1e-30)
    alike = (r >= 0.99) & (t_prev >= 1) & (t_prev <= 4) & (np.abs(t - t_prev) <= 0.2)
    alike &= exact >= 1e-12  # (far smaller ones differ in relative terms, not in any sum)
    assert alike.sum() >= 20
    assert np.all(got[alike] <= 1.1 * exact[alike]), np.max(got[alike] / exact[alike])
    # t' ≤ 0 (the previous half-plane held the mean) and r ≤ 0: Boole's term
    boole = np.asarray(
        risk._entry_bound(jnp.array([1.0, 1.0]), jnp.array([-0.5, 1.0]), jnp.array([0.9, -0.2]))
    )
    np.testing.assert_allclose(boole, stats_sf(np.array([1.0, 1.0])), rtol=1e-6)


def stats_sf(t):
    from scipy import stats

    return stats.norm.sf(t)


def test_entries_count_a_repeated_pass_once_and_independent_ones_each():
    """The union over windows: twelve windows with the same half-plane and a correlation of
    1 count it once; uncorrelated windows (r = 0) count each (Boole); a window after an
    uncounted (braked) one counts in full."""
    n, t0 = 12, 2.0
    t = jnp.full((n, 1), t0)
    inside = jnp.zeros((n, 1), bool)
    u = (jnp.ones((n, 1)), jnp.zeros((n, 1)))
    same = jnp.broadcast_to(jnp.eye(2), (n, 2, 2))  # Cov(p_i, p_{i-1}) = I: r = 1
    counts = jnp.ones(n)
    once = float(risk._entries(t, inside, u, counts, same)[0])
    p = float(stats_sf(t0))
    assert p <= once <= 1.01 * p
    each = float(risk._entries(t, inside, u, counts, jnp.zeros((n, 2, 2)))[0])
    np.testing.assert_allclose(each, n * p, rtol=1e-6)
    gap = counts.at[5].set(0.0)  # window 5 braked: window 6 starts a new run
    twice = float(risk._entries(t, inside, u, gap, same)[0])
    assert 2 * p <= twice <= 2.02 * p


def test_window_cross_covariances_match_the_linearised_motion():
    """``Cov(p_i, p_{i−1})`` of consecutive window midpoints, within a step and across a
    step's end, equals that of the reference's linearisation (central differences of the
    true motion in the start error and each step's velocity error)."""
    k = risk.SUBSTEPS
    for b, s, us in cases()[:4]:
        u = np.asarray(us[0], float)
        ends = jaxnav.belief.rollout(b, jnp.asarray(u), DT, s.Q, "arc", s.noise_model)
        starts = jax.tree.map(lambda a, e: jnp.concatenate([a[None], e[:-1]]), b, ends)
        _, _, cross = risk._windows(jnp.asarray(u), starts, DT, s.Q, "arc", s.noise_model, k)
        blocks = list(position_jacobians(np.asarray(b.mean, float), u, s.noise_model, 2 * k))
        jac = np.concatenate(
            [np.stack([jx[:, 0::2], jy[:, 0::2]]).transpose(2, 0, 1) for _, _, jx, jy in blocks[1:]]
        )  # (N K, 2, D): the midpoints' Jacobians
        dim = jac.shape[-1]
        z_cov = np.zeros((dim, dim))
        z_cov[:3, :3] = np.asarray(b.cov)
        for j in range(u.shape[0]):
            z_cov[3 + 2 * j : 5 + 2 * j, 3 + 2 * j : 5 + 2 * j] = np.asarray(s.Q)
        want = jac[1:] @ z_cov @ jac[:-1].transpose(0, 2, 1)
        np.testing.assert_allclose(np.asarray(cross)[1:], want, rtol=0, atol=1e-7)
        assert np.all(np.asarray(cross)[0] == 0)


def test_predict_within_jacobians_give_its_covariances_and_refuse_a_non_bool():
    """The Jacobians ``predict_within`` returns reproduce its covariances, ``F P Fᵀ + G Q Gᵀ``
    at every level, and its means move along ``F``'s displacement column; a non-bool
    ``jacobians`` is a ValueError naming it."""
    b, s, us = cases()[1]
    pieces = jnp.asarray(us[0][0])
    levels = jnp.array([0.1, 0.5, 0.9, 1.0])
    within, F, G = jaxnav.belief.predict_within(b, pieces, levels, DT, s.Q, jacobians=True)
    plain = jaxnav.belief.predict_within(b, pieces, levels, DT, s.Q)
    np.testing.assert_array_equal(np.asarray(within.cov), np.asarray(plain.cov))
    want = F @ b.cov @ jnp.swapaxes(F, 1, 2) + G @ s.Q @ jnp.swapaxes(G, 1, 2)
    np.testing.assert_allclose(np.asarray(within.cov), np.asarray(want), rtol=1e-12, atol=1e-15)
    moved = np.asarray(within.mean) - np.asarray(b.mean)[None, :]
    np.testing.assert_allclose(np.asarray(F[:, 0, 2]), -moved[:, 1], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(F[:, 1, 2]), moved[:, 0], rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="jacobians"):
        jaxnav.belief.predict_within(b, pieces, levels, DT, s.Q, jacobians=1)


def test_window_cross_covariances_after_an_expected_update():
    """Across a step's end that the planner assumes measured (``risk_updates``), the error
    restarts as ``(I − K)`` times the prior one: a sensor far noisier than the belief leaves
    the open-loop cross-covariance, a perfect one leaves none (consecutive windows across
    that end independent); within a step nothing changes."""
    k = risk.SUBSTEPS
    b, s, us = cases()[0]
    u = jnp.asarray(us[0])
    Q = s.Q

    def cross(R):
        ends = jaxnav.belief.rollout(b, u, DT, Q, "arc", s.noise_model, R=R)
        starts = jax.tree.map(lambda a, e: jnp.concatenate([a[None], e[:-1]]), b, ends)
        return np.asarray(risk._windows(u, starts, DT, Q, "arc", s.noise_model, k)[2])

    open_loop = cross(None)
    blind = cross(1e8 * jnp.eye(3))
    perfect = cross(1e-10 * jnp.eye(3))
    boundaries = [k * n for n in range(1, u.shape[0])]
    assert np.all(np.abs(open_loop[boundaries]) > 1e-4)  # correlated without an update
    np.testing.assert_allclose(blind[boundaries], open_loop[boundaries], rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(perfect[boundaries], 0.0, atol=1e-8)
    np.testing.assert_allclose(perfect[1:k], open_loop[1:k], rtol=1e-12)  # step 1 unchanged


# ---------------------------------------------------------------------------------------
# 2: one Gaussian against one disk


def random_disk_case(rng, kind, elongation=(-8, -3)):
    """``(mean (2,), cov (2, 2), centre (2,), radius)`` of one of four kinds; ``elongation``:
    the range of log10(minor std / major std) of the elongated kind."""
    angle = rng.uniform(0, np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    major = rng.uniform(0.05, 1.0)
    minor = major * rng.uniform(0.2, 1.0)
    mean = rng.normal(0, 1, 2)
    direction = rot @ np.array([1.0, 0.0]) if rng.uniform() < 0.5 else rng.normal(0, 1, 2)
    direction /= np.linalg.norm(direction)
    radius = rng.uniform(0.0, 1.0) * major
    distance = rng.uniform(0.0, 4.0) * major
    if kind == "elongated":  # std ratio 1e-3 to 1e-8, the disk on or off the major axis
        minor = major * 10.0 ** rng.uniform(*elongation)
    elif kind == "tiny":  # stds 1e-6 to 1e-3, the mean within a few of them of the disk
        major *= 10.0 ** rng.uniform(-6, -3) / major
        minor = major * rng.uniform(0.2, 1.0)
        radius = rng.uniform(0.05, 0.5)
        distance = max(radius + rng.normal(0, 2) * major, 0.0)
    elif kind == "inside":
        radius = rng.uniform(0.05, 0.8)
        distance = rng.uniform(0.0, 1.0) * radius
    cov = rot @ np.diag([major**2, minor**2]) @ rot.T
    return mean, cov, mean + distance * direction, radius


def mc_disk(mean, cov, centre, radius, z):
    """Monte Carlo of ``P(‖p − centre‖ ≤ radius)``, ``p ~ N(mean, cov)``, on draws ``z``."""
    out = np.empty(len(mean))
    for i in range(len(mean)):
        p = mean[i] + z @ np_sqrtm(cov[i]).T
        out[i] = np.mean(np.sum((p - centre[i]) ** 2, axis=1) <= radius[i] ** 2)
    return out


DISK_KINDS = ("general", "elongated", "tiny", "inside")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_disk_bound_dominates_monte_carlo(dtype):
    """``disk_bound`` (jit, as inside ``collision_bound``) ≥ a Monte Carlo of P(‖p − c‖ ≤ r)
    (up to a 3σ band) over random Gaussians, very elongated, tiny and with the mean inside the
    disk; in [0, 1], finite, of the input's dtype. The reference uses the inputs as rounded
    to ``dtype``."""
    rng = np.random.default_rng(11)
    # float32 resolves a variance ratio down to ~1e-7 (its eps): elongation to 1e-3 in std
    elongation = (-3, -2) if dtype == np.float32 else (-8, -3)
    cases_ = [random_disk_case(rng, DISK_KINDS[i % 4], elongation) for i in range(400)]
    mean, cov, centre, radius = (np.array([c[j] for c in cases_]).astype(dtype) for j in range(4))
    got = disk_bounds(jnp.asarray(mean), jnp.asarray(cov), jnp.asarray(centre), jnp.asarray(radius))
    assert got.dtype == dtype
    got = np.asarray(got, float)
    assert np.all(np.isfinite(got)) and np.all((got >= 0) & (got <= 1))
    n = 20000
    z = np.random.default_rng(12).standard_normal((n, 2))
    ref = mc_disk(*(a.astype(float) for a in (mean, cov, centre, radius)), z)
    bad = np.flatnonzero(got < ref - band(ref, n))
    assert bad.size == 0, [(DISK_KINDS[i % 4], got[i], ref[i], cases_[i]) for i in bad]
    assert np.sum(ref > 0.01) > 100 and np.sum((ref > 0) & (ref < 0.5)) > 50


@pytest.mark.xfail(
    strict=True,
    reason="float32 near-singular covariance (std ratio 8.6e-5): det = sxx·syy − sxy² cancels "
    "to 0 and the bound is 0 while the true probability is 0.0140 (float64 bound 0.0165; "
    "under jit the float32 result here is 1)",
)
def test_disk_bound_float32_near_singular():
    """A float32 covariance whose variance ratio is below float32's eps: the bound must still
    cover the probability (minimal case of a precision failure, eager evaluation)."""
    mean = np.array([0.05724462494254112, -0.6367143392562866], np.float32)
    cov = np.array(
        [[0.0867445170879364, -0.09861773252487183], [-0.09861773252487183, 0.11211610585451126]],
        np.float32,
    )
    centre = np.array([-0.8338527679443359, 0.3763526380062103], np.float32)
    radius = np.float32(0.3706115186214447)
    got = float(risk.disk_bound(*(jnp.asarray(a) for a in (mean, cov, centre, radius))))
    n = 100000
    z = np.random.default_rng(13).standard_normal((n, 2))
    ref = mc_disk(*(np.asarray(a, float)[None] for a in (mean, cov, centre, radius)), z)[0]
    assert ref > 0.01
    assert got >= ref - band(ref, n)


def test_disk_bound_degenerate_inputs():
    """Point masses, singular and huge covariances, zero radii: finite, in [0, 1], exact
    where the answer is certain, in both dtypes."""
    cases_ = [  # (mean, cov, centre, radius, expected or None)
        ([0.0, 0.0], [[0.0, 0.0], [0.0, 0.0]], [0.0, 0.0], 0.5, 1.0),  # a point inside
        ([0.0, 0.0], [[1.0, 0.0], [0.0, 0.0]], [0.0, 2.0], 0.5, 0.0),  # a line missing the disk
        ([0.0, 0.0], [[1.0, 0.0], [0.0, 0.0]], [2.0, 0.0], 0.5, None),  # a line through it
        ([0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]], [0.0, 0.0], 0.0, 0.0),  # zero radius at the mean
        ([0.0, 0.0], [[1e6, 0.0], [0.0, 1e6]], [0.0, 0.0], 0.1, None),  # huge covariance
        ([0.0, 0.0], [[1e-30, 0.0], [0.0, 1e-30]], [1e-3, 0.0], 0.0, 0.0),  # tiny, outside
        ([3.0, 4.0], [[1e-30, 0.0], [0.0, 1e-30]], [3.0, 4.0], 1e-3, 1.0),  # tiny, inside
    ]
    for dtype in (np.float32, np.float64):
        args = [np.array([c[j] for c in cases_], dtype) for j in range(4)]
        got = disk_bounds(*(jnp.asarray(a) for a in args))
        assert got.dtype == dtype
        got = np.asarray(got, float)
        assert np.all(np.isfinite(got)) and np.all((got >= 0) & (got <= 1)), got
        for g, c in zip(got, cases_, strict=True):
            if c[4] is not None:
                assert g == c[4], (dtype, c, g)
        assert got[2] >= 0.06  # P(|x − 2| <= 0.5) for x ~ N(0, 1) is 0.06: the bound covers it
        assert got[4] >= 0.1**2 / (2 * 1e6)  # ≥ the probability ~ r² / 2σ²


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_disk_bound_point_mass_outside_is_zero(dtype):
    """A point mass outside the disk has probability 0 and its bound is 0."""
    args = [np.asarray(a, dtype) for a in ([0.0, 0.0], np.zeros((2, 2)), [1.0, 0.0], 0.5)]
    assert float(risk.disk_bound(*(jnp.asarray(a) for a in args))) == 0.0


# ---------------------------------------------------------------------------------------
# 3: a wall crossed between step ends


WALL = np.stack([np.full(POINTS, 0.5), np.linspace(-0.925, 0.925, POINTS)], axis=1)


def test_wall_crossed_within_a_step_is_seen():
    """A 1-m straight step through a dense wall at x = 0.5 (both step ends clear of it by far
    more than the radii) gives a bound ≈ 1, as does the Monte Carlo, although the step-end
    beliefs alone see nothing; a slow step that ends at 0.3 m has a small bound."""
    s = world(WALL, vehicle_radius=0.1)
    b = s.belief
    cross = pieces([(1.0, 0.0, 1.0)])
    assert float(single_bound(b, cross, s)) >= 0.99
    assert mc_collision(b, cross, s, n=2000) == 1.0
    ends = jaxnav.belief.rollout(b, jnp.asarray(cross), DT, s.Q)
    rho = jnp.full(M_OBS, 0.1)
    at_ends = [
        disk_bounds(
            jnp.broadcast_to(m[:2], (M_OBS, 2)),
            jnp.broadcast_to(c[:2, :2], (M_OBS, 2, 2)),
            s.obstacles,
            rho,
        )
        for m, c in [(b.mean, b.cov), *zip(ends.mean, ends.cov, strict=True)]
    ]
    assert float(jnp.sum(jnp.stack(at_ends))) < 1e-6  # what a step-end check would report

    slow = pieces([(0.3, 0.0, 1.0)])
    assert float(single_bound(b, slow, s)) < 1e-6
    assert mc_collision(b, slow, s, n=2000) == 0.0


def test_abrupt_stop_before_a_wall_is_safe():
    """Braking 0.2 m in front of a wall (10 σ of clearance) is not counted as a collision."""
    s = world(WALL, vehicle_radius=0.1)
    stop = pieces([(1.0, 0.0, 0.3), (0.0, 0.0, 0.7)])
    assert mc_collision(s.belief, stop, s, n=2000) == 0.0
    assert float(single_bound(s.belief, stop, s)) < 0.01


# ---------------------------------------------------------------------------------------
# 3b: walls and polygons (one program: one wall and one quadrilateral beside the points)

FAR_SQUARE = [[FAR, -FAR], [FAR + 1, -FAR], [FAR + 1, 1 - FAR], [FAR, 1 - FAR]]


def wall_world(segment, radius, polygon=FAR_SQUARE, std=0.01, **kw):
    """:func:`world` without points, with one wall and one polygon (far away by default)."""
    return world([], segments=[segment], segment_radius=radius, polygons=[polygon], std=std, **kw)


def test_wall_bound_dominates_monte_carlo_at_one_instant():
    """A braked candidate counts the current pose only: the bound of a Gaussian against a
    capsule (random covariances, elongated ones included; walls at random distances and
    angles) against 20,000 draws. The ratios (bound / MC) are printed with ``-s``."""
    rng = np.random.default_rng(7)
    braked = jnp.asarray(pieces([(0.0, 0.0, 1.0)], [(0.0, 0.0, 1.0)], [(0.0, 0.0, 1.0)]))
    n, ratios, seen = 20000, [], 0
    for case in range(40):
        cov = random_cov(rng, 0.05, 0.3)
        if case % 4 == 0:  # elongated: a minor std 1/30 of the major one
            w, v = np.linalg.eigh(cov[:2, :2])
            cov[:2, :2] = v @ np.diag([w[1] / 900, w[1]]) @ v.T
        centre = rng.uniform(-1, 1, 2) * 0.6
        half = rng.uniform(0.0, 1.5) * np.array([np.cos(a := rng.uniform(0, np.pi)), np.sin(a)])
        seg = np.concatenate([centre - half, centre + half])
        s = wall_world(seg, rng.uniform(0.0, 0.2), vehicle_radius=0.1)
        b = Belief(jnp.zeros(3), jnp.asarray(cov))
        bound = float(single_bound(b, braked, s))
        draws = rng.multivariate_normal(np.zeros(2), cov[:2, :2], n)
        dist = segment_distance(draws[:, :1], draws[:, 1:], seg)[:, 0]
        mc = float(np.mean(dist < float(s.segment_radii[0]) + 0.1))
        assert bound >= mc - band(mc, n), (case, bound, mc)
        if mc >= MC_FLOOR:
            seen += 1
            ratios.append(bound / mc)
    assert seen >= 15
    print(
        f"\nwall, one instant: {seen} cases, bound/MC median {np.median(ratios):.2f}, "
        f"max {np.max(ratios):.2f}"
    )


def test_walls_and_polygons_crossed_within_a_step_are_seen():
    """A 1-m step through a wall at x = 0.5, or into a polygon's corner, gives a bound ≈ 1,
    as does the Monte Carlo; a slow step that stops short of them gives ≈ 0 in both."""
    cross, slow = pieces([(1.0, 0.0, 1.0)]), pieces([(0.3, 0.0, 1.0)])
    wall = wall_world([0.5, -1.0, 0.5, 1.0], 0.02, vehicle_radius=0.1)
    square = wall_world(
        [FAR, FAR, FAR, FAR], 0.0, [[0.6, -0.2], [1.4, -0.2], [1.4, 0.2], [0.6, 0.2]]
    )
    for s in (wall, square):
        assert float(single_bound(s.belief, cross, s)) >= 0.99
        assert mc_collision(s.belief, cross, s, n=500) == 1.0
        assert float(single_bound(s.belief, slow, s)) < 1e-6
        assert mc_collision(s.belief, slow, s, n=500) == 0.0


def test_a_mean_inside_a_polygon_is_a_certain_collision():
    """The polygon's edges are far (2 m) from a mean deep inside it: the bound is 1 anyway."""
    s = wall_world([FAR, FAR, FAR, FAR], 0.0, [[-2, -2], [2, -2], [2, 2], [-2, 2]])
    assert float(single_bound(s.belief, pieces(), s)) == 1.0


def test_wall_bound_dominates_the_swept_monte_carlo():
    """Arcs and straights passing a wall's end and a polygon's corner at σ = 0.1: the bound
    over the horizon against the true system's Monte Carlo."""
    s = wall_world(
        [1.5, 0.35, 1.5, 3.0],
        0.05,
        [[1.0, -0.9], [2.2, -0.9], [2.2, -0.35]],
        std=0.1,
        vehicle_radius=0.1,
    )
    b = s.belief
    moves = [
        pieces([(1.0, 0.0, 1.0)], [(1.0, 0.0, 1.0)], [(1.0, 0.0, 1.0)]),
        pieces([(1.0, 0.2, 1.0)], [(1.0, 0.2, 1.0)], [(1.0, 0.0, 1.0)]),
        pieces([(1.0, -0.2, 1.0)], [(1.0, -0.1, 1.0)], [(1.0, 0.0, 1.0)]),
        pieces([(0.8, 0.1, 1.0)], [(0.8, -0.3, 1.0)], [(0.8, 0.0, 1.0)]),
    ]
    seen = 0
    for k, us in enumerate(moves):
        bound = float(single_bound(b, us, s))
        mc = mc_collision(b, us, s, n=4000, seed=k)
        assert bound >= mc - band(mc, 4000), (k, bound, mc)
        seen += mc >= MC_FLOOR
    assert seen >= 2


# ---------------------------------------------------------------------------------------
# 4: no obstacles, certain collision, monotonicity


def test_no_obstacles_gives_zero():
    """Without obstacles the bound is exactly 0, in the belief's dtype."""
    b, _, us = cases()[0]
    s = scenarios.make_scenario(
        [0.0, 0.0, 0.0],
        [3.0, 0.0, 0.0],
        start_std=[0.3] * 3,
        actuator_std=[0.3] * 2,
        sensor_std=[0.1] * 3,
    )
    for dtype in (np.float32, np.float64):
        bd = Belief(b.mean.astype(dtype), b.cov.astype(dtype))
        got = risk.collision_bound(bd, jnp.asarray(us[0], dtype), DT, s.astype(dtype))
        assert got.dtype == dtype and float(got) == 0.0


def test_certain_collision_gives_one():
    """The mean inside a big obstacle with a small covariance: ≥ 0.999; many obstacles whose
    terms sum past 1: clipped to exactly 1."""
    us = pieces([(1.0, 0.0, 1.0)], [(1.0, 0.0, 1.0)], [(1.0, 0.0, 1.0)])
    s = world([[0.0, 0.0]], [1.0], std=0.01)
    got = float(single_bound(s.belief, us, s))
    assert 0.999 <= got <= 1.0
    crowd = world(
        np.stack([np.linspace(0, 3, POINTS), np.full(POINTS, 0.05)], 1),
        std=0.05,
        vehicle_radius=0.1,
    )
    assert float(single_bound(crowd.belief, us, crowd)) == 1.0


@jax.jit
def window_covs(b, us, Q):
    """Position covariances (N K, 2, 2) at the bound's window midpoints."""
    ends = jaxnav.belief.rollout(b, us, DT, Q)
    starts = jax.tree.map(lambda a, e: jnp.concatenate([a[None], e[:-1]]), b, ends)
    return risk.window_beliefs(us, starts, DT, Q)[0].cov[:, :2, :2]


def test_monotone_in_uncertainty_where_it_should_be():
    """Scaling the start covariance and Q by c² never lowers the bound while every (window,
    obstacle) pair is ≥ 1.5 σ away from the inflated disk; nearer than that, neither the
    bound nor the true probability is monotone (a small disk at the mean)."""
    # Why this regime: each window's bound is min(Φ̄(t), e^{−t²/2} ρ²/(2√det S)) with the
    # half-plane distance t ∝ 1/c and √det S ∝ c² (covariances are linear in (P₀, Q)). The
    # half-plane term grows with c; the density term ∝ c⁻² e^{−t₀²/2c²} grows iff t ≥ √2;
    # the inflation grows with c too; the entries' bound φ(t')/t' (…) has the correlations
    # fixed (scaling leaves them) and grows as t, t' fall. So t ≥ 1.5 > √2 everywhere ⇒
    # non-decreasing in c.
    us = pieces([(1.0, 0.0, 1.0)], [(1.0, 0.0, 1.0)], [(1.0, 0.0, 1.0)])
    k = risk.SUBSTEPS
    bounds, regime = [], []
    for std in np.geomspace(0.03, 0.3, 12):
        s = world([[1.5, 1.5]], [0.1], std=std, vehicle_radius=0.1)
        bounds.append(float(single_bound(s.belief, us, s)))
        sigma = np.sqrt(np.max(np.linalg.eigvalsh(np.asarray(window_covs(s.belief, us, s.Q)))))
        inflation = (1.0 + 3 * std) * DT / (2 * k)  # v̄Δ/2 of the module doc
        regime.append((1.5 - 0.2 - inflation) / sigma >= 1.5)
    bounds, regime = np.array(bounds), np.array(regime)
    inside = bounds[regime]
    assert len(inside) >= 8 and inside[0] < 1e-20 and inside[-1] > 1e-4  # a wide range
    assert np.all(np.diff(inside) >= 0), inside

    # a braked vehicle on top of a small disk: P = 1 − exp(−ρ²/2σ²) falls as σ grows
    braked = pieces()
    small = []
    for std in (0.1, 0.2, 0.4):
        s = world([[0.0, 0.0]], [0.05], std=std)
        truth = 1 - np.exp(-(0.05**2) / (2 * std**2))
        small.append((float(single_bound(s.belief, braked, s)), truth))
    small = np.array(small)
    assert np.all(np.diff(small, axis=0) < 0) and np.all(small[:, 0] >= small[:, 1])


# ---------------------------------------------------------------------------------------
# 5: dtypes and vmap


def test_float32_agrees_with_float64_and_vmap_with_a_loop():
    """On real candidates: float32 inputs give a float32 bound within 1e-3 (relative) or
    1e-6 (absolute) of float64's; the vmapped bound equals a Python loop over candidates."""
    b64, b32, looped, batched = [], [], [], []
    for b, s, us in cases()[:8]:
        batch = batched_bound(b, us, s)
        batched.append(np.asarray(batch))
        looped.append([float(single_bound(b, u, s)) for u in us])
        bf = Belief(b.mean.astype(np.float32), b.cov.astype(np.float32))
        got = batched_bound(bf, jnp.asarray(us, np.float32), s.astype(np.float32))
        assert got.dtype == np.float32
        b32.append(np.asarray(got, float))
        b64.append(np.asarray(batch))
    b64, b32 = np.concatenate(b64), np.concatenate(b32)
    assert np.sum((b64 > 1e-3) & (b64 < 0.9)) >= 5  # values that test the agreement
    err = np.abs(b32 - b64)
    assert np.all((err <= 1e-3 * b64) | (err <= 1e-6)), np.stack([b64, b32], 1)[err > 1e-6]
    np.testing.assert_allclose(
        np.concatenate(batched), np.concatenate(looped), rtol=1e-9, atol=1e-300
    )


# ---------------------------------------------------------------------------------------
# 6, 7: a braked vehicle counts its pose once


@pytest.mark.parametrize("noise", ["additive", "proportional"])
def test_braked_vehicle_counts_the_current_pose_once(noise):
    """Zero twist over the whole horizon (in one piece per step or split in several) gives
    exactly the bound of the current belief at one instant (``disk_bound`` summed over
    obstacles, no inflation), not N·K times it; and it covers the Monte Carlo."""
    rng = np.random.default_rng(17)
    angle = rng.uniform(0, 2 * np.pi, 6)
    points = rng.uniform(0.3, 0.7, 6)[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
    radii = rng.uniform(0.0, 0.2, 6)
    s = world(points, radii, std=0.15, noise=noise, vehicle_radius=0.1)
    b = Belief(s.belief.mean, jnp.asarray(random_cov(rng, 0.1, 0.2)))
    rho = s.obstacle_radii + s.vehicle_radius
    once = float(
        jnp.sum(
            disk_bounds(
                jnp.broadcast_to(b.mean[:2], (M_OBS, 2)),
                jnp.broadcast_to(b.cov[:2, :2], (M_OBS, 2, 2)),
                s.obstacles,
                rho,
            )
        )
    )
    assert 0.05 < once < 0.5  # not clipped, not negligible
    split = [(0.0, 0.0, 0.25), (0.0, 0.0, 0.5), (0.0, 0.0, 0.25)]
    braked = np.stack(
        [pieces(), pieces(split, split, split), pieces([(0.0, 0.0, 1.0)], split), pieces(split)]
    )
    got = np.asarray(batched_bound(b, braked, s))  # the program of the Monte Carlo tests
    np.testing.assert_allclose(got, once, rtol=1e-12)
    mc = mc_collision(b, pieces(), s, n=N_MC)
    assert mc > 0.01 and once >= mc - band(mc)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(us=np.zeros((3, 7))), "us"),
        (dict(us=np.zeros((0, 7, 3))), "us"),
        (dict(b=Belief(np.zeros(2), np.eye(2))), "b"),
        (dict(b=(np.zeros(3), np.eye(3))), "b"),
        (dict(substeps=0), "substeps"),
        (dict(substeps=True), "substeps"),
    ],
    ids=["us-2d", "us-empty", "b-shape", "b-type", "substeps-0", "substeps-bool"],
)
def test_bad_input_is_a_value_error_naming_it(change, match):
    s = world([[1.0, 0.0]], [0.1])
    args = dict(b=s.belief, us=np.zeros((3, 7, 3)), substeps=4) | change
    with pytest.raises(ValueError, match=match):
        risk.collision_bound(args["b"], args["us"], 1.0, s, substeps=args["substeps"])
