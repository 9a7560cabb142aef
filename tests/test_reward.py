"""Reward (13), its variants, the margin and the smooth surrogate.

Oracles: hand-checkable closed cases on dyadic numbers (exact boundaries), the geometry of
the Minkowski sum ellipse ⊕ disk, the paper's formula evaluated in NumPy bit for bit, and an
independent brute-force implementation (NumPy loops, eigen-decomposition) on random inputs.
"""

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import FINITE_DIFF, assert_close, tol

from jaxnav.planner.reward import (
    ELLIPSE_VARIANTS,
    make_reward_params,
    obstacle_margin,
    reward,
    smooth_reward,
    step_rewards,
)

DTYPES = (np.float32, np.float64)

# Module-level jit (one compile per static variant and shape).
_STEP = jax.jit(step_rewards, static_argnames="ellipse")
_REWARD = jax.jit(reward, static_argnames="ellipse")
_MARGIN = jax.jit(obstacle_margin, static_argnames="ellipse")
_SMOOTH = jax.jit(smooth_reward, static_argnames="ellipse")
_SMOOTH_GRAD = jax.jit(jax.grad(smooth_reward, argnums=(0, 1)), static_argnames="ellipse")
_MARGIN_GRAD = jax.jit(jax.grad(obstacle_margin, argnums=(0, 1)), static_argnames="ellipse")


def _batched(fn):
    """jit(vmap(fn)) over candidates and params, one per ellipse variant."""
    return {
        e: jax.jit(jax.vmap(functools.partial(fn, ellipse=e), in_axes=(0, 0, 0)))
        for e in ELLIPSE_VARIANTS
    }


_B_STEP = _batched(step_rewards)
_B_MARGIN = _batched(obstacle_margin)


def _one(means_xy, cov_xy, dtype=np.float64, yaw_var=0.1):
    """A one-step belief (1, 3), (1, 3, 3) from a position and its 2x2 covariance."""
    means = np.zeros((1, 3), dtype)
    means[0, :2] = means_xy
    covs = np.zeros((1, 3, 3), dtype)
    covs[0, :2, :2] = cov_xy
    covs[0, 2, 2] = yaw_var
    return jnp.asarray(means), jnp.asarray(covs)


def _params(obstacles, goal=(100.0, 100.0), eps=1.0, dtype=np.float64, **kw):
    return make_reward_params(goal, eps, obstacles, dtype=dtype, **kw)


def _hits(means, covs, params, ellipse="diag"):
    """Number of obstacle hits per step (the goal term removed)."""
    goal_in = jnp.sum((means[:, :2] - params.goal[None]) ** 2, axis=-1) <= params.goal_eps
    return np.asarray(goal_in, float) - np.asarray(_STEP(means, covs, params, ellipse=ellipse))


# ----------------------------------------------------------------------------------------
# Independent brute force: NumPy loops over steps and obstacles, eigen-decomposition.


def _brute(means, covs, p, ellipse):
    """Step rewards (N,), squared normalised distances q (N, M), goal distances² (N,)."""
    means, covs = np.asarray(means, np.float64), np.asarray(covs, np.float64)
    goal, eps = np.asarray(p.goal, np.float64), float(p.goal_eps)
    obs, radii = np.asarray(p.obstacles, np.float64), np.asarray(p.obstacle_radii, np.float64)
    vr, k = float(p.vehicle_radius), float(p.k_sigma)
    n, m = means.shape[0], obs.shape[0]
    rewards, qs, goal_d2 = np.zeros(n), np.zeros((n, m)), np.zeros(n)
    for j in range(n):
        s = covs[j, :2, :2]
        s = 0.5 * (s + s.T)
        if ellipse == "diag":
            lam, vecs = np.array([s[0, 0], s[1, 1]]), np.eye(2)
        else:
            lam, vecs = np.linalg.eigh(s)
        a2 = k**2 * lam  # squared k-sigma semi-axes
        r = np.sqrt(a2.mean())  # RMS semi-axis
        goal_d2[j] = np.sum((means[j, :2] - goal) ** 2)
        rewards[j] += goal_d2[j] <= eps
        for i in range(m):
            rho = radii[i] + vr
            axes2 = (1.0 + rho / r) * (a2 + r * rho)  # inflated semi-axes squared
            d = obs[i] - means[j, :2]
            qs[j, i] = sum((vecs[:, ax] @ d) ** 2 / axes2[ax] for ax in range(2))
            rewards[j] -= qs[j, i] <= 1.0
    return rewards, qs, goal_d2


def _random_cases(seed, batch=200, n=3, m=6, dtype=np.float64):
    """Random candidates with obstacles and goals near the predicted means (many hits)."""
    rng = np.random.default_rng(seed)
    means = np.concatenate(
        [rng.normal(0, 2, (batch, n, 2)), rng.uniform(-np.pi, np.pi, (batch, n, 1))], -1
    )
    a = rng.normal(0, 1, (batch, n, 3, 3)) * rng.uniform(0.05, 0.8, (batch, n, 1, 1))
    covs = a @ np.swapaxes(a, -1, -2) + 1e-3 * np.eye(3)
    plist = []
    for b in range(batch):
        std = np.sqrt(covs[b, :, [0, 1], [0, 1]].T)  # (n, 2)
        at = rng.integers(0, n, m)
        obs = means[b, at, :2] + rng.normal(0, 1.3, (m, 2)) * std[at]
        goal = means[b, rng.integers(0, n), :2] + rng.normal(0, 0.6, 2)
        radii = rng.uniform(0, 0.3, m) * (b % 2)  # half of the cases with radii
        plist.append(
            make_reward_params(
                goal,
                rng.uniform(0.1, 1.0),
                obs,
                radii,
                vehicle_radius=rng.uniform(0, 0.2) * (b % 3 > 0),
                k_sigma=rng.choice([1.0, 1.5, 2.0]),
                dtype=dtype,
            )
        )
    params = jax.tree.map(lambda *x: jnp.stack(x), *plist)
    return jnp.asarray(means, dtype), jnp.asarray(covs, dtype), params, plist


CASES = _random_cases(0)


# ----------------------------------------------------------------------------------------
# Hand-checkable closed cases.


@pytest.mark.parametrize("dtype", DTYPES)
def test_one_sigma_boundary_is_inclusive(dtype):
    # sigma_x = 2, sigma_y = 1 around a dyadic mean: x offset 2 and y offset 1 are ON the ellipse.
    mean, cov = (0.5, -1.25), np.diag([4.0, 1.0])
    means, covs = _one(mean, cov, dtype)
    up, down = dtype(np.inf), dtype(-np.inf)
    for obstacle, expected in [
        ((2.5, -1.25), -1.0),
        ((-1.5, -1.25), -1.0),
        ((0.5, -0.25), -1.0),
        ((np.nextafter(dtype(2.5), up), -1.25), 0.0),  # one ulp outside
        ((0.5, np.nextafter(dtype(-2.25), down)), 0.0),
    ]:
        p = _params([obstacle], dtype=dtype)
        assert _STEP(means, covs, p).tolist() == [expected], obstacle
    # "full" equals "diag" for an uncorrelated covariance (up to rounding at the boundary).
    for offset, expected in [((1.999, 0.0), -1.0), ((2.001, 0.0), 0.0), ((0.0, 1.001), 0.0)]:
        p = _params([np.add(mean, offset)], dtype=dtype)
        assert _STEP(means, covs, p, ellipse="full").tolist() == [expected], offset


def test_diag_and_full_differ_for_correlated_covariance():
    # S = [[2, 1], [1, 2]]: eigenvalue 3 along (1, 1), 1 along (1, -1). Mahalanobis:
    # q(t(1, 1)) = 2t²/3, q(t(1, -1)) = 2t²; the paper's diagonal test: q = t²/2 + t²/2 = t².
    means, covs = _one((0.0, 0.0), [[2.0, 1.0], [1.0, 2.0]])
    along_major = _params([[1.2, 1.2]])  # full: 0.96 (hit), diag: 1.44 (miss)
    along_minor = _params([[0.8, -0.8]])  # full: 1.28 (miss), diag: 0.64 (hit)
    assert _STEP(means, covs, along_major, ellipse="full").tolist() == [-1.0]
    assert _STEP(means, covs, along_major, ellipse="diag").tolist() == [0.0]
    assert _STEP(means, covs, along_minor, ellipse="full").tolist() == [0.0]
    assert _STEP(means, covs, along_minor, ellipse="diag").tolist() == [-1.0]
    assert_close(_MARGIN(means, covs, along_major, ellipse="full"), np.sqrt(0.96))
    assert_close(_MARGIN(means, covs, along_major, ellipse="diag"), 1.2)
    assert_close(_MARGIN(means, covs, along_minor, ellipse="full"), np.sqrt(1.28))


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_goal_next_to_obstacle_is_neutral_and_obstacles_add(ellipse):
    means = jnp.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.25, 0.0, 0.0]])
    covs = jnp.broadcast_to(jnp.eye(3), (3, 3, 3))
    # sigma = 1. Step 0: goal + obstacle A inside -> 0; step 1: B and C inside -> -2;
    # step 2: goal + A (0.25 away) -> 0. With k = 0.2 every obstacle is outside.
    p = _params([[0.5, 0.0], [5.5, 0.0], [5.0, -0.5]], goal=(0.0, 0.0), eps=1.0)
    assert _STEP(means, covs, p, ellipse=ellipse).tolist() == [0.0, -2.0, 0.0]
    assert float(_REWARD(means, covs, p, ellipse=ellipse)) == -2.0
    far = _params([[0.5, 0.0], [5.5, 0.0], [5.0, -0.5]], goal=(0.0, 0.0), eps=1.0, k_sigma=0.2)
    assert _STEP(means, covs, far, ellipse=ellipse).tolist() == [1.0, 0.0, 1.0]


@pytest.mark.parametrize("dtype", DTYPES)
def test_k_sigma_scales_the_boundary(dtype):
    means, covs = _one((0.0, 0.0), 0.25 * np.eye(2), dtype)  # sigma = 0.5
    at_2sigma = _params([[1.0, 0.0]], dtype=dtype)
    beyond = _params([[np.nextafter(dtype(1), dtype(2)), 0.0]], dtype=dtype)
    assert _STEP(means, covs, at_2sigma).tolist() == [0.0]  # k = 1: 2 sigma is outside
    assert _STEP(means, covs, at_2sigma._replace(k_sigma=dtype(2))).tolist() == [-1.0]
    assert _STEP(means, covs, beyond._replace(k_sigma=dtype(2))).tolist() == [0.0]


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_margin_is_mahalanobis_over_k_without_radii(ellipse):
    means, covs, params, _ = CASES
    params = params._replace(
        obstacle_radii=jnp.zeros_like(params.obstacle_radii),
        vehicle_radius=jnp.zeros_like(params.vehicle_radius),
    )
    base = _B_MARGIN[ellipse](means, covs, params._replace(k_sigma=jnp.ones_like(params.k_sigma)))
    scaled = _B_MARGIN[ellipse](means, covs, params)
    assert_close(scaled, base / params.k_sigma)


@pytest.mark.parametrize("dtype", DTYPES)
def test_radii_inflate_to_the_predicted_distance(dtype):
    # Isotropic sigma = 1, rho = 0.25 + 0.25: the hit distance is exactly sigma + rho = 1.5.
    means, covs = _one((0.0, 0.0), np.eye(2), dtype)
    kw = dict(obstacle_radii=[0.25], vehicle_radius=0.25, dtype=dtype)
    for ellipse in ELLIPSE_VARIANTS:
        assert _STEP(means, covs, _params([[1.5, 0.0]], dtype=dtype), ellipse=ellipse)[0] == 0
        assert _STEP(means, covs, _params([[1.5, 0.0]], **kw), ellipse=ellipse)[0] == -1
        assert _STEP(means, covs, _params([[0.0, -1.5]], **kw), ellipse=ellipse)[0] == -1
        tilted = _params([[1.5 * 0.6, 1.5 * 0.8]], **kw)  # circle: every direction is exact
        assert_close(_MARGIN(means, covs, tilted, ellipse=ellipse), 1.0, dtype)
    just = np.nextafter(dtype(1.5), dtype(2))
    assert _STEP(means, covs, _params([[just, 0.0]], **kw))[0] == 0


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_radii_on_an_elongated_ellipse(ellipse):
    # sigma = (2, 1), rho = 0.5: documented semi-axes A_i² = (1 + rho/r)(a_i² + r rho),
    # r = sqrt((4 + 1)/2); conservative: A_i >= a_i + rho.
    rho, r = 0.5, np.sqrt(2.5)
    axes = np.sqrt((1 + rho / r) * (np.array([4.0, 1.0]) + r * rho))
    assert np.all(axes >= np.array([2.0, 1.0]) + rho)
    means, covs = _one((1.0, -1.0), np.diag([4.0, 1.0]))
    for scale, expected in [(0.999, -1.0), (1.001, 0.0)]:
        p = _params([[1.0 + scale * axes[0], -1.0], [1.0, -1.0 - scale * axes[1]]],
                    vehicle_radius=rho)  # fmt: skip
        assert _STEP(means, covs, p, ellipse=ellipse).tolist() == [2 * expected]


# ----------------------------------------------------------------------------------------
# Geometry of the inflation: conservative, exact for rho = 0 and for circles, touching.


def _minkowski_boundary(a_mat, rho, t):
    """Points of the boundary of {x: xᵀ A⁻¹ x <= 1} ⊕ disk(rho), by normal angle t (T, 2).

    The boundary point of the ellipse with outward unit normal u is A u / sqrt(uᵀ A u).
    """
    u = np.stack([np.cos(t), np.sin(t)], -1)
    au = u @ a_mat
    return au / np.sqrt(np.sum(u * au, -1, keepdims=True)) + rho * u


_PER_OBSTACLE_MARGIN = {
    e: jax.jit(
        jax.vmap(
            lambda m, c, p, o, e=e: obstacle_margin(m, c, p._replace(obstacles=o[None]), e),
            in_axes=(None, None, None, 0),
        )
    )
    for e in ELLIPSE_VARIANTS
}


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_inflated_ellipse_contains_the_minkowski_sum(ellipse):
    rng = np.random.default_rng(1)
    t = np.linspace(0, 2 * np.pi, 257)[:-1]
    naive_misses = 0
    for case in range(40):
        angle = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        std = np.exp(rng.uniform(-3, 1.5, 2))
        if case % 5 == 0:
            std[1] = std[0]  # isotropic
        s = rot @ np.diag(std**2) @ rot.T
        k = rng.choice([1.0, 2.0, 3.0])
        rho = 0.0 if case % 4 == 0 else np.exp(rng.uniform(-3, 1))
        a_mat = k**2 * (np.diag(np.diag(s)) if ellipse == "diag" else s)
        boundary = _minkowski_boundary(a_mat, rho, t)
        mean = rng.normal(0, 3, 2)
        means, covs = _one(mean, s)
        p = _params([[0.0, 0.0]], k_sigma=k, vehicle_radius=rho)
        margins = np.asarray(_PER_OBSTACLE_MARGIN[ellipse](means, covs, p, boundary + mean))
        assert margins.max() <= 1.0 + 1e-12, case  # conservative: every point is a hit
        lam, vecs = np.linalg.eigh(a_mat)
        if rho == 0.0 or np.isclose(lam[0], lam[1], rtol=1e-12):
            assert_close(margins, np.ones_like(margins))  # exact
        # Touching: normals at 45 degrees to the axes have support r; there margin = 1.
        for sign in (1.0, -1.0):
            u_angle = np.arctan2(vecs[1, 0] + sign * vecs[1, 1], vecs[0, 0] + sign * vecs[0, 1])
            touch = _minkowski_boundary(a_mat, rho, np.array([u_angle]))
            m_touch = _PER_OBSTACLE_MARGIN[ellipse](means, covs, p, touch + mean)
            assert_close(m_touch, [1.0])
        # The naive "semi-axes a_i + rho" ellipse is not conservative (lies inside the sum).
        local = boundary @ vecs
        naive = np.sum(local**2 / (np.sqrt(lam) + rho) ** 2, -1)
        assert naive.min() >= 1.0 - 1e-9
        naive_misses += np.any(naive > 1.0 + 1e-9)
    assert naive_misses > 20


# ----------------------------------------------------------------------------------------
# Against the brute force and the paper's formula.


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_matches_brute_force(ellipse):
    means, covs, params, plist = CASES
    steps = np.asarray(_B_STEP[ellipse](means, covs, params))
    margins = np.asarray(_B_MARGIN[ellipse](means, covs, params))
    checked = hits = goals = 0
    for b, p in enumerate(plist):
        ref, q, goal_d2 = _brute(means[b], covs[b], p, ellipse)
        assert_close(margins[b], np.sqrt(q.min()), rtol=1e-9)
        if np.abs(q - 1).min() < 1e-9 or np.abs(goal_d2 - float(p.goal_eps)).min() < 1e-9:
            continue
        np.testing.assert_array_equal(steps[b], ref, err_msg=f"case {b}")
        checked += 1
        hits += np.sum(q <= 1)
        goals += np.sum(goal_d2 <= float(p.goal_eps))
    assert checked > 190 and hits > 200 and goals > 50  # not vacuous
    assert hits < 0.8 * checked * q.size  # and not all hits


@pytest.mark.parametrize("dtype", DTYPES)
def test_paper_mode_is_the_papers_formula_bit_for_bit(dtype):
    # Obstacles within a few ulps of the 1-sigma boundary; the hit decisions must equal
    # NumPy's  dx**2/sxx + dy**2/syy <= 1  in the same dtype (so the baseline agrees).
    rng = np.random.default_rng(2)
    n, m = 8, 64
    var = rng.uniform(0.01, 4.0, (n, 2))
    dx = rng.uniform(-1, 1, (n, m)) * np.sqrt(var[:, :1])
    dy = np.sqrt(var[:, 1:] * (1 - dx**2 / var[:, :1])) * rng.choice([-1, 1], (n, m))
    means = np.zeros((n, 3), dtype)
    means[:, :2] = rng.normal(0, 5, (n, 2))
    covs = np.zeros((n, 3, 3), dtype)
    covs[:, [0, 1], [0, 1]] = var
    covs[:, 2, 2] = 0.1
    hits = []
    for j in range(n):
        obs = (means[j, :2] + np.stack([dx[j], dy[j]], -1)).astype(dtype)
        d = obs - means[j, :2]
        ref = d[:, 0] ** 2 / covs[j, 0, 0] + d[:, 1] ** 2 / covs[j, 1, 1] <= 1
        p = _params(obs, dtype=dtype)
        got = _hits(jnp.asarray(means[j : j + 1]), jnp.asarray(covs[j : j + 1]), p)
        assert got.tolist() == [ref.sum()], j
        hits.append(ref.sum())
    assert 0 < sum(hits) < n * m  # both sides of the boundary occur


# ----------------------------------------------------------------------------------------
# Margin, zero obstacles, smooth surrogate, gradients.


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_margin_below_one_iff_some_obstacle_hit(ellipse):
    means, covs, params, _ = CASES
    steps = _B_STEP[ellipse](means, covs, params)
    goal_in = jnp.sum((means[..., :2] - params.goal[:, None]) ** 2, -1) <= params.goal_eps[:, None]
    any_hit = np.asarray(jnp.any(goal_in - steps > 0, axis=-1))
    margin = np.asarray(_B_MARGIN[ellipse](means, covs, params))
    np.testing.assert_array_equal(margin <= 1.0, any_hit)
    assert 0 < any_hit.sum() < any_hit.size


@pytest.mark.parametrize(
    ("dtype", "dy", "syy"), [(np.float64, 2.0**-26, 1.0), (np.float32, 2.0**-11, 2.0)]
)
def test_margin_agrees_with_hits_at_one_ulp(dtype, dy, syy):
    # q = 1 + eps exactly: a miss; sqrt(1 + eps) rounds to 1, the margin must still be > 1.
    means, covs = _one((0.0, 0.0), np.diag([1.0, syy]), dtype)
    p = _params([[1.0, dy]], dtype=dtype)
    assert _STEP(means, covs, p).tolist() == [0.0]
    assert float(_MARGIN(means, covs, p)) > 1.0


@pytest.mark.parametrize("dtype", DTYPES)
def test_zero_obstacles(dtype):
    means = jnp.asarray([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]], dtype)
    covs = jnp.broadcast_to(jnp.eye(3, dtype=dtype), (2, 3, 3))
    p = make_reward_params([3.0, 0.0], 0.5, [], dtype=dtype)
    assert p.obstacles.shape == (0, 2) and p.obstacle_radii.shape == (0,)
    for ellipse in ELLIPSE_VARIANTS:
        assert _STEP(means, covs, p, ellipse=ellipse).tolist() == [0.0, 1.0]
        margin = _MARGIN(means, covs, p, ellipse=ellipse)
        assert margin.dtype == dtype and float(margin) == float(np.finfo(dtype).max)
        assert_close(_SMOOTH(means, covs, p, 0.01, ellipse=ellipse), 1.0, dtype)
        for g in _SMOOTH_GRAD(means, covs, p, 0.3, ellipse=ellipse):
            assert np.all(np.isfinite(g))


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_smooth_reward_converges_to_reward(ellipse):
    means, covs, params, plist = CASES
    exact = np.asarray(_B_STEP[ellipse](means, covs, params)).sum(-1)
    away = np.zeros(len(plist), bool)
    for b, p in enumerate(plist):
        _, q, d2 = _brute(means[b], covs[b], p, ellipse)
        away[b] = np.abs(q - 1).min() > 0.05 and np.abs(1 - d2 / float(p.goal_eps)).min() > 0.05
    assert away.sum() > 100
    smooth = jax.jit(
        jax.vmap(lambda m, c, p, t: smooth_reward(m, c, p, t, ellipse), in_axes=(0, 0, 0, None))
    )
    errors = []
    for temperature in (0.3, 0.1, 0.03, 0.01, 0.001):
        errors.append(np.abs(np.asarray(smooth(means, covs, params, temperature)) - exact)[away])
    mean_errors = [e.mean() for e in errors]
    assert all(a > b for a, b in itertools.pairwise(mean_errors)), mean_errors
    assert errors[-1].max() < 1e-12


def _sym(x):
    return 0.5 * (x + np.swapaxes(x, -1, -2))


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_gradients_match_finite_differences(ellipse):
    means, covs, _, plist = CASES
    rng = np.random.default_rng(3)
    h = 1e-5
    for b in range(6):
        m, c, p = np.asarray(means[b]), np.asarray(covs[b]), plist[b]
        dm, dc = rng.normal(size=m.shape), _sym(rng.normal(size=c.shape)) * 0.1
        for fn, grad, args in [
            (_SMOOTH, _SMOOTH_GRAD, (0.5,)),
            (_MARGIN, _MARGIN_GRAD, ()),
        ]:
            gm, gc = grad(m, c, p, *args, ellipse=ellipse)
            analytic = np.sum(gm * dm) + np.sum(gc * dc)

            plus, minus = (
                float(fn(m + e * dm, c + e * dc, p, *args, ellipse=ellipse)) for e in (h, -h)
            )
            numeric = (plus - minus) / (2 * h)
            np.testing.assert_allclose(analytic, numeric, **FINITE_DIFF, err_msg=f"{fn} {b}")


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_finite_everywhere(dtype, ellipse):
    # Mean exactly on an obstacle point and on the goal; isotropic, huge, tiny, correlated
    # covariances; with and without radii.
    p = make_reward_params([1.0, 2.0], 0.5, [[1.0, 2.0], [1.0, 2.9]], dtype=dtype)
    p_rad = p._replace(vehicle_radius=jnp.asarray(0.3, dtype))
    for cov in (np.eye(2), 1e8 * np.eye(2), 1e-12 * np.eye(2), [[2.0, 1.999], [1.999, 2.0]]):
        means, covs = _one((1.0, 2.0), cov, dtype)
        for params in (p, p_rad):
            for fn, grad, args in [
                (_SMOOTH, _SMOOTH_GRAD, (0.1,)),
                (_MARGIN, _MARGIN_GRAD, ()),
            ]:
                value = fn(means, covs, params, *args, ellipse=ellipse)
                assert value.dtype == dtype and np.isfinite(value)
                for g in grad(means, covs, params, *args, ellipse=ellipse):
                    assert g.dtype == dtype and np.all(np.isfinite(g)), (cov, fn)
            expected = _brute(means, covs, params, ellipse)[0].sum()
            assert float(_REWARD(means, covs, params, ellipse=ellipse)) == expected
    # Zero covariance (not PD, outside the contract): still no NaN; it is a point (or disk).
    means, covs = _one((1.0, 2.0), np.zeros((2, 2)), dtype, yaw_var=0.0)
    assert _STEP(means, covs, p, ellipse=ellipse).tolist() == [0.0]  # goal, on obstacle
    assert _STEP(means, covs, p_rad, ellipse=ellipse).tolist() == [0.0]
    assert np.isfinite(_MARGIN(means, covs, p, ellipse=ellipse))
    assert np.isfinite(_SMOOTH(means, covs, p, 0.1, ellipse=ellipse))


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_scale_invariance_huge_and_tiny(dtype, ellipse):
    # (d, S, rho) -> (s d, s² S, s rho) leaves every normalised distance unchanged; s² spans
    # variances of 1e-12 ... 1e8.
    means, covs, params, _ = CASES
    m, c, p = means[:8].astype(dtype), covs[:8].astype(dtype), jax.tree.map(lambda x: x[:8], params)
    base = np.asarray(_B_MARGIN[ellipse](m, c, p))
    steps = np.asarray(_B_STEP[ellipse](m, c, p))
    for s in (1e-6, 1e4):
        ps = p._replace(
            goal=p.goal * s,
            goal_eps=p.goal_eps * s**2,
            obstacles=p.obstacles * s,
            obstacle_radii=p.obstacle_radii * s,
            vehicle_radius=p.vehicle_radius * s,
        )
        ms, cs = m.at[..., :2].multiply(s), c * s**2
        margin = _B_MARGIN[ellipse](ms, cs, ps)
        assert margin.dtype == dtype
        assert_close(margin, base, dtype, rtol=100 * tol(dtype)["rtol"])
        np.testing.assert_array_equal(_B_STEP[ellipse](ms, cs, ps), steps)


# ----------------------------------------------------------------------------------------
# vmap, dtypes, validation.


@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_vmap_equals_loop(ellipse):
    means, covs, params, plist = CASES
    b = slice(0, 5)
    steps = _B_STEP[ellipse](means[b], covs[b], jax.tree.map(lambda x: x[b], params))
    margins = _B_MARGIN[ellipse](means[b], covs[b], jax.tree.map(lambda x: x[b], params))
    smooth = jax.vmap(lambda m, c, p: smooth_reward(m, c, p, 0.2, ellipse))(
        means[b], covs[b], jax.tree.map(lambda x: x[b], params)
    )
    for i in range(5):
        np.testing.assert_array_equal(steps[i], _STEP(means[i], covs[i], plist[i], ellipse=ellipse))
        assert_close(margins[i], _MARGIN(means[i], covs[i], plist[i], ellipse=ellipse))
        assert_close(smooth[i], _SMOOTH(means[i], covs[i], plist[i], 0.2, ellipse=ellipse))


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("ellipse", ELLIPSE_VARIANTS)
def test_dtype_is_kept(dtype, ellipse):
    means, covs, _, plist = CASES
    p = plist[0]  # float64 leaves: must not promote float32 beliefs
    m, c = means[0].astype(dtype), covs[0].astype(dtype)
    assert _STEP(m, c, p, ellipse=ellipse).dtype == dtype
    assert _REWARD(m, c, p, ellipse=ellipse).dtype == dtype
    assert _MARGIN(m, c, p, ellipse=ellipse).dtype == dtype
    assert _SMOOTH(m, c, p, np.float64(0.1), ellipse=ellipse).dtype == dtype
    assert all(g.dtype == dtype for g in _SMOOTH_GRAD(m, c, p, 0.1, ellipse=ellipse))
    steps = _STEP(m, c, p, ellipse=ellipse)
    assert_close(steps, _STEP(means[0], covs[0], p, ellipse=ellipse), dtype)


GOOD = dict(goal=[1.0, 2.0], goal_eps=0.5, obstacles=[[0.0, 0.0], [1.0, 1.0]])


def test_make_reward_params_accepts_and_traces():
    p = make_reward_params(**GOOD, obstacle_radii=0.2, vehicle_radius=0.1, k_sigma=2.0)
    np.testing.assert_array_equal(p.obstacle_radii, [0.2, 0.2])
    assert all(isinstance(leaf, jax.Array) for leaf in p)
    # Inside jit only shapes are checked; the result equals the eager one.
    traced = jax.jit(lambda g, o: make_reward_params(g, 0.5, o, 0.2, 0.1, 2.0))
    jax.tree.map(np.testing.assert_array_equal, traced(p.goal, p.obstacles), p)
