"""Obstacle geometry: points, walls (segments of a half-thickness) and filled polygons.

Pure, broadcasting JAX functions shared by the risk bound, the paper's reward, the
cost-to-go map and the closed loop's collision check. A polygon is stored as its vertices
``(V, 2)``, padded to a common V by repeating its first vertex: the padding adds edges of
zero length at that vertex, which change no distance and cross no ray.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jaxnav.scenarios import Scenario

__all__ = ["clearance", "inside_polygons", "polygon_edges", "segment_offsets"]


def _lifted(*arrays):
    """The arrays with leading axes of 1 up to a common rank (broadcasting made explicit)."""
    arrays = [jnp.asarray(a) for a in arrays]
    rank = max(a.ndim for a in arrays)
    return [a.reshape((1,) * (rank - a.ndim) + a.shape) for a in arrays]


def segment_offsets(px, py, segments: Float[Array, "... 4"], metric=(1.0, 0.0, 1.0)):
    """Offsets ``(dx, dy)`` from points to the closest point of each segment (broadcasting).

    "Closest" in the quadratic form ``dᵀ A d`` of ``metric = (a11, a12, a22)`` (positive
    semi-definite; default the Euclidean distance): along the segment ``a + t (b − a)``,
    ``t = clip(−(a − p)ᵀ A (b − a) / (b − a)ᵀ A (b − a), 0, 1)``. A zero-length segment is
    its point, exactly (``t = 0``).

    Args:
        px, py: the points' coordinates, broadcasting against ``segments[..., 0]``.
        segments: ``(x0, y0, x1, y1)`` in the last axis.
        metric: the entries of A, each broadcasting like ``px``.

    Returns:
        ``(dx, dy)``: closest point minus point.

    >>> import jax.numpy as jnp
    >>> dx, dy = segment_offsets(0.0, 1.0, jnp.array([-1.0, 0.0, 1.0, 0.0]))
    >>> float(dx), float(dy)
    (0.0, -1.0)
    """
    segments = jnp.asarray(segments)
    if segments.ndim < 1 or segments.shape[-1] != 4:
        raise ValueError(f"segments: expected (..., 4) = (x0, y0, x1, y1), got {segments.shape}")
    if len(metric) != 3:
        raise ValueError(f"metric: expected (a11, a12, a22), got {len(metric)} entries")
    ends = [segments[..., i] for i in range(4)]
    px, py, a11, a12, a22, x0, y0, x1, y1 = _lifted(px, py, *metric, *ends)
    ex, ey = x1 - x0, y1 - y0
    d0x, d0y = x0 - px, y0 - py
    num = a11 * d0x * ex + a12 * (d0x * ey + d0y * ex) + a22 * d0y * ey
    den = a11 * ex * ex + 2.0 * a12 * ex * ey + a22 * ey * ey
    t = jnp.clip(-num / jnp.where(den > 0, den, 1.0), 0.0, 1.0)
    return d0x + t * ex, d0y + t * ey


def polygon_edges(polygons: Float[Array, "P V 2"]) -> Float[Array, "P V 4"]:
    """The edges ``(x0, y0, x1, y1)`` of each polygon: vertex i to vertex i + 1 (cyclic)."""
    polygons = jnp.asarray(polygons)
    if polygons.ndim != 3 or polygons.shape[1] < 3 or polygons.shape[2] != 2:
        raise ValueError(f"polygons: expected (P, V, 2) with V >= 3, got {polygons.shape}")
    return jnp.concatenate([polygons, jnp.roll(polygons, -1, axis=-2)], axis=-1)


def inside_polygons(px, py, polygons: Float[Array, "P V 2"]) -> Bool[Array, "... P"]:
    """Whether each point lies inside each polygon (crossing number of a ray towards +x).

    ``px``, ``py`` of any (common) shape S give ``S + (P,)``. A point on an edge may count
    either way; the callers treat edges by distance.
    """
    e = polygon_edges(polygons)
    px, py = jnp.asarray(px)[..., None, None], jnp.asarray(py)[..., None, None]
    px, py, x0, y0, x1, y1 = _lifted(px, py, *(e[..., i] for i in range(4)))
    spans = (y0 > py) != (y1 > py)
    dy = jnp.where(spans, y1 - y0, 1.0)
    crosses = spans & (px < x0 + (py - y0) * (x1 - x0) / dy)
    return jnp.sum(crosses, axis=-1) % 2 == 1


def clearance(xy: Float[Array, "... 2"], scenario) -> Float[Array, ...]:
    """Distance between the vehicle disk at positions ``xy`` and the nearest obstacle.

    Every kind counts: point disks, walls (capsules of their half-thickness) and filled
    polygons; negative where they overlap (inside a polygon, minus the distance to its
    boundary). ``finfo.max`` where the scenario has no obstacles.

    >>> import jax.numpy as jnp, jaxnav
    >>> s = jaxnav.scenarios.make_scenario([0, 0, 0], [5, 0, 0], start_std=[0.1] * 3,
    ...     actuator_std=[0.1] * 2, sensor_std=[0.1] * 3, segments=[[2, -1, 2, 1]],
    ...     segment_radius=0.1, vehicle_radius=0.2)
    >>> round(float(clearance(jnp.array([0.0, 0.0]), s)), 6)
    1.7
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    xy = jnp.asarray(xy)
    if xy.ndim < 1 or xy.shape[-1] != 2:
        raise ValueError(f"xy: expected positions (..., 2), got shape {xy.shape}")
    dtype = jnp.result_type(xy, float)
    flat = xy.reshape(-1, 2).astype(dtype)
    x, y = flat[:, 0:1], flat[:, 1:2]  # (K, 1) against (1, obstacles)
    row = lambda a: a.astype(dtype)[None]  # noqa: E731
    gaps = []
    if scenario.obstacles.shape[0]:
        dx, dy = x - row(scenario.obstacles[:, 0]), y - row(scenario.obstacles[:, 1])
        gaps.append(jnp.sqrt(dx * dx + dy * dy) - row(scenario.obstacle_radii))
    if scenario.segments.shape[0]:
        dx, dy = segment_offsets(x, y, row(scenario.segments))
        gaps.append(jnp.sqrt(dx * dx + dy * dy) - row(scenario.segment_radii))
    if scenario.polygons.shape[0]:
        polygons = scenario.polygons.astype(dtype)
        dx, dy = segment_offsets(x[..., None], y[..., None], polygon_edges(polygons)[None])
        boundary = jnp.min(jnp.sqrt(dx * dx + dy * dy), axis=-1)
        gaps.append(jnp.where(inside_polygons(x[:, 0], y[:, 0], polygons), -boundary, boundary))
    if not gaps:
        return jnp.full(xy.shape[:-1], jnp.finfo(dtype).max, dtype)
    nearest = jnp.min(jnp.concatenate(gaps, axis=-1), axis=-1)
    return (nearest - scenario.vehicle_radius.astype(dtype)).reshape(xy.shape[:-1])
