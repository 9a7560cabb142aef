"""The cost-to-go of three bundled worlds at their start heading, with its greedy path.

Usage::

    python experiments/plot_costtogo.py --out experiments/figures   # writes costtogo.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

WORLDS = ("paper-fig4b", "slalom", "reverse-bay")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("experiments/figures"))
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxnav
    from jaxnav import cli, costtogo, plotting

    fig, axes = plt.subplots(1, len(WORLDS), figsize=(6 * len(WORLDS), 5))
    for ax, name in zip(axes, WORLDS, strict=True):
        s = jaxnav.scenarios.load(name)
        table = costtogo.build(s)
        plotting.plot_cost_to_go(ax, table, float(s.start[2]), start=s.start)
        plotting.plot_map(ax, s)
        ax.set_title(f"{name}: {float(costtogo.lookup(table, s.start)):.1f} s to the goal")
        ax.legend(loc="lower right", fontsize=7)
    args.out.mkdir(parents=True, exist_ok=True)
    cli.save_figure(fig, args.out / "costtogo.png")


if __name__ == "__main__":
    main()
