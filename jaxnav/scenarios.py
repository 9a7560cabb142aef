"""Scenarios: the world a decision is made in, validated once at the boundary.

A :class:`Scenario` holds the start belief, the goal and its tolerance, the obstacles (points
with optional radii, walls, filled polygons), the vehicle's limits and radius, and the
noise models (actuator ``Q`` on the velocities, sensor ``R`` on the observed pose). It is a
JAX pytree whose array fields are leaves and whose ``name`` is static, so it passes straight
into jitted planners.

Scenarios are stored as TOML (read with :mod:`tomllib`, written with ``tomli_w``)::

    name = "example"
    [start]
    pose = [7.0, 13.0, 0.0]          # x, y (world units), yaw (rad)
    std = [0.1, 0.1, 0.1]            # or cov = [[...], [...], [...]]
    [goal]
    pose = [12.0, 15.0, 1.5707963]
    eps = 0.25                       # goal area: |p - goal|^2 <= eps (units^2)
    [vehicle]
    v_max = 1.0                      # units / s
    omega_max = 1.0                  # rad / s; turning radius = v_max / omega_max
    radius = 0.2
    [noise]
    model = "additive"               # or "proportional" (jaxnav.dynamics.noise_gains)
    actuator_std = [0.1, 0.1]        # or actuator_cov (2x2), on (v, omega)
    sensor_std = [0.1, 0.1, 0.1]     # or sensor_cov (3x3), on (x, y, yaw)
    [obstacles]
    points = [[9.0, 14.0]]           # (M, 2); may be empty
    radii = [0.0]                    # optional, (M,)
    segments = [[8, 16, 11, 16]]     # walls (x0, y0, x1, y1); optional
    segment_radius = 0.05            # their half-thickness: one number or one per wall
    polygons = [[[6, 11], [7, 11], [7, 12]]]  # filled, >= 3 vertices, not self-intersecting
    [[movers]]                       # optional, one table per moving obstacle
    position = [9.0, 10.0]           # where it is now
    velocity = [0.0, 1.0]            # its constant velocity, as far as is known ...
    velocity_std = [0.1, 0.1]        # ... and how far not (the true one is drawn from it)
    radius = 0.3
    [sensing]                        # optional: sensor std grows away from beacons
    beacons = [[10.0, 12.0]]         # (B, 2)
    gain = 0.5                       # std at p: sensor std * (1 + gain * distance to nearest)
    [map]
    bounds = [5.0, 15.0, 10.0, 18.0] # xmin, xmax, ymin, ymax, for plots (optional)

The paper's scenarios ship with the package (``paper-fig4a``, ``paper-fig4b``,
``paper-fig5``, ``paper-fig2``); :func:`load` takes such a name or a path. Files are checked
strictly: a table or key not in this schema (a typo would otherwise fall back to a default),
a number given as text or a bool, or any invalid value is refused with a ``ValueError`` that
names the file and the field.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tomli_w
from jaxtyping import Array, Float

from jaxnav.belief import Belief, check_covariance
from jaxnav.dynamics import NOISE_MODELS

__all__ = [
    "Scenario",
    "builtin_names",
    "check_scenario",
    "from_dict",
    "immutable_and_checked",
    "load",
    "make_scenario",
    "save",
    "to_dict",
]

_DATA = "data"


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated navigation problem (build it with :func:`make_scenario` or :func:`load`).

    Attributes:
        start: start pose mean (3,) = (x, y, yaw), world units and radians.
        start_cov: covariance (3, 3) of the start pose.
        goal: goal pose (3,); the Reeds-Shepp paths end at this pose.
        goal_eps: goal area, ``|p - goal_xy|^2 <= goal_eps`` (world units squared).
        obstacles: point obstacles (M, 2); M may be 0.
        obstacle_radii: radius of each obstacle (M,), >= 0.
        segments: walls (S, 4) = (x0, y0, x1, y1); S may be 0.
        segment_radii: half-thickness of each wall (S,), >= 0.
        polygons: filled polygons (P, V, 2), each padded to V vertices by repeating its
            first (:mod:`jaxnav.geometry`); P may be 0.
        vehicle_radius: radius of the disk that bounds the vehicle, >= 0.
        v_max: speed of the Reeds-Shepp controls (units/s), > 0.
        omega_max: turn rate on arcs (rad/s), > 0; turning radius = v_max / omega_max.
        Q: actuator noise covariance (2, 2) on (v, omega).
        R: sensor noise covariance (3, 3) on the observed pose, at a beacon (or everywhere
            without beacons).
        movers: moving obstacles' estimated states (K, 4) = (x, y, vx, vy) now, moving at
            constant velocity; K may be 0 (the closed loop replaces them with its estimate
            at every step).
        mover_covs: covariance (K, 4, 4) of each mover's state estimate.
        mover_radii: radius of each mover (K,), >= 0.
        beacons: positions (B, 2) near which the sensor is best; B may be 0.
        sensing_gain: growth of the sensor std with the distance d to the nearest beacon,
            per world unit: the covariance at p is ``(1 + sensing_gain · d)² R``
            (:meth:`Scenario.sensor_cov`); 0 without beacons.
        noise_model: how the actuator error enters the commanded twist (static), one of
            :data:`jaxnav.dynamics.NOISE_MODELS`: ``"additive"`` (the paper's, default)
            or ``"proportional"``; in both a braked vehicle (zero command) holds its pose.
        name: label (static, not traced).
        bounds: (xmin, xmax, ymin, ymax) of the map for plotting (static), or None.
    """

    start: Float[Array, 3]
    start_cov: Float[Array, "3 3"]
    goal: Float[Array, 3]
    goal_eps: Float[Array, ""]
    obstacles: Float[Array, "M 2"]
    obstacle_radii: Float[Array, " M"]
    segments: Float[Array, "S 4"]
    segment_radii: Float[Array, " S"]
    polygons: Float[Array, "P V 2"]
    vehicle_radius: Float[Array, ""]
    v_max: Float[Array, ""]
    omega_max: Float[Array, ""]
    Q: Float[Array, "2 2"]
    R: Float[Array, "3 3"]
    movers: Float[Array, "K 4"]
    mover_covs: Float[Array, "K 4 4"]
    mover_radii: Float[Array, " K"]
    beacons: Float[Array, "B 2"]
    sensing_gain: Float[Array, ""]
    noise_model: str = "additive"
    name: str = "scenario"
    bounds: tuple[float, float, float, float] | None = None

    @property
    def belief(self) -> Belief:
        """The start belief ``Belief(start, start_cov)``."""
        return Belief(self.start, self.start_cov)

    @property
    def has_walls(self) -> bool:
        """Whether the world has walls or polygons (beside point obstacles)."""
        return self.segments.shape[0] + self.polygons.shape[0] > 0

    def sensor_scale(self, xy: Float[Array, 2]) -> Float[Array, ""]:
        """The factor of the sensor's std at position ``xy`` (jit-safe): ``1 + sensing_gain
        · distance to the nearest beacon``; 1 without beacons."""
        if jnp.shape(xy) != (2,):
            raise ValueError(f"xy: expected a position (2,) (vmap for more), got {jnp.shape(xy)}")
        if self.beacons.shape[0] == 0:
            return jnp.ones((), self.R.dtype)
        xy = jnp.asarray(xy, self.R.dtype)
        return 1.0 + self.sensing_gain * jnp.min(jnp.linalg.norm(self.beacons - xy[None], axis=-1))

    def sensor_cov(self, xy: Float[Array, 2]) -> Float[Array, "3 3"]:
        """The sensor noise covariance at position ``xy`` (jit-safe): ``sensor_scale(xy)² R``;
        ``R`` itself without beacons.

        >>> s = load("light-dark")
        >>> d = float(jnp.linalg.norm(s.start[:2] - s.beacons[0]))
        >>> bool(jnp.allclose(s.sensor_cov(s.start[:2]), (1 + s.sensing_gain * d) ** 2 * s.R))
        True
        """
        scale = self.sensor_scale(xy)  # checks xy
        if self.beacons.shape[0] == 0:
            return self.R
        return (scale * scale) * self.R

    @property
    def turning_radius(self) -> Float[Array, ""]:
        """``v_max / omega_max`` (world units)."""
        return self.v_max / self.omega_max

    def with_uncertainty(self, sigma: float) -> Scenario:
        """The same world with initial, actuator and sensor std all equal to ``sigma``.

        This is the paper's single uncertainty knob (Fig. 4: 0.1 and 0.2): start covariance
        ``sigma^2 I3``, ``Q = sigma^2 I2``, ``R = sigma^2 I3`` (yaw components in radians).

        >>> s = load("paper-fig4a").with_uncertainty(0.2)
        >>> round(float(s.Q[0, 0]), 4), round(float(s.R[2, 2]), 4)
        (0.04, 0.04)
        """
        sigma = _positive("sigma", sigma)
        dtype = self.start.dtype
        var = jnp.asarray(sigma**2, dtype)
        return dataclasses.replace(
            self,
            start_cov=var * jnp.eye(3, dtype=dtype),
            Q=var * jnp.eye(2, dtype=dtype),
            R=var * jnp.eye(3, dtype=dtype),
        )

    def traced(self) -> Scenario:
        """The scenario without its static labels (name, bounds), for jitted entry points.

        ``name`` and ``bounds`` are static pytree metadata; stripping them means scenarios
        that differ only in labels share one compilation.
        """
        return dataclasses.replace(self, name="scenario", bounds=None)

    def astype(self, dtype) -> Scenario:
        """The same scenario with every array field cast to ``dtype`` (itself if they are)."""
        if all(getattr(self, f).dtype == jnp.dtype(dtype) for f in _DATA_FIELDS):
            return self
        fields = {f: getattr(self, f).astype(dtype) for f in _DATA_FIELDS}
        return dataclasses.replace(self, **fields)


_META_FIELDS = ["noise_model", "name", "bounds"]
_DATA_FIELDS = [f.name for f in dataclasses.fields(Scenario) if f.name not in _META_FIELDS]
jax.tree_util.register_dataclass(Scenario, data_fields=_DATA_FIELDS, meta_fields=_META_FIELDS)


def _numeric(name: str, value) -> np.ndarray:
    """``value`` as a float64 array if it holds only real numbers (no bools, no strings)."""
    if isinstance(value, jax.core.Tracer):
        raise ValueError(f"{name} must be a concrete value (validate before jit), got a tracer")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged nested lists
        raise ValueError(f"{name} must be numeric, got {value!r}") from None
    if arr.dtype.kind not in "iuf":  # b: bool, U/S: text, O: mixed or ragged, c: complex
        raise ValueError(f"{name} must be numeric, got {value!r}")
    return arr.astype(np.float64)


def _scalar(name: str, value) -> float:
    arr = _numeric(name, value)
    if arr.shape != ():
        raise ValueError(f"{name} must be a number, got {value!r}")
    return float(arr)


def _positive(name: str, value) -> float:
    value = _scalar(name, value)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def _nonnegative(name: str, value) -> float:
    value = _scalar(name, value)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value}")
    return value


def _noise_model(name: str, value) -> None:
    if not isinstance(value, str) or value not in NOISE_MODELS:
        raise ValueError(f"{name} must be one of {NOISE_MODELS}, got {value!r}")


def _shape_text(shape: tuple[int | None, ...]) -> str:
    """``(3,)``, ``(M, 2)``: a shape as Python prints it, None as M."""
    dims = ["M" if d is None else str(d) for d in shape]
    return "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"


def _finite_array(name: str, value, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape`` (None = any size), finite, else ValueError."""
    arr = _numeric(name, value)
    wrong = arr.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)
    )
    if wrong:
        raise ValueError(f"{name} must have shape {_shape_text(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _obstacles(name: str, value) -> np.ndarray:
    """Obstacle points (M, 2); an empty sequence (or None) means no obstacles."""
    if value is None:
        return np.zeros((0, 2))
    arr = _numeric(name, value)
    if arr.shape == (0,):  # [] or (): no obstacles
        return np.zeros((0, 2))
    return _finite_array(name, arr, (None, 2))


def _segments(name: str, value) -> np.ndarray:
    """Walls (S, 4); an empty sequence (or None) means none."""
    arr = np.zeros((0,)) if value is None else _numeric(name, value)
    return np.zeros((0, 4)) if arr.shape == (0,) else _finite_array(name, arr, (None, 4))


def _cross(o, a, b) -> float:
    """z of (a − o) × (b − o)."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _segments_meet(p, q, r, s) -> bool:
    """Whether the closed segments pq and rs have a point in common."""
    d1, d2, d3, d4 = _cross(r, s, p), _cross(r, s, q), _cross(p, q, r), _cross(p, q, s)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True

    def on(a, b, c):  # c on segment ab, given collinear
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(
            a[1], b[1]
        )

    return (
        (d1 == 0 and on(r, s, p))
        or (d2 == 0 and on(r, s, q))
        or (d3 == 0 and on(p, q, r))
        or (d4 == 0 and on(p, q, s))
    )


def _polygon(name: str, value) -> np.ndarray:
    """One simple polygon (V, 2), V >= 3; a last vertex equal to the first is dropped."""
    arr = _finite_array(name, value, (None, 2))
    if len(arr) > 1 and np.array_equal(arr[0], arr[-1]):
        arr = arr[:-1]
    n = len(arr)
    if n < 3:
        raise ValueError(f"{name} must have at least 3 vertices, got {n}")
    edges = [(arr[i], arr[(i + 1) % n]) for i in range(n)]
    for i in range(n):
        if np.array_equal(*edges[i]):
            raise ValueError(f"{name} repeats vertex {i}: {arr[i].tolist()}")
    for i in range(n):
        # the next edge turning straight back overlaps this one
        (a, b), (_, c) = edges[i], edges[(i + 1) % n]
        if _cross(a, b, c) == 0 and float(np.dot(b - a, c - b)) < 0:
            raise ValueError(f"{name} intersects itself (edges {i} and {(i + 1) % n} overlap)")
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # adjacent through vertex 0
            if _segments_meet(*edges[i], *edges[j]):
                raise ValueError(f"{name} intersects itself (edges {i} and {j})")
    twice_area = np.sum(arr[:, 0] * np.roll(arr[:, 1], -1) - np.roll(arr[:, 0], -1) * arr[:, 1])
    if twice_area == 0:
        raise ValueError(f"{name} has zero area: {arr.tolist()}")
    return arr


def _polygons(name: str, value) -> np.ndarray:
    """Polygons (P, V, 2), each padded to the largest V by repeating its first vertex."""
    if value is None or (isinstance(value, list | tuple) and len(value) == 0):
        return np.zeros((0, 3, 2))
    if isinstance(value, np.ndarray | jax.Array) and np.ndim(value) == 3:
        value = list(np.asarray(value))
    if not isinstance(value, list | tuple):
        raise ValueError(f"{name} must be a list of polygons (lists of [x, y]), got {value!r}")
    polys = [_polygon(f"{name}[{i}]", p) for i, p in enumerate(value)]
    v = max(len(p) for p in polys)
    return np.stack([np.concatenate([p, np.repeat(p[:1], v - len(p), axis=0)]) for p in polys])


def _unpadded(polygon: np.ndarray) -> np.ndarray:
    """A stored polygon without the repeats of its first vertex that pad it."""
    n = len(polygon)
    while n > 3 and np.array_equal(polygon[n - 1], polygon[0]):
        n -= 1
    return polygon[:n]


_MOVER_KEYS = ("position", "velocity", "velocity_std", "radius")


def _movers(name: str, value) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(states (K, 4), covariances (K, 4, 4), radii (K,))`` of mover tables: the position
    known, the velocity's std on the diagonal."""
    if value is None:
        value = ()
    if not isinstance(value, list | tuple):
        raise ValueError(f"{name} must be a list of tables, got {value!r}")
    states, covs, radii = [], [], []
    for i, table in enumerate(value):
        where = f"{name}[{i}]"
        if not isinstance(table, dict):
            raise ValueError(f"{where} must be a table, got {table!r}")
        unknown = set(table) - set(_MOVER_KEYS)
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {sorted(unknown)}; expected {list(_MOVER_KEYS)}"
            )
        for key in ("position", "velocity"):
            if key not in table:
                raise ValueError(f"{where} needs a {key} [x, y]")
        std = _finite_array(f"{where}.velocity_std", table.get("velocity_std", (0.0, 0.0)), (2,))
        if np.any(std < 0):
            raise ValueError(f"{where}.velocity_std must be >= 0, got {std.tolist()}")
        states.append(
            np.concatenate(
                [
                    _finite_array(f"{where}.position", table["position"], (2,)),
                    _finite_array(f"{where}.velocity", table["velocity"], (2,)),
                ]
            )
        )
        covs.append(np.diag(np.concatenate([np.zeros(2), std**2])))
        radii.append(_nonnegative(f"{where}.radius", table.get("radius", 0.0)))
    k = len(states)
    return np.reshape(states, (k, 4)), np.reshape(covs, (k, 4, 4)), np.reshape(radii, (k,))


def _dtype(dtype):
    """The floating dtype of a scenario's arrays (default: JAX's default float)."""
    if dtype is None:
        return jnp.zeros(()).dtype
    try:
        dtype = np.dtype(dtype)
    except TypeError:
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}") from None
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"dtype must be float32 or float64, got {dtype}")
    return dtype


def _covariance(std_name: str, cov_name: str, std, cov, dim: int) -> np.ndarray:
    """A covariance from exactly one of ``std`` (dim,) or ``cov`` (dim, dim)."""
    if (std is None) == (cov is None):
        raise ValueError(
            f"give exactly one of {std_name} ({dim},) or {cov_name} ({dim}, {dim}), "
            f"got {'both' if std is not None else 'neither'}"
        )
    if std is not None:
        std = _finite_array(std_name, std, (dim,))
        if np.any(std <= 0):
            raise ValueError(f"{std_name} must be > 0, got {std.tolist()}")
        cov = np.diag(std**2)
    cov = _finite_array(cov_name, cov, (dim, dim))
    check_covariance(cov_name, cov, dim)
    return cov


def make_scenario(
    start,
    goal,
    *,
    start_std=None,
    start_cov=None,
    goal_eps: float = 0.25,
    obstacles=(),
    obstacle_radii=None,
    segments=(),
    segment_radius=0.0,
    polygons=(),
    vehicle_radius: float = 0.0,
    v_max: float = 1.0,
    omega_max: float = 1.0,
    actuator_std=None,
    actuator_cov=None,
    sensor_std=None,
    sensor_cov=None,
    movers=(),
    beacons=(),
    sensing_gain: float = 0.0,
    noise_model: str = "additive",
    name: str = "scenario",
    bounds=None,
    dtype=None,
) -> Scenario:
    """Build a :class:`Scenario` from plain values, refusing bad input with a ValueError.

    Each covariance is given either as standard deviations (a diagonal covariance) or in
    full; exactly one of the two. ``segment_radius`` is one half-thickness for all walls or
    one per wall; ``movers`` is a sequence of dicts with ``position``, ``velocity`` (both
    required), ``velocity_std`` (default 0) and ``radius`` (default 0), as the TOML
    ``[[movers]]`` tables; a polygon is a sequence of at least 3 vertices [x, y], not
    self-intersecting (closing it by repeating the first vertex is optional). ``dtype``
    defaults to float64 when x64 is enabled, else float32.

    >>> s = make_scenario([0, 0, 0], [3, 1, 0], start_std=[0.1] * 3,
    ...                   actuator_std=[0.1, 0.1], sensor_std=[0.1] * 3,
    ...                   obstacles=[[1.5, 0.5]])
    >>> s.obstacles.shape, s.obstacle_radii.shape
    ((1, 2), (1,))
    """
    given = dict(
        start=start,
        goal=goal,
        start_std=start_std,
        start_cov=start_cov,
        goal_eps=goal_eps,
        obstacles=obstacles,
        obstacle_radii=obstacle_radii,
        segments=segments,
        segment_radius=segment_radius,
        polygons=polygons,
        vehicle_radius=vehicle_radius,
        v_max=v_max,
        omega_max=omega_max,
        actuator_std=actuator_std,
        actuator_cov=actuator_cov,
        sensor_std=sensor_std,
        sensor_cov=sensor_cov,
        movers=movers,
        beacons=beacons,
        sensing_gain=sensing_gain,
        noise_model=noise_model,
        name=name,
        bounds=bounds,
    )
    return _build({k: k for k in given}, given, dtype)


_TOML_PATHS = {
    "start": "start.pose",
    "goal": "goal.pose",
    "start_std": "start.std",
    "start_cov": "start.cov",
    "goal_eps": "goal.eps",
    "obstacles": "obstacles.points",
    "obstacle_radii": "obstacles.radii",
    "segments": "obstacles.segments",
    "segment_radius": "obstacles.segment_radius",
    "polygons": "obstacles.polygons",
    "vehicle_radius": "vehicle.radius",
    "v_max": "vehicle.v_max",
    "omega_max": "vehicle.omega_max",
    "actuator_std": "noise.actuator_std",
    "actuator_cov": "noise.actuator_cov",
    "sensor_std": "noise.sensor_std",
    "sensor_cov": "noise.sensor_cov",
    "noise_model": "noise.model",
    "movers": "movers",
    "beacons": "sensing.beacons",
    "sensing_gain": "sensing.gain",
    "name": "name",
    "bounds": "map.bounds",
}
"""Where each of :func:`make_scenario`'s values is in a TOML file, for :func:`from_dict`'s
messages."""


def _build(names: dict[str, str], given: dict, dtype) -> Scenario:
    """:func:`make_scenario` of the values ``given`` (keyed as its parameters), its messages
    naming each value as ``names`` does."""

    def covariance(kind: str, dim: int):
        std, cov = f"{kind}_std", f"{kind}_cov"
        return _covariance(names[std], names[cov], given[std], given[cov], dim)

    obstacles = _obstacles(names["obstacles"], given["obstacles"])
    m = obstacles.shape[0]
    radii = np.zeros(m) if given["obstacle_radii"] is None else given["obstacle_radii"]
    radii = _finite_array(names["obstacle_radii"], radii, (m,))
    if np.any(radii < 0):
        raise ValueError(f"{names['obstacle_radii']} must be >= 0, got {radii.tolist()}")
    segments = _segments(names["segments"], given["segments"])
    seg_radii = _numeric(names["segment_radius"], given["segment_radius"])
    seg_radii = np.broadcast_to(seg_radii, (len(segments),)) if seg_radii.ndim == 0 else seg_radii
    seg_radii = _finite_array(names["segment_radius"], seg_radii, (len(segments),))
    if np.any(seg_radii < 0):
        raise ValueError(f"{names['segment_radius']} must be >= 0, got {seg_radii.tolist()}")
    beacons = given["beacons"]
    beacons = np.zeros((0,)) if beacons is None else _numeric(names["beacons"], beacons)
    beacons = np.zeros((0, 2)) if beacons.shape == (0,) else beacons
    beacons = _finite_array(names["beacons"], beacons, (None, 2))
    gain = _nonnegative(names["sensing_gain"], given["sensing_gain"])
    if (gain > 0) != (len(beacons) > 0):
        raise ValueError(
            f"{names['sensing_gain']} and {names['beacons']} go together: a gain > 0 needs "
            f"beacons and beacons need a gain > 0, got gain {gain} and {len(beacons)} beacons"
        )
    bounds, name, noise_model = given["bounds"], given["name"], given["noise_model"]
    if bounds is not None:
        bounds = tuple(float(b) for b in _finite_array(names["bounds"], bounds, (4,)))
        if not (bounds[0] < bounds[1] and bounds[2] < bounds[3]):
            raise ValueError(f"{names['bounds']} must be (xmin < xmax, ymin < ymax), got {bounds}")
    if not isinstance(name, str) or not name:
        raise ValueError(f"{names['name']} must be a non-empty string, got {name!r}")
    _noise_model(names["noise_model"], noise_model)
    values = dict(
        start=_finite_array(names["start"], given["start"], (3,)),
        start_cov=covariance("start", 3),
        goal=_finite_array(names["goal"], given["goal"], (3,)),
        goal_eps=_positive(names["goal_eps"], given["goal_eps"]),
        obstacles=obstacles,
        obstacle_radii=radii,
        segments=segments,
        segment_radii=seg_radii,
        polygons=_polygons(names["polygons"], given["polygons"]),
        vehicle_radius=_nonnegative(names["vehicle_radius"], given["vehicle_radius"]),
        v_max=_positive(names["v_max"], given["v_max"]),
        omega_max=_positive(names["omega_max"], given["omega_max"]),
        Q=covariance("actuator", 2),
        R=covariance("sensor", 3),
        **dict(
            zip(
                ("movers", "mover_covs", "mover_radii"),
                _movers(names["movers"], given["movers"]),
                strict=True,
            )
        ),
        beacons=beacons,
        sensing_gain=gain,
    )
    dtype = _dtype(dtype)
    arrays = {k: jnp.asarray(v, dtype=dtype) for k, v in values.items()}
    return Scenario(**arrays, noise_model=noise_model, name=name, bounds=bounds)


def check_scenario(scenario: Scenario) -> None:
    """Check a :class:`Scenario`'s fields again (one changed with ``dataclasses.replace``).

    Shapes always (also of traced fields); values, when concrete, as :func:`make_scenario`
    does: finite, ``goal_eps``, ``v_max``, ``omega_max`` > 0, radii >= 0, covariances
    symmetric positive definite. ``plan`` and ``simulate`` call it on their argument.

    Raises:
        ValueError: ``scenario`` is no Scenario, or a field (``scenario.<field>``) is bad.

    >>> check_scenario(dataclasses.replace(load("paper-fig4a"), goal_eps=jnp.asarray(0.0)))
    Traceback (most recent call last):
    ...
    ValueError: scenario.goal_eps must be finite and > 0, got 0.0
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    if scenario is _last_checked[0]:  # a decision loop passes one scenario again and again
        return
    _noise_model("scenario.noise_model", scenario.noise_model)
    m = jnp.shape(scenario.obstacles)[0] if jnp.ndim(scenario.obstacles) == 2 else None
    n = jnp.shape(scenario.segments)[0] if jnp.ndim(scenario.segments) == 2 else None
    polys = jnp.shape(scenario.polygons)
    k = jnp.shape(scenario.movers)[0] if jnp.ndim(scenario.movers) == 2 else None
    polys = polys[:2] if len(polys) == 3 and (polys[1] >= 3 or polys[0] == 0) else (None, 3)
    shapes = {
        "start": (3,),
        "start_cov": (3, 3),
        "goal": (3,),
        "goal_eps": (),
        "obstacles": (m, 2),
        "obstacle_radii": (m,),
        "segments": (n, 4),
        "segment_radii": (n,),
        "polygons": (*polys, 2),
        "vehicle_radius": (),
        "v_max": (),
        "omega_max": (),
        "Q": (2, 2),
        "R": (3, 3),
        "movers": (k, 4),
        "mover_covs": (k, 4, 4),
        "mover_radii": (k,),
        "beacons": (jnp.shape(scenario.beacons)[0] if jnp.ndim(scenario.beacons) == 2 else None, 2),
        "sensing_gain": (),
    }
    for field, shape in shapes.items():
        got = jnp.shape(getattr(scenario, field))
        if got != shape:
            raise ValueError(f"scenario.{field} must have shape {_shape_text(shape)}, got {got}")
    leaves = [getattr(scenario, f) for f in shapes]
    if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
        return
    for field in ("start", "goal", "obstacles", "obstacle_radii", "segments", "segment_radii"):
        _finite_array(f"scenario.{field}", getattr(scenario, field), shapes[field])
    _finite_array("scenario.polygons", scenario.polygons, shapes["polygons"])
    for field in ("goal_eps", "v_max", "omega_max"):
        _positive(f"scenario.{field}", getattr(scenario, field))
    _nonnegative("scenario.vehicle_radius", scenario.vehicle_radius)
    _nonnegative("scenario.sensing_gain", scenario.sensing_gain)
    _finite_array("scenario.beacons", scenario.beacons, shapes["beacons"])
    for field in ("movers", "mover_covs", "mover_radii"):
        _finite_array(f"scenario.{field}", getattr(scenario, field), shapes[field])
    if np.any(np.asarray(scenario.mover_radii) < 0):
        raise ValueError("scenario.mover_radii must be >= 0")
    for field in ("obstacle_radii", "segment_radii"):
        if np.any(np.asarray(getattr(scenario, field)) < 0):
            raise ValueError(f"scenario.{field} must be >= 0")
    for field, dim in (("start_cov", 3), ("Q", 2), ("R", 3)):
        check_covariance(f"scenario.{field}", getattr(scenario, field), dim)
    # JAX arrays cannot change, so a scenario made of them passes again (NumPy ones could)
    if all(isinstance(leaf, jax.Array) for leaf in leaves):
        _last_checked[0] = scenario


_last_checked: list[Scenario | None] = [None]
"""The last scenario of JAX arrays that passed :func:`check_scenario`."""


def immutable_and_checked(scenario: Scenario) -> bool:
    """Whether ``scenario`` is the last one to pass :func:`check_scenario` and holds only
    JAX arrays (which cannot change): memos keyed on the object itself are then safe."""
    return scenario is _last_checked[0]


# The keys each table of a scenario file may hold (anything else is a typo, refused).
_SCHEMA = {
    "start": ("pose", "std", "cov"),
    "goal": ("pose", "eps"),
    "vehicle": ("v_max", "omega_max", "radius"),
    "noise": ("model", "actuator_std", "actuator_cov", "sensor_std", "sensor_cov"),
    "obstacles": ("points", "radii", "segments", "segment_radius", "polygons"),
    "sensing": ("beacons", "gain"),
    "map": ("bounds",),
}


def _table(doc: dict, key: str, source: str) -> dict:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise ValueError(f"{source}: [{key}] must be a table, got {type(value).__name__}")
    unknown = set(value) - set(_SCHEMA[key])
    if unknown:
        raise ValueError(
            f"{source}: unknown key(s) {sorted(unknown)} in [{key}]; expected {list(_SCHEMA[key])}"
        )
    return value


def from_dict(doc: dict, source: str = "scenario") -> Scenario:
    """A :class:`Scenario` from the TOML schema in the module docstring (as a dict).

    Raises:
        ValueError: an unknown table or key, a missing pose, or any invalid value (the
            message names ``source`` and the field).
    """
    if not isinstance(doc, dict):
        raise ValueError(f"{source}: a scenario must be a table, got {type(doc).__name__}")
    known = {"name", "description", "movers", *_SCHEMA}
    unknown = set(doc) - known
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {sorted(unknown)}; expected {sorted(known)}")
    start, goal = _table(doc, "start", source), _table(doc, "goal", source)
    vehicle, noise = _table(doc, "vehicle", source), _table(doc, "noise", source)
    obstacles, map_ = _table(doc, "obstacles", source), _table(doc, "map", source)
    sensing = _table(doc, "sensing", source)
    for table, key in ((start, "start"), (goal, "goal")):
        if "pose" not in table:
            raise ValueError(f"{source}: missing field {key}.pose (x, y, yaw)")
    try:
        given = dict(
            start=start["pose"],
            goal=goal["pose"],
            start_std=start.get("std"),
            start_cov=start.get("cov"),
            goal_eps=goal.get("eps", 0.25),
            obstacles=obstacles.get("points", ()),
            obstacle_radii=obstacles.get("radii"),
            segments=obstacles.get("segments", ()),
            segment_radius=obstacles.get("segment_radius", 0.0),
            polygons=obstacles.get("polygons", ()),
            vehicle_radius=vehicle.get("radius", 0.0),
            v_max=vehicle.get("v_max", 1.0),
            omega_max=vehicle.get("omega_max", 1.0),
            actuator_std=noise.get("actuator_std"),
            actuator_cov=noise.get("actuator_cov"),
            sensor_std=noise.get("sensor_std"),
            sensor_cov=noise.get("sensor_cov"),
            noise_model=noise.get("model", "additive"),
            movers=doc.get("movers", ()),
            beacons=sensing.get("beacons", ()),
            sensing_gain=sensing.get("gain", 0.0),
            name=doc.get("name", source),
            bounds=map_.get("bounds"),
        )
        return _build(_TOML_PATHS, given, None)
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None


def to_dict(scenario: Scenario) -> dict:
    """The TOML schema dict of ``scenario`` (full covariances, so nothing is lost; a
    mover's estimate is written as its TOML table: its mean and velocity std)."""

    def lst(a):
        return np.asarray(a, dtype=np.float64).tolist()

    doc = {
        "name": scenario.name,
        "start": {"pose": lst(scenario.start), "cov": lst(scenario.start_cov)},
        "goal": {"pose": lst(scenario.goal), "eps": float(scenario.goal_eps)},
        "vehicle": {
            "v_max": float(scenario.v_max),
            "omega_max": float(scenario.omega_max),
            "radius": float(scenario.vehicle_radius),
        },
        "noise": {
            "model": scenario.noise_model,
            "actuator_cov": lst(scenario.Q),
            "sensor_cov": lst(scenario.R),
        },
        "obstacles": {"points": lst(scenario.obstacles), "radii": lst(scenario.obstacle_radii)},
    }
    if scenario.segments.shape[0]:
        radii = np.asarray(scenario.segment_radii, np.float64)
        doc["obstacles"]["segments"] = lst(scenario.segments)
        same = bool(np.all(radii == radii[0]))
        doc["obstacles"]["segment_radius"] = float(radii[0]) if same else radii.tolist()
    if scenario.polygons.shape[0]:
        polys = np.asarray(scenario.polygons, np.float64)
        doc["obstacles"]["polygons"] = [_unpadded(p).tolist() for p in polys]
    if scenario.movers.shape[0]:
        states, covs = np.asarray(scenario.movers, np.float64), np.asarray(scenario.mover_covs)
        doc["movers"] = [
            {
                "position": state[:2].tolist(),
                "velocity": state[2:].tolist(),
                "velocity_std": np.sqrt(np.diag(cov)[2:].astype(np.float64)).tolist(),
                "radius": float(radius),
            }
            for state, cov, radius in zip(
                states, covs, np.asarray(scenario.mover_radii), strict=True
            )
        ]
    if scenario.beacons.shape[0]:
        doc["sensing"] = {"beacons": lst(scenario.beacons), "gain": float(scenario.sensing_gain)}
    if scenario.bounds is not None:
        doc["map"] = {"bounds": list(scenario.bounds)}
    return doc


def builtin_names() -> tuple[str, ...]:
    """Names of the scenarios shipped with jaxnav (``load`` accepts them)."""
    files = resources.files("jaxnav").joinpath(_DATA).iterdir()
    return tuple(sorted(f.name.removesuffix(".toml") for f in files if f.name.endswith(".toml")))


def load(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name (see :func:`builtin_names`) or a TOML file.

    Raises:
        ValueError: unknown name, unreadable file, invalid TOML, or invalid content.

    >>> s = load("paper-fig4a")
    >>> [round(float(v), 2) for v in s.start]
    [7.0, 13.0, 0.0]
    """
    name = str(name_or_path)
    if name in builtin_names():
        text = resources.files("jaxnav").joinpath(_DATA, f"{name}.toml").read_text()
        source = name
    else:
        path = Path(name)
        if not path.is_file():
            raise ValueError(
                f"scenario {name!r} is neither a built-in ({', '.join(builtin_names())}) "
                "nor an existing file"
            )
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: cannot read scenario file ({err})") from None
        source = str(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{source}: not valid TOML ({err})") from None
    return from_dict(doc, source)


def save(scenario: Scenario, path: str | Path) -> None:
    """Write ``scenario`` as TOML; ``load(path)`` gives it back."""
    Path(path).write_text(tomli_w.dumps(to_dict(scenario)))
