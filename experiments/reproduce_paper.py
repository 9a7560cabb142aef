"""Regenerate the paper's figures (Figs. 1-5) and print a table of behaviours and rates.

    python experiments/reproduce_paper.py --out DIR [--seeds 200]

Writes ``fig1.png`` (planner path, predicted ellipses and the executed first decision on
the second map), ``fig2.png`` (planner path vs decision path), ``fig3.png`` (v(t) and ω(t)
of the planner and of the first decision), ``fig4a.png``, ``fig4b.png`` and ``fig5.png``
(closed-loop episodes with their belief ellipses), and ``table.txt`` (the table printed).
The planner is the paper's Algorithm 1 (``rule="sequential"``), N = 3 steps of 1 s.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import jaxnav
from jaxnav import analysis, plotting
from jaxnav import reeds_shepp as rs
from jaxnav.status import Outcome, Status

CONFIG = jaxnav.PlannerConfig(rule="sequential", num_durations=1024)
MAX_STEPS = jaxnav.closed_loop.DEFAULT_MAX_STEPS
WALL_X, ROW_SPACING = 10.9, 0.31  # the middle column of the Fig. 4 wall, its row spacing


def _map_axes(scenario, title):
    fig, ax = plt.subplots(figsize=(6, 5))
    plotting.plot_map(ax, scenario)
    ax.set_title(title)
    return fig, ax


def first_decision_figures(out: Path) -> list[str]:
    """Figs. 1-3 on the second map (``paper-fig2``)."""
    s = jaxnav.scenarios.load("paper-fig2")
    d = jaxnav.plan(s.belief, s, CONFIG)
    ep = jaxnav.simulate(jax.random.key(0), s, CONFIG, max_steps=MAX_STEPS)
    fig, ax = _map_axes(s, "Fig. 1: planner path, predicted ellipses, first decision")
    plotting.plot_decision(ax, s, s.start, d)
    ax.legend(loc="best", fontsize=7)
    fig.savefig(out / "fig1.png", dpi=120)
    fig, ax = _map_axes(s, "Fig. 2: planner path vs decision path")
    ref = np.asarray(rs.sample(s.start, (d.reference.steer, d.reference.lengths), 1.0, 200))
    ax.plot(ref[:, 0], ref[:, 1], "--", color="0.5", label="planner path")
    plotting.plot_episode(ax, ep, label="decision path", color="tab:red")
    ax.legend(loc="best", fontsize=7)
    fig.savefig(out / "fig2.png", dpi=120)
    fig, (ax_v, ax_w) = plt.subplots(2, 1, sharex=True, figsize=(6, 4))
    horizon = int(np.ceil(float(rs.length(d.reference)) / float(s.v_max) / CONFIG.dt))
    planner_us = rs.controls(d.reference, s.turning_radius, s.v_max, CONFIG.dt, horizon)
    plotting.plot_controls(ax_v, ax_w, planner_us, CONFIG.dt, color="0.5", ls="--", label="planner")
    plotting.plot_controls(ax_v, ax_w, d.controls, CONFIG.dt, color="tab:red", label="decision")
    ax_v.legend(fontsize=7)
    ax_v.set_title("Fig. 3: controls of the planner and of the first decision")
    fig.savefig(out / "fig3.png", dpi=120)
    plt.close("all")
    return [
        f"paper-fig2 first decision: {Status(int(d.status)).label}, first arc "
        f"{float(d.reference_first_arc):.3f} s -> {float(d.first_arc):.3f} s "
        f"(planner's first steer {int(d.reference.steer[0]):+d})"
    ]


def episode_figure(out: Path, s, ep, file: str, index: int, why: str) -> str:
    """Draw episode ``index`` of a Monte Carlo batch on its map; a line describing it."""
    m = ep.metrics
    outcome = Outcome(int(m.outcome)).label
    fig, ax = _map_axes(s, f"{s.name} (run {index}, {why}): {outcome}")
    plotting.plot_episode(ax, ep, label="decision path")
    ax.legend(loc="best", fontsize=7)
    fig.savefig(out / file, dpi=120)
    plt.close(fig)
    statuses = [Status(int(x)).label for x in ep.statuses[: int(m.steps) + 1]]
    return (
        f"{s.name} run {index} ({why}): {outcome} in {int(m.steps)} steps, "
        f"cusps {int(m.cusps)}, min clearance {float(m.min_clearance):.3f}; "
        f"decisions {' '.join(statuses)}"
    )


def monte_carlo(out: Path, seeds: int) -> list[str]:
    """Figs. 4a, 4b, 5 and the table of rates (± binomial std) over ``seeds`` runs each.

    The figures show the first run of each batch, except Fig. 4b, which shows the first run
    that takes the wide passage and reaches the goal (the paper's story; the table says how
    often that happens).
    """
    header = ("success", "collision", "no feasible", "narrow", "wide")
    rows = [
        f"{'scenario':<12} {'runs':>5} "
        + " ".join(f"{h:>14}" for h in header)
        + f" {'cusps':>6} {'steps':>6}"
    ]
    lines = []
    keys = jax.random.split(jax.random.key(1), seeds)

    def rate(flags):
        p = float(np.mean(flags))
        return f"{p:6.3f} ± {np.sqrt(p * (1 - p) / seeds):.3f}"

    for name, file in (
        ("paper-fig4a", "fig4a.png"),
        ("paper-fig4b", "fig4b.png"),
        ("paper-fig5", "fig5.png"),
    ):
        s = jaxnav.scenarios.load(name)
        eps = jax.device_get(jaxnav.simulate_many(keys, s, CONFIG, max_steps=MAX_STEPS))
        m = eps.metrics
        runs = [jax.tree.map(lambda a, i=i: a[i], eps) for i in range(seeds)]
        taken = [None] * seeds
        if name.startswith("paper-fig4"):
            taken = [analysis.passage_taken(ep, s, WALL_X, ROW_SPACING) for ep in runs]
        index, why = 0, "first run"
        if name == "paper-fig4b":
            story = [i for i in range(seeds) if taken[i] == "wide" and m.success[i]]
            index, why = (story[0], "first wide-passage success") if story else (0, why)
        lines.append(episode_figure(out, s, runs[index], file, index, why))
        cells = (
            m.success,
            m.collision,
            m.outcome == 3,
            [t == "narrow" for t in taken],
            [t == "wide" for t in taken],
        )
        rows.append(
            f"{name:<12} {seeds:>5} "
            + " ".join(f"{rate(c):>14}" for c in cells)
            + f" {np.mean(m.cusps):6.2f} {np.mean(m.steps):6.1f}"
        )
    return [*lines, "", *rows]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seeds", type=int, default=200, help="Monte Carlo runs per scenario")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    lines = first_decision_figures(args.out) + monte_carlo(args.out, args.seeds)
    text = "\n".join(lines)
    print(text)
    (args.out / "table.txt").write_text(text + "\n")


if __name__ == "__main__":
    main()
