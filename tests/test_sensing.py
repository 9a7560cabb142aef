"""Position-dependent sensing (beacons): the sensor model, the EKF that predicts with it
(against filterpy), the closed loop's noise, the cost-to-go's band, TOML, and the
light-dark world, where it changes the way taken."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tomli_w
from filterpy.kalman import ExtendedKalmanFilter
from helpers import assert_close

import jaxnav
from jaxnav import belief, costtogo, dynamics, scenarios
from jaxnav.status import Outcome


def beacon_world(gain=1.5, beacons=((2.0, 1.0), (-1.0, -2.0)), **kw):
    return scenarios.make_scenario(
        [0.0, 0.0, 0.3],
        [6.0, 0.0, 0.0],
        start_std=[0.3, 0.3, 0.1],
        actuator_std=[0.1, 0.05],
        sensor_std=[0.05, 0.08, 0.03],
        beacons=beacons,
        sensing_gain=gain,
        **kw,
    )


def test_sensor_cov_is_the_sensor_covariance_scaled_by_the_nearest_beacon():
    s = beacon_world()
    rng = np.random.default_rng(0)
    R = np.asarray(s.R)
    for xy in rng.uniform(-4, 4, (20, 2)):
        d = min(np.hypot(*(xy - np.array(b))) for b in ((2.0, 1.0), (-1.0, -2.0)))
        np.testing.assert_allclose(
            s.sensor_cov(jnp.asarray(xy)), (1 + 1.5 * d) ** 2 * R, rtol=1e-12
        )
        assert float(s.sensor_scale(jnp.asarray(xy))) == pytest.approx(1 + 1.5 * d, rel=1e-12)
    np.testing.assert_allclose(s.sensor_cov(jnp.array([2.0, 1.0])), R, rtol=1e-12)  # at a beacon
    plain = scenarios.load("paper-fig4a")
    assert plain.sensor_cov(jnp.array([3.0, 4.0])) is plain.R
    assert float(plain.sensor_scale(jnp.array([3.0, 4.0]))) == 1.0


def test_the_expected_updates_use_the_sensor_at_each_predicted_mean_as_filterpy():
    """belief.rollout with R = Scenario.sensor_cov against filterpy's EKF: predict with the
    model's Jacobians, then update by a measurement equal to the predicted mean with the
    covariance at that mean."""
    s = beacon_world()
    dt = 0.8
    us = np.array([[1.0, 0.3], [0.8, -0.4], [-0.5, 0.2], [1.2, 0.0], [0.7, 0.5]])
    got = belief.rollout(s.belief, jnp.asarray(us), dt, s.Q, R=s.sensor_cov)
    ekf = ExtendedKalmanFilter(dim_x=3, dim_z=3)
    ekf.x, ekf.P = np.asarray(s.start)[:, None], np.asarray(s.start_cov)
    for k, u in enumerate(us):
        x = jnp.asarray(ekf.x[:, 0])
        F, G = dynamics.jacobians(x, jnp.asarray(u), dt)
        ekf.F, ekf.Q = np.asarray(F), np.asarray(G) @ np.asarray(s.Q) @ np.asarray(G).T
        ekf.predict()
        ekf.x = np.asarray(dynamics.step(x, jnp.asarray(u), dt))[:, None]  # nonlinear mean
        R = (
            np.asarray(s.R)
            * (1 + 1.5 * min(np.hypot(*(ekf.x[:2, 0] - b)) for b in ((2.0, 1.0), (-1.0, -2.0))))
            ** 2
        )
        ekf.update(ekf.x.copy(), HJacobian=lambda x: np.eye(3), Hx=lambda x: x, R=R)
        assert_close(got.mean[k], ekf.x[:, 0])
        assert_close(got.cov[k], ekf.P)
    # and the sensor's growth matters: with R everywhere as at a beacon, the posteriors shrink
    flat = belief.rollout(s.belief, jnp.asarray(us), dt, s.Q, R=s.R)
    assert np.all(
        np.trace(np.asarray(flat.cov), axis1=1, axis2=2)
        < np.trace(np.asarray(got.cov), axis1=1, axis2=2)
    )


CONSISTENCY = jaxnav.PlannerConfig(rule="paper", num_durations=16, families=("words", "arc"))


def test_the_closed_loop_draws_the_sensor_noise_where_the_vehicle_is():
    """One step from a broad start belief: the filter's posterior uses R at its predicted
    mean (checked against the Joseph form in NumPy), and its errors are consistent with it
    (mean NEES 3 within a 3σ band over 400 seeds), which holds only if the measurement
    noise was drawn with the std at the true position (here 2 to 5 times the beacon's)."""
    s = beacon_world()
    n = 400
    eps = jaxnav.simulate_many(jax.random.split(jax.random.key(3), n), s, CONSISTENCY, max_steps=1)
    moved = np.asarray(eps.metrics.steps) == 1
    assert moved.sum() >= 390
    nees = []
    for i in np.flatnonzero(moved):
        prior = belief.predict(s.belief, eps.controls[i, 0], CONSISTENCY.dt, s.Q)
        P, m = np.asarray(prior.cov), np.asarray(prior.mean)
        R = np.asarray(s.sensor_cov(jnp.asarray(m[:2])))
        K = P @ np.linalg.inv(P + R)
        joseph = (np.eye(3) - K) @ P @ (np.eye(3) - K).T + K @ R @ K.T
        np.testing.assert_allclose(eps.covs[i, 1], joseph, rtol=1e-9, atol=1e-12)
        e = np.asarray(eps.means[i, 1] - eps.true_poses[i, 1])
        nees.append(e @ np.linalg.solve(joseph, e))
    scale = [float(s.sensor_scale(eps.true_poses[i, 1, :2])) for i in np.flatnonzero(moved)]
    assert min(scale) > 1.5
    assert abs(np.mean(nees) - 3.0) <= 3 * np.sqrt(6 / len(nees))


def test_the_band_sigma_follows_the_local_sensor():
    s = beacon_world(beacons=((2.0, 1.0),))
    xs, ys = np.array([2.0, 3.0, 5.0, 8.0]), np.array([1.0])
    grid = costtogo.sigma_grid(s, xs, ys)
    assert grid[0, 0] == pytest.approx(costtogo.expected_sigma(s), rel=1e-9)  # at the beacon
    for x, sigma in zip(xs, grid[:, 0], strict=True):
        scaled = dataclasses.replace(s, R=(1 + 1.5 * (x - 2.0)) ** 2 * s.R)
        assert sigma == pytest.approx(costtogo.expected_sigma(scaled), rel=1e-3)  # interpolated
    assert np.all(np.diff(grid[:, 0]) > 0)


def test_sensing_round_trips_through_toml_and_bad_tables_are_refused(tmp_path):
    s = scenarios.load("light-dark")
    scenarios.save(s, tmp_path / "ld.toml")
    again = scenarios.load(tmp_path / "ld.toml")
    np.testing.assert_array_equal(np.asarray(again.beacons), np.asarray(s.beacons))
    assert float(again.sensing_gain) == float(s.sensing_gain) == 0.7
    assert scenarios.to_dict(again) == scenarios.to_dict(s)
    assert "sensing" not in scenarios.to_dict(scenarios.load("room"))
    doc = scenarios.to_dict(s)
    for sensing, message in (
        ({"gain": 1.0}, r"sensing\.gain and sensing\.beacons go together"),
        ({"beacons": [[1.0, 2.0]]}, r"sensing\.gain and sensing\.beacons go together"),
        ({"beacons": [[1.0, 2.0]], "gain": -1.0}, r"sensing\.gain must be finite and >= 0"),
        ({"beacons": [[1.0, 2.0, 3.0]], "gain": 1.0}, r"sensing\.beacons must have shape \(M, 2\)"),
        (
            {"beacons": [[1.0, 2.0]], "gain": 1.0, "range": 3},
            r"unknown key\(s\) \['range'\] in \[sensing\]",
        ),
    ):
        path = tmp_path / "bad.toml"
        path.write_text(tomli_w.dumps({**doc, "sensing": sensing}))
        with pytest.raises(ValueError, match=message):
            scenarios.load(path)


def crossing_heights(poses, x=7.0):
    """The y of each path (T, 3) where it first crosses x (nan if it never does)."""
    out = []
    for path in poses:
        i = np.flatnonzero((path[:-1, 0] < x) & (path[1:, 0] >= x))
        if i.size == 0:
            out.append(np.nan)
            continue
        a, b = path[i[0]], path[i[0] + 1]
        out.append(a[1] + (x - a[0]) / (b[0] - a[0]) * (b[1] - a[1]))
    return np.array(out)


def test_light_dark_goes_past_the_beacon_and_without_it_through_the_short_doorway():
    """The same world with and without the beacon (the sensor as good everywhere as at the
    beacon). Without it the cost-to-go's own path takes the straight doorway (y = 4); with
    it, driving on through that doorway costs 1.5 s more than without (its band is scaled
    by the belief the sensor allows there); and in closed loop (8 fixed seeds, default
    config) the vehicle reaches the goal through the northern doorway (y = 7), past the
    beacon."""
    s = scenarios.load("light-dark")
    flat = dataclasses.replace(
        s, beacons=jnp.zeros((0, 2), s.R.dtype), sensing_gain=0.0 * s.sensing_gain
    )
    flat_table, table = costtogo.build(flat), costtogo.build(s)
    _, poses = costtogo.greedy(flat_table, flat.start, 40, repeat=2)
    assert abs(crossing_heights(np.asarray(poses)[None])[0] - 4.0) < 0.4
    before = jnp.asarray([6.0, 4.0, 0.0], s.start.dtype)
    assert float(costtogo.lookup(table, before)) > float(costtogo.lookup(flat_table, before)) + 1.5
    keys = jax.random.split(jax.random.key(20261220), 8)
    eps = jaxnav.simulate_many(keys, s, jaxnav.PlannerConfig(), max_steps=40)
    outcome = np.asarray(eps.metrics.outcome)
    assert np.sum(outcome == Outcome.GOAL) >= 7 and np.sum(outcome == Outcome.COLLISION) == 0
    heights = crossing_heights(np.asarray(eps.true_poses)[outcome == Outcome.GOAL])
    assert np.all(np.abs(heights - 7.0) < 0.4), heights


def test_plot_map_marks_the_beacons():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxnav import plotting

    s = scenarios.load("light-dark")
    fig, ax = plt.subplots()
    plotting.plot_map(ax, s)
    (line,) = [ln for ln in ax.lines if ln.get_label() == "beacons"]
    np.testing.assert_array_equal(np.stack(line.get_data(), 1), np.asarray(s.beacons))
    plt.close(fig)


def test_the_sensor_model_refuses_a_position_of_the_wrong_shape():
    for s in (beacon_world(), scenarios.load("paper-fig4a")):
        with pytest.raises(ValueError, match=r"xy: expected a position \(2,\)"):
            s.sensor_cov(jnp.zeros(3))
