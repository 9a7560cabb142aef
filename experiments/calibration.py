r"""Calibration of the collision bound against Monte Carlo on the true system.

    python experiments/calibration.py [--out DIR] [--samples 2000] [--decisions 12] [--quick]

For every scenario and σ, decision beliefs are taken from the start and from a closed-loop
episode of the default rule ``"chance"``; from each belief, candidates of
``planner.evaluate`` are sampled across the range of their predicted collision bound (strata
of risk crossed with the paper's reward test), and the decisions of rules ``"chance"`` and
``"paper"`` are added. The episodes and the rules' decisions use ``--durations`` (64, the
default's) first-arc durations.
Each decision's controls (N steps) are then driven open loop by the true system: start pose
``x0 ~ N(b.mean, b.cov)``, one actuator error ``w ~ N(0, Q)`` per step entering every piece
by the scenario's noise gains, exact arc motion, and a collision check of the vehicle disk
against every obstacle disk at the start and at ``INSTANTS`` instants of every step.

Writes to ``--out``:

* ``calibration.csv``: one row per decision (bound, reward, Monte Carlo frequency, ...);
* ``calibration.txt``: reliability by bins of predicted risk with Wilson 95 % intervals,
  the paper's reward test against Monte Carlo, and coverage of the bound;
* ``calibration.png``: the reliability plot and the decisions the reward test accepts.

For the planner, every scenario's obstacle list is padded with far-away points of radius 0
to one common length, so that its jitted functions compile once (the padding changes no
reward and no bound: its terms underflow to exactly 0); the Monte Carlo sees the scenario
itself.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import itertools
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import jaxnav
from jaxnav import dynamics
from jaxnav.belief import Belief
from jaxnav.planner import risk
from jaxnav.sweep import wilson_interval

SCENARIOS = (
    "paper-fig4a",
    "paper-fig4b",
    "paper-fig5",
    "wall-detour",
    "slalom",
    "corridor",
    "reverse-bay",
    "clutter",
)
SIGMAS = (0.05, 0.1, 0.2, 0.3)
QUICK_SCENARIOS = ("paper-fig5", "wall-detour")
QUICK_SIGMAS = (0.1, 0.3)

INSTANTS = 32
"""Collision checks per step of the true system (evenly spaced, the step's end included)."""
EVAL_CONFIG = jaxnav.PlannerConfig(rule="paper", num_durations=32)
"""Config whose candidates are sampled (1,728 candidates, rule irrelevant here)."""
MAX_STEPS = 30
"""Step limit of the closed-loop episodes that supply decision beliefs."""
STRATA = (0.0, 1e-4, 1e-3, 1e-2, 0.1, math.inf)
"""Edges of the predicted-risk strata the candidates are sampled from."""
REPORT_BINS = (0.0, 1e-3, 1e-2, 0.05, 0.2, 1.0)
"""Edges of the predicted-risk bins of the table and the reliability plot."""
FAR = 1.0e4
"""Coordinate of the padding obstacles (world units)."""
FIELDS = (
    "scenario",
    "sigma",
    "belief_step",
    "source",
    "predicted_bound",
    "decision_risk",
    "paper_reward",
    "mc_frequency",
    "mc_collisions",
    "samples",
)


# ---------------------------------------------------------------------------------------
# the true system


def _true_collision(key, mean, chol, us, scenario, dt: float, instants: int):
    """Whether one draw of the true system driving ``us`` open loop touches an obstacle."""
    dtype = mean.dtype
    k0, kw = jax.random.split(key)
    x0 = mean + chol @ jax.random.normal(k0, (3,), dtype)
    ws = jax.random.normal(kw, (us.shape[0], 2), dtype) @ jnp.linalg.cholesky(scenario.Q).T
    levels = jnp.arange(1, instants + 1, dtype=dtype) / instants

    def drive(x, inputs):
        pieces, w = inputs
        gains = dynamics.noise_gains(pieces, scenario.noise_model)
        noisy = pieces.at[:, :2].add(gains * w[None, :])
        poses = jax.vmap(lambda s: dynamics.step(x, dynamics.truncate(noisy, s), dt))(levels)
        return poses[-1], poses[:, :2]

    _, positions = jax.lax.scan(drive, x0, (us, ws))
    points = jnp.concatenate([x0[None, :2], positions.reshape(-1, 2)])
    offsets = points[:, None, :] - scenario.obstacles[None, :, :]
    reach = scenario.obstacle_radii + scenario.vehicle_radius
    return jnp.any(jnp.sum(offsets * offsets, axis=-1) < reach * reach)


@functools.partial(jax.jit, static_argnames=("dt", "samples", "instants"))
def true_collisions(key, mean, chol, us, scenario, dt: float, samples: int, instants: int):
    """Number of ``samples`` draws of the true system that collide (module doc)."""
    keys = jax.random.split(key, samples)
    hits = jax.vmap(lambda k: _true_collision(k, mean, chol, us, scenario, dt, instants))(keys)
    return jnp.sum(hits)


@functools.partial(jax.jit, static_argnames="dt")
def bounds(b: Belief, controls, scenario, dt: float):
    """:func:`jaxnav.planner.risk.collision_bound` of every control sequence ``controls``
    (C, N, P, 3)."""
    return jax.vmap(lambda us: risk.collision_bound(b, us, dt, scenario))(controls)


# ---------------------------------------------------------------------------------------
# decisions


def padded(scenario, count: int):
    """``scenario`` with its obstacles padded to ``count`` by far points of radius 0."""
    extra = count - scenario.obstacles.shape[0]
    dtype = scenario.obstacles.dtype
    return dataclasses.replace(
        scenario,
        obstacles=jnp.concatenate([scenario.obstacles, jnp.full((extra, 2), FAR, dtype)]),
        obstacle_radii=jnp.concatenate([scenario.obstacle_radii, jnp.zeros(extra, dtype)]),
    )


def decision_beliefs(scenario, config, count: int, key) -> list[tuple[int, Belief]]:
    """The start belief and ``count - 1`` beliefs spread along one closed-loop episode."""
    found = [(0, scenario.belief)]
    if count < 2:
        return found
    ep = jaxnav.simulate(key, scenario, config, max_steps=MAX_STEPS)
    steps = int(ep.metrics.steps)
    picks = sorted({round(k * steps / count) for k in range(1, count)} - {0})
    return found + [(t, Belief(ep.means[t], ep.covs[t])) for t in picks]


def stratified(bound, accepted, quota: int, rng: np.random.Generator) -> list[int]:
    """Up to ``quota`` indices drawn round-robin from the cells (risk stratum × accepted)."""
    stratum = np.digitize(bound, STRATA[1:-1])
    cells = []
    for s, a in itertools.product(range(len(STRATA) - 1), (True, False)):
        members = np.flatnonzero((stratum == s) & (accepted == a))
        if members.size:
            cells.append(rng.permutation(members))
    cells = [cells[i] for i in rng.permutation(len(cells))]
    interleaved = itertools.chain.from_iterable(itertools.zip_longest(*cells))
    return [int(i) for i in interleaved if i is not None][:quota]


def candidate_decisions(b: Belief, scenario, quota: int, rng) -> list[dict]:
    """``quota`` distinct candidates of :data:`EVAL_CONFIG` spread over the risk range."""
    cs, scores = jaxnav.planner.evaluate(b, scenario, EVAL_CONFIG)
    every = np.asarray(bounds(b, scores.controls, scenario, EVAL_CONFIG.dt))  # fixed shape
    controls = np.asarray(scores.controls)
    valid = np.flatnonzero(np.asarray(cs.valid))
    flat = np.round(controls[valid].reshape(valid.size, -1), 6)
    valid = valid[np.sort(np.unique(flat, axis=0, return_index=True)[1])]
    bound, reward = every[valid], np.asarray(scores.reward)[valid]
    picks = stratified(bound, reward >= 0, quota, rng)
    return [
        dict(source="candidate", controls=controls[valid[i]], bound=bound[i], reward=reward[i])
        for i in picks
    ]


def rule_decisions(b: Belief, scenario, configs: dict) -> list[dict]:
    """The decision of every rule in ``configs``, with its recomputed bound."""
    found = []
    for rule, config in configs.items():
        d = jaxnav.plan(b, scenario, config)
        bound = bounds(b, d.controls[None], scenario, config.dt)[0]
        found.append(
            dict(
                source=rule,
                controls=np.asarray(d.controls),
                bound=float(bound),
                reward=float(d.reward),
                decision_risk=float(d.risk),
            )
        )
    return found


def monte_carlo(b: Belief, scenario, controls, key, samples: int, dt: float) -> int:
    """Collisions among ``samples`` draws of the true system for one decision."""
    chol = np.linalg.cholesky(np.asarray(b.cov, np.float64))
    dtype = scenario.start.dtype
    count = true_collisions(
        key,
        jnp.asarray(b.mean, dtype),
        jnp.asarray(chol, dtype),
        jnp.asarray(controls, dtype),
        scenario,
        dt,
        samples,
        INSTANTS,
    )
    return int(count)


def calibrate(name: str, sigma: float, world, count: int, args, rng, key) -> list[dict]:
    """CSV rows of every decision evaluated for one (scenario, σ).

    The planner sees ``world`` padded to ``count`` obstacles (one compilation for all
    scenarios); the Monte Carlo, whose cost grows with the obstacles, the world itself.
    """
    scenario = padded(world, count)
    rule_configs = {
        rule: jaxnav.PlannerConfig(rule=rule, num_durations=args.durations)
        for rule in ("chance", "paper")
    }
    key, k_episode = jax.random.split(key)
    beliefs = decision_beliefs(scenario, rule_configs["chance"], args.beliefs, k_episode)
    quotas = [len(q) for q in np.array_split(np.arange(args.decisions), len(beliefs))]
    rows = []
    for (step, b), quota in zip(beliefs, quotas, strict=True):
        chosen = candidate_decisions(b, scenario, quota, rng)
        chosen += rule_decisions(b, scenario, rule_configs)
        for item in chosen:
            key, k_mc = jax.random.split(key)
            hits = monte_carlo(b, world, item["controls"], k_mc, args.samples, EVAL_CONFIG.dt)
            rows.append(
                dict(
                    scenario=name,
                    sigma=sigma,
                    belief_step=step,
                    source=item["source"],
                    predicted_bound=float(item["bound"]),
                    decision_risk=item.get("decision_risk", math.nan),
                    paper_reward=float(item["reward"]),
                    mc_frequency=hits / args.samples,
                    mc_collisions=hits,
                    samples=args.samples,
                )
            )
    return rows


# ---------------------------------------------------------------------------------------
# summaries


def write_csv(rows: list[dict], path: Path) -> None:
    """One line per decision, columns :data:`FIELDS`."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)


def pooled(rows: list[dict]) -> tuple[float, float, float]:
    """Observed collision frequency of ``rows`` pooled over their draws, and its Wilson CI."""
    hits = sum(r["mc_collisions"] for r in rows)
    n = sum(r["samples"] for r in rows)
    return (hits / n, *wilson_interval(hits, n))


def binned(rows: list[dict]) -> list[tuple[str, list[dict]]]:
    """``rows`` split by :data:`REPORT_BINS` of predicted bound (the last bin closed)."""
    edges = REPORT_BINS
    out = []
    for i, (lo, hi) in enumerate(itertools.pairwise(edges)):
        last = i == len(edges) - 2
        members = [
            r
            for r in rows
            if lo <= r["predicted_bound"] < hi or (last and r["predicted_bound"] == hi)
        ]
        out.append((f"[{lo:g}, {hi:g}{']' if last else ')'}", members))
    return out


def _fraction(k: int, n: int) -> str:
    """``k/n = p [lo, hi]`` with the Wilson 95 % interval."""
    if n == 0:
        return "-"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {k / n:.3f} [{lo:.3f}, {hi:.3f}]"


def reliability_lines(rows: list[dict]) -> list[str]:
    """The table of predicted bound against observed frequency, by bin."""
    head = f"{'bin':<14}{'count':>6}{'mean bound':>12}{'observed [95% CI]':>30}{'bound/obs':>11}"
    lines = [head, "-" * len(head)]
    for label, members in binned(rows):
        if not members:
            lines.append(f"{label:<14}{0:>6}")
            continue
        mean = float(np.mean([r["predicted_bound"] for r in members]))
        freq, lo, hi = pooled(members)
        ratio = f"{mean / freq:.2f}" if freq > 0 else "inf"
        observed = f"{freq:.2e} [{lo:.2e}, {hi:.2e}]"
        lines.append(f"{label:<14}{len(members):>6}{mean:>12.2e}{observed:>30}{ratio:>11}")
    return lines


def paper_test_lines(rows: list[dict]) -> list[str]:
    """How the paper's reward ≥ 0 test fares against Monte Carlo, overall and by source."""
    lines = []
    groups = [("all sampled", rows)] + [
        (source, [r for r in rows if r["source"] == source])
        for source in ("candidate", "paper", "chance")
    ]
    for label, group in groups:
        accepted = [r for r in group if r["paper_reward"] >= 0]
        if not accepted:
            lines.append(f"{label}: no decision with reward >= 0")
            continue
        over = sum(r["mc_frequency"] > 0.01 for r in accepted)
        freq, lo, hi = pooled(accepted)
        bound = float(np.mean([r["predicted_bound"] for r in accepted]))
        lines += [
            f"{label} ({len(accepted)} of {len(group)} decisions have reward >= 0):",
            f"  MC frequency > 1 %: {_fraction(over, len(accepted))}",
            f"  mean MC frequency (pooled): {freq:.4f} [{lo:.4f}, {hi:.4f}]; "
            f"mean predicted bound {bound:.4f}",
        ]
    return lines


def _covers(row: dict) -> bool:
    """The bound is not below the Monte Carlo frequency minus 3 binomial sd."""
    p = row["mc_frequency"]
    return row["predicted_bound"] >= p - 3 * math.sqrt(p * (1 - p) / row["samples"])


def coverage_lines(rows: list[dict]) -> list[str]:
    """How often the bound is valid (≥ MC − 3 sd) and how often it is tight (≤ 10 MC + 0.01)."""
    n = len(rows)
    valid = sum(_covers(r) for r in rows)
    tight = sum(r["predicted_bound"] <= 10 * r["mc_frequency"] + 0.01 for r in rows)
    lines = [
        f"bound >= MC - 3 sd (valid upper bound):  {_fraction(valid, n)}",
        f"bound <= 10 MC + 0.01 (not too loose):   {_fraction(tight, n)}",
    ]
    diffs = [
        abs(r["predicted_bound"] - r["decision_risk"]) for r in rows if r["source"] != "candidate"
    ]
    if diffs:
        lines.append(
            "max |Decision.risk - open-loop bound|, rule decisions (Decision.risk assumes the"
            f" expected updates after step 1, risk_updates): {max(diffs):.2e}"
        )
    violators = sorted(
        (r for r in rows if not _covers(r)), key=lambda r: r["predicted_bound"] - r["mc_frequency"]
    )
    for r in violators[:10]:
        lines.append(
            f"  violation: {r['scenario']} sigma={r['sigma']:g} step={r['belief_step']} "
            f"{r['source']}: bound {r['predicted_bound']:.4f} < MC {r['mc_frequency']:.4f}"
        )
    return lines


def summary_text(rows: list[dict], args, seconds: float) -> str:
    """The whole ``calibration.txt``."""
    scenarios = sorted({r["scenario"] for r in rows})
    sigmas = sorted({r["sigma"] for r in rows})
    parts = [
        "Collision bound (jaxnav.planner.risk.collision_bound) against Monte Carlo"
        " on the true system",
        f"scenarios: {', '.join(scenarios)}; sigmas: {', '.join(f'{s:g}' for s in sigmas)}",
        f"{len(rows)} decisions, {args.samples} draws each, {INSTANTS} checks per step; "
        f"rule decisions with num_durations={args.durations}; wall time {seconds:.0f} s",
        "",
        "Reliability by predicted bound (observed = collisions / draws, pooled; Wilson 95 %):",
        *reliability_lines(rows),
        "",
        "The paper's test (reward >= 0 accepts a decision) against Monte Carlo:",
        "(candidates are sampled by risk stratum, not as a planner meets them)",
        *paper_test_lines(rows),
        "",
        "Coverage, per decision:",
        *coverage_lines(rows),
    ]
    return "\n".join(parts) + "\n"


# ---------------------------------------------------------------------------------------
# figure


def _error_bars(freq, lo, hi):
    """Asymmetric error bar lengths for matplotlib."""
    return np.array([np.subtract(freq, lo), np.subtract(hi, freq)])


def plot_reliability(ax, rows: list[dict]) -> None:
    """Observed frequency per bin of predicted bound, every decision faintly, the diagonal."""
    ax.scatter(
        [r["predicted_bound"] for r in rows],
        [r["mc_frequency"] for r in rows],
        s=6,
        color="0.7",
        label="one decision",
    )
    xs, stats = [], []
    for _, members in binned(rows):
        if members:
            xs.append(float(np.mean([r["predicted_bound"] for r in members])))
            stats.append(pooled(members))
    freq, lo, hi = (np.array(v) for v in zip(*stats, strict=True))
    ax.errorbar(
        xs,
        freq,
        yerr=_error_bars(freq, lo, hi),
        fmt="o",
        color="tab:blue",
        capsize=3,
        label="bin: observed, Wilson 95 %",
    )
    _diagonal(ax)
    ax.set_xlabel("predicted collision bound")
    ax.set_ylabel("Monte Carlo collision frequency")
    ax.set_title("Reliability of the bound (must lie on or below y = x)")
    ax.legend(loc="upper left", fontsize=7)


def plot_paper_test(ax, rows: list[dict]) -> None:
    """Per (scenario, σ): the decisions reward ≥ 0 accepts, observed vs predicted."""
    scenarios = sorted({r["scenario"] for r in rows})
    sigmas = sorted({r["sigma"] for r in rows})
    markers = dict(zip(scenarios, "osD^vP*X", strict=False))
    colours = dict(zip(sigmas, plt.cm.viridis(np.linspace(0, 0.9, len(sigmas))), strict=True))
    for name, sigma in itertools.product(scenarios, sigmas):
        accepted = [
            r
            for r in rows
            if r["scenario"] == name and r["sigma"] == sigma and r["paper_reward"] >= 0
        ]
        if not accepted:
            continue
        freq, lo, hi = pooled(accepted)
        x = float(np.mean([r["predicted_bound"] for r in accepted]))
        ax.errorbar(
            [x],
            [freq],
            yerr=_error_bars([freq], [lo], [hi]),
            fmt=markers[name],
            color=colours[sigma],
            capsize=2,
            ms=5,
        )
    ax.axhline(0.01, color="tab:red", lw=0.8, ls=":", label="1 % collision")
    _diagonal(ax)
    handles = [
        plt.Line2D([], [], marker=markers[n], ls="", color="0.3", label=n) for n in scenarios
    ]
    handles += [
        plt.Line2D([], [], marker="s", ls="", color=colours[s], label=f"σ = {s:g}") for s in sigmas
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=6, ncol=2)
    ax.set_xlabel("mean predicted bound of the accepted decisions")
    ax.set_ylabel("their pooled Monte Carlo collision frequency")
    ax.set_title("Decisions the paper's test accepts (reward ≥ 0)")


def _diagonal(ax) -> None:
    """y = x on symlog axes over [0, 1]."""
    grid = np.concatenate([[0.0], np.logspace(-5, 0, 50)])
    ax.plot(grid, grid, "k--", lw=0.8, label="y = x")
    for axis in (ax.set_xscale, ax.set_yscale):
        axis("symlog", linthresh=1e-4)
    ax.set_xlim(-1e-5, 1.05)  # a margin below 0 (linear there) keeps zeros visible
    ax.set_ylim(-1e-5, 1.05)
    ax.grid(alpha=0.3)


def write_figure(rows: list[dict], path: Path) -> None:
    """``calibration.png``: the reliability plot and the paper's test."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5.5))
    plot_reliability(left, rows)
    plot_paper_test(right, rows)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------------
# main


def parse_args(argv=None) -> argparse.Namespace:
    """Command-line options; ``--quick`` shrinks the grid to a run of about a minute."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("experiments/figures"))
    p.add_argument("--samples", type=int, default=2000, help="Monte Carlo draws per decision")
    p.add_argument(
        "--decisions",
        type=int,
        default=12,
        help="sampled candidates per (scenario, sigma), besides the rules' decisions",
    )
    p.add_argument(
        "--beliefs",
        type=int,
        default=3,
        help="decision beliefs per (scenario, sigma): the start and along an episode",
    )
    p.add_argument(
        "--durations",
        type=int,
        default=64,
        help="num_durations of the episodes and of the rules' decisions",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="two scenarios, two sigmas, start only")
    args = p.parse_args(argv)
    args.scenarios, args.sigmas = SCENARIOS, SIGMAS
    if args.quick:
        args.scenarios, args.sigmas = QUICK_SCENARIOS, QUICK_SIGMAS
        args.samples, args.decisions, args.beliefs = min(args.samples, 1000), 6, 1
    for name in ("samples", "decisions", "beliefs", "durations"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be >= 1")
    return args


def main(argv=None) -> None:
    """Run the calibration and write the CSV, the table and the figure."""
    args = parse_args(argv)
    start = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    worlds = {name: jaxnav.scenarios.load(name) for name in args.scenarios}
    count = max(s.obstacles.shape[0] for s in worlds.values())
    rng = np.random.default_rng(args.seed)
    key = jax.random.key(args.seed)
    rows = []
    for name, sigma in itertools.product(args.scenarios, args.sigmas):
        key, k_combo = jax.random.split(key)
        world = worlds[name].with_uncertainty(sigma)
        rows += calibrate(name, sigma, world, count, args, rng, k_combo)
        print(
            f"{name:<12} sigma={sigma:<5g} {len(rows):>5} decisions "
            f"{time.perf_counter() - start:7.1f} s",
            flush=True,
        )
    seconds = time.perf_counter() - start
    write_csv(rows, args.out / "calibration.csv")
    text = summary_text(rows, args, seconds)
    (args.out / "calibration.txt").write_text(text)
    write_figure(rows, args.out / "calibration.png")
    print(text, end="")
    print(f"wrote {args.out}/calibration.{{csv,txt,png}} in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
