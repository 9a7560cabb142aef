"""The decision: candidates, their scores, a selection rule, and optional refinement.

The modules in the order of one decision: :mod:`~jaxnav.planner.config` (what to decide
with) -> :mod:`~jaxnav.planner.candidates` (first-arc variants of Reeds-Shepp paths and the
lattice path) -> :mod:`~jaxnav.planner.scoring` (predicted beliefs, the paper's reward of
:mod:`~jaxnav.planner.reward` and the collision bound of :mod:`~jaxnav.planner.risk`) ->
:mod:`~jaxnav.planner.rules` (selection) -> :mod:`~jaxnav.planner.refine` (gradient steps
on the arc lengths) -> :mod:`~jaxnav.planner.decision` (``plan``: all of it, jit-compiled).
"""

from jaxnav.planner import candidates, config, decision, refine, reward, risk, rules, scoring
from jaxnav.planner.decision import *  # noqa: F403  (the public names of a decision)

__all__ = [  # the modules, then the names of a decision
    "candidates",
    "config",
    "decision",
    "refine",
    "reward",
    "risk",
    "rules",
    "scoring",
    *decision.__all__,
]
