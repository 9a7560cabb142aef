"""Named codes: what a decision did (:class:`Status`) and how an episode ended (:class:`Outcome`).

Both are ``IntEnum``: inside jit they are plain int32 codes (``Decision.status``,
``Metrics.outcome``); outside, ``Status(int(d.status))`` names one and ``.message`` says
what it means.

>>> Status.NO_FEASIBLE.label, Outcome(1).label
('no_feasible', 'goal')
"""

from __future__ import annotations

import enum

__all__ = ["Outcome", "Status"]


class _Named(enum.IntEnum):
    """An int code with a lower-case label (as stored by sweeps) and a message."""

    def __new__(cls, value: int, message: str):
        member = int.__new__(cls, value)
        member._value_ = value
        member.message = message
        return member

    @property
    def label(self) -> str:
        """The lower-case name, e.g. ``"no_feasible"`` (the form sweeps store)."""
        return self.name.lower()

    @classmethod
    def labels(cls) -> tuple[str, ...]:
        """Every label, in code order (``labels()[code]``)."""
        return tuple(m.label for m in cls)


class Status(_Named):
    """The status of one decision (:attr:`jaxnav.planner.Decision.status`)."""

    REFERENCE = 0, "the Reeds-Shepp optimum itself was selected (its reward is >= 0)"
    MODIFIED = 1, "another candidate (a changed first arc) was selected"
    NO_FEASIBLE = (
        2,
        ("no candidate is feasible (reward >= 0; rule 'chance': risk <= budget): the fallback"),
    )
    AT_GOAL = 3, "the belief mean is inside the goal area: stand still"
    WAIT = (
        4,
        (
            "rule 'chance': no moving candidate is within the budget but standing still is: "
            "stand still and observe, decide again at the next step (at most "
            "PlannerConfig.wait_limit decisions in a row; then the least risky move)"
        ),
    )


class Outcome(_Named):
    """How an episode ended (:attr:`jaxnav.closed_loop.Metrics.outcome`)."""

    RUNNING = 0, "the episode has not ended (never the outcome of a finished episode)"
    GOAL = 1, "the planner reported AT_GOAL: the estimate is in the goal area"
    COLLISION = 2, "the true vehicle disk touched an obstacle disk"
    NO_FEASIBLE = 3, "nothing was feasible and the episode stops on that (stop_on_infeasible)"
    STEP_LIMIT = 4, "max_steps decisions were executed without reaching the goal"
