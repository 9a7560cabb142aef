"""Candidate families: grid layout, masks, and which candidates reach the goal."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav import reeds_shepp as rs
from jaxnav.planner import candidates as cand

G = 8
START = jnp.array([0.3, -0.2, 0.4])
GOAL = jnp.array([3.0, 1.5, -1.0])
R, V = 1.3, 0.8
STEP = cand.grid_step(V / R, G, 2 * np.pi)

generate = jax.jit(cand.generate, static_argnums=(4, 6))


@pytest.fixture(scope="module")
def batch():
    return generate(START, GOAL, R, V, G, STEP, ("words", "arc"))[0]


def ends(batch):
    return jax.vmap(lambda s, ell: rs.integrate(START, (s, ell), R))(
        batch.path.steer, batch.path.lengths
    )


def test_layout_and_counts(batch):
    assert batch.path.steer.shape == (54 * G, cand.NUM_SEGMENTS)
    assert batch.path.lengths.shape == (54 * G, cand.NUM_SEGMENTS)
    np.testing.assert_array_equal(batch.family, [0] * 48 * G + [1] * 6 * G)
    np.testing.assert_array_equal(batch.offset[:G], np.arange(G) - G // 2)


def test_word_variants_change_only_the_first_arc(batch):
    paths, totals = rs.all_paths(START, GOAL, R)
    words = batch.path.word[: 48 * G].reshape(48, G)
    np.testing.assert_array_equal(words, np.repeat(np.arange(48)[:, None], G, axis=1))
    lengths = np.asarray(batch.path.lengths[: 48 * G]).reshape(48, G, 6)
    np.testing.assert_array_equal(lengths[:, :, 1:5], np.repeat(paths.lengths[:, None, 1:], G, 1))
    np.testing.assert_array_equal(lengths[:, :, 5], 0)
    # offset 0 is the word itself; the first arc grows by v * step per offset
    np.testing.assert_allclose(lengths[:, G // 2, 0], paths.lengths[:, 0], rtol=1e-12)
    first = np.abs(lengths[:, :, 0])
    valid = np.asarray(batch.valid[: 48 * G]).reshape(48, G)
    tau = np.abs(paths.lengths[:, 0])[:, None] / V + (np.arange(G) - G // 2) * STEP
    np.testing.assert_allclose(first[valid], V * tau[valid], rtol=1e-12, atol=1e-12)
    # masks: infeasible words everywhere, negative durations of feasible words
    feasible = np.isfinite(totals)
    np.testing.assert_array_equal(valid, feasible[:, None] & (tau >= 0))
    assert valid.sum() > 0 and (~valid).sum() > 0


def test_reaches_goal_is_true_where_the_path_ends_at_the_goal(batch):
    end = np.asarray(ends(batch))
    err = np.hypot(end[:, 0] - GOAL[0], end[:, 1] - GOAL[1])
    yaw_err = np.abs(np.angle(np.exp(1j * (end[:, 2] - GOAL[2]))))
    closes = (err < 1e-9) & (yaw_err < 1e-9)
    reach = np.asarray(batch.reaches_goal)
    assert reach.sum() == 6 * G + np.isfinite(rs.all_paths(START, GOAL, R)[1]).sum()
    assert np.all(closes[reach])
    # the changed word variants miss the goal (their first arc changed by >= one step)
    word_changed = np.asarray(batch.valid & (batch.family == 0) & (batch.offset != 0))
    assert not np.any(closes[word_changed])


def test_arc_family_starts_with_its_first_arc(batch):
    arc = slice(48 * G, None)
    steer0 = np.asarray(batch.path.steer[arc, 0]).reshape(6, G)
    ell0 = np.asarray(batch.path.lengths[arc, 0]).reshape(6, G)
    np.testing.assert_array_equal(steer0[:, 0], [1, 0, -1, 1, 0, -1])
    np.testing.assert_allclose(
        ell0,
        np.array([1, 1, 1, -1, -1, -1])[:, None] * V * STEP * np.arange(G)[None, :],
        rtol=1e-12,
        atol=1e-15,
    )
    np.testing.assert_allclose(batch.first_arc[arc].reshape(6, G), np.abs(ell0) / V, rtol=1e-12)
