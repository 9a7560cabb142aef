"""Matplotlib figures of scenarios, decisions, episodes and sweeps (not imported by ``jaxnav``).

Every drawing function takes the ``Axes`` to draw on and returns its figure, so figures
compose: a map, then a decision's paths and ellipses, then an episode on top. Inputs are
checked first (a batch of episodes where one is expected, wrong shapes) with a
``ValueError`` that says what was given.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
from matplotlib import animation, colors
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse, Polygon

from jaxnav import belief as belief_lib
from jaxnav import costtogo as ctg
from jaxnav import reeds_shepp as rs
from jaxnav.closed_loop import Episode
from jaxnav.planner import Decision, PlannerConfig
from jaxnav.planner.candidates import Candidates
from jaxnav.planner.scoring import Scores
from jaxnav.scenarios import Scenario

__all__ = [
    "animate_episode",
    "candidate_tracks",
    "control_signal",
    "demo_figure",
    "ellipse_axes",
    "episode_figure",
    "plot_candidates",
    "plot_controls",
    "plot_cost_to_go",
    "plot_decision",
    "plot_ellipses",
    "plot_episode",
    "plot_map",
    "plot_sweep",
    "plot_sweep_paths",
    "sweep_figures",
]


def _shape_error(name: str, want: str, got) -> ValueError:
    return ValueError(f"{name} must have shape {want}, got {np.shape(got)}")


def _check_episode(episode: Episode) -> None:
    if not isinstance(episode, Episode):
        raise ValueError(f"episode must be an Episode, got {type(episode).__name__}")
    if np.ndim(episode.true_poses) != 2:
        raise ValueError(
            f"episode is a batch of {np.shape(episode.true_poses)[0]} episodes; pick one "
            f"first: jax.tree.map(lambda a: a[i], episodes)"
        )


def ellipse_axes(cov2, k_sigma: float = 1.0, diagonal: bool = True):
    """Width, height (full axes) and angle (degrees) of the k-σ ellipse of a 2×2 covariance.

    With ``diagonal`` (the paper's ellipse) only ``σ_xx``, ``σ_yy`` are used.

    >>> ellipse_axes(np.array([[4.0, 1.0], [1.0, 1.0]]))
    (4.0, 2.0, 0.0)
    """
    cov2 = np.asarray(cov2, float)
    if diagonal:
        return (
            2 * k_sigma * float(np.sqrt(cov2[0, 0])),
            2 * k_sigma * float(np.sqrt(cov2[1, 1])),
            0.0,
        )
    vals, vecs = np.linalg.eigh(0.5 * (cov2 + cov2.T))
    angle = float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))
    return 2 * k_sigma * float(np.sqrt(vals[1])), 2 * k_sigma * float(np.sqrt(vals[0])), angle


def plot_ellipses(ax: Axes, means, covs, k_sigma: float = 1.0, diagonal: bool = True, **style):
    """Draw the uncertainty ellipse of every belief ``(means (K, 3), covs (K, 3, 3))``."""
    means, covs = np.asarray(means), np.asarray(covs)
    if means.ndim != 2 or means.shape[1] != 3:
        raise _shape_error("means", "(K, 3)", means)
    if covs.shape != (means.shape[0], 3, 3):
        raise _shape_error("covs", f"({means.shape[0]}, 3, 3)", covs)
    style = {"fill": False, "color": "tab:blue", "lw": 0.8, **style}
    for m, c in zip(means, covs, strict=True):
        w, h, angle = ellipse_axes(c[:2, :2], k_sigma, diagonal)
        ax.add_patch(Ellipse((m[0], m[1]), w, h, angle=angle, **style))
    return ax.figure


_MOVER = "tab:purple"


def _capsule(segment, radius: float, arc_points: int = 12) -> np.ndarray:
    """Outline (K, 2) of the points within ``radius`` of ``segment`` (x0, y0, x1, y1); a
    zero radius gives a hairline."""
    a, b = np.asarray(segment[:2], float), np.asarray(segment[2:], float)
    radius = max(float(radius), 1e-3 * max(float(np.linalg.norm(b - a)), 1.0))
    half = np.arctan2(*(b - a)[::-1]) + np.linspace(-0.5 * np.pi, 0.5 * np.pi, arc_points)

    def cap(centre, angles):
        return centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)

    return np.concatenate([cap(b, half), cap(a, half + np.pi)])


def plot_map(ax: Axes, scenario: Scenario):
    """Obstacles (points with their radii, walls, polygons), movers (where they are, an
    arrow for the velocity of one second), beacons, the goal area and pose, the start."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    obstacles = np.asarray(scenario.obstacles)
    ax.plot(obstacles[:, 0], obstacles[:, 1], "k.", ms=6, label="obstacles")
    for (x, y), r in zip(obstacles, np.asarray(scenario.obstacle_radii), strict=True):
        if r > 0:
            ax.add_patch(Circle((x, y), r, color="0.4", alpha=0.5))
    shapes = [
        *map(_capsule, np.asarray(scenario.segments), np.asarray(scenario.segment_radii)),
        *np.asarray(scenario.polygons),
    ]
    for i, outline in enumerate(shapes):
        label = "walls" if i == 0 else None
        ax.add_patch(Polygon(outline, closed=True, color="0.3", alpha=0.6, label=label))
    for i, (state, r) in enumerate(
        zip(np.asarray(scenario.movers), np.asarray(scenario.mover_radii), strict=True)
    ):
        label = "movers" if i == 0 else None
        ax.add_patch(Circle(state[:2], max(float(r), 0.02), color=_MOVER, alpha=0.5, label=label))
        ax.arrow(*state[:2], *state[2:], color=_MOVER, width=0.03, length_includes_head=True)
    if scenario.beacons.shape[0]:
        beacons = np.asarray(scenario.beacons)
        ax.plot(beacons[:, 0], beacons[:, 1], "*", color="gold", mec="0.3", ms=13, label="beacons")
    goal, start = np.asarray(scenario.goal), np.asarray(scenario.start)
    eps_radius = float(np.sqrt(scenario.goal_eps))
    ax.add_patch(Circle(goal[:2], eps_radius, color="tab:green", alpha=0.3))
    for pose, color, label in ((start, "tab:blue", "start"), (goal, "tab:green", "goal")):
        ax.quiver(
            *pose[:2],
            np.cos(pose[2]),
            np.sin(pose[2]),
            color=color,
            scale=12,
            width=0.006,
            label=label,
        )
    if scenario.bounds is not None:
        ax.set_xlim(*scenario.bounds[:2])
        ax.set_ylim(*scenario.bounds[2:])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return ax.figure


def plot_cost_to_go(ax: Axes, table: ctg.CostToGo, heading: float, start=None, steps: int = 400):
    """The cost-to-go (seconds) at one ``heading`` as a heat map, and its greedy path.

    Unreachable poses (``+inf``: obstacles, closed-off pockets) are left blank. With
    ``start`` (a pose (3,)), the table's own path from it (:func:`jaxnav.costtogo.greedy`,
    up to ``steps`` primitives) is drawn on top, reverse stretches dashed.
    """
    if not isinstance(table, ctg.CostToGo):
        raise ValueError(f"table must be a costtogo.CostToGo, got {type(table).__name__}")
    _, nx, ny = table.values.shape
    cell, origin = float(table.cell), np.asarray(table.origin, np.float64)
    xs = origin[0] + cell * np.arange(nx)
    ys = origin[1] + cell * np.arange(ny)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    poses = np.concatenate([grid, np.full((grid.shape[0], 1), heading)], axis=1)
    dtype = table.values.dtype
    values = np.asarray(jax.vmap(lambda p: ctg.lookup(table, p))(jnp.asarray(poses, dtype)))
    values = np.ma.masked_invalid(values.reshape(nx, ny).T)
    image = ax.pcolormesh(xs, ys, values, shading="nearest", cmap="viridis_r")
    ax.figure.colorbar(image, ax=ax, label=f"cost-to-go (s) at heading {heading:.2f} rad")
    if start is not None:
        moves, path = ctg.greedy(table, jnp.asarray(start, dtype), steps)
        moves, path = np.asarray(moves), np.asarray(path)
        n = int(np.sum(moves >= 0))
        for k in range(n):
            gear = ctg.PRIMITIVES[moves[k]][1]
            ax.plot(*path[k : k + 2, :2].T, "-" if gear > 0 else "--", color="tab:red", lw=2)
        ax.plot([], [], "-", color="tab:red", lw=2, label="cost-to-go path (dashed: reverse)")
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return ax.figure


def plot_decision(ax: Axes, scenario: Scenario, start, decision: Decision, k_sigma=1.0, dt=1.0):
    """The planner's Reeds-Shepp path, the decision's path, and its predicted ellipses;
    with movers, their predicted positions and ellipses at the same step ends (``dt``:
    the config's seconds per step)."""
    if not isinstance(decision, Decision):
        raise ValueError(f"decision must be a Decision, got {type(decision).__name__}")
    if np.ndim(decision.status) != 0:
        raise ValueError("decision is a batch; pick one first: jax.tree.map(lambda a: a[i], d)")
    r = float(scenario.turning_radius)
    ref = rs.sample(start, (decision.reference.steer, decision.reference.lengths), r, 200)
    path = rs.sample(start, (decision.path.steer, decision.path.lengths), r, 200)
    ref, path = np.asarray(ref), np.asarray(path)
    ax.plot(ref[:, 0], ref[:, 1], "--", color="0.5", label="planner path")
    ax.plot(path[:, 0], path[:, 1], "-", color="tab:red", label="decision path")
    steps = decision.beliefs.mean.shape[0]
    for state, cov in zip(
        np.asarray(scenario.movers), np.asarray(scenario.mover_covs), strict=True
    ):
        ahead = [belief_lib.predict_mover(state, cov, (j + 1) * dt) for j in range(steps)]
        means = np.stack([np.asarray(m[:2]) for m, _ in ahead])
        covs = np.stack([np.asarray(c[:2, :2]) for _, c in ahead])
        ax.plot(means[:, 0], means[:, 1], "x", color=_MOVER)
        for m, c in zip(means, covs, strict=True):
            w, h, angle = ellipse_axes(c, k_sigma, diagonal=False)
            ax.add_patch(Ellipse(m, w, h, angle=angle, fill=False, ls="--", color=_MOVER))
    return plot_ellipses(ax, decision.beliefs.mean, decision.beliefs.cov, k_sigma, color="tab:red")


def plot_episode(ax: Axes, episode: Episode, k_sigma=1.0, label="episode", color="tab:blue"):
    """True path, estimated path and the belief ellipses of one episode."""
    _check_episode(episode)
    n = int(episode.metrics.steps) + 1
    true, means = np.asarray(episode.true_poses[:n]), np.asarray(episode.means[:n])
    ax.plot(true[:, 0], true[:, 1], "-", color=color, label=f"{label}: true")
    ax.plot(means[:, 0], means[:, 1], "o", ms=3, color=color, label=f"{label}: estimate")
    movers = np.asarray(episode.mover_positions[:n])
    for k in range(movers.shape[1]):
        ax.plot(movers[:, k, 0], movers[:, k, 1], ".-", color=_MOVER, lw=0.8, ms=3)
    return plot_ellipses(ax, means, np.asarray(episode.covs[:n]), k_sigma, color=color)


def control_signal(controls, dt: float):
    """Staircase ``(t, v, ω)`` of piecewise controls ``(N, P, 3)`` for plotting against time.

    Every piece of positive duration contributes its start and end instants, so a step plot
    (``drawstyle="steps-post"``) shows the segment boundaries that fall inside steps.

    >>> t, v, w = control_signal(np.array([[[1.0, 1.0, 0.25], [1.0, 0.0, 0.75]]]), 1.0)
    >>> t.tolist(), v.tolist(), w.tolist()
    ([0.0, 0.25, 1.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.0])
    """
    controls = np.asarray(controls, float)
    if controls.ndim != 3 or controls.shape[2] != 3:
        raise _shape_error("controls", "(N, P, 3)", controls)
    ts, vs, ws, t = [], [], [], 0.0
    for step in controls:
        for v, w, frac in step:
            if frac > 0:
                ts.append(t)
                vs.append(v)
                ws.append(w)
                t += frac * dt
    ts.append(t)
    vs.append(vs[-1] if vs else 0.0)
    ws.append(ws[-1] if ws else 0.0)
    return np.asarray(ts), np.asarray(vs), np.asarray(ws)


def plot_controls(ax_v: Axes, ax_w: Axes, controls, dt: float, **style):
    """v(t) on ``ax_v`` and ω(t) on ``ax_w`` of piecewise controls ``(N, P, 3)`` (Fig. 3)."""
    t, v, w = control_signal(controls, dt)
    ax_v.plot(t, v, drawstyle="steps-post", **style)
    ax_w.plot(t, w, drawstyle="steps-post", **style)
    ax_v.set_ylabel("v")
    ax_w.set_ylabel("ω")
    ax_w.set_xlabel("t [s]")
    return ax_v.figure


def candidate_tracks(
    start, candidates: Candidates, scenario: Scenario, config: PlannerConfig, num: int = 24
):
    """Positions ``(C, num, 2)`` along each candidate over the predicted horizon.

    Each path is sampled at ``num`` equal arc lengths up to what the horizon drives,
    ``min(length, v_max · N · dt)``: the part of the path that the reward scores.
    """
    r = scenario.turning_radius
    reach = jnp.asarray(scenario.v_max * config.horizon * config.dt)
    fractions = jnp.linspace(0.0, 1.0, num)

    def track(steer, lengths):
        stop = jnp.minimum(jnp.sum(jnp.abs(lengths)), reach)
        return jax.vmap(lambda s: rs.pose_at(start, (steer, lengths), r, s))(fractions * stop)

    tracks = jax.jit(jax.vmap(track))(candidates.path.steer, candidates.path.lengths)
    return np.asarray(tracks)[:, :, :2]


def plot_candidates(
    ax: Axes,
    scenario: Scenario,
    start,
    candidates: Candidates,
    scores: Scores,
    config: PlannerConfig,
    max_paths: int = 400,
    cmap: str = "RdYlGn",
):
    """The candidates of one decision (:func:`jaxnav.planner.evaluate`) coloured by reward.

    Draws at most ``max_paths`` valid candidates (evenly spread over the candidate list,
    so every family and word keeps its share) over the predicted horizon, as one line
    collection coloured by the reward (13), and a colour bar.
    """
    reward, valid = np.asarray(scores.reward), np.asarray(candidates.valid)
    if reward.ndim != 1 or valid.shape != reward.shape:
        raise ValueError(
            f"candidates and scores must be one decision's (C,) batches, got valid "
            f"{valid.shape} and reward {reward.shape}"
        )
    if max_paths < 1:
        raise ValueError(f"max_paths must be >= 1, got {max_paths}")
    index = np.flatnonzero(valid)
    if index.size > max_paths:
        index = index[np.linspace(0, index.size - 1, max_paths).round().astype(int)]
    picked = jax.tree.map(lambda a: a[index], candidates)
    tracks = candidate_tracks(start, picked, scenario, config)
    low, high = float(reward[index].min(initial=0)), float(reward[index].max(initial=0))
    norm = colors.Normalize(min(low, -1.0), max(high, 1.0))
    lines = LineCollection(tracks, array=reward[index], cmap=cmap, norm=norm, lw=0.6, alpha=0.7)
    lines.set_label(f"candidates ({index.size} of {valid.sum()} valid)")
    ax.add_collection(lines)
    ax.figure.colorbar(lines, ax=ax, label="reward (13)")
    return ax.figure


_RATES = ("success", "collision")
_MEANS = ("time", "path_length", "cusps")
_LABELS = {
    "success": "success rate",
    "collision": "collision rate",
    "time": "time to goal [s]",
    "path_length": "path length",
    "cusps": "cusps",
}


def plot_sweep(ax: Axes, summary: Sequence[Mapping], metric: str, scenario: str | None = None):
    """``metric`` against σ, one line per (scenario, variant), with its 95 % interval band.

    Args:
        ax: axes to draw on.
        summary: rows of :func:`jaxnav.sweep.summarize`.
        metric: a rate (``"success"``, ``"collision"``: Wilson band) or a mean over the
            successful episodes (``"time"``, ``"path_length"``, ``"cusps"``: ± band).
        scenario: draw only this scenario's rows (default: all; lines are labelled
            "scenario / variant" when there are several).
    """
    if metric not in _RATES + _MEANS:
        raise ValueError(f"metric must be one of {_RATES + _MEANS}, got {metric!r}")
    rows = [r for r in summary if scenario is None or r["scenario"] == scenario]
    if not rows:
        raise ValueError(f"summary has no rows for scenario {scenario!r}")
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["variant"]), []).append(r)
    several = len({s for s, _ in groups}) > 1
    for (s, v), group in groups.items():
        group = sorted((r for r in group if r[metric] is not None), key=lambda r: r["sigma"])
        if not group:
            continue
        sigma = np.array([r["sigma"] for r in group])
        value = np.array([r[metric] for r in group])
        if metric in _RATES:
            low = np.array([r[f"{metric}_lo"] for r in group])
            high = np.array([r[f"{metric}_hi"] for r in group])
        else:
            half = np.array([r[f"{metric}_ci"] or 0.0 for r in group])
            low, high = value - half, value + half
        (line,) = ax.plot(sigma, value, "o-", ms=3, label=f"{s} / {v}" if several else v)
        ax.fill_between(sigma, low, high, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("σ (all standard deviations)")
    ax.set_ylabel(_LABELS[metric])
    if metric in _RATES:
        ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=7)
    return ax.figure


def plot_sweep_paths(ax: Axes, episodes_by_sigma: Mapping[float, Episode], cmap="viridis"):
    """True paths of a batch of episodes per σ (leading axis = seeds), coloured by σ."""
    if not episodes_by_sigma:
        raise ValueError("episodes_by_sigma is empty")
    levels = sorted(episodes_by_sigma)
    colour = colors.Normalize(min(levels), max(levels) if len(levels) > 1 else min(levels) + 1)
    palette = matplotlib.colormaps[cmap]
    for sigma in levels:
        batch = jax.device_get(episodes_by_sigma[sigma])
        if np.ndim(batch.true_poses) != 3:
            raise ValueError(f"episodes_by_sigma[{sigma}] must be a batch (simulate_many)")
        for i in range(batch.true_poses.shape[0]):
            n = int(batch.metrics.steps[i]) + 1
            xy = batch.true_poses[i, :n, :2]
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                "-",
                lw=1,
                color=palette(colour(sigma)),
                label=f"σ = {sigma:g}" if i == 0 else None,
            )
    ax.legend(fontsize=7)
    return ax.figure


def animate_episode(
    path: str | os.PathLike, scenario: Scenario, episode: Episode, fps: int = 4, k_sigma=1.0
) -> Figure:
    """Save an episode as an animated GIF: one frame per step (true pose, estimate, ellipse;
    each mover where it is, and the ellipse of the vehicle's estimate of it).

    Frame ``t`` shows the true path and the estimates up to step ``t`` and the belief
    ellipse at ``t``; there are ``steps + 1`` frames. The file appears complete or not at
    all (written under a temporary name, then renamed).
    """
    _check_episode(episode)
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"path must end in .gif, got {str(path)!r}")
    n = int(episode.metrics.steps) + 1
    true, means = np.asarray(episode.true_poses[:n]), np.asarray(episode.means[:n])
    covs = np.asarray(episode.covs[:n])
    fig = Figure(figsize=(5, 4))
    FigureCanvasAgg(fig)  # a canvas of its own: no pyplot state, renders headless
    ax = fig.add_subplot()
    plot_map(ax, scenario)
    (true_line,) = ax.plot([], [], "-", color="tab:blue", label="true")
    (estimate,) = ax.plot([], [], "o", ms=3, color="tab:orange", label="estimate")
    ellipse = ax.add_patch(Ellipse((0, 0), 0, 0, fill=False, color="tab:orange"))
    movers, radii = np.asarray(episode.mover_positions[:n]), np.asarray(scenario.mover_radii)
    mover_means, mover_covs = (
        np.asarray(episode.mover_means[:n]),
        np.asarray(episode.mover_covs[:n]),
    )
    discs = [
        ax.add_patch(Circle((0, 0), max(float(r), 0.02), color=_MOVER, alpha=0.6)) for r in radii
    ]
    guesses = [
        ax.add_patch(Ellipse((0, 0), 0, 0, fill=False, ls="--", color=_MOVER)) for _ in radii
    ]
    ax.legend(loc="lower right", fontsize=7)

    def frame(t):
        true_line.set_data(true[: t + 1, 0], true[: t + 1, 1])
        estimate.set_data(means[: t + 1, 0], means[: t + 1, 1])
        w, h, angle = ellipse_axes(covs[t, :2, :2], k_sigma)
        ellipse.set_center(means[t, :2])
        ellipse.set_width(w)
        ellipse.set_height(h)
        ellipse.set_angle(angle)
        for k, (disc, guess) in enumerate(zip(discs, guesses, strict=True)):
            disc.set_center(movers[t, k])
            w, h, angle = ellipse_axes(mover_covs[t, k], k_sigma, diagonal=False)
            guess.set_center(mover_means[t, k])
            guess.set_width(w)
            guess.set_height(h)
            guess.set_angle(angle)
        ax.set_title(f"{scenario.name}: step {t} of {n - 1}")
        return true_line, estimate, ellipse, *discs, *guesses

    movie = animation.FuncAnimation(fig, frame, frames=n, blit=False)
    tmp = path.with_name(f".{path.stem}.tmp.gif")
    movie.save(tmp, writer=animation.PillowWriter(fps=fps))
    os.replace(tmp, path)
    return fig


# ---------------------------------------------------------------------------------------
# whole figures: the layouts of the command line's outputs


def _decision_title(first: Decision | None) -> str:
    """ "; first decision's risk ≤ r" for a planner's decision, nothing without one (MPPI)."""
    return "" if first is None else f"; first decision's risk ≤ {float(first.risk):.2g}"


def demo_figure(runs: Sequence[tuple[Scenario, float, Episode, Decision | None]]) -> Figure:
    """One panel per run ``(scenario, sigma, episode, first decision or None)``: the map,
    the first decision (when there is one) and the executed episode, titled by outcome."""
    from jaxnav.status import Outcome

    fig = Figure(figsize=(6 * len(runs), 5))
    for i, (s, sigma, episode, first) in enumerate(runs):
        ax = fig.add_subplot(1, len(runs), i + 1)
        plot_map(ax, s)
        if first is not None:
            plot_decision(ax, s, s.start, first)
        plot_episode(ax, episode, label="executed", color="tab:blue")
        outcome = Outcome(int(episode.metrics.outcome)).label
        ax.set_title(f"{s.name}, σ = {sigma:g}: {outcome}{_decision_title(first)}")
        ax.legend(loc="lower right", fontsize=7)
    return fig


def episode_figure(
    scenario: Scenario, episode: Episode, dt: float, first: Decision | None = None, title=""
) -> Figure:
    """The map with the first decision (when given) and the episode, beside the executed
    controls v and ω over time (``dt``: the decision period)."""
    _check_episode(episode)
    fig = Figure(figsize=(11, 5))
    grid = fig.add_gridspec(2, 2, width_ratios=(3, 2))
    ax = fig.add_subplot(grid[:, 0])
    plot_map(ax, scenario)
    if first is not None:
        plot_decision(ax, scenario, scenario.start, first)
    plot_episode(ax, episode, label="executed")
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title(title)
    ax_v = fig.add_subplot(grid[0, 1])
    ax_w = fig.add_subplot(grid[1, 1], sharex=ax_v)
    steps = int(episode.metrics.steps)
    plot_controls(ax_v, ax_w, episode.controls[:steps], dt, color="tab:blue")
    ax_v.set_title("executed controls")
    return fig


def sweep_figures(
    summary: Sequence[Mapping],
    scenarios: Mapping[str, Scenario],
    paths: Mapping[str, Mapping[float, Episode]] | None = None,
    paths_title: str = "",
) -> dict[str, Figure]:
    """The figures of a sweep by file name: ``rates.png`` (success and collision rates
    against σ), ``path_length.png``, and with ``paths`` (scenario name -> episodes by σ)
    ``paths.png``; one column per scenario."""
    names = list(scenarios)
    if paths and set(paths) != set(names):
        raise ValueError(f"paths must have episodes for the scenarios {names}, got {list(paths)}")
    figures = {}
    for file, metrics in (
        ("rates.png", ("success", "collision")),
        ("path_length.png", ("path_length",)),
    ):
        fig = Figure(figsize=(4.5 * len(names), 3.2 * len(metrics)))
        axes = fig.subplots(len(metrics), len(names), squeeze=False)
        for row, metric in enumerate(metrics):
            for col, name in enumerate(names):
                plot_sweep(axes[row, col], summary, metric, scenario=name)
                axes[row, col].set_title(name, fontsize=9)
        figures[file] = fig
    if paths:
        fig = Figure(figsize=(6 * len(names), 5))
        for ax, name in zip(fig.subplots(1, len(names), squeeze=False)[0], names, strict=True):
            plot_map(ax, scenarios[name])
            plot_sweep_paths(ax, paths[name])
            ax.set_title(f"{name}{paths_title}", fontsize=9)
        figures["paths.png"] = fig
    return figures
