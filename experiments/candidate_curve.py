"""Decision quality and cost against the candidate count G (issue 14, item 2).

The default config at G first-arc durations per word and family (``num_durations``), in
closed loop on seven bundled worlds (paper-fig4a, whose world paper-fig4b shares,
paper-fig5 and the five test worlds), and the time of one decision (the compiled program
alone, float32) over the states of one episode. The episodes are a sweep
(``jaxnav.sweep.run``, one variant per G), so an interrupted run resumes where it stopped.

Usage::

    python experiments/candidate_curve.py --out experiments/figures/candidates --seeds 40

writes ``curve.csv`` (per G: episodes, success and collision with Wilson 95 % bounds, the
mean time to the goal, the median decision time in ms) and ``curve.png`` beside the sweep
folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

WORLDS = (
    "paper-fig4a",
    "paper-fig5",
    "wall-detour",
    "slalom",
    "corridor",
    "reverse-bay",
    "clutter",
)
DURATIONS = (16, 32, 64, 128)
TIMED = "paper-fig4b"  # the world of bench.py plan


def decision_ms(configs: dict, sigma: float, rounds: int = 5) -> dict:
    """Per key of ``configs``, the median time of one float32 decision over the states of
    its closed-loop episode of :data:`TIMED` (seed 0), in ms. The configs are timed in
    turn, round after round, so that the drift of a shared machine falls on all alike."""
    import jax
    import jax.numpy as jnp

    import jaxnav

    s = jaxnav.scenarios.load(TIMED).with_uncertainty(sigma).astype(jnp.float32)
    states = {}
    for key, config in configs.items():
        episode = jaxnav.simulate(jax.random.key(0), s, config)
        states[key] = [
            jaxnav.planner.decision._boundary(
                jaxnav.belief.Belief(episode.means[k], episode.covs[k]), s, config
            )
            for k in range(int(episode.metrics.steps))
        ]
    runs = {key: [] for key in configs}
    for _ in range(rounds):
        for key, calls in states.items():
            for args in calls:
                t0 = time.perf_counter()
                jax.block_until_ready(jaxnav.planner.decision._plan_jit(*args))
                runs[key].append(time.perf_counter() - t0)
    return {key: 1e3 * statistics.median(r) for key, r in runs.items()}


def curve(rows, durations, times_ms) -> list[dict]:
    """Per G, pooled over worlds: episodes, success and collision rates with Wilson bounds,
    and the mean time to the goal of the successful episodes (with its 95 % half-width)."""
    from jaxnav import sweep

    out = []
    for g in durations:
        group = [r for r in rows if r["variant"] == f"G={g}"]
        entry = {"durations": g, "episodes": len(group), "decision_ms": times_ms[g]}
        for rate in ("success", "collision"):
            k = sum(bool(r[rate]) for r in group)
            entry[rate] = k / len(group)
            entry[f"{rate}_lo"], entry[f"{rate}_hi"] = sweep.wilson_interval(k, len(group))
        time, half = sweep.mean_interval([r["time"] for r in group if r["success"]])
        entry["time"], entry["time_ci"] = time, half
        out.append(entry)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("experiments/figures/candidates"))
    parser.add_argument("--seeds", type=int, default=40, help="episodes per world and G")
    parser.add_argument("--sigma", type=float, default=0.1)
    parser.add_argument("--durations", type=int, nargs="+", default=list(DURATIONS))
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS))
    args = parser.parse_args(argv)

    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxnav
    from jaxnav import cli, sweep

    default = jaxnav.PlannerConfig()
    variants = {f"G={g}": dataclasses.replace(default, num_durations=g) for g in args.durations}
    rows = sweep.run(
        args.out / "sweep",
        args.worlds,
        variants,
        sigmas=[args.sigma],
        seeds=args.seeds,
        chunk=min(args.seeds, 20),
    )
    times_ms = decision_ms({g: variants[f"G={g}"] for g in args.durations}, args.sigma)
    table = curve(rows, args.durations, times_ms)
    columns = list(table[0])
    lines = [",".join(columns)]
    lines += [",".join("" if e[c] is None else f"{e[c]:.6g}" for c in columns) for e in table]
    (args.out / "curve.csv").write_text("\n".join(lines) + "\n")
    for e in table:
        count = jaxnav.planner.num_candidates(variants[f"G={e['durations']}"])
        success = f"{e['success']:.3f} [{e['success_lo']:.3f}, {e['success_hi']:.3f}]"
        collision = f"{e['collision']:.3f} [{e['collision_lo']:.3f}, {e['collision_hi']:.3f}]"
        print(
            f"G={e['durations']:>4} ({count:,} candidates): success {success}, collision"
            f" {collision}, time to goal {e['time']:.2f} ± {e['time_ci'] or 0:.2f} s,"
            f" {e['decision_ms']:.1f} ms per decision ({e['episodes']} episodes)"
        )

    fig, (rates, cost) = plt.subplots(1, 2, figsize=(11, 4))
    gs = [e["durations"] for e in table]
    for name, colour in (("success", "tab:green"), ("collision", "tab:red")):
        values = [e[name] for e in table]
        errors = [
            [v - e[f"{name}_lo"] for v, e in zip(values, table, strict=True)],
            [e[f"{name}_hi"] - v for v, e in zip(values, table, strict=True)],
        ]
        rates.errorbar(gs, values, yerr=errors, marker="o", capsize=3, color=colour, label=name)
    rates.set(
        xscale="log",
        xlabel="first-arc durations G",
        ylabel="rate per episode",
        title=f"closed loop, {len(args.worlds)} worlds × {args.seeds} seeds, σ {args.sigma:g}",
    )
    rates.legend()
    cost.plot(gs, [1e3 / e["decision_ms"] for e in table], marker="o")
    cost.set(
        xscale="log",
        ylim=(0, None),
        xlabel="first-arc durations G",
        ylabel="decisions per second",
        title=f"one decision, {TIMED}, float32\n(median over the states of an episode)",
    )
    for ax in (rates, cost):  # the grid's own ticks only (a log axis adds minor labels)
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xticks(gs, [str(g) for g in gs])
    fig.tight_layout()
    cli.save_figure(fig, args.out / "curve.png")


if __name__ == "__main__":
    main()
