"""Moving obstacles: their prediction and Kalman update (against closed forms and filterpy),
the collision bound against a Monte Carlo of both motions, TOML, and the crossing world."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tomli_w
from filterpy.kalman import KalmanFilter
from helpers import assert_close

import jaxnav
from jaxnav import belief, scenarios
from jaxnav.planner import risk
from jaxnav.status import Outcome


def random_spd(rng, n, scale):
    a = rng.standard_normal((n, n))
    return scale * (a @ a.T + 0.1 * np.eye(n))


def test_mover_prediction_is_the_constant_velocity_closed_form():
    rng = np.random.default_rng(0)
    for _ in range(10):
        m, P, t = rng.normal(size=4), random_spd(rng, 4, 0.05), rng.uniform(0, 5)
        mean, cov = belief.predict_mover(jnp.asarray(m), jnp.asarray(P), t)
        assert_close(mean, np.concatenate([m[:2] + t * m[2:], m[2:]]))
        pp = P[:2, :2] + t * (P[:2, 2:] + P[2:, :2]) + t * t * P[2:, 2:]
        assert_close(cov[:2, :2], pp)
        F = np.block([[np.eye(2), t * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
        assert_close(cov, F @ P @ F.T)


def test_mover_tracking_matches_filterpy():
    """Predict one step, update by a position measurement, 20 times, as filterpy's linear
    Kalman filter does."""
    rng = np.random.default_rng(1)
    dt = 0.7
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x, kf.P = rng.normal(size=(4, 1)), random_spd(rng, 4, 0.1)
    kf.F = np.block([[np.eye(2), dt * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
    kf.H, kf.Q = np.eye(2, 4), np.zeros((4, 4))
    mean, cov = jnp.asarray(kf.x[:, 0]), jnp.asarray(kf.P)
    for _ in range(20):
        R = random_spd(rng, 2, 0.02)
        z = rng.normal(size=2)
        kf.predict()
        kf.update(z[:, None], R=R)
        mean, cov = belief.update_mover(
            *belief.predict_mover(mean, cov, dt), jnp.asarray(z), jnp.asarray(R)
        )
        assert_close(mean, kf.x[:, 0])
        assert_close(cov, kf.P)


def crossing_world(mover_std=0.2, std=0.1, **mover):
    table = {
        "position": [2.0, -2.0],
        "velocity": [0.0, 1.0],
        "velocity_std": [mover_std] * 2,
        "radius": 0.3,
    }
    return scenarios.make_scenario(
        [0.0, 0.0, 0.0],
        [6.0, 0.0, 0.0],
        start_std=[std] * 3,
        actuator_std=[std] * 2,
        sensor_std=[std] * 3,
        vehicle_radius=0.1,
        movers=[{**table, **mover}],
    )


def mc_with_mover(b, us, s, n=20000, seed=0, per_step=40):
    """NumPy Monte Carlo: the vehicle's start from its belief, one actuator error per step,
    exact arc motion; the mover's state from its estimate, constant velocity; then the
    vehicle braked at its end for as long again (the bound's tail). A collision is a
    distance below the summed radii at any of the instants."""
    rng = np.random.default_rng(seed)
    dt = 1.0
    x = np.asarray(b.mean) + rng.standard_normal((n, 3)) @ np.linalg.cholesky(np.asarray(b.cov)).T
    w = rng.standard_normal((len(us), n, 2)) @ np.linalg.cholesky(np.asarray(s.Q)).T
    state = (
        np.asarray(s.movers[0])
        + rng.standard_normal((n, 4))
        @ np.linalg.cholesky(np.asarray(s.mover_covs[0]) + 1e-12 * np.eye(4)).T
    )
    reach = float(s.mover_radii[0] + s.vehicle_radius)
    hit = np.zeros(n, bool)
    t = 0.0
    for k, step in enumerate(np.asarray(us)):
        for v, om, frac in step:
            for _ in range(per_step if frac > 0 else 0):
                tau = frac * dt / per_step
                vv, oo = v + w[k, :, 0], om + w[k, :, 1]
                th = x[:, 2]
                turn = oo * tau
                small = np.abs(turn) < 1e-9
                safe = np.where(small, 1.0, oo)
                x = np.stack(
                    [
                        x[:, 0]
                        + np.where(
                            small,
                            vv * tau * np.cos(th),
                            vv / safe * (np.sin(th + turn) - np.sin(th)),
                        ),
                        x[:, 1]
                        + np.where(
                            small,
                            vv * tau * np.sin(th),
                            -vv / safe * (np.cos(th + turn) - np.cos(th)),
                        ),
                        th + turn,
                    ],
                    1,
                )
                t += tau
                mover = state[:, :2] + t * state[:, 2:]
                hit |= np.hypot(*(x[:, :2] - mover).T) < reach
    for extra in np.linspace(0, len(us) * dt, 40 * len(us)):
        mover = state[:, :2] + (t + extra) * state[:, 2:]
        hit |= np.hypot(*(x[:, :2] - mover).T) < reach
    return float(hit.mean())


bound = jax.jit(lambda b, us, s: risk.collision_bound(b, us, 1.0, s))


@pytest.mark.parametrize(
    ("speed", "mover_std", "start"),
    [
        (1.0, 0.2, (2.0, -2.0)),
        (0.5, 0.1, (2.0, -2.5)),
        (0.0, 0.1, (0.8, -1.2)),
        (1.0, 0.3, (4.0, -3.0)),
    ],
)
def test_the_bound_with_a_mover_dominates_monte_carlo(speed, mover_std, start):
    """Straight on at ``speed`` for 3 s while the mover crosses the way: the bound against a
    Monte Carlo of both motions (3σ binomial band), and not vacuous where it is small.
    Measured (``-s``): 0.28 against 0.021 for the braked vehicle with the mover passing
    0.4 m clear, where every window of the pass counts it again."""
    s = crossing_world(mover_std, position=list(start))
    us = jnp.zeros((3, 7, 3)).at[:, 0].set(jnp.array([speed, 0.0, 1.0]))
    got = float(bound(s.belief, us, s))
    mc = mc_with_mover(s.belief, us, s)
    assert got >= mc - 3 * np.sqrt(mc * (1 - mc) / 20000), (got, mc)
    print(f"\nmover, speed {speed}: bound {got:.3g}, Monte Carlo {mc:.3g}")
    if mc < 0.05:  # a near pass: not vacuous (the union over windows counts it several times)
        assert got < 0.5, (got, mc)


def test_a_mover_far_away_adds_nothing_and_one_on_the_vehicle_makes_it_certain():
    far = crossing_world(position=[50.0, 50.0])
    us = jnp.zeros((3, 7, 3)).at[:, 0].set(jnp.array([1.0, 0.0, 1.0]))
    assert float(bound(far.belief, us, far)) < 1e-12
    near = crossing_world(position=[0.0, 0.0], velocity=[0.0, 0.0], mover_std=0.01)
    assert float(bound(near.belief, us, near)) == 1.0


def test_movers_round_trip_through_toml_and_bad_tables_are_refused(tmp_path):
    s = scenarios.load("crossing")
    assert s.movers.shape == (1, 4) and s.mover_covs.shape == (1, 4, 4)
    np.testing.assert_allclose(np.diag(np.asarray(s.mover_covs[0])), [0, 0, 0.01, 0.01])
    scenarios.save(s, tmp_path / "c.toml")
    again = scenarios.load(tmp_path / "c.toml")
    for field in ("movers", "mover_covs", "mover_radii"):
        np.testing.assert_array_equal(
            np.asarray(getattr(again, field)), np.asarray(getattr(s, field))
        )
    doc = scenarios.to_dict(s)
    mover = doc["movers"][0]
    for change, message in (
        ({"velocity": None}, r"movers\[0\] needs a velocity"),
        ({"position": None}, r"movers\[0\] needs a position"),
        ({"velocity_std": [-0.1, 0.1]}, r"movers\[0\]\.velocity_std must be >= 0"),
        ({"radius": -1.0}, r"movers\[0\]\.radius must be finite and >= 0"),
        ({"velocity": [1.0]}, r"movers\[0\]\.velocity must have shape \(2,\)"),
        ({"heading": 1.0}, r"movers\[0\]: unknown key\(s\) \['heading'\]"),
    ):
        table = {k: v for k, v in {**mover, **change}.items() if v is not None}
        path = tmp_path / "bad.toml"
        path.write_text(tomli_w.dumps({**doc, "movers": [table]}))
        with pytest.raises(ValueError, match=message) as err:
            scenarios.load(path)
        assert str(path) in str(err.value)


@functools.cache
def crossing_episodes():
    """8 fixed seeds of the crossing world at the default config (shared by two tests)."""
    keys = jax.random.split(jax.random.key(20261221), 8)
    return jaxnav.simulate_many(
        keys, scenarios.load("crossing"), jaxnav.PlannerConfig(), max_steps=40
    )


def test_the_vehicle_passes_behind_the_crossing_pedestrian():
    """The crossing world, 8 fixed seeds, default config: the goal in at least 7, no
    collision, and where the vehicle crosses the pedestrian's line (x = 6.5) the pedestrian
    has already gone by (it is north of the vehicle by more than their radii)."""
    eps = crossing_episodes()
    outcome = np.asarray(eps.metrics.outcome)
    assert np.sum(outcome == Outcome.GOAL) >= 7 and np.sum(outcome == Outcome.COLLISION) == 0
    poses, movers = np.asarray(eps.true_poses), np.asarray(eps.mover_positions)
    assert movers.shape == (8, 41, 1, 2)
    # the pedestrian walks on at its own (drawn) velocity, whatever the vehicle does
    np.testing.assert_allclose(
        np.diff(movers[:, :12, 0], axis=1),
        np.diff(movers[:, :2, 0], axis=1).repeat(11, 1),
        atol=1e-5,
    )
    for i in np.flatnonzero(outcome == Outcome.GOAL):
        k = np.flatnonzero(poses[i, :, 0] >= 6.5)[0]
        assert movers[i, k, 0, 1] - poses[i, k, 1] > 0.4, (i, movers[i, k, 0], poses[i, k])


def test_plots_draw_the_movers_and_their_predicted_ellipses(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Ellipse

    from jaxnav import plotting

    s = scenarios.load("crossing")
    eps = jaxnav.simulate_many(
        jax.random.split(jax.random.key(20261221), 8), s, jaxnav.PlannerConfig(), max_steps=40
    )
    episode = jax.tree.map(lambda a: a[0], eps)
    decision = jaxnav.plan(s.belief, s, jaxnav.PlannerConfig())
    fig, ax = plt.subplots()
    plotting.plot_map(ax, s)
    (disc,) = [p for p in ax.patches if isinstance(p, Circle) and p.get_label() == "movers"]
    np.testing.assert_allclose(disc.center, np.asarray(s.movers[0, :2]))
    before = len(ax.patches)
    plotting.plot_decision(ax, s, s.start, decision)
    dashed = [
        p for p in ax.patches[before:] if isinstance(p, Ellipse) and p.get_linestyle() == "--"
    ]
    assert len(dashed) == decision.beliefs.mean.shape[0]  # one per step end
    for j, ellipse in enumerate(dashed):  # at the mover's mean (j + 1) seconds on, as wide as 1σ
        mean, cov = belief.predict_mover(s.movers[0], s.mover_covs[0], j + 1.0)
        np.testing.assert_allclose(ellipse.center, np.asarray(mean[:2]), atol=1e-6)
        assert max(ellipse.width, ellipse.height) == pytest.approx(
            2 * np.sqrt(np.linalg.eigvalsh(np.asarray(cov[:2, :2]))[-1]), rel=1e-5
        )
    lines = len(ax.lines)
    plotting.plot_episode(ax, episode)
    n = int(episode.metrics.steps) + 1
    mover_line = ax.lines[lines + 2]
    np.testing.assert_allclose(mover_line.get_xydata(), np.asarray(episode.mover_positions[:n, 0]))
    plt.close(fig)
    gif = tmp_path / "crossing.gif"
    plotting.animate_episode(gif, s, episode)
    assert gif.stat().st_size > 1000


def test_mppi_costs_the_movers_where_their_mean_will_be():
    from jaxnav import mppi

    s = crossing_world(position=[2.0, -2.0], velocity=[0.0, 1.0])
    poses = jnp.stack([jnp.linspace(0.5, 4.0, 8), jnp.zeros(8), jnp.zeros(8)], axis=-1)
    got = np.asarray(mppi._mover_clearance(poses, 0.5, s))
    t = 0.5 * np.arange(1, 9)
    mover = np.stack([np.full(8, 2.0), -2.0 + t], -1)
    want = np.hypot(*(np.asarray(poses[:, :2]) - mover).T) - 0.3 - 0.1
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert got.min() < 0  # this straight run meets the mover at t = 2 s
    none = scenarios.load("paper-fig4a")
    assert np.all(np.asarray(mppi._mover_clearance(poses, 0.5, none)) == np.finfo(np.float64).max)


def test_mover_functions_refuse_bad_shapes():
    m, P = jnp.zeros(4), jnp.eye(4)
    with pytest.raises(
        ValueError, match=r"expected a mover's \(x, y, vx, vy\) \(4,\) and \(4, 4\)"
    ):
        belief.predict_mover(jnp.zeros(3), P, 1.0)
    with pytest.raises(ValueError, match="t: expected a scalar time"):
        belief.predict_mover(m, P, jnp.ones(2))
    with pytest.raises(ValueError, match=r"z, R: expected shapes \(2,\), \(2, 2\)"):
        belief.update_mover(m, P, jnp.zeros(3), jnp.eye(2))
