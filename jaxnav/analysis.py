"""Post-hoc analysis of episodes: where a path crossed a line, which gap of a wall it used.

Plain NumPy on finished results (not traced). Used by the paper-behaviour tests and
``experiments/reproduce_paper.py`` to say which passage of the Fig. 4 wall a run took.
"""

from __future__ import annotations

import itertools

import numpy as np

from jaxnav.closed_loop import Episode
from jaxnav.scenarios import Scenario

__all__ = [
    "column_gaps",
    "crossing_y",
    "passage_taken",
]


def crossing_y(poses, x: float) -> float:
    """y where the polyline through ``poses`` (K, ≥2) first crosses x = ``x`` left to right.

    Between consecutive poses the path is taken as straight. Returns NaN if it never does.

    >>> crossing_y([[0.0, 0.0], [2.0, 1.0], [3.0, 5.0]], 1.0)
    0.5
    """
    p = np.asarray(poses, float)
    for a, b in itertools.pairwise(p):
        if a[0] < x <= b[0]:
            return float(a[1] + (x - a[0]) / (b[0] - a[0]) * (b[1] - a[1]))
    return float("nan")


def column_gaps(obstacles, x: float, spacing: float) -> list[tuple[float, float]]:
    """Gaps (y0, y1) between consecutive obstacle points of the column at ``x``.

    A gap is an interval wider than ``spacing`` (the column's row spacing), bottom to top.

    >>> column_gaps([[1.0, 0.0], [1.0, 0.3], [1.0, 1.5], [2.0, 0.8]], 1.0, 0.31)
    [(0.3, 1.5)]
    """
    pts = np.asarray(obstacles, float)
    ys = np.sort(pts[np.isclose(pts[:, 0], x), 1])
    return [(float(a), float(b)) for a, b in itertools.pairwise(ys) if b - a > spacing]


def passage_taken(episode: Episode, scenario: Scenario, x: float, spacing: float) -> str | None:
    """``"narrow"`` or ``"wide"``: which gap of the column at ``x`` the true path used.

    The narrowest gap of the column is the narrow passage and the widest the wide one;
    ``None`` if the path crossed the column elsewhere or never.
    """
    gaps = column_gaps(scenario.obstacles, x, spacing)
    widths = [b - a for a, b in gaps]
    named = {"narrow": gaps[int(np.argmin(widths))], "wide": gaps[int(np.argmax(widths))]}
    y = crossing_y(np.asarray(episode.true_poses)[: int(episode.metrics.steps) + 1], x)
    for name, (lo, hi) in named.items():
        if lo < y < hi:
            return name
    return None
