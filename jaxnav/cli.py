"""The ``jaxnav`` command: ``demo``, ``run``, ``sweep`` and ``bench``.

    jaxnav demo [--out DIR]                     Fig. 4 of the paper and a detour, one figure
    jaxnav run SCENARIO [--sigma S] [--seed K]  one episode: figure (and GIF), metrics
    jaxnav sweep [--out DIR] [...]              an uncertainty sweep (resumable; --workers N
                                                or --scheduler ADDRESS run it on Dask)
    jaxnav bench [SECTION ...]                  experiments/bench.py (source checkouts)

``jaxnav COMMAND --help`` explains every option. Bad options and bad inputs (a missing or
invalid scenario file, a folder that is not a sweep) end with one ``jaxnav: error:`` line
and exit status 2; nothing is overwritten.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import runpy
import sys
import time
from pathlib import Path

import jax

from jaxnav import scenarios, sweep
from jaxnav.closed_loop import DEFAULT_MAX_STEPS as MAX_STEPS
from jaxnav.status import Outcome

__all__ = [
    "main",
    "parser",
]

DEMO_RUNS = (("paper-fig4a", 0.1), ("paper-fig4b", 0.2), ("wall-detour", 0.1))
"""The demo's scenarios and their uncertainty: the paper's Fig. 4a and 4b, and a detour."""


# ---------------------------------------------------------------------------------------
# argument types: each failure is one line from argparse


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be finite and > 0, got {text}")
    return value


def _count(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def _variant(text: str) -> str:
    if text not in sweep.VARIANTS:
        raise argparse.ArgumentTypeError(
            f"unknown variant {text!r}; one of {sorted(sweep.VARIANTS)}"
        )
    return text


def _figure_bytes(fig, suffix: str = "png") -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format=suffix, dpi=120)
    return buffer.getvalue()


def save_figure(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` atomically (complete or absent); the path."""
    fig.tight_layout()
    sweep.atomic_write(path, _figure_bytes(fig, path.suffix.lstrip(".")))
    print(f"wrote {path}")
    return path


def _metrics_line(name: str, episode) -> str:
    m = jax.device_get(episode.metrics)
    return (
        f"{name}: {Outcome(int(m.outcome)).label} after {int(m.steps)} steps, "
        f"path {float(m.path_length):.2f}, cusps {int(m.cusps)}, "
        f"min clearance {float(m.min_clearance):.3f}"
    )


def _first_decision(s, config):
    """The planner's first decision from the start belief, to draw; None for MPPI, which
    has no candidate set to show."""
    import jaxnav

    return jaxnav.plan(s.belief, s, config) if isinstance(config, jaxnav.PlannerConfig) else None


# ---------------------------------------------------------------------------------------
# commands


def demo(args) -> None:
    """The paper's Fig. 4 scenarios and a detour (:data:`DEMO_RUNS`) end to end, one figure
    (``OUT/demo.png``)."""
    import jaxnav
    from jaxnav import plotting

    config = sweep.VARIANTS[args.variant]
    runs = []
    for name, sigma in DEMO_RUNS:
        s = scenarios.load(name).with_uncertainty(sigma)
        t0 = time.perf_counter()
        first = _first_decision(s, config)
        episode = jaxnav.simulate(jax.random.key(args.seed), s, config)
        print(f"{_metrics_line(name, episode)} ({time.perf_counter() - t0:.1f} s incl. compile)")
        runs.append((s, sigma, episode, first))
    args.out.mkdir(parents=True, exist_ok=True)
    save_figure(plotting.demo_figure(runs), args.out / "demo.png")


def run(args) -> None:
    """One closed-loop episode: metrics, ``OUT/run-….png`` and, with ``--gif``, a GIF."""
    import jaxnav
    from jaxnav import plotting

    s = scenarios.load(args.scenario)
    if args.sigma is not None:
        s = s.with_uncertainty(args.sigma)
    config = sweep.VARIANTS[args.variant]
    first = _first_decision(s, config)
    episode = jaxnav.simulate(jax.random.key(args.seed), s, config, max_steps=args.max_steps)
    print(_metrics_line(s.name, episode))
    title = f"{s.name}, {args.variant}, seed {args.seed}"
    fig = plotting.episode_figure(s, episode, config.dt, first, title)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"run-{s.name}-{args.variant}-seed{args.seed}"
    save_figure(fig, args.out / f"{stem}.png")
    if args.gif:
        plotting.animate_episode(args.out / f"{stem}.gif", s, episode)
        print(f"wrote {args.out / f'{stem}.gif'}")


def sweep_plots(out: Path, table, scenario_map, variant_map, sigmas, paths: int, chunk, steps):
    """Rates, path length and decision paths of a sweep, written to ``OUT/*.png``."""
    from jaxnav import plotting

    variant, episodes = next(iter(variant_map)), None
    if paths:  # the first variant's episodes of the first seeds, recomputed
        config = variant_map[variant]
        episodes = {
            name: sweep.sample_paths(s, config, sigmas, paths, chunk, steps)
            for name, s in scenario_map.items()
        }
    title = f", {variant}: first {paths} seeds per σ"
    for file, fig in plotting.sweep_figures(table, scenario_map, episodes, title).items():
        save_figure(fig, out / file)


def sweep_command(args) -> None:
    """Run or resume a sweep, print and save its summary, draw its plots."""
    scenario_map = sweep.resolve_scenarios(args.scenarios)
    variant_map = sweep.resolve_variants(args.variants)
    with contextlib.ExitStack() as stack:
        executor = None
        if args.workers is not None or args.scheduler is not None:
            executor = stack.enter_context(sweep.dask_executor(args.workers, args.scheduler))
        rows = sweep.run(
            args.out,
            scenario_map.values(),
            variant_map,
            sigmas=args.sigmas,
            seeds=args.seeds,
            chunk=args.chunk,
            max_steps=args.max_steps,
            progress=not args.quiet,
            executor=executor,
        )
    table = sweep.write_summary(args.out, rows)
    print(sweep.summary_text(table), end="")
    print(f"wrote {args.out / sweep.EPISODES} ({len(rows)} episodes of this grid)")
    if not args.no_plots:
        paths = min(args.paths, args.seeds)
        sweep_plots(
            args.out,
            table,
            scenario_map,
            variant_map,
            args.sigmas,
            paths,
            args.chunk,
            args.max_steps,
        )


def bench(args) -> None:
    """Run ``experiments/bench.py`` of the source checkout this package was installed from."""
    script = Path(__file__).resolve().parents[1] / "experiments" / "bench.py"
    if not script.is_file():
        raise ValueError(f"jaxnav bench needs a source checkout: {script} not found")
    sys.argv = [str(script), *args.sections]
    runpy.run_path(str(script), run_name="__main__")


# ---------------------------------------------------------------------------------------
# the parser


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (the usage is one ``--help`` away)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parser() -> argparse.ArgumentParser:
    """The ``jaxnav`` argument parser (one sub-parser per command)."""
    top = _Parser(prog="jaxnav", description="Belief-space decision making for a car-like vehicle.")
    commands = top.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = commands.add_parser("demo", help="Fig. 4 of the paper and a detour end to end, one figure")
    p.description = (
        "Run one closed-loop episode of paper-fig4a (all std 0.1), paper-fig4b (all std "
        "0.2) and wall-detour (all std 0.1) with the default planner (or --variant), print "
        "their metrics and write OUT/demo.png."
    )
    p.add_argument("--out", type=Path, default=Path("figures"), help="output folder (figures)")
    p.add_argument("--seed", type=_count(0), default=0, help="PRNG seed of the episodes (0)")
    p.add_argument("--variant", type=_variant, default="default", help="planner variant (default)")
    p.set_defaults(handler=demo)

    p = commands.add_parser("run", help="one episode of a scenario: metrics, figure, GIF")
    p.description = "Plan and run one closed-loop episode; print its metrics and draw it."
    p.add_argument(
        "scenario", help=f"built-in name ({', '.join(scenarios.builtin_names())}) or .toml"
    )
    p.add_argument("--sigma", type=_positive_float, help="set every std to SIGMA (default: file's)")
    p.add_argument("--seed", type=_count(0), default=0, help="PRNG seed (0)")
    p.add_argument("--variant", type=_variant, default="default", help="planner variant (default)")
    p.add_argument(
        "--max-steps", type=_count(1), default=MAX_STEPS, help=f"step limit ({MAX_STEPS})"
    )
    p.add_argument("--out", type=Path, default=Path("figures"), help="output folder (figures)")
    p.add_argument("--gif", action="store_true", help="also write an animated GIF of the episode")
    p.add_argument("--x64", action="store_true", help="compute in float64")
    p.set_defaults(handler=run)

    p = commands.add_parser("sweep", help="closed-loop episodes over a grid of σ (resumable)")
    p.description = (
        "Run episodes over scenarios x planner variants x σ levels x seeds. Every finished "
        "chunk of episodes is appended to OUT/episodes.csv; re-running with the same --out "
        "resumes and runs only what is missing. Writes OUT/summary.csv, OUT/summary.txt and "
        "the plots rates.png, path_length.png and paths.png. Variants: "
        + "; ".join(f"{k} = {v}" for k, v in _variant_help().items())
    )
    p.add_argument("--out", type=Path, default=Path("sweep"), help="output folder (sweep)")
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=list(sweep.DEFAULT_SCENARIOS),
        metavar="SCENARIO",
        help=f"built-in names or .toml paths (default: {' '.join(sweep.DEFAULT_SCENARIOS)})",
    )
    p.add_argument(
        "--variants",
        nargs="+",
        type=_variant,
        default=list(sweep.DEFAULT_VARIANTS),
        metavar="VARIANT",
        help=f"planner variants (default: {' '.join(sweep.DEFAULT_VARIANTS)})",
    )
    p.add_argument(
        "--sigmas",
        nargs="+",
        type=_positive_float,
        default=list(sweep.DEFAULT_SIGMAS),
        metavar="SIGMA",
        help="uncertainty levels (default: 0.05 0.1 ... 0.4)",
    )
    p.add_argument("--seeds", type=_count(1), default=40, help="episodes per cell (40)")
    p.add_argument("--chunk", type=_count(1), default=10, help="episodes per durable write (10)")
    p.add_argument(
        "--max-steps", type=_count(1), default=MAX_STEPS, help=f"step limit ({MAX_STEPS})"
    )
    engine = p.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers",
        type=_count(1),
        metavar="N",
        help="run the chunks on a local Dask cluster of N worker processes (dask extra)",
    )
    engine.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the chunks on the running Dask scheduler at ADDRESS (tcp://HOST:PORT)",
    )
    p.add_argument("--paths", type=_count(0), default=3, help="seeds per σ in paths.png (3)")
    p.add_argument("--no-plots", action="store_true", help="write no plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--x64", action="store_true", help="compute in float64")
    p.set_defaults(handler=sweep_command)

    p = commands.add_parser("bench", help="the benchmarks of experiments/bench.py")
    p.description = "Run experiments/bench.py (needs a source checkout and the test extra)."
    p.add_argument("sections", nargs="*", help="sections to run (default: all)")
    p.set_defaults(handler=bench)
    return top


def _variant_help() -> dict[str, str]:
    short = {}
    for name, config in sweep.VARIANTS.items():
        default = type(config)()
        changed = [
            f"{f}={getattr(config, f)!r}"
            for f in type(config).__dataclass_fields__
            if getattr(config, f) != getattr(default, f)
        ]
        short[name] = ", ".join(changed) or f"{type(config).__name__}()"
    return short


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jaxnav`` console script; the exit status."""
    args = parser().parse_args(argv)
    if getattr(args, "x64", False):
        jax.config.update("jax_enable_x64", True)
    import matplotlib

    matplotlib.use("Agg")
    try:
        args.handler(args)
    except (ValueError, OSError, ImportError) as e:
        print(f"jaxnav: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxnav: interrupted; finished episodes are saved, re-run to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
