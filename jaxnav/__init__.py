"""jaxnav: belief-space decision making for a car-like vehicle, in JAX.

The modules follow the data flow of one decision: :mod:`~jaxnav.scenarios` (the world) ->
:mod:`~jaxnav.costtogo` (the map's cost-to-go, once per map) -> :mod:`~jaxnav.reeds_shepp`
(time-optimal paths) -> :mod:`~jaxnav.planner` (candidates, their predicted beliefs over
:mod:`~jaxnav.belief` and :mod:`~jaxnav.dynamics`, the paper's reward and the collision
bound, a selection rule, refinement), or the sampling baseline :mod:`~jaxnav.mppi`; then
the loop, :mod:`~jaxnav.closed_loop`, and experiments over it, :mod:`~jaxnav.sweep`.
Figures live in :mod:`jaxnav.plotting` and the command line in :mod:`jaxnav.cli` (neither
imported here).

Importing jaxnav turns on a persistent compilation cache in the user's cache directory
(``~/.cache/jaxnav/xla``) unless JAX has one configured; ``JAXNAV_CACHE_DIR`` moves it, and
``JAXNAV_CACHE_DIR=off`` leaves it off (:mod:`jaxnav._cache`).
"""

from jaxnav import (
    _cache,  # noqa: F401  (first: it turns the cache on before anything compiles)
    baseline,
    belief,
    closed_loop,
    costtogo,
    dynamics,
    mppi,
    planner,
    reeds_shepp,
    scenarios,
    status,
    sweep,
)
from jaxnav.belief import Belief
from jaxnav.closed_loop import Episode, Metrics, simulate, simulate_many
from jaxnav.mppi import MPPIConfig
from jaxnav.planner import Decision, PlannerConfig, plan
from jaxnav.scenarios import Scenario

__all__ = [
    "Belief",
    "Decision",
    "Episode",
    "MPPIConfig",
    "Metrics",
    "PlannerConfig",
    "Scenario",
    "baseline",
    "belief",
    "closed_loop",
    "costtogo",
    "dynamics",
    "mppi",
    "plan",
    "planner",
    "reeds_shepp",
    "scenarios",
    "simulate",
    "simulate_many",
    "status",
    "sweep",
]
