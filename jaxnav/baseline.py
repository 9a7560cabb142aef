"""The paper's Algorithm 1 as written: one candidate at a time, in plain NumPy and Python.

This is jaxnav's reference for behaviour and its speed baseline. It shares no numerics with
the JAX modules (only the Reeds-Shepp optimum, the paper's ``NonholonomicSequence``, comes
from :mod:`jaxnav.reeds_shepp`): the EKF prediction, the control sampling and the reward are
written again here, sequentially and plainly, following the equations of ``docs/method.md``.

Algorithm 1 (one decision)::

    path = ReedsShepp(mean, goal)                  # NonholonomicSequence
    reward = predict_and_score(path)
    if reward >= 0: execute path
    l1 = first duration tau0 + k*delta, k = 1, 2, ...  with reward >= 0   # lengthen
    l2 = first duration tau0 - k*delta >= 0, k = 1, 2, ...  with reward >= 0  # shorten
    whichDirection(l1, l2): the one whose predicted mean is nearest the goal (ties: shorter)

The grid (``delta``, the number of steps each way) is the planner's, so that
``plan(..., PlannerConfig(rule="sequential"))`` must return the same decision.
Only the paper's reward (``ellipse="diag"``, with ``k_sigma`` and radii) is implemented.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from jaxnav import reeds_shepp as rs
from jaxnav.planner import candidates as cand

__all__ = [
    "BaselineDecision",
    "arc_piece",
    "controls",
    "decide",
    "euler_piece",
    "predict",
    "reward",
    "score_path",
]

_GEAR0 = {name: 1 if name[1] == "+" else -1 for name in rs.WORDS}


class BaselineDecision(NamedTuple):
    """Result of :func:`decide` (NumPy values).

    Attributes:
        steer, lengths: the selected path (5 segments, signed lengths).
        offset: grid index k of its first-arc duration (0: the Reeds-Shepp optimum).
        first_arc: its first-arc duration, seconds.
        reward: its reward (13).
        feasible: whether a candidate with reward >= 0 was found.
        evaluations: number of N-step predictions evaluated (candidates scored).
    """

    steer: np.ndarray
    lengths: np.ndarray
    offset: int
    first_arc: float
    reward: float
    feasible: bool
    evaluations: int


def arc_piece(x, v, w, tau):
    """Exact constant-twist motion for ``tau`` s: new pose and Jacobians F (3x3), G (3x2)."""
    th = x[2]
    if abs(w * tau) < 1e-9:  # straight (series to second order in the turn)
        turn = w * tau
        dx = v * tau * (math.cos(th) - 0.5 * turn * math.sin(th))
        dy = v * tau * (math.sin(th) + 0.5 * turn * math.cos(th))
        gv = np.array([tau * math.cos(th), tau * math.sin(th), 0.0])
        gw = np.array([-0.5 * v * tau**2 * math.sin(th), 0.5 * v * tau**2 * math.cos(th), tau])
    else:
        th1 = th + w * tau
        dx = v / w * (math.sin(th1) - math.sin(th))
        dy = v / w * (math.cos(th) - math.cos(th1))
        gv = np.array(
            [
                dx / v if v else (math.sin(th1) - math.sin(th)) / w,
                dy / v if v else (math.cos(th) - math.cos(th1)) / w,
                0.0,
            ]
        )
        gw = np.array(
            [v * tau * math.cos(th1) / w - dx / w, v * tau * math.sin(th1) / w - dy / w, tau]
        )
    new = np.array([x[0] + dx, x[1] + dy, x[2] + w * tau])
    F = np.eye(3)
    F[0, 2], F[1, 2] = -dy, dx
    return new, F, np.stack([gv, gw], axis=1)


def euler_piece(x, v, w, tau):
    """The paper's Euler step (6) for ``tau`` s: new pose and Jacobians F, G (eqs. 7-8)."""
    c, s = math.cos(x[2]), math.sin(x[2])
    new = np.array([x[0] + tau * v * c, x[1] + tau * v * s, x[2] + tau * w])
    F = np.array([[1.0, 0.0, -v * tau * s], [0.0, 1.0, v * tau * c], [0.0, 0.0, 1.0]])
    G = np.array([[tau * c, 0.0], [tau * s, 0.0], [0.0, tau]])
    return new, F, G


def predict(mean, cov, pieces, dt, Q, model="arc", noise="additive"):
    """One EKF prediction over a step of pieces (v, omega, fraction): eqs. (7)-(8).

    The velocity error is constant over the step, so F and G of the step are the chained
    piece Jacobians: F = F_P ... F_1, G = sum_i F_P ... F_(i+1) G_i diag(gains_i), where a
    braked piece (zero twist) has gains 0 and a moving one 1 ("additive"), or |v|, |omega|
    ("proportional").
    """
    piece = arc_piece if model == "arc" else euler_piece
    x, F, G = np.asarray(mean, float), np.eye(3), np.zeros((3, 2))
    for v, w, frac in pieces:
        x, Fi, Gi = piece(x, v, w, frac * dt)
        if noise == "proportional":
            gains = np.array([abs(v), abs(w)])
        else:
            gains = np.full(2, 1.0 if (v != 0 or w != 0) else 0.0)
        F, G = Fi @ F, Fi @ G + Gi * gains
    P = F @ cov @ F.T + G @ Q @ G.T
    return x, 0.5 * (P + P.T)


def controls(steer, lengths, turning_radius, v_max, dt, horizon):
    """Pieces (v, omega, fraction) of each of ``horizon`` steps that drive the path."""
    ends = np.cumsum(np.abs(lengths)) / v_max
    starts = ends - np.abs(lengths) / v_max
    steps = []
    for k in range(horizon):
        t0, t1 = k * dt, (k + 1) * dt
        pieces = []
        for kappa, ell, a, b in zip(steer, lengths, starts, ends, strict=True):
            overlap = min(b, t1) - max(a, t0)
            if overlap > 0 and ell != 0:
                v = math.copysign(v_max, ell)
                pieces.append((v, kappa * v / turning_radius, overlap / dt))
        idle = 1.0 - sum(p[2] for p in pieces)
        if idle > 0:
            pieces.append((0.0, 0.0, idle))
        steps.append(pieces)
    return steps


def reward(means, covs, goal, eps, obstacles, rho, k_sigma):
    """Reward (13) of predicted beliefs: +1 per step in the goal area, -1 per obstacle hit.

    The 1-sigma ellipse of diag(P) scaled by ``k_sigma``; an obstacle of inflation radius
    ``rho`` (obstacle + vehicle radius) is tested against the conservative outer ellipse of
    the Minkowski sum used by :mod:`jaxnav.planner.reward` (exact for ``rho = 0``).
    """
    total = 0.0
    for m, P in zip(means, covs, strict=True):
        if (m[0] - goal[0]) ** 2 + (m[1] - goal[1]) ** 2 <= eps:
            total += 1.0
        kxx, kyy = k_sigma**2 * P[0, 0], k_sigma**2 * P[1, 1]
        r = k_sigma * math.sqrt(0.5 * (P[0, 0] + P[1, 1]))
        for (ox, oy), ro in zip(obstacles, rho, strict=True):
            qxx = kxx + kxx / r * ro + ro * (r + ro)
            qyy = kyy + kyy / r * ro + ro * (r + ro)
            if (ox - m[0]) ** 2 / qxx + (oy - m[1]) ** 2 / qyy <= 1.0:
                total -= 1.0
    return total


def score_path(mean, cov, steer, lengths, scenario, config) -> tuple[float, float, float]:
    """``(reward, distance, length)`` of ONE path from belief ``(mean, cov)``: the reward (13)
    of its N predicted beliefs, the last predicted mean's distance to the goal position,
    and the path's length (what the paper's rules select on).

    >>> import jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> p = rs.shortest(s.start, s.goal, s.turning_radius)
    >>> value, dist, length = score_path(s.start, s.start_cov, p.steer, p.lengths, s,
    ...                                  jaxnav.PlannerConfig(rule="paper"))
    >>> value >= 0, dist < length
    (True, True)
    """
    m, P = np.asarray(mean, float), np.asarray(cov, float)
    goal = np.asarray(scenario.goal, float)
    r, v_max = float(scenario.turning_radius), float(scenario.v_max)
    Q = np.asarray(scenario.Q, float)
    rho = np.asarray(scenario.obstacle_radii, float) + float(scenario.vehicle_radius)
    ells = np.asarray(lengths, float)
    means, covs = [], []
    for pieces in controls(np.asarray(steer), ells, r, v_max, config.dt, config.horizon):
        m, P = predict(m, P, pieces, config.dt, Q, config.model, scenario.noise_model)
        means.append(m)
        covs.append(P)
    obstacles = np.asarray(scenario.obstacles, float)
    eps = float(scenario.goal_eps)
    value = reward(means, covs, goal, eps, obstacles, rho, config.k_sigma)
    dist = math.hypot(means[-1][0] - goal[0], means[-1][1] - goal[1])
    return value, dist, float(np.sum(np.abs(ells)))


def decide(mean, cov, scenario, config) -> BaselineDecision:
    """Algorithm 1 for one decision from belief ``(mean, cov)`` in ``scenario``.

    Args:
        mean, cov: the current belief.
        scenario: a :class:`jaxnav.scenarios.Scenario`.
        config: a :class:`jaxnav.planner.PlannerConfig` (horizon, dt, grid, model,
            k_sigma; ``ellipse`` must be ``"diag"``).

    >>> import jaxnav
    >>> s = jaxnav.scenarios.load("paper-fig4a")
    >>> d = decide(s.start, s.start_cov, s, jaxnav.PlannerConfig(num_durations=64))
    >>> d.feasible, d.evaluations >= 1
    (True, True)
    """
    if config.ellipse != "diag":
        raise ValueError(
            f"baseline implements the paper's reward only (ellipse='diag'), "
            f"got ellipse={config.ellipse!r}"
        )
    if scenario.has_walls:
        raise ValueError(
            "baseline implements the paper's point obstacles only; this scenario has walls or "
            "polygons (use jaxnav.plan)"
        )
    mean, cov = np.asarray(mean, float), np.asarray(cov, float)
    goal = np.asarray(scenario.goal, float)
    r, v_max = float(scenario.turning_radius), float(scenario.v_max)
    step = cand.grid_step(float(scenario.omega_max), config.num_durations, config.first_arc_span)
    ref = rs.shortest(mean, goal, r)
    steer, lengths = np.asarray(ref.steer), np.asarray(ref.lengths, float)
    gear, tau0 = _GEAR0[rs.WORDS[int(ref.word)]], abs(lengths[0]) / v_max
    evaluations = 0

    def evaluate(k):
        nonlocal evaluations
        evaluations += 1
        ells = lengths.copy()
        ells[0] = gear * v_max * (tau0 + k * step)
        return (*score_path(mean, cov, steer, ells, scenario, config), ells)

    def result(k, found):
        value, _, _, ells = evaluate(k)
        return BaselineDecision(steer, ells, k, tau0 + k * step, value, found, evaluations)

    value, *_ = evaluate(0)
    if value >= 0:
        return result(0, True)
    half = config.num_durations // 2
    found = {}
    for k in range(1, half):  # lengthen: searchDirection(+)
        value, dist, length, _ = evaluate(k)
        if value >= 0:
            found[k] = (dist, length)
            break
    for k in range(-1, -half - 1, -1):  # shorten, down to a zero-length arc
        if tau0 + k * step < 0:
            break
        value, dist, length, _ = evaluate(k)
        if value >= 0:
            found[k] = (dist, length)
            break
    if not found:
        return result(0, False)
    # whichDirection: nearest the goal, then shorter (the planner's tie rule).
    best = min(d for d, _ in found.values())
    tol = 64 * np.finfo(float).eps * (1 + best)
    k = min((k for k, (d, _) in found.items() if d <= best + tol), key=lambda k: found[k][1])
    return result(k, True)
