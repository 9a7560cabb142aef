"""Motion model: closed-form Jacobians against autodiff, exactness of the arc step, pieces."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import EULER_TO_ARC, assert_close
from hypothesis import given
from hypothesis import strategies as st

from jaxnav import dynamics

MODELS = dynamics.MODELS
_step = jax.jit(dynamics.step, static_argnames="model")
_jac = jax.jit(dynamics.jacobians, static_argnames=("model", "noise"))


def _autodiff_jacobians(x, u, dt, model, noise="additive"):
    """(∂f/∂x, ∂f/∂w) of ``dynamics.step`` by forward-mode autodiff, w entering every twist:
    added to each moving piece ("additive"; a piece with zero twist is braked) or scaled by
    the piece's own |v|, |ω| ("proportional")."""
    pieces = u
    if u.shape == (2,):
        pieces = jnp.concatenate([u, jnp.ones((1,), u.dtype)]).reshape(1, 3)
    v, omega = pieces[:, 0], pieces[:, 1]
    if noise == "additive":
        moving = ((v != 0) | (omega != 0)).astype(x.dtype)
        gains = jnp.stack([moving, moving], axis=1)
    else:
        gains = jnp.stack([jnp.abs(v), jnp.abs(omega)], axis=1)

    def f(x, w):
        pad = jnp.concatenate(
            [gains * w[None, :], jnp.zeros((pieces.shape[0], 1), w.dtype)], axis=1
        )
        return dynamics.step(x, pieces + pad, dt, model)

    return jax.jacfwd(f, argnums=(0, 1))(x, jnp.zeros(2, x.dtype))


_autodiff = jax.jit(_autodiff_jacobians, static_argnames=("model", "noise"))


def _pieces(rng, n):
    frac = rng.uniform(0.0, 1.0, n)
    frac[rng.integers(n)] = 0.0  # one no-op row somewhere
    frac /= frac.sum()
    return jnp.asarray(np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), frac]))


finite = dict(allow_nan=False, allow_infinity=False)
st_x = st.tuples(
    st.floats(-20, 20, **finite), st.floats(-20, 20, **finite), st.floats(-7, 7, **finite)
)
st_v = st.floats(-3, 3, **finite)
st_w = st.one_of(st.just(0.0), st.just(1e-9), st.just(-1e-9), st.floats(-3, 3, **finite))
st_dt = st.floats(0.01, 2.0, **finite)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("omega", [0.0, 1e-9, -1e-9, 1e-4, 0.05, 0.2, -1.0, 3.0])
def test_jacobians_match_autodiff(model, omega):
    x = jnp.array([1.0, -2.0, 0.7])
    u = jnp.array([1.3, omega])
    F, G = _jac(x, u, 0.8, model=model)
    Fa, Ga = _autodiff(x, u, 0.8, model=model)
    assert_close(F, Fa)
    assert_close(G, Ga)


@given(x=st_x, v=st_v, w=st_w, dt=st_dt, model=st.sampled_from(MODELS))
def test_jacobians_match_autodiff_random(x, v, w, dt, model):
    x, u = jnp.array(x), jnp.array([v, w])
    F, G = _jac(x, u, dt, model=model)
    Fa, Ga = _autodiff(x, u, dt, model=model)
    assert_close(F, Fa)
    assert_close(G, Ga)


@pytest.mark.parametrize("noise", dynamics.NOISE_MODELS)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("seed", range(4))
def test_piecewise_jacobians_match_autodiff(model, seed, noise):
    rng = np.random.default_rng(seed)
    pieces = _pieces(rng, 5)
    if seed == 0:  # straight and (numerically) straight pieces
        pieces = pieces.at[1, 1].set(0.0).at[2, 1].set(1e-9)
    if seed == 1:  # a braked piece (zero twist) between moving ones
        pieces = pieces.at[2, :2].set(0.0)
    x = jnp.asarray(rng.normal(size=3))
    F, G = _jac(x, pieces, 1.3, model=model, noise=noise)
    Fa, Ga = _autodiff(x, pieces, 1.3, model=model, noise=noise)
    assert_close(F, Fa)
    assert_close(G, Ga)


@pytest.mark.parametrize("noise", dynamics.NOISE_MODELS)
@pytest.mark.parametrize("model", MODELS)
def test_braked_step_holds_the_pose_exactly(model, noise):
    """A zero command is a braked vehicle: G = 0, so no error can move it."""
    x = jnp.array([1.0, -2.0, 0.7])
    stop = jnp.array([[0.0, 0.0, 0.4], [0.0, 0.0, 0.6]])
    F, G = _jac(x, stop, 1.0, model=model, noise=noise)
    np.testing.assert_array_equal(np.asarray(G), 0.0)
    np.testing.assert_array_equal(np.asarray(F), np.eye(3))


@pytest.mark.parametrize("model", MODELS)
def test_piecewise_jacobians_are_the_chain_rule(model):
    """F = F_P⋯F_1 and G = Σ (F_P⋯F_{i+1}) G_i, from single-piece Jacobians."""
    pieces = _pieces(np.random.default_rng(7), 4)
    dt = 0.9
    x = jnp.array([0.3, -0.2, 0.9])
    F, G = np.eye(3), np.zeros((3, 2))
    for v, w, frac in np.asarray(pieces):
        Fi, Gi = _jac(x, jnp.array([v, w]), frac * dt, model=model)
        x = _step(x, jnp.array([v, w]), frac * dt, model=model)
        F, G = np.asarray(Fi) @ F, np.asarray(Fi) @ G + np.asarray(Gi)
    F2, G2 = _jac(jnp.array([0.3, -0.2, 0.9]), pieces, dt, model=model)
    assert_close(F2, F)
    assert_close(G2, G)


def test_derivatives_finite_and_continuous_at_zero_turn_rate():
    """Gradients of the arc step and of its Jacobians (what refinement differentiates)."""
    x = jnp.array([0.5, 0.5, 0.3])

    def loss(u):
        F, G = dynamics.arc_jacobians(x, u, 1.0)
        return jnp.sum(dynamics.arc_step(x, u, 1.0) ** 2) + jnp.sum(F**2) + jnp.sum(G**2)

    grad = jax.jit(jax.grad(loss))
    hess = jax.jit(jax.hessian(loss))
    g0, g1 = grad(jnp.array([1.2, 0.0])), grad(jnp.array([1.2, 1e-9]))
    h0, h1 = hess(jnp.array([1.2, 0.0])), hess(jnp.array([1.2, 1e-9]))
    assert np.all(np.isfinite(g0)) and np.all(np.isfinite(h0))
    assert_close(g0, g1, atol=1e-8)
    assert_close(h0, h1, atol=1e-8)
    # and across the series/closed-form switch of sinc (|ω dt / 2| = 0.1)
    ga, gb = grad(jnp.array([1.2, 0.2 - 1e-9])), grad(jnp.array([1.2, 0.2 + 1e-9]))
    assert_close(ga, gb, atol=1e-8)


def _textbook_arc(x, u, dt):
    px, py, th = x
    v, w = u
    if w == 0:
        return np.array([px + v * dt * np.cos(th), py + v * dt * np.sin(th), th])
    r = v / w
    return np.array(
        [
            px + r * (np.sin(th + w * dt) - np.sin(th)),
            py - r * (np.cos(th + w * dt) - np.cos(th)),
            th + w * dt,
        ]
    )


@given(x=st_x, v=st_v, w=st.one_of(st.just(0.0), st.floats(-3, -0.1), st.floats(0.1, 3)), dt=st_dt)
def test_arc_step_is_the_circular_arc(x, v, w, dt):
    got = _step(jnp.array(x), jnp.array([v, w]), dt, model="arc")
    assert_close(got, _textbook_arc(x, (v, w), dt))


@given(x=st_x, v=st_v, w=st_w, dt=st_dt)
def test_arc_half_steps_compose(x, v, w, dt):
    x, u = jnp.array(x), jnp.array([v, w])
    half = _step(_step(x, u, dt / 2, model="arc"), u, dt / 2, model="arc")
    assert_close(half, _step(x, u, dt, model="arc"))


def test_arc_step_is_the_limit_of_euler_substeps():
    x, u, dt = jnp.array([1.0, 2.0, 0.4]), jnp.array([1.5, 1.0]), 1.0

    @jax.jit
    def euler_n(n):
        return jax.lax.fori_loop(0, n, lambda i, s: dynamics.euler_step(s, u, dt / n), x)

    exact = dynamics.arc_step(x, u, dt)
    err = [float(jnp.linalg.norm(euler_n(n) - exact)) for n in (1024, 2048)]
    assert 0.45 < err[1] / err[0] < 0.55  # first order: the error halves with the step
    richardson = 2 * euler_n(2048) - euler_n(1024)  # cancels the O(1/n) term
    assert_close(richardson, exact, **EULER_TO_ARC)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_control_equals_single_piece(model, dtype):
    x = jnp.array([0.2, -0.4, 2.0], dtype)
    u = jnp.array([1.1, -0.6], dtype)
    piece = jnp.array([[1.1, -0.6, 1.0]], dtype)
    np.testing.assert_array_equal(_step(x, u, 0.7, model=model), _step(x, piece, 0.7, model=model))
    for a, b in zip(_jac(x, u, 0.7, model=model), _jac(x, piece, 0.7, model=model), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("model", MODELS)
def test_zero_fraction_pieces_are_no_ops(model):
    x = jnp.array([0.2, -0.4, 2.0])
    pieces = jnp.array([[1.0, 0.5, 0.3], [-0.5, 0.0, 0.7]])
    padded = jnp.array(
        [[9.0, 3.0, 0.0], [1.0, 0.5, 0.3], [-7.0, -2.0, 0.0], [-0.5, 0.0, 0.7], [5.0, 1.0, 0.0]]
    )
    assert_close(_step(x, padded, 1.1, model=model), _step(x, pieces, 1.1, model=model))
    for a, b in zip(
        _jac(x, padded, 1.1, model=model), _jac(x, pieces, 1.1, model=model), strict=True
    ):
        assert_close(a, b)


@pytest.mark.parametrize("model", MODELS)
def test_pieces_are_consecutive_steps(model):
    x = jnp.array([3.0, 1.0, -0.5])
    pieces = jnp.array([[1.0, 0.5, 0.25], [-0.5, 0.0, 0.5], [2.0, -1.0, 0.25]])
    dt = 2.0
    y = x
    for v, w, frac in np.asarray(pieces):
        y = _step(y, jnp.array([v, w]), frac * dt, model=model)
    assert_close(_step(x, pieces, dt, model=model), y)


@given(x=st_x, v=st_v, w=st_w, dt=st_dt)
def test_euler_is_paper_equation_6(x, v, w, dt):
    px, py, th = x
    got = _step(jnp.array(x), jnp.array([v, w]), dt, model="euler")
    assert_close(got, [px + dt * v * np.cos(th), py + dt * v * np.sin(th), th + dt * w])
    F, G = _jac(jnp.array(x), jnp.array([v, w]), dt, model="euler")
    assert_close(F, [[1, 0, -v * dt * np.sin(th)], [0, 1, v * dt * np.cos(th)], [0, 0, 1]])
    # eq. (7)-(8)'s G for a moving command; a zero command is a braked vehicle (no error)
    moving = float(v != 0 or w != 0)
    assert_close(G, moving * np.array([[dt * np.cos(th), 0], [dt * np.sin(th), 0], [0, dt]]))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("pieces", [False, True])
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_dtype_is_kept(model, pieces, dtype):
    u = jnp.array([[1.0, 0.3, 0.4], [0.5, -0.2, 0.6]]) if pieces else jnp.array([1.0, 0.3])
    x = jnp.array([1.0, 2.0, 0.5])
    ref = _step(x, u, np.float64(0.5), model=model), *_jac(x, u, 0.5, model=model)
    # dt as a NumPy float64 and u as float64 must not promote a float32 state
    out = (
        _step(x.astype(dtype), u, np.float64(0.5), model=model),
        *_jac(x.astype(dtype), u, np.float64(0.5), model=model),
    )
    for o, r in zip(out, ref, strict=True):
        assert o.dtype == dtype
        assert_close(o, np.asarray(r).astype(dtype))


def test_models_constant():
    assert dynamics.MODELS == ("arc", "euler")
    assert dynamics.arc_step(jnp.zeros(3), jnp.array([1.0, 0.0]), 1.0)[0] == 1.0
