"""Sweep presets and the grid: named planner variants, default axes, argument checks."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from jaxnav import scenarios
from jaxnav.mppi import MPPIConfig
from jaxnav.planner import PlannerConfig, RefineConfig
from jaxnav.scenarios import Scenario

VARIANTS: dict[str, PlannerConfig | MPPIConfig] = {
    "algorithm1": PlannerConfig(rule="sequential", num_durations=1024),
    "mahalanobis": PlannerConfig(rule="sequential", num_durations=1024, ellipse="full"),
    "refined": PlannerConfig(rule="sequential", num_durations=1024, refine=RefineConfig(steps=20)),
    "paper-rule": PlannerConfig(rule="paper", num_durations=64),
    "risk": PlannerConfig(rule="risk", num_durations=64),
    "default": PlannerConfig(),
    "mppi": MPPIConfig(),
}
"""Named planner variants: the paper's Algorithm 1 (``rule="sequential"``, G = 1024), the
same with the full Mahalanobis ellipse, the same with the optax refinement, the ``paper``
and ``risk`` rules over all candidate families (G = 64), the default config, and the MPPI
baseline (:mod:`jaxnav.mppi`, its defaults)."""

DEFAULT_SCENARIOS = ("paper-fig4a", "paper-fig5")
DEFAULT_VARIANTS = ("algorithm1", "mahalanobis")
DEFAULT_SIGMAS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)


# ---------------------------------------------------------------------------------------
# the grid


def resolve_scenarios(items: Iterable[str | Scenario]) -> dict[str, Scenario]:
    """Scenarios by label from built-in names, TOML paths or :class:`Scenario` objects."""
    out: dict[str, Scenario] = {}
    for item in items:
        s = item if isinstance(item, Scenario) else scenarios.load(item)
        if s.name in out:
            raise ValueError(f"scenarios: two scenarios are named {s.name!r}")
        out[s.name] = s
    if not out:
        raise ValueError("scenarios: give at least one scenario")
    return out


def resolve_variants(items: Iterable[str] | Mapping[str, PlannerConfig | MPPIConfig]) -> dict:
    """Planner configs by name: a mapping name -> config, or names from :data:`VARIANTS`."""
    if isinstance(items, Mapping):
        out = dict(items)
        for name, config in out.items():
            if (
                not isinstance(name, str)
                or not name
                or not isinstance(config, PlannerConfig | MPPIConfig)
            ):
                raise ValueError(
                    f"variants: {name!r} must map a name to a PlannerConfig or an MPPIConfig"
                )
    else:
        out = {}
        for name in items:
            if name not in VARIANTS:
                raise ValueError(f"variants: unknown variant {name!r}; known: {sorted(VARIANTS)}")
            out[name] = VARIANTS[name]
    if not out:
        raise ValueError("variants: give at least one variant")
    return out


def check_sigmas(sigmas: Iterable[float]) -> tuple[float, ...]:
    """The σ levels as floats, each finite and > 0, without repeats."""
    try:
        values = tuple(float(s) for s in sigmas)
    except (TypeError, ValueError):
        raise ValueError(f"sigmas must be numbers, got {sigmas!r}") from None
    if not values:
        raise ValueError("sigmas: give at least one level")
    for s in values:
        if not math.isfinite(s) or s <= 0:
            raise ValueError(f"sigmas must be finite and > 0, got {s}")
    if len(set(values)) != len(values):
        raise ValueError(f"sigmas must not repeat, got {list(values)}")
    return values


def check_count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value
