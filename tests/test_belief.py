"""EKF belief: oracles (filterpy, the linear Kalman filter), Monte Carlo consistency, numerics,
batching, dtypes, compilation and input validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter
from helpers import FINITE_DIFF, assert_close
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from jaxnav import baseline, belief, dynamics
from jaxnav.belief import Belief

MODELS = dynamics.MODELS
_predict = jax.jit(belief.predict, static_argnames="model")
_update = jax.jit(belief.update)
_rollout = jax.jit(belief.rollout, static_argnames="model")


def _random_belief(rng, scale=0.1):
    A = rng.normal(size=(3, 3)) * scale
    return Belief(jnp.asarray(rng.normal(size=3) * 5), jnp.asarray(A @ A.T + scale**2 * np.eye(3)))


def _random_cov(rng, n, scale):
    A = rng.normal(size=(n, n)) * scale
    return A @ A.T + scale**2 * np.eye(n)


def _random_control(rng, pieces):
    if not pieces:
        return jnp.asarray([rng.uniform(-2, 2), rng.uniform(-1.5, 1.5)])
    frac = rng.uniform(size=3)
    return jnp.asarray(
        np.column_stack([rng.uniform(-2, 2, 3), rng.uniform(-1.5, 1.5, 3), frac / frac.sum()])
    )


# ---------------------------------------------------------------------------------------
# Oracles


class _EKF(ExtendedKalmanFilter):
    """filterpy's EKF with our nonlinear mean propagation (its predict_x is linear)."""

    def __init__(self, dt, model):
        super().__init__(dim_x=3, dim_z=3)
        self.dt, self.model = dt, model

    def predict_x(self, u=0):
        self.x = np.asarray(_step(jnp.asarray(self.x[:, 0]), u, self.dt, model=self.model))[:, None]


_step = jax.jit(dynamics.step, static_argnames="model")
_jacobians = jax.jit(dynamics.jacobians, static_argnames="model")


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("pieces", [False, True], ids=["twist", "pieces"])
def test_matches_filterpy_ekf(model, pieces):
    rng = np.random.default_rng(1 + pieces)
    dt = 0.7
    b = _random_belief(rng)
    ekf = _EKF(dt, model)
    ekf.x, ekf.P = np.asarray(b.mean)[:, None], np.asarray(b.cov)
    H_pos = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # a position-only sensor
    for k in range(40):
        if rng.uniform() < 0.6:
            u = _random_control(rng, pieces)
            Q = _random_cov(rng, 2, 0.1)
            F, G = _jacobians(jnp.asarray(ekf.x[:, 0]), u, dt, model=model)
            ekf.F, ekf.Q = np.asarray(F), np.asarray(G) @ Q @ np.asarray(G).T
            ekf.predict(u=u)
            b = _predict(b, u, dt, jnp.asarray(Q), model=model)
        else:
            H = np.eye(3) if k % 2 else H_pos
            R = _random_cov(rng, H.shape[0], 0.2)
            z = H @ (np.asarray(b.mean) + rng.normal(size=3) * 0.3)
            ekf.update(z[:, None], HJacobian=lambda x, H=H: H, Hx=lambda x, H=H: H @ x, R=R)
            b = _update(b, jnp.asarray(z), jnp.asarray(R), None if k % 2 else jnp.asarray(H))
        assert_close(b.mean, ekf.x[:, 0])
        assert_close(b.cov, ekf.P)


@pytest.mark.parametrize("turns", [-2, -1, 1, 3])
def test_a_heading_measured_in_another_turn_gives_the_same_update(turns):
    """The heading innovation is wrapped: a reading off by whole turns changes nothing
    (beyond the rounding of 2π·turns); rows of H that mix the heading are not wrapped."""
    b = belief.Belief(jnp.array([1.0, 2.0, 3.0]), jnp.diag(jnp.array([0.04, 0.05, 0.02])))
    R = 0.01 * jnp.eye(3)
    z = jnp.array([1.1, 1.9, -3.1])  # 0.183 rad from the estimate across ±π
    base = _update(b, z + jnp.array([0, 0, 2 * np.pi]), R)
    other = _update(b, z + jnp.array([0, 0, 2 * np.pi * (turns + 1)]), R)
    np.testing.assert_allclose(other.mean, base.mean, rtol=0, atol=1e-12 * (1 + abs(turns)))
    np.testing.assert_array_equal(other.cov, base.cov)
    # within π of the estimate: the plain innovation, a heading correction of K (z - m)
    gain = 0.02 / (0.02 + 0.01)
    np.testing.assert_allclose(base.mean[2], 3.0 + gain * (z[2] + 2 * np.pi - 3.0), rtol=1e-13)
    # a row (0, 1, 1) observes y + θ: a sum, not a heading, so it is not wrapped
    H = jnp.array([[1.0, 0, 0], [0, 1.0, 1.0]])
    plain = _update(b, jnp.array([1.0, 5.0]), R[:2, :2], H)
    shifted = _update(b, jnp.array([1.0, 5.0 + 2 * np.pi]), R[:2, :2], H)
    assert not np.allclose(plain.mean, shifted.mean, atol=1e-3)


def _information_filter_update(m, P, z, R):
    """Closed-form linear KF update with H = I in information form (inverses on purpose)."""
    Pi = np.linalg.inv(np.linalg.inv(P) + np.linalg.inv(R))
    return Pi @ (np.linalg.solve(P, m) + np.linalg.solve(R, z)), Pi


@pytest.mark.parametrize("model", MODELS)
def test_zero_speed_is_the_linear_kalman_filter(model):
    """v = 0 and noise on ω only: x⁺ = x + (0, 0, (ω + w_ω) dt) is exactly linear-Gaussian."""
    rng = np.random.default_rng(3)
    dt, q = 0.5, 0.03
    Q = jnp.diag(jnp.array([0.0, q]))  # no speed error: else the noise input depends on θ
    b = _random_belief(rng)
    m, P = np.asarray(b.mean), np.asarray(b.cov)
    for _ in range(15):
        w = rng.uniform(-1, 1)
        b = _predict(b, jnp.array([0.0, w]), dt, Q, model=model)
        m, P = m + np.array([0.0, 0.0, w * dt]), P + np.diag([0.0, 0.0, q * dt**2])
        assert_close(b.mean, m)
        assert_close(b.cov, P)
        z, R = m + rng.normal(size=3) * 0.2, _random_cov(rng, 3, 0.2)
        b = _update(b, jnp.asarray(z), jnp.asarray(R))
        m, P = _information_filter_update(m, P, z, R)
        assert_close(b.mean, m)
        assert_close(b.cov, P)
    us = jnp.column_stack([jnp.zeros(6), jnp.linspace(-1, 1, 6)])
    bs = _rollout(b, us, dt, Q, model=model)
    assert_close(bs.mean[-1], m + np.array([0.0, 0.0, float(us[:, 1].sum()) * dt]))
    assert_close(bs.cov[-1], P + np.diag([0.0, 0.0, 6 * q * dt**2]))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("pieces", [False, True], ids=["twist", "pieces"])
def test_rollout_equals_repeated_predict(model, pieces):
    rng = np.random.default_rng(5)
    b = _random_belief(rng)
    us = jnp.stack([_random_control(rng, pieces) for _ in range(8)])
    Q = jnp.asarray(_random_cov(rng, 2, 0.1))
    bs = _rollout(b, us, 0.6, Q, model=model)
    assert bs.mean.shape == (8, 3) and bs.cov.shape == (8, 3, 3)
    for k in range(8):
        b = _predict(b, us[k], 0.6, Q, model=model)
        assert_close(bs.mean[k], b.mean)
        assert_close(bs.cov[k], b.cov)


@pytest.mark.parametrize("model", MODELS)
def test_rollout_pair_is_both_rollouts_bit_for_bit(model):
    """One scan for the open-loop and the expected-update covariances: each equals its own
    rollout exactly, and the updated track equals predict-then-update step by step."""
    rng = np.random.default_rng(8)
    b = _random_belief(rng)
    us = jnp.stack([_random_control(rng, True) for _ in range(5)])
    Q, R = jnp.asarray(_random_cov(rng, 2, 0.1)), jnp.asarray(_random_cov(rng, 3, 0.05))
    bs, ups = belief.rollout_pair(b, us, 0.6, Q, model, "proportional", R)
    ref = belief.rollout(b, us, 0.6, Q, model, "proportional")
    ref_up = belief.rollout(b, us, 0.6, Q, model, "proportional", R=R)
    for got, want in ((bs, ref), (ups, ref_up)):
        assert np.array_equal(got.mean, want.mean) and np.array_equal(got.cov, want.cov)
    for k in range(5):
        b = belief.predict(b, us[k], 0.6, Q, model=model, noise="proportional")
        b = belief.update(b, b.mean, R)  # the expected measurement: the predicted mean
        assert_close(ups.cov[k], b.cov)
    assert np.all(
        np.linalg.eigvalsh(np.asarray(ups.cov)) < np.linalg.eigvalsh(np.asarray(bs.cov)) + 1e-15
    )
    with pytest.raises(ValueError, match="R: rollout_pair needs"):
        belief.rollout_pair(b, us, 0.6, Q, model, "additive", None)
    with pytest.raises(ValueError, match="R: expected shape"):
        belief.rollout_pair(b, us, 0.6, Q, model, "additive", jnp.eye(2))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_the_written_out_cholesky_solve_is_as_accurate_as_lapack(dtype):
    """The expected update's 3 x 3 solve, over SPD matrices of condition number 1 to 1e6:
    its error against NumPy's float64 solve is within 4x that of LAPACK's Cholesky solve
    in the same dtype (jax.scipy's cho_solve, which it replaced), and exact on I."""
    from jax.scipy.linalg import cho_factor, cho_solve

    rng = np.random.default_rng(3)
    for cond in (1.0, 1e2, 1e6):
        q, _ = np.linalg.qr(rng.normal(size=(200, 3, 3)))
        eig = np.stack([np.ones(200), np.full(200, np.sqrt(cond)), np.full(200, cond)], -1)
        S = np.einsum("nij,nj,nkj->nik", q, eig / cond, q)
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        B = rng.normal(size=(200, 3, 3))
        want = np.linalg.solve(S, B)
        Sd, Bd = S.astype(dtype), B.astype(dtype)
        got = np.asarray(jax.vmap(belief._solve_spd3)(Sd, Bd), np.float64)
        lapack = jax.vmap(lambda s, x: cho_solve(cho_factor(s, lower=True), x))(Sd, Bd)
        err, err_lapack = (np.abs(x - want).max() for x in (got, np.asarray(lapack, np.float64)))
        assert err <= 4 * err_lapack + 10 * np.finfo(dtype).eps, (cond, err, err_lapack)
    eye = jnp.eye(3, dtype=dtype)
    assert np.array_equal(belief._solve_spd3(eye, 2 * eye), 2 * eye)


@pytest.mark.parametrize("model", MODELS)
def test_rollout_gradient_matches_finite_differences(model):
    """What refinement differentiates: predicted covariance and mean w.r.t. the pieces
    (speeds, turn rates incl. ω = 0 exactly, and the fractions that place a boundary)."""
    b = Belief(jnp.array([1.0, 2.0, 0.3]), jnp.diag(jnp.array([0.04, 0.04, 0.01])))
    Q = jnp.diag(jnp.array([0.04, 0.01]))
    pieces = jnp.array([[[1.0, 1.0, 0.3], [1.0, 0.0, 0.7]], [[1.0, 0.0, 0.6], [-1.0, -1.0, 0.4]]])

    def loss(pieces):
        bs = belief.rollout(b, pieces, 1.0, Q, model=model)
        return jnp.sum(bs.cov[-1] * jnp.arange(9.0).reshape(3, 3)) + jnp.sum(bs.mean**2)

    grad = jax.jit(jax.grad(loss))(pieces)
    assert np.all(np.isfinite(grad))
    f, h = jax.jit(loss), 1e-5
    fd = np.zeros(pieces.shape)
    for idx in np.ndindex(*pieces.shape):
        e = jnp.zeros(pieces.shape).at[idx].set(h)
        fd[idx] = (float(f(pieces + e)) - float(f(pieces - e))) / (2 * h)
    assert_close(grad, fd, **FINITE_DIFF)


# ---------------------------------------------------------------------------------------
# Numerics


@jax.jit
def _long_run(b, us, zs, Q, R, do_update):
    def body(b, inp):
        u, z, upd = inp
        b = belief.predict(b, u, 0.5, Q)
        bu = belief.update(b, z, R)
        b = jax.tree.map(lambda x, y: jnp.where(upd, x, y), bu, b)
        return b, b.cov

    return jax.lax.scan(body, b, (us, zs, do_update))[1]


@given(
    seed=st.integers(0, 2**31),
    p0=st.sampled_from([1e-8, 1e3]),
    q=st.sampled_from([1e-8, 1e3]),
    r=st.sampled_from([1e-8, 1e3]),
    every=st.sampled_from([1, 3, 1000]),
)
def test_covariances_stay_symmetric_positive_definite(seed, p0, q, r, every):
    rng = np.random.default_rng(seed)
    n = 200
    b = Belief(jnp.asarray(rng.normal(size=3)), jnp.asarray(_random_cov(rng, 3, 1.0) * p0))
    us = jnp.asarray(np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n)]))
    zs = jnp.asarray(rng.normal(size=(n, 3)))
    Q, R = jnp.asarray(_random_cov(rng, 2, 1.0) * q), jnp.asarray(_random_cov(rng, 3, 1.0) * r)
    covs = np.asarray(_long_run(b, us, zs, Q, R, jnp.arange(n) % every == 0))
    assert np.all(np.isfinite(covs))
    np.testing.assert_array_equal(covs, np.swapaxes(covs, 1, 2))  # symmetric exactly
    for P in covs:
        np.linalg.cholesky(P)  # raises unless positive definite
        assert np.linalg.eigvalsh(P)[0] > 0


# ---------------------------------------------------------------------------------------
# Monte Carlo consistency
#
# Noise levels: speed std 0.05 m/s and turn-rate std 0.02 rad/s per 1 s step, sensor std
# 0.05 m / 0.05 m / 0.02 rad, initial std the same. The heading std then stays ≲ 0.02 rad
# (filtered) and ≲ 0.07 rad (10 open-loop steps), so the terms the EKF drops (second order in
# the heading error, ~ v·dt·σ_θ²/2 per step ≤ 2.5 mm) are far below the position std
# (≳ 3 cm): the linearisation is adequate and the NEES must be chi-square(3).

N_SEEDS, STEPS, DT = 400, 20, 1.0
Q_MC = jnp.diag(jnp.array([0.05, 0.02]) ** 2)
R_MC = jnp.diag(jnp.array([0.05, 0.05, 0.02]) ** 2)
P0_MC = R_MC
US_MC = jnp.column_stack(
    [1.0 + 0.5 * jnp.sin(jnp.arange(STEPS) / 3.0), 0.6 * jnp.cos(jnp.arange(STEPS) / 4.0)]
)


def _nees(x, b):
    e = x - b.mean
    return e @ jnp.linalg.solve(b.cov, e)


@jax.jit
def _monte_carlo(key):
    """One seed: true noisy system (exact arc, w ~ N(0, Q) per step, z = x + v) and filters."""
    k0, kw, kv = jax.random.split(key, 3)
    m0 = jnp.array([7.0, 13.0, 0.0])
    x0 = m0 + jnp.linalg.cholesky(P0_MC) @ jax.random.normal(k0, (3,))
    ws = jax.random.normal(kw, (STEPS, 2)) @ jnp.linalg.cholesky(Q_MC).T
    vs = jax.random.normal(kv, (STEPS, 3)) @ jnp.linalg.cholesky(R_MC).T

    def body(carry, inp):
        x, b = carry
        u, w, v = inp
        x = dynamics.arc_step(x, u + w, DT)
        b = belief.update(belief.predict(b, u, DT, Q_MC), x + v, R_MC)
        return (x, b), (x, _nees(x, b))

    b0 = Belief(m0, P0_MC)
    _, (xs, nees_filtered) = jax.lax.scan(body, (x0, b0), (US_MC, ws, vs))
    predicted = belief.rollout(b0, US_MC[:10], DT, Q_MC)  # open loop: same truth, no update
    nees_open = jax.vmap(_nees)(xs[:10], predicted)
    return nees_filtered, nees_open


FILTERED_AT, OPEN_LOOP_AT = (1, 5, 10, 20), (1, 5, 10)


def _chi2_band(n, checks):
    """Band for the seed-average NEES, n·avg ~ chi-square(3n): 95 % for all ``checks`` together
    (Bonferroni: each check at 1 − 0.05/checks), so a correct filter fails with ≤ 5 % chance
    for any fixed key, instead of 1 − 0.95^checks ≈ 30 % with seven 95 % bands."""
    alpha = 0.05 / checks
    return stats.chi2.ppf([alpha / 2, 1 - alpha / 2], 3 * n) / n


def test_nees_is_consistent():
    keys = jax.random.split(jax.random.key(20240), N_SEEDS)
    nees_filtered, nees_open = jax.vmap(_monte_carlo)(keys)
    lo, hi = _chi2_band(N_SEEDS, len(FILTERED_AT) + len(OPEN_LOOP_AT))
    for name, nees, steps in [
        ("filtered", nees_filtered, FILTERED_AT),
        ("open-loop", nees_open, OPEN_LOOP_AT),
    ]:
        for k in steps:
            avg = float(nees[:, k - 1].mean())
            assert lo <= avg <= hi, (
                f"{name} NEES at step {k}: {avg:.3f} not in [{lo:.3f}, {hi:.3f}]"
            )


# ---------------------------------------------------------------------------------------
# Batching, dtypes, compilation


def _batch(rng, n, pieces):
    bs = [_random_belief(rng) for _ in range(n)]
    b = Belief(jnp.stack([x.mean for x in bs]), jnp.stack([x.cov for x in bs]))
    return b, jnp.stack([_random_control(rng, pieces) for _ in range(n)])


@pytest.mark.parametrize("pieces", [False, True], ids=["twist", "pieces"])
def test_vmap_equals_loop(pieces):
    rng = np.random.default_rng(11)
    n = 5
    b, u = _batch(rng, n, pieces)
    us = jnp.stack([jnp.stack([_random_control(rng, pieces) for _ in range(4)]) for _ in range(n)])
    zs = jnp.asarray(rng.normal(size=(n, 3)))
    Q, R = jnp.asarray(_random_cov(rng, 2, 0.1)), jnp.asarray(_random_cov(rng, 3, 0.1))
    pv = jax.jit(jax.vmap(belief.predict, in_axes=(0, 0, None, None)))(b, u, 0.5, Q)
    uv = jax.jit(jax.vmap(belief.update, in_axes=(0, 0, None)))(b, zs, R)
    rv = jax.jit(jax.vmap(belief.rollout, in_axes=(0, 0, None, None)))(b, us, 0.5, Q)
    for i in range(n):
        bi = Belief(b.mean[i], b.cov[i])
        for got, want in [
            (jax.tree.map(lambda x, i=i: x[i], pv), _predict(bi, u[i], 0.5, Q)),
            (jax.tree.map(lambda x, i=i: x[i], uv), _update(bi, zs[i], R)),
            (jax.tree.map(lambda x, i=i: x[i], rv), _rollout(bi, us[i], 0.5, Q)),
        ]:
            assert_close(got.mean, want.mean)
            assert_close(got.cov, want.cov)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("pieces", [False, True], ids=["twist", "pieces"])
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_dtype_is_kept(model, pieces, dtype):
    rng = np.random.default_rng(13)
    b64 = _random_belief(rng)
    b = jax.tree.map(lambda x: x.astype(dtype), b64)
    u = _random_control(rng, pieces)
    us = jnp.stack([_random_control(rng, pieces) for _ in range(3)])
    # Q, R, z as NumPy float64 must not promote a float32 belief
    Q, R = _random_cov(rng, 2, 0.1), _random_cov(rng, 3, 0.1)
    z = np.asarray(b64.mean) + 0.1
    # references: the NumPy baseline (predict) and a NumPy Joseph update, in float64
    m64, P64 = np.asarray(b64.mean), np.asarray(b64.cov)

    def numpy_predict(m, P, control):
        rows = np.atleast_2d(np.asarray(control, float))
        rows = np.column_stack([rows, np.ones(len(rows))]) if rows.shape[1] == 2 else rows
        return baseline.predict(m, P, rows, 0.5, Q, model)

    K = P64 @ np.linalg.inv(P64 + R)
    IK = np.eye(3) - K
    rolled, (m, P) = [], (m64, P64)
    for control in us:
        m, P = numpy_predict(m, P, control)
        rolled.append((m, P))
    cases = [
        (_predict(b, u, 0.5, Q, model=model), numpy_predict(m64, P64, u)),
        (_update(b, z, R), (m64 + K @ (z - m64), IK @ P64 @ IK.T + K @ R @ K.T)),
        (_rollout(b, us, 0.5, Q, model=model), [np.stack(x) for x in zip(*rolled, strict=True)]),
    ]
    for got, ref in cases:
        for g, r in zip(got, ref, strict=True):
            assert g.dtype == dtype
            assert_close(g, np.asarray(r).astype(dtype))


class _CompileCounter:
    """Counts JAX traces and backend compilations while active (jax.monitoring events)."""

    EVENTS = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/backend_compile_duration",
    )

    def __init__(self):
        self.count = 0

    def _listen(self, event, duration, **kwargs):
        if event in self.EVENTS:
            self.count += 1

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self._listen)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self._listen)


def test_second_rollout_call_compiles_nothing():
    rng = np.random.default_rng(17)
    batched = jax.jit(jax.vmap(belief.rollout, in_axes=(0, 0, None, None)))
    b, _ = _batch(rng, 7, False)
    us = jnp.asarray(rng.uniform(-1, 1, size=(7, 5, 2)))
    Q = jnp.asarray(_random_cov(rng, 2, 0.1))
    with _CompileCounter() as first:
        jax.block_until_ready(batched(b, us, 0.5, Q))
    assert first.count >= 1  # the counter sees compilations
    b2, _ = _batch(rng, 7, False)
    args = jax.block_until_ready((b2, us * 2.0, 0.25, Q * 3.0))  # new values, same types
    with _CompileCounter() as second:
        jax.block_until_ready(batched(*args))
    assert second.count == 0


def test_eager_steps_and_predictions_of_pieces_compile_nothing_after_the_first():
    """Outside jit, stepping and predicting pieces (P > 1, chained by a scan over the
    pieces) compiles once per shape, not at every call."""
    first_u = jnp.asarray([[1.0, 0.3, 0.5], [1.0, -0.2, 0.5]])
    other_u = jnp.asarray([[0.5, -0.1, 0.25], [-1.0, 0.4, 0.75]])
    b = Belief(jnp.zeros(3), 0.01 * jnp.eye(3))
    Q = 0.04 * jnp.eye(2)

    def calls(u):
        return dynamics.step(b.mean, u, 1.0), belief.predict(b, u, 1.0, Q)

    with _CompileCounter() as first:
        jax.block_until_ready(calls(first_u))
    assert first.count >= 1
    with _CompileCounter() as again:
        jax.block_until_ready(calls(other_u))
    assert again.count == 0


# ---------------------------------------------------------------------------------------
# Validation at the boundary

_GOOD3 = [[0.04, 0.01, 0.0], [0.01, 0.04, 0.0], [0.0, 0.0, 0.01]]
# Bad input (every field): tests/test_bad_input.py.


def test_validation_accepts_good_input():
    Q = belief.check_covariance("Q", [[0.04, 0.001], [0.001, 0.01]], 2)
    assert Q.shape == (2, 2) and Q.dtype == np.float64
    assert belief.check_covariance("Q", np.diag([0.0, 0.01]), 2, allow_singular=True).shape == (
        2,
        2,
    )
    assert belief.check_covariance("Q", np.eye(2, dtype=np.float32) * 1e-3, 2).dtype == np.float32
    assert belief.check_dt(np.float32(0.25)) == 0.25
    assert belief.check_controls([[1.0, 0.0]]).shape == (1, 2)
    assert belief.check_controls([[[1.0, 0.0, 0.5], [1.0, 1.0, 0.5]]]).shape == (1, 2, 3)
    assert belief.check_controls([1.0, 0.5], "u", steps=False).shape == (2,)
    b = belief.make_belief(np.zeros(3), np.asarray(_GOOD3))
    assert isinstance(b, Belief) and b.mean.dtype == jnp.float64
    b32 = belief.make_belief(np.zeros(3, np.float32), np.asarray(_GOOD3, np.float32))
    assert b32.mean.dtype == jnp.float32 and b32.cov.dtype == jnp.float32
    assert belief.make_belief([0, 0, 0], _GOOD3, dtype=jnp.float32).cov.dtype == jnp.float32


@pytest.mark.parametrize(
    "mean, cov",
    [
        (np.zeros(2), _GOOD3),
        ([0.0, np.nan, 0.0], _GOOD3),
        (np.zeros(3), np.eye(2)),
        (np.zeros(3), np.triu(np.ones((3, 3)))),
        (np.zeros(3), np.diag([1.0, -1.0, 1.0])),
    ],
    ids=["mean-shape", "mean-nan", "cov-shape", "cov-asymmetric", "cov-indefinite"],
)
def test_check_belief_refuses_what_make_belief_refuses_with_its_message(mean, cov):
    with pytest.raises(ValueError) as made:
        belief.make_belief(mean, cov)
    with pytest.raises(ValueError) as checked:
        belief.check_belief(mean, cov)
    assert str(checked.value) == str(made.value)


def test_check_belief_returns_the_values_as_numpy_in_their_own_dtype():
    m, c = belief.check_belief(jnp.arange(3, dtype=jnp.float32), np.asarray(_GOOD3, np.float32))
    assert type(m) is np.ndarray and type(c) is np.ndarray
    assert m.dtype == c.dtype == np.float32
    np.testing.assert_array_equal(m, [0, 1, 2])
    np.testing.assert_array_equal(c, np.asarray(_GOOD3, np.float32))


def test_validation_refuses_tracers():
    with pytest.raises(TypeError, match="tracer"):
        jax.jit(lambda Q: belief.check_covariance("Q", Q, 2))(jnp.eye(2))
