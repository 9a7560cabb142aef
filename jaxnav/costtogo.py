r"""Cost-to-go over poses among the obstacles: value iteration on a pose lattice.

:func:`build` computes ``V(x, y, θ)``, the least time to the goal area over forward and
reverse arc primitives, by value iteration on a pose lattice with a costly band round
obstacles scaled by the expected position uncertainty; :func:`lookup` interpolates it,
:func:`greedy` follows it. One table per map answers every candidate's horizon end.

The method, with its derivation: ``docs/costtogo.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jaxnav import geometry
from jaxnav.scenarios import Scenario, check_scenario, immutable_and_checked

__all__ = [
    "PRIMITIVES",
    "CostToGo",
    "Lattice",
    "build",
    "check_table",
    "greedy",
    "lookup",
    "segments",
    "sigma_grid",
    "table_for",
]

PRIMITIVES = ((1, 1), (0, 1), (-1, 1), (1, -1), (0, -1), (-1, -1))
"""The lattice's motions as (steer, gear): steer +1 left, 0 straight, -1 right (Reeds-Shepp
convention: the heading turns by ``steer · gear · Δ``), gear +1 forward, -1 reverse."""

_STEER = np.array([p[0] for p in PRIMITIVES])
_GEAR = np.array([p[1] for p in PRIMITIVES])
_BIG = 1e30  # "not reached (yet)" during the sweeps; inf afterwards
_LONG = 4  # bins turned by the lattice's long moves
_FINE = 4  # the clearance grid is this many times finer than the lattice
_MAX_STATES = 8_000_000
_SHAPE_STEP = 16  # lattice sides are multiples of this many points (_grid)


@dataclasses.dataclass(frozen=True)
class Lattice:
    """Resolution and costs of the cost-to-go (hashable: part of :class:`PlannerConfig`).

    Attributes:
        cell: spacing of the lattice positions, world units; ``None`` (default): 0.2, or
            the map's larger extent / 150 if that is coarser (at most 150 cells a side of
            the map; the lattice rounds each side up to a multiple of 16 points).
        headings: H, heading bins (an arc primitive turns by one bin, 2π/H).
        band_sigma: σ of the costly band round obstacles, world units; ``None``
            (default): :func:`expected_sigma` of the scenario.
        band_weight: extra cost rate at an obstacle's edge (1 + band_weight there).
        heading_tolerance: goal heading tolerance, radians (≥ π/H so that a bin is in it).
        padding: free space round the box of start, goal and obstacles, world units, when
            the scenario has no ``bounds`` (with bounds, the lattice covers them); obstacles
            farther from both start and goal than their distance plus 10 turning radii do
            not stretch the box.
        max_sweeps: cap on the Bellman sweeps (converged tables stop earlier).
    """

    cell: float | None = None
    headings: int = 32
    band_sigma: float | None = None
    band_weight: float = 400.0
    heading_tolerance: float = math.pi / 8
    padding: float = 2.0
    max_sweeps: int = 3000

    def __post_init__(self):
        for name in ("headings", "max_sweeps"):
            value = getattr(self, name)
            if not _is_int(value) or value < (4 if name == "headings" else 1):
                least = 4 if name == "headings" else 1
                raise ValueError(f"Lattice.{name} must be an int >= {least}, got {value!r}")
            object.__setattr__(self, name, int(value))
        fields = ("band_weight", "padding", "heading_tolerance")
        fields = (*fields, *(f for f in ("cell", "band_sigma") if getattr(self, f) is not None))
        for name in fields:
            value = getattr(self, name)
            positive = name in ("cell", "heading_tolerance")
            if (
                isinstance(value, bool | np.bool_)
                or not isinstance(value, numbers.Real)
                or not math.isfinite(value)
                or value < 0
                or (positive and value == 0)
            ):
                bound = "> 0" if positive else ">= 0"
                raise ValueError(f"Lattice.{name} must be finite and {bound}, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.heading_tolerance < math.pi / self.headings:
            raise ValueError(
                f"Lattice.heading_tolerance must be >= pi / headings = "
                f"{math.pi / self.headings:.4g} (half a heading bin), got {self.heading_tolerance}"
            )


@dataclasses.dataclass(frozen=True)
class CostToGo:
    """A cost-to-go table (build it with :func:`build`; a pytree: pass it through jit).

    Attributes:
        values: (H, X, Y) seconds to the goal area from lattice pose
            ``(origin + cell (i, j), 2π h / H)``; ``+inf`` where unreachable. X and Y are
            multiples of 16: the lattice covers the map and a margin round it, so that maps
            of about the same size share compiled programs.
        clearance: (4 X - 3, 4 Y - 3) distance from the vehicle disk to the nearest
            obstacle disk on a grid of spacing ``cell / 4`` from ``origin`` (negative:
            blocked); every fourth entry is a lattice position.
        origin: (2,) position of lattice point (0, 0).
        cell: lattice spacing, world units.
        sigma: σ of the costly band round obstacles, world units: one number, or (with
            beacons) one per entry of the clearance grid (:func:`sigma_grid`).
        band_weight: extra cost rate at an obstacle's edge.
        v_max: the vehicle's speed (lengths to seconds).
        turning_radius: the vehicle's turning radius, world units.
        goal: (3,) the goal pose; ``goal_eps`` its area (squared radius).
        key: what the table was built for (:func:`check_table` compares it).
        sweeps: Bellman sweeps run.
        samples: collision samples per primitive (static).
        tau: duration of one primitive, seconds (static).
    """

    values: Float[Array, "H X Y"]
    clearance: Float[Array, "FX FY"]
    origin: Float[Array, 2]
    cell: Float[Array, ""]
    sigma: Float[Array, ""] | Float[Array, "FX FY"]
    band_weight: Float[Array, ""]
    v_max: Float[Array, ""]
    turning_radius: Float[Array, ""]
    goal: Float[Array, 3]
    goal_eps: Float[Array, ""]
    key: Float[Array, " K"]
    sweeps: Int[Array, ""]
    samples: int = 2
    tau: float = 0.2

    @property
    def headings(self) -> int:
        """H, the number of heading bins (static)."""
        return self.values.shape[0]

    def astype(self, dtype) -> CostToGo:
        """The same table with its real-valued arrays in ``dtype`` (key kept in float64);
        itself if they are."""
        names = ("values", "clearance", "origin", "cell", "sigma", "band_weight", "v_max")
        names = (*names, "turning_radius", "goal", "goal_eps")
        if all(getattr(self, n).dtype == jnp.dtype(dtype) for n in names):
            return self
        return dataclasses.replace(self, **{n: getattr(self, n).astype(dtype) for n in names})


_TABLE_META = ["samples", "tau"]
jax.tree_util.register_dataclass(
    CostToGo,
    data_fields=[f.name for f in dataclasses.fields(CostToGo) if f.name not in _TABLE_META],
    meta_fields=_TABLE_META,
)


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


def expected_sigma(scenario: Scenario, dt: float = 1.0, updates: int = 50) -> float:
    """Position standard deviation of the belief ``dt`` after an update, at the EKF's steady state.

    The EKF of a vehicle driving straight at ``v_max`` (the linearisation at heading 0:
    ``F = [[1, 0, 0], [0, 1, v dt], [0, 0, 1]]``, ``G = [[dt, 0], [0, v dt²/2], [0, dt]]``)
    is iterated ``updates`` times from the start covariance with the sensor's ``R``; the
    result is the larger axis of the position block one prediction after the last update.

    >>> import jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")  # all standard deviations 0.1
    >>> round(expected_sigma(s), 3)
    0.131
    """

    def key(a):
        return np.asarray(a, np.float64).tobytes()

    noise = (key(scenario.Q), key(scenario.R), key(scenario.start_cov))
    return _steady_sigma(float(scenario.v_max), *noise, float(dt), int(updates))


@functools.lru_cache(maxsize=64)  # plan asks for it on every call
def _steady_sigma(v: float, Q: bytes, R: bytes, P: bytes, dt: float, updates: int) -> float:
    F = np.array([[1, 0, 0], [0, 1, v * dt], [0, 0, 1]], np.float64)
    G = np.array([[dt, 0], [0, v * dt * dt / 2], [0, dt]], np.float64)
    Q = G @ np.frombuffer(Q).reshape(2, 2) @ G.T
    R = np.frombuffer(R).reshape(3, 3)
    P = np.frombuffer(P).reshape(3, 3)
    for _ in range(updates):
        P = F @ P @ F.T + Q
        P = P - P @ np.linalg.solve(P + R, P)
    P = F @ P @ F.T + Q
    return float(np.sqrt(max(np.linalg.eigvalsh(P[:2, :2])[-1], 0.0)))


def band_sigma(scenario: Scenario, lattice: Lattice) -> float:
    """The σ of the costly band: the lattice's own, else :func:`expected_sigma` (with
    beacons: at a beacon, where the sensor is best; :func:`sigma_grid` elsewhere)."""
    return lattice.band_sigma if lattice.band_sigma is not None else expected_sigma(scenario)


def sigma_grid(scenario: Scenario, xs: np.ndarray, ys: np.ndarray, levels: int = 128):
    """:func:`expected_sigma` with the sensor of each position ``(xs[i], ys[j])``: a grid
    (len(xs), len(ys)) for a scenario with beacons, whose sensor std grows away from them
    (:meth:`jaxnav.scenarios.Scenario.sensor_scale`); the steady state is computed at
    ``levels`` scales between the least and the largest on the grid and interpolated.
    """
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)
    beacons = np.asarray(scenario.beacons, np.float64)
    d = np.min(np.linalg.norm(grid[:, :, None, :] - beacons, axis=-1), axis=-1)
    scale = 1.0 + float(scenario.sensing_gain) * d
    levels_at = np.geomspace(scale.min(), max(scale.max(), scale.min() * (1 + 1e-9)), levels)
    R = np.asarray(scenario.R, np.float64)
    sigmas = [
        expected_sigma(dataclasses.replace(scenario, R=jnp.asarray(k * k * R))) for k in levels_at
    ]
    return np.interp(scale, levels_at, sigmas)


def _extent(scenario: Scenario, lattice: Lattice) -> tuple[float, float, float, float]:
    if scenario.bounds is not None:
        return scenario.bounds
    start = np.asarray(scenario.start, np.float64)[:2]
    goal = np.asarray(scenario.goal, np.float64)[:2]
    obstacles = _obstacle_points(scenario)
    # obstacles farther than any sensible way from start to goal do not stretch the map
    reach = np.linalg.norm(goal - start) + 10 * float(scenario.v_max / scenario.omega_max)
    near = np.minimum(
        np.linalg.norm(obstacles - start, axis=1), np.linalg.norm(obstacles - goal, axis=1)
    )
    pts = np.concatenate([start[None], goal[None], obstacles[near <= reach]])
    lo, hi = pts.min(0) - lattice.padding, pts.max(0) + lattice.padding
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _obstacle_points(scenario: Scenario) -> np.ndarray:
    """Every obstacle's defining points (centres, wall ends, polygon vertices), (K, 2)."""
    return np.concatenate(
        [
            np.asarray(scenario.obstacles, np.float64).reshape(-1, 2),
            np.asarray(scenario.segments, np.float64).reshape(-1, 2),
            np.asarray(scenario.polygons, np.float64).reshape(-1, 2),
        ]
    )


def _key(scenario: Scenario, sigma: float, cell: float, lattice: Lattice) -> np.ndarray:
    head = [
        *np.asarray(scenario.goal, np.float64),
        float(scenario.goal_eps),
        float(scenario.vehicle_radius),
        float(scenario.v_max),
        float(scenario.omega_max),
        sigma,
        cell,
        lattice.headings,
        lattice.heading_tolerance,
        lattice.band_weight,
    ]
    return np.concatenate(
        [
            np.asarray(head, np.float64),
            np.asarray(scenario.obstacles, np.float64).ravel(),
            np.asarray(scenario.obstacle_radii, np.float64),
            np.asarray(scenario.segments, np.float64).ravel(),
            np.asarray(scenario.segment_radii, np.float64),
            np.asarray(scenario.polygons, np.float64).ravel(),
            np.asarray(scenario.beacons, np.float64).ravel(),
            np.asarray(scenario.sensing_gain, np.float64).reshape(1),
        ]
    )


_KEY_NAMES = (
    ("goal", 0, 3),
    ("goal_eps", 3, 4),
    ("vehicle radius", 4, 5),
    ("v_max", 5, 6),
    ("omega_max", 6, 7),
    ("band sigma (the expected position std)", 7, 8),
    ("resolution (cell)", 8, 9),
    ("resolution (headings)", 9, 10),
    ("heading tolerance", 10, 11),
    ("band weight", 11, 12),
)


def _clearance_grid(xs, ys, scenario: Scenario):
    """Vehicle-disk clearance to the nearest obstacle at every lattice position (at most
    1e3: a finite value far from everything)."""
    grid = jnp.stack(jnp.broadcast_arrays(xs[:, None], ys[None, :]), axis=-1)
    return jnp.minimum(geometry.clearance(grid, scenario), 1e3)


def _rate(clearance, sigma, band_weight):
    """Cost rate (1 far from obstacles, 1 + band_weight at their edge); inf when blocked."""
    z = clearance / jnp.maximum(sigma, jnp.finfo(clearance.dtype).tiny)
    rate = 1 + band_weight * jnp.exp(-0.5 * jnp.minimum(z * z, 1e4))
    return jnp.where(clearance < 0, jnp.inf, rate)


def _motion(theta, steer, gear, s, r):
    """Displacement (dx, dy) and heading change of driving ``s`` (world units) of a primitive
    from heading ``theta``.

    The displacement at heading 0, ``r / steer (sin t, 1 - cos t)`` for an arc that turns by
    ``t`` (``1 - cos t = 2 sin²(t/2)``: no cancellation on short arcs), ``(gear s, 0)`` for
    a straight, rotated by ``theta``: only the rotation depends on the pose, so under vmap
    over poses one sine and cosine per pose serve every primitive and sample.
    """
    turn = steer * gear * s / r
    straight = steer == 0
    radius = r / jnp.where(straight, 1.0, steer)
    ahead = jnp.where(straight, gear * s, radius * jnp.sin(turn))
    aside = jnp.where(straight, 0.0, 2 * radius * jnp.sin(turn / 2) ** 2)
    cos, sin = jnp.cos(theta), jnp.sin(theta)
    return cos * ahead - sin * aside, sin * ahead + cos * aside, turn


def _bilinear(grid, u, w):
    """``grid`` (X, Y) at fractional indices (u, w) (clamped to the grid), bilinearly."""
    nx, ny = grid.shape
    u = jnp.clip(u, 0, nx - 1)
    w = jnp.clip(w, 0, ny - 1)
    i = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, nx - 2)
    j = jnp.clip(jnp.floor(w).astype(jnp.int32), 0, ny - 2)
    fu, fw = u - i, w - j
    return (
        (1 - fu) * (1 - fw) * grid[i, j]
        + fu * (1 - fw) * grid[i + 1, j]
        + (1 - fu) * fw * grid[i, j + 1]
        + fu * fw * grid[i + 1, j + 1]
    )


def _samples(lattice_cell: float, length: float) -> int:
    """Collision samples per primitive: spaced at most half a cell (and at least two)."""
    return max(2, math.ceil(2 * length / lattice_cell))


@functools.partial(jax.jit, static_argnames=("shape", "headings", "samples", "max_sweeps"))
def _solve(
    scenario, origin, cell, sigma, band_weight, tol_heading, shape, headings, samples, max_sweeps
):
    """The sweeps: (values (H, X, Y) with inf, fine clearance grid, sweeps run)."""
    dtype = origin.dtype
    nx, ny = shape
    xs = origin[0] + cell * jnp.arange(nx, dtype=dtype)
    ys = origin[1] + cell * jnp.arange(ny, dtype=dtype)
    fine_x = origin[0] + cell / _FINE * jnp.arange(_FINE * (nx - 1) + 1, dtype=dtype)
    fine_y = origin[1] + cell / _FINE * jnp.arange(_FINE * (ny - 1) + 1, dtype=dtype)
    fine = _clearance_grid(fine_x, fine_y, scenario)
    clear = fine[::_FINE, ::_FINE]  # at the lattice positions
    r = (scenario.v_max / scenario.omega_max).astype(dtype)
    step = 2 * math.pi / headings
    length = r * step  # of a primitive that turns by one bin
    tau = length / scenario.v_max.astype(dtype)
    thetas = step * jnp.arange(headings, dtype=dtype)
    # Short moves (one bin) for fine manoeuvres, long ones (LONG bins) for accuracy: the
    # interpolation error of a semi-Lagrangian sweep grows with the number of moves.
    steer = jnp.asarray(np.tile(_STEER, 2), dtype)
    gear = jnp.asarray(np.tile(_GEAR, 2), dtype)
    bins = np.repeat([1, _LONG], len(PRIMITIVES))
    samples = samples * _LONG

    # Per (primitive, heading): sample offsets along the primitive, in cells.
    frac = jnp.arange(1, samples + 1, dtype=dtype) / samples
    reach = jnp.asarray(bins, dtype)[:, None, None] * frac[None, None, :] * length
    dx, dy, _ = _motion(thetas[None, :, None], steer[:, None, None], gear[:, None, None], reach, r)
    # (A, H, S)
    u = jnp.arange(nx, dtype=dtype)[:, None]
    w = jnp.arange(ny, dtype=dtype)[None, :]

    def along(offx, offy):  # clearance (X, Y) at every lattice position + one offset
        return _bilinear(fine, _FINE * (u + offx / cell), _FINE * (w + offy / cell))

    sample_clear = jax.vmap(jax.vmap(jax.vmap(along)))(dx, dy)  # (A, H, S, X, Y)
    start_sigma = sample_sigma = sigma
    if sigma.ndim == 2:  # the band's σ where each sample is (beacons: sigma_grid)

        def sigma_along(offx, offy):
            return _bilinear(sigma, _FINE * (u + offx / cell), _FINE * (w + offy / cell))

        sample_sigma = jax.vmap(jax.vmap(jax.vmap(sigma_along)))(dx, dy)
        start_sigma = sigma[::_FINE, ::_FINE]
    rates = _rate(sample_clear, sample_sigma, band_weight)
    start_rate = _rate(clear, start_sigma, band_weight)
    mean_rate = (start_rate[None, None] + jnp.sum(rates, axis=2)) / (samples + 1)
    duration = tau * jnp.asarray(bins, dtype)[:, None, None, None]
    cost = jnp.where(jnp.isfinite(mean_rate), duration * mean_rate, _BIG)  # (A, H, X, Y)

    # The primitive's end: heading bin h + steer·gear, position offset (ex, ey) cells.
    ex, ey = dx[..., -1] / cell, dy[..., -1] / cell  # (A, H)
    ix, iy = jnp.floor(ex).astype(jnp.int32), jnp.floor(ey).astype(jnp.int32)
    fx, fy = ex - ix, ey - iy
    end_h = jnp.asarray(
        (np.arange(headings)[None, :] + (np.tile(_STEER * _GEAR, 2) * bins)[:, None]) % headings,
        jnp.int32,
    )
    pad = samples + 3  # > |offset| + 1: every end's corners lie in the padded grid
    corners = ((0, 0), (1, 0), (0, 1), (1, 1))
    corner_w = ((1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy)

    def shifted(grid_pad, h, a_ix, a_iy, di, dj):  # grid[h] at lattice + (ix + di, iy + dj)
        starts = (h, pad + a_ix + di, pad + a_iy + dj)
        return jax.lax.dynamic_slice(grid_pad, starts, (1, nx, ny))[0]

    shift_all = jax.vmap(
        jax.vmap(shifted, (None, 0, 0, 0, None, None)), (None, 0, 0, 0, None, None)
    )
    # Weights of the free corners, renormalised: blocked lattice points do not leak BIG.
    free_pad = jnp.pad((clear >= 0).astype(dtype), pad)[None]
    zero_h = jnp.zeros_like(end_h)
    weights = [
        wc[..., None, None] * shift_all(free_pad, zero_h, ix, iy, di, dj)
        for wc, (di, dj) in zip(corner_w, corners, strict=True)
    ]
    total = sum(weights)
    ok = total > 1e-6
    weights = [jnp.where(ok, wt / jnp.where(ok, total, 1), 0) for wt in weights]
    cost = jnp.where(ok, cost, _BIG)

    goal_d2 = (xs[:, None] - scenario.goal[0]) ** 2 + (ys[None, :] - scenario.goal[1]) ** 2
    # V = 0 a cell inside the goal area's edge (at least the nearest lattice points), so
    # that interpolated values reach 0 only where the vehicle is in the area
    radius = jnp.maximum(jnp.sqrt(scenario.goal_eps.astype(dtype)) - cell, 0.75 * cell)
    radius2 = radius**2
    dtheta = jnp.angle(jnp.exp(1j * (thetas - scenario.goal[2].astype(dtype))))
    slack = 1e-5  # bins and cells exactly on the boundary are in, whatever the dtype
    goal = (
        (jnp.abs(dtheta) <= tol_heading + slack)[:, None, None]
        & (goal_d2 <= radius2 * (1 + slack))[None]
        & (clear >= 0)[None]
    )  # (H, X, Y)

    def sweep(v):  # one Bellman update of the whole lattice
        v_pad = jnp.pad(v, ((0, 0), (pad, pad), (pad, pad)), constant_values=_BIG)
        num = den = jnp.zeros((), dtype)
        for wt, (di, dj) in zip(weights, corners, strict=True):
            corner = shift_all(v_pad, end_h, ix, iy, di, dj)
            w_reached = jnp.where(corner < _BIG, wt, 0)  # unreached corners are left out
            num = num + w_reached * jnp.where(corner < _BIG, corner, 0)
            den = den + w_reached
        q = jnp.where(den > 1e-6, cost + num / jnp.where(den > 1e-6, den, 1), _BIG)
        return jnp.where(goal, 0.0, jnp.min(jnp.minimum(q, _BIG), axis=0))

    def cond(carry):
        _, busy, k = carry
        return busy & (k < max_sweeps)

    def body(carry):
        v, _, k = carry
        new = sweep(v)
        reached, was = new < _BIG, v < _BIG
        change = jnp.max(jnp.where(reached & was, jnp.abs(new - v), 0.0))
        busy = jnp.any(reached != was) | (change > 1e-4 * tau)
        return new, busy, k + 1

    v0 = jnp.where(goal, 0.0, _BIG).astype(dtype)
    v, _, k = jax.lax.while_loop(cond, body, (v0, jnp.asarray(True), jnp.zeros((), jnp.int32)))
    return jnp.where(v < _BIG, v, jnp.inf), fine, k


def _grid(extent, cell: float) -> tuple[tuple[float, float], tuple[int, int]]:
    """Origin and shape (X, Y) of the lattice that covers ``extent`` at spacing ``cell``.

    Each side is rounded up to a multiple of ``_SHAPE_STEP`` points, the extra ones split
    on both sides of the map: maps of about the same size then give tables of one shape,
    and so share the compiled programs of the sweeps, ``plan`` and ``simulate`` (a table's
    shape is part of their signature).
    """
    origin, shape = [], []
    for lo, hi in ((extent[0], extent[1]), (extent[2], extent[3])):
        points = math.floor((hi - lo) / cell) + 1
        rounded = -(-points // _SHAPE_STEP) * _SHAPE_STEP
        origin.append(lo - (rounded - points) // 2 * cell)
        shape.append(rounded)
    return (origin[0], origin[1]), (shape[0], shape[1])


def _cell_size(extent, lattice: Lattice) -> float:
    if lattice.cell is not None:
        return lattice.cell
    return max(0.2, max(extent[1] - extent[0], extent[3] - extent[2]) / 150)


def build(scenario: Scenario, lattice: Lattice | None = None) -> CostToGo:
    """The cost-to-go table of ``scenario``'s map and goal (built once, reused per decision).

    Args:
        scenario: the world; its obstacles, goal, vehicle and position uncertainty shape
            the table (its ``bounds``, when set, the lattice's extent).
        lattice: resolution and costs, default ``Lattice()``.

    Returns:
        A :class:`CostToGo` in the scenario's dtype.

    Raises:
        ValueError: a bad scenario or lattice; a goal outside the map or inside an obstacle;
            a lattice of more than 8 million poses (choose a larger ``cell``).

    >>> import jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> table = build(s)
    >>> bool(lookup(table, s.start) > 0), bool(lookup(table, s.goal) < 0.5)
    (True, True)
    """
    args, kwargs = _solve_args(scenario, lattice)
    lattice = Lattice() if lattice is None else lattice
    values, clearance, sweeps = _solve(*args, **kwargs)
    _, origin, cell, sigma, band_weight, _ = args
    r = scenario.v_max / scenario.omega_max
    return CostToGo(
        values=values,
        clearance=clearance,
        origin=origin,
        cell=cell,
        sigma=sigma,
        band_weight=band_weight,
        v_max=scenario.v_max,
        turning_radius=r.astype(cell.dtype),
        goal=scenario.goal,
        goal_eps=scenario.goal_eps,
        key=jnp.asarray(_key(scenario, band_sigma(scenario, lattice), float(cell), lattice)),
        sweeps=sweeps,
        samples=kwargs["samples"],
        tau=2 * math.pi / (lattice.headings * float(scenario.omega_max)),
    )


def _solve_args(scenario: Scenario, lattice: Lattice | None):
    """Validated arguments of :func:`_solve` for ``scenario`` (positional, keyword)."""
    check_scenario(scenario)
    lattice = Lattice() if lattice is None else lattice
    if not isinstance(lattice, Lattice):
        raise ValueError(f"lattice must be a costtogo.Lattice, got {type(lattice).__name__}")
    extent = _extent(scenario, lattice)
    cell = _cell_size(extent, lattice)
    origin, (nx, ny) = _grid(extent, cell)
    if nx * ny * lattice.headings > _MAX_STATES:
        raise ValueError(
            f"Lattice: {nx} x {ny} x {lattice.headings} poses for a map of "
            f"{extent[1] - extent[0]:.3g} x {extent[3] - extent[2]:.3g} at cell {cell:.3g}: "
            f"choose a cell that gives at most {_MAX_STATES:,} poses"
        )
    goal = np.asarray(scenario.goal, np.float64)
    if not (extent[0] <= goal[0] <= extent[1] and extent[2] <= goal[1] <= extent[3]):
        raise ValueError(f"goal {goal[:2].tolist()} is outside the map {list(extent)}")
    if float(geometry.clearance(goal[:2].astype(scenario.start.dtype), scenario)) < 0:
        raise ValueError(
            f"goal {goal[:2].tolist()} is inside an obstacle (the vehicle disk there overlaps one)"
        )
    dtype = scenario.start.dtype
    length = float(scenario.v_max) / float(scenario.omega_max) * 2 * math.pi / lattice.headings
    sigma = band_sigma(scenario, lattice)
    if lattice.band_sigma is None and scenario.beacons.shape[0]:
        fine = cell / _FINE * np.arange(_FINE * (max(nx, ny) - 1) + 1)
        sigma = sigma_grid(
            scenario,
            origin[0] + fine[: _FINE * (nx - 1) + 1],
            origin[1] + fine[: _FINE * (ny - 1) + 1],
        )
    args = (
        scenario.traced(),
        jnp.asarray(origin, dtype),
        jnp.asarray(cell, dtype),
        jnp.asarray(sigma, dtype),
        jnp.asarray(lattice.band_weight, dtype),
        jnp.asarray(lattice.heading_tolerance, dtype),
    )
    kwargs = dict(
        shape=(nx, ny),
        headings=lattice.headings,
        samples=_samples(cell, length),
        max_sweeps=lattice.max_sweeps,
    )
    return args, kwargs


@functools.lru_cache(maxsize=16)
def _cached(fingerprint: bytes, scenario_box, lattice: Lattice) -> CostToGo:
    return build(scenario_box[0], lattice)


def table_for(scenario: Scenario, lattice: Lattice | None = None) -> CostToGo:
    """:func:`build`, memoised on the world and lattice (for ``plan`` without a table)."""
    lattice = Lattice() if lattice is None else lattice
    last = _last_table[0]
    if last is not None and last[0] is scenario and last[1] == lattice:
        return last[2]  # the same scenario object as the last call (a loop of decisions)
    check_scenario(scenario)
    extent = _extent(scenario, lattice)
    cell = _cell_size(extent, lattice)
    key = _key(scenario, band_sigma(scenario, lattice), cell, lattice)
    fingerprint = key.tobytes() + repr((extent, str(scenario.start.dtype))).encode()
    table = _cached(fingerprint, _Box(scenario), lattice)
    if immutable_and_checked(scenario):  # then the same object is the same world next time
        _last_table[0] = (scenario, lattice, table)
    return table


_last_table: list = [None]
"""(scenario, lattice, table) of the last :func:`table_for` call on an immutable scenario."""


class _Box(tuple):
    """Holds a scenario for the memo without hashing it (the fingerprint is the key)."""

    def __new__(cls, scenario):
        return super().__new__(cls, (scenario,))

    def __hash__(self):
        return 0

    def __eq__(self, other):
        return True


def check_table(table: CostToGo, scenario: Scenario, lattice: Lattice | None = None) -> None:
    """Refuse a table built for another map, goal, vehicle or resolution (ValueError)."""
    if not isinstance(table, CostToGo):
        raise ValueError(f"table must be a costtogo.CostToGo, got {type(table).__name__}")
    lattice = Lattice() if lattice is None else lattice
    cell = _cell_size(_extent(scenario, lattice), lattice)
    want = _key(scenario, band_sigma(scenario, lattice), cell, lattice)
    have = np.asarray(table.key, np.float64)
    for name, lo, hi in _KEY_NAMES:
        if not np.allclose(have[lo:hi], want[lo:hi], rtol=1e-6, atol=1e-9):
            raise ValueError(
                f"table was built for another {name}: {have[lo:hi].tolist()}, this "
                f"scenario and lattice have {want[lo:hi].tolist()}"
            )
    n = len(_KEY_NAMES) + 2
    if have.shape != want.shape or not np.allclose(have[n:], want[n:], rtol=1e-6, atol=1e-9):
        raise ValueError("table was built for another map (the obstacles or their radii differ)")


def lookup(table: CostToGo, pose: Float[Array, 3]) -> Float[Array, ""]:
    """``V`` at ONE pose (x, y, θ), seconds: trilinear between lattice poses (vmap for more).

    Corners that are unreachable are left out of the interpolation (the rest renormalised);
    ``+inf`` where all are, or where the pose itself is blocked. Outside the lattice, the
    value at the nearest lattice point plus the distance to it at ``v_max``.
    """
    dtype = table.values.dtype
    pose = jnp.asarray(pose, dtype)
    h, nx, ny = table.values.shape
    u = (pose[0] - table.origin[0]) / table.cell
    w = (pose[1] - table.origin[1]) / table.cell
    uc, wc = jnp.clip(u, 0, nx - 1), jnp.clip(w, 0, ny - 1)
    outside = jnp.hypot(u - uc, w - wc) * table.cell / table.v_max
    k = jnp.mod(pose[2], 2 * math.pi) / (2 * math.pi / h)
    k0 = jnp.floor(k).astype(jnp.int32)
    fk = k - k0
    i = jnp.clip(jnp.floor(uc).astype(jnp.int32), 0, nx - 2)
    j = jnp.clip(jnp.floor(wc).astype(jnp.int32), 0, ny - 2)
    fu, fw = uc - i, wc - j
    num = jnp.zeros((), dtype)
    den = jnp.zeros((), dtype)
    for dk, wk in ((0, 1 - fk), (1, fk)):
        for di, wi in ((0, 1 - fu), (1, fu)):
            for dj, wj in ((0, 1 - fw), (1, fw)):
                v = table.values[(k0 + dk) % h, i + di, j + dj]
                weight = jnp.where(jnp.isfinite(v), wk * wi * wj, 0)
                num = num + weight * jnp.where(jnp.isfinite(v), v, 0)
                den = den + weight
    blocked = _bilinear(table.clearance, _FINE * uc, _FINE * wc) < 0
    value = jnp.where((den > 1e-6) & ~blocked, num / jnp.where(den > 1e-6, den, 1), jnp.inf)
    return value + outside


def _primitive_ends(table: CostToGo, pose, repeat: int = 1):
    """Cost (inf: blocked) and end pose of each primitive, driven ``repeat`` times, from ONE
    continuous pose."""
    dtype = table.values.dtype
    length = repeat * table.tau * table.v_max
    steer, gear = jnp.asarray(_STEER, dtype), jnp.asarray(_GEAR, dtype)
    samples = repeat * table.samples
    frac = jnp.arange(1, samples + 1, dtype=dtype) / samples
    reach = frac[None, :] * length
    dx, dy, turn = _motion(pose[2], steer[:, None], gear[:, None], reach, table.turning_radius)
    fine = table.cell / _FINE
    u = (pose[0] + dx - table.origin[0]) / fine
    w = (pose[1] + dy - table.origin[1]) / fine
    clear = _bilinear(table.clearance, u, w)  # (A, S)
    u0 = (pose[0] - table.origin[0]) / fine
    w0 = (pose[1] - table.origin[1]) / fine
    sigma0 = sigma = table.sigma
    if sigma.ndim == 2:  # per position (beacons)
        sigma0, sigma = _bilinear(sigma, u0, w0), _bilinear(sigma, u, w)
    start = _rate(_bilinear(table.clearance, u0, w0), sigma0, table.band_weight)
    rate = (start + jnp.sum(_rate(clear, sigma, table.band_weight), -1)) / (samples + 1)
    ends = jnp.stack([pose[0] + dx[:, -1], pose[1] + dy[:, -1], pose[2] + turn[:, -1]], -1)
    return repeat * table.tau * rate, ends


def greedy(
    table: CostToGo,
    pose: Float[Array, 3],
    steps: int,
    repeat: int = 1,
    hysteresis: float = 0.05,
):
    """The table's own path from ONE pose: ``steps`` moves, each the best next one.

    A move is a primitive driven ``repeat`` times (static: longer moves, fewer segments).
    At each pose the move of least ``cost + V(end)`` is driven (the previous one is kept
    while within ``hysteresis`` of the best, relative to the move's duration, so that
    near-ties do not chatter); the path stops (-1) in the goal area or where every move
    is blocked.

    Returns:
        ``(moves (steps,) int32 indices into PRIMITIVES or -1, poses (steps + 1, 3))``.
    """
    dtype = table.values.dtype
    pose = jnp.asarray(pose, dtype)

    def one(carry, _):
        p, prev = carry
        cost, ends = _primitive_ends(table, p, repeat)
        q = cost + jax.vmap(lambda e: lookup(table, e))(ends)
        best = jnp.argmin(q)
        slack = hysteresis * repeat * table.tau
        keep = (prev >= 0) & (q[jnp.maximum(prev, 0)] <= q[best] + slack)
        a = jnp.where(keep, prev, best).astype(jnp.int32)
        at_goal = jnp.sum((p[:2] - table.goal[:2]) ** 2) <= table.goal_eps
        a = jnp.where(at_goal | ~jnp.isfinite(q[a]), -1, a)
        nxt = jnp.where(a >= 0, ends[jnp.maximum(a, 0)], p)
        return (nxt, a), (a, nxt)

    _, (prims, poses) = jax.lax.scan(one, (pose, jnp.asarray(-1, jnp.int32)), None, length=steps)
    return prims, jnp.concatenate([pose[None], poses])


def segments(table: CostToGo, prims: Int[Array, " K"], max_segments: int, repeat: int = 1):
    """Runs of equal moves of ONE greedy path (``repeat`` primitives each) as path segments
    (the first ``max_segments``).

    Returns:
        ``(steer (max_segments,) int32, signed lengths (max_segments,))`` in the convention of
        :class:`jaxnav.reeds_shepp.Path` (unused segments have length 0).
    """
    dtype = table.values.dtype
    change = jnp.concatenate([jnp.ones(1, bool), prims[1:] != prims[:-1]])
    seg = jnp.cumsum(change) - 1
    keep = (prims >= 0) & (seg < max_segments)
    target = jnp.where(keep, seg, max_segments)  # out of range: dropped
    count = jnp.zeros(max_segments, dtype).at[target].add(1, mode="drop")
    which = jnp.zeros(max_segments, jnp.int32).at[target].set(prims, mode="drop")
    steer = jnp.where(count > 0, jnp.asarray(_STEER, jnp.int32)[which], 0)
    gear = jnp.asarray(_GEAR, dtype)[which]
    length = repeat * table.tau * table.v_max
    return steer, jnp.where(count > 0, gear * count * length, 0)
