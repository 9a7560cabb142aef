"""Write the bundled ``clutter`` world: seeded random point obstacles between start and goal.

    python experiments/make_clutter_world.py        # rewrites jaxnav/data/clutter.toml

The file is a pure function of the constants below (``tests/test_worlds.py`` regenerates it
and compares). Rule: candidates ``(x, y, r)`` are drawn one at a time from
``numpy.random.default_rng(SEED)`` as ``x ~ U(AREA x)``, ``y ~ U(AREA y)``, ``r ~ U(RADII)``,
rounded to 3 decimals; a candidate is kept when its disk is at least ``CLEARANCE`` from the
vehicle's disk at the start and at the goal; drawing stops at ``COUNT`` kept.
"""

import json
from pathlib import Path

import numpy as np

SEED = 7
COUNT = 50
START = (1.0, 5.0, 0.0)
GOAL = (15.0, 5.0, 0.0)
AREA = (2.0, 14.0, 1.0, 9.0)  # xmin, xmax, ymin, ymax of the obstacle centres
RADII = (0.1, 0.3)
VEHICLE_RADIUS = 0.1
CLEARANCE = 0.6
BOUNDS = (0.0, 16.0, 0.0, 10.0)
OUT = Path(__file__).resolve().parents[1] / "jaxnav" / "data" / "clutter.toml"

DESCRIPTION = (
    f"Random clutter: start {START[:2]} heading +x, goal {GOAL[:2]} heading +x (14 m apart), "
    f"vehicle radius {VEHICLE_RADIUS}; {COUNT} point obstacles with radii in {RADII}, centres "
    f"uniform in x {AREA[:2]}, y {AREA[2:]}, drawn by experiments/make_clutter_world.py from "
    f"numpy.random.default_rng({SEED}) (x, y, r per candidate, rounded to 3 decimals; a "
    f"candidate closer than {CLEARANCE} m to the vehicle's disk at the start or the goal is "
    f"dropped). The straight line is blocked; the widest way through keeps between 0.5 and "
    f"0.8 m from every obstacle (about 0.66 m). The planner must weave between the obstacles, "
    f"trading path length against the clearance of its ellipses. All std = 0.1."
)


def clutter_obstacles(seed: int = SEED, count: int = COUNT) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle centres (count, 2) and radii (count,) by the rule in the module docstring."""
    rng = np.random.default_rng(seed)
    lo = np.array([AREA[0], AREA[2], RADII[0]])
    hi = np.array([AREA[1], AREA[3], RADII[1]])
    ends = np.array([START[:2], GOAL[:2]])
    kept = []
    while len(kept) < count:
        x, y, r = np.round(rng.uniform(lo, hi), 3)
        gaps = np.hypot(ends[:, 0] - x, ends[:, 1] - y) - r - VEHICLE_RADIUS
        if gaps.min() >= CLEARANCE:
            kept.append((x, y, r))
    kept = np.array(kept)
    return kept[:, :2], kept[:, 2]


def _numbers(values) -> str:
    return ", ".join(repr(float(v)) for v in values)


def world_toml(seed: int = SEED, count: int = COUNT) -> str:
    """The TOML text of the clutter world."""
    points, radii = clutter_obstacles(seed, count)
    lines = [
        'name = "clutter"',
        f"description = {json.dumps(DESCRIPTION)}",
        "",
        "[start]",
        f"pose = [{_numbers(START)}]",
        "std = [0.1, 0.1, 0.1]",
        "",
        "[goal]",
        f"pose = [{_numbers(GOAL)}]",
        "eps = 0.09",
        "",
        "[vehicle]",
        "v_max = 1.0",
        "omega_max = 1.0",
        f"radius = {VEHICLE_RADIUS!r}",
        "",
        "[noise]",
        "actuator_std = [0.1, 0.1]",
        "sensor_std = [0.1, 0.1, 0.1]",
        "",
        "[obstacles]",
        "points = [",
        *(f"    [{_numbers(p)}]," for p in points),
        "]",
        "radii = [",
        *(f"    {_numbers(radii[i : i + 8])}," for i in range(0, len(radii), 8)),
        "]",
        "",
        "[map]",
        f"bounds = [{_numbers(BOUNDS)}]",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    OUT.write_text(world_toml())
    print(f"wrote {OUT}")
