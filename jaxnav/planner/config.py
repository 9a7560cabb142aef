"""Planner settings: :class:`PlannerConfig`, and :class:`RefineConfig` for the optional refinement.

Both are frozen dataclasses and pytrees. Their *static* fields (what shapes the program:
horizon, step, grid size, families, rule, models) select a compiled program; their *traced*
numbers (ellipse size, risk budget and weight, grid span, the fallback's choice, the
refinement's rates and weights) enter it as arguments, so that sweeping one compiles
nothing new.

>>> import dataclasses, jax
>>> c = PlannerConfig()
>>> leaves = jax.tree.leaves(dataclasses.replace(c, k_sigma=2.0))
>>> len(leaves) == len(jax.tree.leaves(c)), 2.0 in leaves
(True, True)
"""

from __future__ import annotations

import dataclasses
import math

import jax

from jaxnav import costtogo as ctg
from jaxnav import dynamics
from jaxnav import reeds_shepp as rs
from jaxnav._checks import (
    check_bool,
    check_choice,
    check_int,
    check_number,
    register_config,
)
from jaxnav.planner import candidates as cand
from jaxnav.planner import reward as reward_lib
from jaxnav.planner import risk as risk_lib

__all__ = [
    "COSTS_TO_GO",
    "FALLBACKS",
    "RULES",
    "PlannerConfig",
    "RefineConfig",
    "lattice_progress",
    "num_candidates",
    "uses_table",
]

RULES = ("chance", "paper", "sequential", "risk")
FALLBACKS = ("stop", "best")
COSTS_TO_GO = ("lattice", "reeds-shepp")
_DEFAULT_LATTICE = ctg.Lattice()


def _optax_names() -> tuple[str, ...]:
    import optax

    return tuple(
        n
        for n in ("adam", "adamw", "sgd", "rmsprop", "adabelief", "lion", "nadam")
        if hasattr(optax, n)
    )


@dataclasses.dataclass(frozen=True)
class RefineConfig:
    """Settings of the optax refinement of the selected candidate (:mod:`jaxnav.planner.refine`).

    Static: ``steps``, ``optimizer``; traced: the rest.

    Attributes:
        steps: optimiser steps.
        optimizer: an optax optimiser name (e.g. ``"adam"``, ``"sgd"``).
        learning_rate: its learning rate.
        temperature: temperature of the smooth reward surrogate.
        time_weight: weight of the total path time in the refinement loss (per s).
        goal_weight: weight of the squared terminal error to the goal in the refinement
            loss (per unit² / rad²).
    """

    steps: int = 50
    optimizer: str = "adam"
    learning_rate: float = 0.05
    temperature: float = 0.05
    time_weight: float = 0.01
    goal_weight: float = 0.1

    def __post_init__(self):
        object.__setattr__(self, "steps", check_int("RefineConfig", "steps", self.steps))
        for name in ("learning_rate", "temperature", "time_weight", "goal_weight"):
            value = check_number("RefineConfig", name, getattr(self, name), name == "learning_rate")
            object.__setattr__(self, name, value)
        if self.optimizer not in _optax_names():
            raise ValueError(f"RefineConfig.optimizer: unknown optax optimiser {self.optimizer!r}")


register_config(RefineConfig, ("learning_rate", "temperature", "time_weight", "goal_weight"))


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Planner settings (a pytree: one compilation per distinct static part).

    Static (a new value compiles a new program): ``horizon``, ``dt`` (it sets how many
    cost-to-go primitives a lattice tail's move takes), ``num_durations``, ``families``,
    ``rule``, ``cost_to_go``, ``lattice``, ``risk_substeps``, ``risk_updates``,
    ``risk_chunk``, ``model``,
    ``ellipse``, and the refinement's steps and optimiser. Traced (changing them reuses the
    program): ``first_arc_span``, ``risk_budget``, ``risk_weight``, ``wait_limit``,
    ``k_sigma``, ``fallback`` (as its index in :data:`FALLBACKS`) and the refinement's
    numbers.

    Attributes:
        horizon: N, number of predicted steps (paper: 3).
        dt: T, seconds per step (paper: 1).
        num_durations: G, first-arc durations per word and per first arc (default 64: in
            closed loop on the bundled worlds it reaches the goal as often, collides as
            rarely and arrives as fast as 128, at half the candidates, while 16 and 32 arrive
            later; README, ``experiments/candidate_curve.py``; the paper's Algorithm 1 is
            reproduced at 1024, ``jaxnav.sweep.VARIANTS``).
        first_arc_span: heading range of the duration grid, radians: family "words" varies
            each first arc by ±span/2 around its own, family "arc" from 0 to span.
        families: candidate families (:data:`jaxnav.planner.candidates.FAMILIES`); default: all
            three for rule ``"chance"``, ``("words", "arc")`` (the paper's) for the others.
        rule: selection rule, one of :data:`RULES`.
        cost_to_go: rule ``"chance"``'s time from the horizon's end to the goal, one of
            :data:`COSTS_TO_GO`: ``"lattice"`` (default, :mod:`jaxnav.costtogo`: round the
            obstacles, heading- and reverse-aware) or ``"reeds-shepp"`` (obstacle-blind).
        lattice: resolution and costs of the cost-to-go table (:class:`~jaxnav.costtogo.Lattice`).
        risk_budget: rule ``"chance"``: the largest collision probability (the bound of
            :func:`jaxnav.planner.risk.collision_bound` over the horizon) a decision may take, in
            (0, 1]. Default 0.01: measured in closed loop (README), the rate of collisions
            per episode stays below 1 % because only the first of the N steps is executed
            before the next decision, and the bound exceeds the true probability.
        risk_substeps: windows per step of the collision bound (``substeps`` there).
        risk_updates: the collision bound of steps 2 … N assumes the vehicle's expected
            measurement update at each step end (:func:`jaxnav.belief.rollout` with ``R``:
            the covariance the EKF will have when it gets there, as it observes every
            step and decides again); the first step, the one executed, is the same either
            way. ``False``: the open-loop prediction for every step, whose 3-σ ellipse at
            the horizon's end is about 1 m across at σ = 0.1, so that no decision passes a
            wall within 1 % (README: the measured effect).
        risk_chunk: rule ``"chance"`` bounds the candidates in ascending progress, this many
            at a time, and stops once the decision is settled (a feasible one found, the
            next beyond its tie); ``None``: every candidate in one pass. Any value decides
            the same, bit for bit; ``Decision.num_feasible`` counts the feasible candidates
            among those bounded, so only ``None`` gives the full count.
        risk_weight: weight of the risk term of rule ``"risk"`` (world units).
        wait_limit: rule ``"chance"``: decisions in a row that may stand still (status
            ``WAIT``, or ``NO_FEASIBLE`` standing still) while nothing moving is within the
            budget. The next such decision moves on the least risky candidate (status
            ``NO_FEASIBLE``) if the step it executes, the only one before the next
            decision, is within the budget when bounded with four times
            ``risk_substeps`` windows: waiting pays while observations shrink the belief
            or movers pass, and a vehicle whose belief has converged beside an obstacle
            would otherwise wait for ever. Default 10 (seconds at ``dt = 1``); 0: never
            wait.
        model: motion model of the prediction, ``"arc"`` (exact) or ``"euler"`` (paper).
        ellipse: reward ellipse, ``"diag"`` (paper) or ``"full"`` (Mahalanobis).
        k_sigma: ellipse boundary in standard deviations (paper: 1).
        fallback: decision when nothing is feasible, one of :data:`FALLBACKS`.
        refine: the optax refinement of :mod:`jaxnav.planner.refine` on the selected candidate,
            with these settings (:class:`RefineConfig`); ``None`` (default): none.
    """

    horizon: int = 3
    dt: float = 1.0
    num_durations: int = 64
    first_arc_span: float = 2 * math.pi
    families: tuple[str, ...] | None = None
    rule: str = "chance"
    cost_to_go: str = "lattice"
    lattice: ctg.Lattice = _DEFAULT_LATTICE
    risk_budget: float = 0.01
    risk_substeps: int = risk_lib.SUBSTEPS
    risk_updates: bool = True
    risk_chunk: int | None = 64
    risk_weight: float = 1.0
    wait_limit: int = 10
    model: str = "arc"
    ellipse: str = "diag"
    k_sigma: float = 1.0
    fallback: str = "stop"
    refine: RefineConfig | None = None

    def __post_init__(self):
        for name in ("horizon", "num_durations", "risk_substeps"):
            object.__setattr__(self, name, check_int("PlannerConfig", name, getattr(self, name)))
        if self.num_durations % 2:
            raise ValueError(
                f"PlannerConfig.num_durations must be even (a grid centred on each word's "
                f"own duration), got {self.num_durations}"
            )
        if not isinstance(self.wait_limit, jax.core.Tracer):
            object.__setattr__(
                self, "wait_limit", check_int("PlannerConfig", "wait_limit", self.wait_limit, 0)
            )
        for name in ("dt", "first_arc_span", "k_sigma", "risk_budget", "risk_weight"):
            value = check_number("PlannerConfig", name, getattr(self, name), name != "risk_weight")
            object.__setattr__(self, name, value)
        if isinstance(self.risk_budget, float) and self.risk_budget > 1:  # not a tracer
            raise ValueError(
                "PlannerConfig.risk_budget must be a probability in (0, 1], "
                f"got {self.risk_budget!r}"
            )
        check_choice("PlannerConfig", "rule", self.rule, RULES)
        if not isinstance(self.fallback, jax.core.Tracer):
            check_choice("PlannerConfig", "fallback", self.fallback, FALLBACKS)
        check_choice("PlannerConfig", "model", self.model, dynamics.MODELS)
        check_choice("PlannerConfig", "ellipse", self.ellipse, reward_lib.ELLIPSE_VARIANTS)
        check_choice("PlannerConfig", "cost_to_go", self.cost_to_go, COSTS_TO_GO)
        if self.risk_chunk is not None:
            object.__setattr__(
                self, "risk_chunk", check_int("PlannerConfig", "risk_chunk", self.risk_chunk)
            )
        if not isinstance(self.lattice, ctg.Lattice):
            raise ValueError(
                f"PlannerConfig.lattice must be a costtogo.Lattice, got {self.lattice!r}"
            )
        families = self.families
        if families is None:
            families = cand.FAMILIES if self.rule == "chance" else ("words", "arc")
        if (
            isinstance(families, str)
            or not isinstance(families, tuple | list)
            or not families
            or not all(isinstance(f, str) and f in cand.FAMILIES for f in families)
        ):
            raise ValueError(
                f"PlannerConfig.families must be a non-empty tuple from {cand.FAMILIES}, "
                f"got {families!r}"
            )
        object.__setattr__(self, "families", tuple(f for f in cand.FAMILIES if f in families))
        check_bool("PlannerConfig", "risk_updates", self.risk_updates)
        if self.refine is not None and not isinstance(self.refine, RefineConfig):
            raise ValueError(
                "PlannerConfig.refine must be a RefineConfig or None "
                f"(refine=RefineConfig() for the defaults), got {self.refine!r}"
            )


register_config(
    PlannerConfig,
    ("first_arc_span", "risk_budget", "risk_weight", "wait_limit", "k_sigma", "fallback", "refine"),
    choices={"fallback": FALLBACKS},
)


def num_candidates(config: PlannerConfig) -> int:
    """Number of candidates that :func:`jaxnav.plan` scores per decision under ``config``.

    >>> num_candidates(PlannerConfig())
    3840
    """
    if config.rule == "sequential":
        return config.num_durations
    per_family = {"words": rs.NUM_WORDS, "arc": 6, "lattice": 6}
    return config.num_durations * sum(per_family[f] for f in config.families)


def uses_table(config: PlannerConfig) -> bool:
    """Whether decisions under ``config`` need a :class:`jaxnav.costtogo.CostToGo` table."""
    return lattice_progress(config) or "lattice" in config.families


def lattice_progress(config: PlannerConfig) -> bool:
    """Rule "chance" with the lattice cost-to-go (other rules do not select on progress)."""
    return config.rule == "chance" and config.cost_to_go == "lattice"
