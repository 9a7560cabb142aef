"""Figures render headless and draw what they say (counts of ellipses, lines, labels)."""

import matplotlib

matplotlib.use("Agg")
import jax
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.patches import Circle, Ellipse
from PIL import Image

from jaxnav import closed_loop, planner, plotting, scenarios, sweep

SMALL = planner.PlannerConfig(num_durations=32)


@pytest.fixture
def ax():
    fig, ax = plt.subplots()
    yield ax
    plt.close(fig)


def test_ellipse_axes_diag_and_full():
    cov = np.array([[4.0, 1.5], [1.5, 1.0]])
    assert plotting.ellipse_axes(cov, 2.0) == (8.0, 4.0, 0.0)
    w, h, angle = plotting.ellipse_axes(cov, 1.0, diagonal=False)
    vals = np.linalg.eigvalsh(cov)
    np.testing.assert_allclose([w, h], 2 * np.sqrt(vals[::-1]))
    # the major axis direction is an eigenvector of the largest eigenvalue
    u = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    np.testing.assert_allclose(cov @ u, vals[1] * u, atol=1e-12)


def test_map_draws_obstacles_goal_and_bounds(ax):
    s = scenarios.load("paper-fig4a")
    plotting.plot_map(ax, s)
    (points,) = [line for line in ax.lines if line.get_label() == "obstacles"]
    assert len(points.get_xdata()) == s.obstacles.shape[0]
    goal_circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(goal_circles) == 1  # no obstacle radii in this scenario: only the goal area
    np.testing.assert_allclose(goal_circles[0].radius, np.sqrt(float(s.goal_eps)))
    assert ax.get_xlim() == s.bounds[:2] and ax.get_ylim() == s.bounds[2:]


def test_decision_draws_both_paths_and_one_ellipse_per_step(ax):
    s = scenarios.load("paper-fig4a")
    config = SMALL
    d = planner.plan(s.belief, s, config)
    assert plotting.plot_decision(ax, s, s.start, d) is ax.figure
    labels = [line.get_label() for line in ax.lines]
    assert labels == ["planner path", "decision path"]
    assert sum(isinstance(a, Ellipse) for a in ax.patches) == config.horizon
    # the decision path starts at the start pose
    np.testing.assert_allclose(ax.lines[1].get_xydata()[0], np.asarray(s.start[:2]), atol=1e-12)


def synthetic_episode(steps=3, t=6, offset=0.0):
    """An episode of ``steps`` executed steps out of ``t`` (poses on a diagonal)."""
    poses = np.cumsum(np.ones((t + 1, 3)), axis=0) + offset
    metrics = closed_loop.Metrics(
        *[np.asarray(v) for v in (1, True, False, steps, 3.0, 3.0, 0, 1.0, 2.0, 0.1)]
    )
    return closed_loop.Episode(
        true_poses=poses,
        means=poses,
        covs=np.broadcast_to(0.01 * np.eye(3), (t + 1, 3, 3)),
        controls=np.zeros((t, 7, 3)),
        statuses=np.zeros(t, int),
        first_arcs=np.zeros(t),
        rewards=np.zeros(t),
        risks=np.zeros(t),
        metrics=metrics,
        mover_positions=np.zeros((t + 1, 0, 2)),
        mover_means=np.zeros((t + 1, 0, 2)),
        mover_covs=np.zeros((t + 1, 0, 2, 2)),
    )


def stack(episodes):
    return jax.tree.map(lambda *a: np.stack(a), *episodes)


def test_episode_draws_only_the_executed_steps(ax):
    steps = 3
    episode = synthetic_episode(steps)
    assert plotting.plot_episode(ax, episode, label="run") is ax.figure
    assert [line.get_label() for line in ax.lines] == ["run: true", "run: estimate"]
    assert len(ax.lines[0].get_xdata()) == steps + 1
    assert sum(isinstance(p, Ellipse) for p in ax.patches) == steps + 1


def test_control_signal_keeps_boundaries_inside_steps():
    pieces = np.array(
        [
            [[1.0, 1.0, 0.5], [1.0, 0.0, 0.5], [0.0, 0.0, 0.0]],
            [[1.0, 0.0, 0.25], [-1.0, -1.0, 0.5], [0.0, 0.0, 0.25]],
        ]
    )
    t, v, w = plotting.control_signal(pieces, 2.0)
    np.testing.assert_allclose(t, [0.0, 1.0, 2.0, 2.5, 3.5, 4.0])
    np.testing.assert_allclose(v, [1, 1, 1, -1, 0, 0])
    np.testing.assert_allclose(w, [1, 0, 0, -1, 0, 0])


def test_plot_controls_draws_v_and_omega():
    fig, (ax_v, ax_w) = plt.subplots(2, 1)
    pieces = np.array([[[1.0, 1.0, 1.0]], [[-1.0, 0.0, 1.0]]])
    plotting.plot_controls(ax_v, ax_w, pieces, 1.0, label="decision")
    np.testing.assert_allclose(ax_v.lines[0].get_ydata(), [1, -1, -1])
    np.testing.assert_allclose(ax_w.lines[0].get_ydata(), [1, 0, 0])
    assert ax_w.get_xlabel() == "t [s]"
    plt.close(fig)


def test_candidates_coloured_by_reward_end_where_the_prediction_does(ax):
    s = scenarios.load("paper-fig4a")
    cs, scores = planner.evaluate(s.belief, s, SMALL)
    fig = plotting.plot_candidates(ax, s, s.start, cs, scores, SMALL, max_paths=100)
    assert fig is ax.figure
    (lines,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    tracks = lines.get_segments()
    assert len(tracks) == 100 < int(np.sum(cs.valid))
    valid = np.flatnonzero(np.asarray(cs.valid))
    picked = valid[np.linspace(0, valid.size - 1, 100).round().astype(int)]
    np.testing.assert_array_equal(lines.get_array(), np.asarray(scores.reward)[picked])
    starts = np.array([tr[0] for tr in tracks])
    np.testing.assert_allclose(starts, np.broadcast_to(np.asarray(s.start[:2]), starts.shape))
    # each track ends where the noise-free rollout of its controls is after N steps
    ends = np.array([tr[-1] for tr in tracks])
    np.testing.assert_allclose(ends, np.asarray(scores.beliefs.mean)[picked, -1, :2], atol=1e-9)
    assert fig.axes[-1].get_ylabel() == "reward (13)"


def test_candidates_refuse_a_batch_of_decisions(ax):
    s = scenarios.load("paper-fig4a")
    cs, scores = planner.evaluate(s.belief, s, SMALL)
    batch = jax.tree.map(lambda a: np.stack([a, a]), (cs, scores))
    with pytest.raises(ValueError, match="one decision's"):
        plotting.plot_candidates(ax, s, s.start, *batch, SMALL)


def _summary():
    rows = []
    for variant, success_at in (("a", {0.1: 2, 0.2: 1, 0.3: 0}), ("b", {0.1: 2, 0.2: 2, 0.3: 1})):
        for sigma, k in success_at.items():
            for seed in range(2):
                outcome = "goal" if seed < k else "collision"
                rows.append(
                    {
                        "scenario": "s",
                        "variant": variant,
                        "sigma": sigma,
                        "seed": seed,
                        "outcome": outcome,
                        "success": outcome == "goal",
                        "collision": outcome == "collision",
                        "time": 3.0 + sigma,
                        "path_length": 2.0 + sigma,
                        "cusps": seed,
                    }
                )
    return sweep.summarize(rows)


def test_sweep_rates_draw_one_line_and_band_per_variant(ax):
    summary = _summary()
    assert plotting.plot_sweep(ax, summary, "success") is ax.figure
    assert [line.get_label() for line in ax.lines] == ["a", "b"]
    np.testing.assert_allclose(ax.lines[0].get_xdata(), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [1.0, 0.5, 0.0])
    np.testing.assert_allclose(ax.lines[1].get_ydata(), [1.0, 1.0, 0.5])
    assert len(ax.collections) == 2  # the Wilson bands
    assert ax.get_ylabel() == "success rate"


def test_sweep_means_skip_levels_without_successes(ax):
    plotting.plot_sweep(ax, _summary(), "path_length")
    np.testing.assert_allclose(ax.lines[0].get_xdata(), [0.1, 0.2])  # no success at 0.3
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [2.1, 2.2])


@pytest.mark.parametrize(
    "kwargs, match",
    [({"metric": "speed"}, "metric must be one of"), ({"scenario": "x"}, "no rows for scenario")],
)
def test_sweep_plot_bad_input(ax, kwargs, match):
    with pytest.raises(ValueError, match=match):
        plotting.plot_sweep(ax, _summary(), **{"metric": "success", **kwargs})


def test_sweep_paths_one_line_per_episode_one_label_per_sigma(ax):
    batch = {0.1: stack([synthetic_episode(2), synthetic_episode(3, offset=1)])}
    batch[0.3] = stack([synthetic_episode(4)])
    plotting.plot_sweep_paths(ax, batch)
    assert [len(line.get_xdata()) for line in ax.lines] == [3, 4, 5]
    labels = [line.get_label() for line in ax.lines]
    assert labels[0] == "σ = 0.1" and labels[2] == "σ = 0.3" and labels[1].startswith("_")
    assert ax.lines[0].get_color() != ax.lines[2].get_color()


def test_episode_gif_has_one_frame_per_step(tmp_path):
    s = scenarios.load("paper-fig5")
    path = tmp_path / "episode.gif"
    plotting.animate_episode(path, s, synthetic_episode(steps=4))
    with Image.open(path) as gif:
        assert gif.n_frames == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.gif"]


@pytest.mark.parametrize(
    "draw, match",
    [
        (lambda ax: plotting.plot_episode(ax, stack([synthetic_episode()] * 2)), "a batch of 2"),
        (lambda ax: plotting.animate_episode("x.png", None, synthetic_episode()), "end in .gif"),
        (lambda ax: plotting.plot_ellipses(ax, np.zeros((2, 2)), np.zeros((2, 3, 3))), "means"),
        (lambda ax: plotting.plot_ellipses(ax, np.zeros((2, 3)), np.zeros((3, 3))), "covs"),
        (lambda ax: plotting.plot_map(ax, "paper-fig4a"), "scenario must be a Scenario"),
        (lambda ax: plotting.control_signal(np.zeros((3, 2)), 1.0), "controls must have shape"),
    ],
    ids=["batched-episode", "gif-suffix", "means-shape", "covs-shape", "map-name", "controls"],
)
def test_plots_refuse_bad_input(ax, draw, match):
    with pytest.raises(ValueError, match=match):
        draw(ax)


# whole figures: the command line's layouts


def test_sweep_figures_one_panel_per_scenario_and_metric():
    world = scenarios.load("paper-fig5")
    figures = plotting.sweep_figures(_summary(), {"s": world})
    assert sorted(figures) == ["path_length.png", "rates.png"]
    assert [len(figures[f].axes) for f in ("rates.png", "path_length.png")] == [2, 1]
    assert [ax.get_ylabel() for ax in figures["rates.png"].axes] == [
        "success rate",
        "collision rate",
    ]
    paths = {"s": {0.1: stack([synthetic_episode(2), synthetic_episode(3)])}}
    figures = plotting.sweep_figures(_summary(), {"s": world}, paths, ", first seeds")
    (ax,) = figures["paths.png"].axes
    lengths = [len(line.get_xdata()) for line in ax.lines]
    assert ax.get_title() == "s, first seeds" and lengths[-2:] == [3, 4]  # after the map's
    with pytest.raises(ValueError, match=r"paths must have episodes for the scenarios \['s'\]"):
        plotting.sweep_figures(_summary(), {"s": world}, {"other": paths["s"]})


def test_episode_and_demo_figures_title_the_outcome_and_show_a_decision_only_if_given():
    world = scenarios.load("paper-fig5")
    episode = synthetic_episode(3)
    fig = plotting.episode_figure(world, episode, 1.0, title="run")
    assert [ax.get_title() for ax in fig.axes] == ["run", "executed controls", ""]
    (demo_ax,) = plotting.demo_figure([(world, 0.2, episode, None)]).axes
    assert demo_ax.get_title() == "paper-fig5, σ = 0.2: goal"  # no decision: no risk
    labels = [line.get_label() for line in demo_ax.lines]
    assert "decision path" not in labels and "executed: true" in labels
