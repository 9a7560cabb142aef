"""Shared tolerances and small test utilities, so that no test widens a tolerance on its own."""

import numpy as np

# Absolute/relative tolerances by dtype. float64 results are compared at the level of
# accumulated rounding of a few hundred flops; float32 at its own precision.
TOL = {
    np.dtype("float64"): dict(rtol=1e-10, atol=1e-10),
    np.dtype("float32"): dict(rtol=1e-4, atol=1e-5),
}


def tol(dtype) -> dict:
    """Tolerances (rtol, atol) for arrays of ``dtype``, for ``np.testing.assert_allclose``."""
    return TOL[np.dtype(dtype)]


def assert_close(actual, desired, dtype=None, **override):
    """``assert_allclose`` with the project's tolerance for ``dtype`` (default: desired's)."""
    desired = np.asarray(desired)
    kw = dict(tol(dtype or desired.dtype))
    kw.update(override)
    np.testing.assert_allclose(np.asarray(actual), desired, **kw)


# Reeds-Shepp paths (jaxnav.reeds_shepp), per dtype, relative to the problem scale
# (r + |goal - start| + |start|): a returned path's end misses its goal by at most this
# (position / scale, heading / (1 + |goal - start| / r)), and a returned length exceeds a
# known path's by at most this (× scale). The word formulas round arcs within 64 ulp (times
# the lever-arm ratio) to 0, and near-singular goals (tiny arcs, sideways shifts) amplify
# the rounding of the goal itself by up to ~1e3.
RS_CLOSURE = {np.dtype("float64"): 1e-11, np.dtype("float32"): 2e-3}
RS_LENGTH = {np.dtype("float64"): 1e-10, np.dtype("float32"): 2e-3}
# float32 against float64 distance on generic goals (relative): the bound.
RS_FLOAT32 = dict(rtol=1e-4, atol=0.0)

# Gradients against central finite differences (h = 1e-5, float64): O(h²) truncation plus
# O(eps/h) rounding.
FINITE_DIFF = dict(rtol=1e-6, atol=1e-8)

# Richardson-extrapolated Euler substeps (2·E(2048) − E(1024)) against the exact arc step:
# the O(1/n) error cancels, the O(1/n²) remainder is ~5e-8 at v = 1.5 m/s, ω = 1 rad/s, 1 s.
EULER_TO_ARC = dict(rtol=0.0, atol=5e-7)


def flood_reaches(free, start, goal) -> bool:
    """Whether cell ``goal`` of the boolean grid ``free`` is reached from cell ``start`` by a
    4-connected flood fill through free cells (False if either is not free)."""
    if not (free[start] and free[goal]):
        return False
    reach = np.zeros_like(free)
    reach[start] = True
    while not reach[goal]:
        grown = reach.copy()
        grown[1:] |= reach[:-1]
        grown[:-1] |= reach[1:]
        grown[:, 1:] |= reach[:, :-1]
        grown[:, :-1] |= reach[:, 1:]
        grown &= free
        if np.array_equal(grown, reach):
            return False
        reach = grown
    return True


def uniform_world(obstacles, start=(0.0, 0.0, 0.0), goal=(4.0, 0.0, 0.0), sigma=0.1, **kw):
    """A scenario whose initial, actuator and sensor std all equal ``sigma``."""
    from jaxnav import scenarios

    return scenarios.make_scenario(
        start,
        goal,
        start_std=[sigma] * 3,
        actuator_std=[sigma] * 2,
        sensor_std=[sigma] * 3,
        obstacles=obstacles,
        **kw,
    )


def blocked_world():
    """Every position reachable within 3 steps has an obstacle inside its 1-σ ellipse.

    64 obstacles of radius 0.5 on a grid of spacing 1 (nodes at ±0.5 … ±3.5): every point
    of the square is within 0.71 of a node, inside the ellipse of radius σ + ρ = 0.3 + 0.5;
    the start is 0.21 clear of the nearest disk.
    """
    axis = np.arange(-3.5, 3.6, 1.0)
    grid = np.stack(np.meshgrid(axis, axis), -1).reshape(-1, 2)
    return uniform_world(grid, obstacle_radii=np.full(len(grid), 0.5), sigma=0.3)


# Padded worlds: plan and simulate compile once per obstacle count, so the tests' worlds
# (the paper's included) are padded to this one count with far-away points, which add
# exactly 0 to the reward, the collision bound and the clearances. It is blocked_world's
# count.
PADDED_OBSTACLES = 64
FAR = 1e3
"""Distance of the padding points from the origin (world units): never inside an ellipse."""


def padded(points, radii=None, count=PADDED_OBSTACLES, offset=(0.0, 0.0)):
    """``(obstacles (count, 2), radii (count,))``: the given ones, then far-away zero-radius points.

    The padding lies at ``offset + (FAR, -FAR)``, farther than any test world reaches.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    radii = np.zeros(len(points)) if radii is None else np.broadcast_to(radii, len(points))
    if len(points) > count:
        raise ValueError(f"{len(points)} obstacles do not fit in {count}")
    far = np.broadcast_to(np.add(offset, (FAR, -FAR)), (count - len(points), 2))
    return np.concatenate([points, far]), np.concatenate([radii, np.zeros(len(far))])


def pad(s, count=PADDED_OBSTACLES, *, keep_map=False):
    """Scenario ``s`` with far-away obstacles appended up to ``count``, under one name.

    The name and bounds are static (pytree metadata) in a Scenario: ``plan`` compiles anew
    for each distinct name, so every padded world gets make_scenario's default ones.
    ``keep_map``: keep them instead, for a world whose bounds are its cost-to-go lattice's
    extent (the padding lies outside it: the same table, whose ``key`` alone differs).
    Worlds of the same shapes then share one compiled program.
    """
    import dataclasses

    import jax.numpy as jnp

    points, radii = padded(s.obstacles, s.obstacle_radii, count)
    dtype = s.obstacles.dtype
    return dataclasses.replace(
        s,
        obstacles=jnp.asarray(points, dtype),
        obstacle_radii=jnp.asarray(radii, dtype),
        name=s.name if keep_map else "scenario",
        bounds=s.bounds if keep_map else None,
    )


BASE = dict(
    start=[0.0, 0.0, 0.0],
    goal=[3.0, 1.0, 0.0],
    start_std=[0.1, 0.1, 0.05],
    actuator_std=[0.1, 0.1],
    sensor_std=[0.1, 0.1, 0.1],
    obstacles=[[1.5, 0.5], [2.0, -1.0]],
)
"""Keyword arguments of a small valid scenario (two obstacles)."""


def build(**changes):
    """The scenario of :data:`BASE` with ``changes`` applied (for validation tests)."""
    from jaxnav.scenarios import make_scenario

    return make_scenario(**{**BASE, **changes})
