"""Scenario container: validation, uncertainty knob, TOML round trip, pytree behaviour."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import build

from jaxnav import scenarios


def test_builtins_load_and_are_valid():
    names = scenarios.builtin_names()
    assert {"paper-fig4a", "paper-fig4b", "paper-fig5", "paper-fig2"} <= set(names)
    for name in names:
        s = scenarios.load(name)
        assert s.name == name
        assert s.obstacles.shape[1] == 2 and s.obstacles.shape[0] == s.obstacle_radii.shape[0]


def test_paper_fig4_share_the_world_and_differ_in_sigma():
    a, b = scenarios.load("paper-fig4a"), scenarios.load("paper-fig4b")
    np.testing.assert_array_equal(a.start, [7.0, 13.0, 0.0])
    np.testing.assert_allclose(a.goal, [12.0, 15.0, np.pi / 2])
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    np.testing.assert_allclose(np.sqrt(np.diag(a.R)), 0.1)
    np.testing.assert_allclose(np.sqrt(np.diag(b.R)), 0.2)
    np.testing.assert_allclose(a.with_uncertainty(0.2).Q, b.Q)


def test_with_uncertainty_sets_all_three_noise_models():
    s = build().with_uncertainty(0.3)
    np.testing.assert_allclose(s.start_cov, 0.09 * np.eye(3))
    np.testing.assert_allclose(s.Q, 0.09 * np.eye(2))
    np.testing.assert_allclose(s.R, 0.09 * np.eye(3))
    with pytest.raises(ValueError, match="sigma"):
        s.with_uncertainty(0.0)


def test_toml_round_trip_is_exact(tmp_path):
    s = build(
        start_cov=[[0.02, 0.01, 0.0], [0.01, 0.03, 0.0], [0.0, 0.0, 0.01]],
        start_std=None,
        obstacle_radii=[0.1, 0.3],
        vehicle_radius=0.25,
        name="round-trip",
        bounds=[-1, 4, -2, 2],
    )
    path = tmp_path / "s.toml"
    scenarios.save(s, path)
    t = scenarios.load(path)
    assert (t.name, t.bounds) == (s.name, s.bounds)
    for leaf_s, leaf_t in zip(jax.tree.leaves(s), jax.tree.leaves(t), strict=True):
        np.testing.assert_array_equal(leaf_s, leaf_t)


def test_scenario_is_a_pytree_with_static_name():
    s = build(name="pytree")
    leaves, treedef = jax.tree.flatten(s)
    assert len(leaves) == 19  # the 19 array fields; name, bounds, noise_model static
    assert jax.tree.unflatten(treedef, leaves).name == "pytree"
    moved = jax.jit(lambda sc: sc.start + 1.0)(s)
    np.testing.assert_allclose(moved, [1.0, 1.0, 1.0])


def test_astype_and_default_dtype():
    s = build()
    assert s.start.dtype == jnp.float64  # conftest enables x64
    s32 = s.astype(jnp.float32)
    assert all(leaf.dtype == jnp.float32 for leaf in jax.tree.leaves(s32))
    assert s32.with_uncertainty(0.1).Q.dtype == jnp.float32


def test_no_obstacles_is_allowed():
    s = build(obstacles=[])
    assert s.obstacles.shape == (0, 2) and s.obstacle_radii.shape == (0,)


def test_a_scenario_of_numpy_arrays_is_checked_again_after_it_changes():
    # check_scenario skips a scenario it passed before only when its arrays cannot change
    s = scenarios.load("paper-fig4a")
    scenarios.check_scenario(s)
    assert scenarios.immutable_and_checked(s)
    mutable = dataclasses.replace(s, obstacles=np.array(s.obstacles))
    scenarios.check_scenario(mutable)
    assert not scenarios.immutable_and_checked(mutable)
    mutable.obstacles[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"scenario\.obstacles"):
        scenarios.check_scenario(mutable)


def test_the_planner_memo_keeps_one_table_per_scenario_object_and_rebuilds_a_changed_one():
    from jaxnav import costtogo

    s = scenarios.load("paper-fig4a")
    table = costtogo.table_for(s)
    assert costtogo.table_for(s) is table
    assert s.astype(s.start.dtype) is s and table.astype(table.values.dtype) is table
    mutable = dataclasses.replace(s, obstacles=np.array(s.obstacles))
    assert costtogo.table_for(mutable) is table  # the same world: the memo by its contents
    mutable.obstacles[:] += 0.5  # moved in place: another world, another table
    moved = costtogo.table_for(mutable)
    assert moved is not table
    costtogo.check_table(moved, mutable)
    with pytest.raises(ValueError, match="another map"):
        costtogo.check_table(table, mutable)
