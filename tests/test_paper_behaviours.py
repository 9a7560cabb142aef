"""The paper's reported behaviours (``docs/method.md`` §4), asserted on the shipped layouts.

The paper gives no obstacle coordinates; ``jaxnav/data/paper-*.toml`` are layouts built so
that the behaviours appear (their ``description`` fields say how). Every claim is checked
with the paper's own decision rule (``rule="sequential"``: Algorithm 1, only the first arc of
the Reeds-Shepp optimum is changed), N = 3 steps of dt = 1 s, and the default grid of 1024
first-arc durations:

* Fig. 4a (all std 0.1) goes through the NARROW passage, which lies on the optimal path;
* Fig. 4b (all std 0.2) first follows the planner's path, then its predicted ellipses hit
  the wall, it turns (the planner's first left arc is lengthened), drives a cusp and takes
  the WIDE passage;
* Fig. 5: the goal lies next to obstacles; the step that reaches the goal area is neutral
  (+1 - 1) and the goal is reached;
* Figs. 1-3 (the second map): the first decision lengthens the planner's first left arc.

Fixed seeds are single episodes of the Monte Carlo batches (``keys[i]`` of one
``jax.random.split``), so one compiled ``simulate_many`` serves both kinds of claim (and
Fig. 4a / 4b share it: same shapes). Monte Carlo thresholds are set from measured rates with
a binomial bound, ``p̂ ∓ 4·sqrt(p̂(1-p̂)/n)`` rounded outwards (see each constant).
"""

import jax
import numpy as np
import pytest
from helpers import pad

import jaxnav
from jaxnav import analysis, planner, scenarios
from jaxnav.belief import Belief
from jaxnav.planner import reward as reward_lib
from jaxnav.planner import scoring
from jaxnav.status import Status

CONFIG = planner.PlannerConfig(rule="sequential", num_durations=1024)  # N=3, dt=1
MAX_STEPS = 30  # the longest measured episode took 11 steps (fig4b)
N_FIG4 = 200  # Monte Carlo episodes per uncertainty level of Fig. 4
N_FIG5 = 100  # fewer for Fig. 5: its own compilation, and a near-1 rate needs fewer runs
KEY = jax.random.key(2024)

# Fixed seeds: indices into jax.random.split(KEY, n), each the first episode of its batch
# that shows the behaviour. Fig. 4b: 19 of the 200 σ = 0.2 episodes show the whole story
# (indices 5, 11, 19, 71, 75, 78, 81, 83, ...); the Monte Carlo tests below give the rates.
SEED_FIG4A = 0
SEED_FIG4B = 5
SEED_FIG5 = 0


def load(name):
    """A paper world padded with far-away points (``helpers.pad``, which add exactly 0 to
    every term) to Fig. 4's obstacle count: every figure's decisions use one compiled plan."""
    return pad(scenarios.load(name), len(scenarios.load("paper-fig4a").obstacles))


# ---------------------------------------------------------------- geometry helpers


def wall_column(scenario) -> float:
    """x of the middle column of the Fig. 4 wall (the columns at x >= 10.5)."""
    xs = np.unique(np.round(np.asarray(scenario.obstacles)[:, 0], 6))
    wall = xs[xs >= 10.5]
    return float(wall[len(wall) // 2])


ROW_SPACING = 0.31  # the wall's rows are 0.3 apart: any larger interval is a gap


def passages(scenario, x: float) -> dict[str, tuple[float, float]]:
    """The narrowest and the widest gap of the obstacle column at ``x``."""
    gaps = analysis.column_gaps(scenario.obstacles, x, ROW_SPACING)
    widths = [b - a for a, b in gaps]
    return {"narrow": gaps[int(np.argmin(widths))], "wide": gaps[int(np.argmax(widths))]}


def passage_taken(episode, scenario) -> str | None:
    """ "narrow" / "wide": the gap where the path crosses the middle column (None: neither)."""
    return analysis.passage_taken(episode, scenario, wall_column(scenario), ROW_SPACING)


def episode(batch, i):
    return jax.tree.map(lambda a: a[i], batch)


def decision_at(ep, k, scenario):
    """The decision the loop took at step k (re-planned from the recorded belief)."""
    return jaxnav.plan(Belief(ep.means[k], ep.covs[k]), scenario, CONFIG)


@jax.jit
def _path_reward(b, steer, lengths, scenario):
    _, bs = scoring.predict(b, steer, lengths, scenario, CONFIG)
    params = scoring.reward_params(scenario, CONFIG.k_sigma)
    return reward_lib.reward(bs.mean, bs.cov, params, CONFIG.ellipse)


def reference_reward(b, decision, scenario) -> float:
    """Reward (13) of the planner's Reeds-Shepp optimum itself, from belief ``b``."""
    ref = decision.reference
    return float(_path_reward(b, ref.steer, ref.lengths, scenario))


@jax.jit
def _step_rewards(bs, scenario):
    params = scoring.reward_params(scenario, CONFIG.k_sigma)
    return reward_lib.step_rewards(bs.mean, bs.cov, params, CONFIG.ellipse)


def goal_step_terms(decision, scenario):
    """Per predicted step: (in the goal area, obstacles inside the ellipse, step reward)."""
    bs = decision.beliefs
    r = np.asarray(_step_rewards(bs, scenario))
    d2 = np.sum((np.asarray(bs.mean[:, :2]) - np.asarray(scenario.goal[:2])) ** 2, axis=-1)
    in_goal = (d2 <= float(scenario.goal_eps)).astype(float)
    return in_goal, in_goal - r, r  # hits = goal term - step reward


def neutral_goal_step(ep, scenario) -> bool:
    """Some decision among the last three executed ones has a neutral goal step (+1 -1)."""
    n = int(ep.metrics.steps)
    for k in range(max(0, n - 3), n):
        in_goal, hits, _ = goal_step_terms(decision_at(ep, k, scenario), scenario)
        if np.any((in_goal == 1) & (hits >= 1)):
            return True
    return False


def rate(x) -> float:
    return float(np.mean(np.asarray(x)))


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def fig4():
    keys = jax.random.split(KEY, N_FIG4)
    out = {}
    for name in ("paper-fig4a", "paper-fig4b"):
        s = load(name)
        batch = jaxnav.simulate_many(keys, s, CONFIG, max_steps=MAX_STEPS)
        taken = [passage_taken(episode(batch, i), s) for i in range(N_FIG4)]
        out[name] = (s, batch, np.array([t or "" for t in taken]))
    return out


@pytest.fixture(scope="module")
def fig5():
    s = load("paper-fig5")
    keys = jax.random.split(KEY, N_FIG5)
    return s, jaxnav.simulate_many(keys, s, CONFIG, max_steps=MAX_STEPS)


# ---------------------------------------------------------------- the layouts


def test_fig4_layout_has_a_narrow_passage_on_the_optimal_path_and_a_wider_one():
    s = load("paper-fig4a")
    x = wall_column(s)
    gaps = passages(s, x)
    (n0, n1), (w0, w1) = gaps["narrow"], gaps["wide"]
    assert n1 - n0 < w1 - w0
    d = jaxnav.plan(s.belief, s, CONFIG)
    ref = np.asarray(
        jaxnav.reeds_shepp.sample(s.start, (d.reference.steer, d.reference.lengths), 1.0, 400)
    )
    assert (
        n0 < analysis.crossing_y(ref, x) < n1
    )  # the Reeds-Shepp optimum goes through the narrow gap


# ---------------------------------------------------------------- fixed seeds


def test_fig4a_fixed_seed_goes_through_the_narrow_passage(fig4):
    _, batch, taken = fig4["paper-fig4a"]
    ep = episode(batch, SEED_FIG4A)
    assert bool(ep.metrics.success) and not bool(ep.metrics.collision)
    assert taken[SEED_FIG4A] == "narrow"


def _fig4b_story(ep, s):
    """The steps of Fig. 4b's story in ``ep``, or the first one that is missing."""
    statuses = np.asarray(ep.statuses)
    if statuses[0] != Status.REFERENCE:
        return "first decision not the reference"
    for k in range(1, int(ep.metrics.steps)):
        if statuses[k] != Status.MODIFIED:
            continue
        b = Belief(ep.means[k], ep.covs[k])
        d = decision_at(ep, k, s)
        lengthened = (
            int(d.reference.steer[0]) == 1
            and float(d.first_arc) > float(d.reference_first_arc)
            and reference_reward(b, d, s) < 0
        )
        if lengthened:
            return k
    return "no lengthened first left arc"


def test_fig4b_fixed_seed_follows_turns_drives_a_cusp_and_takes_the_wide_passage(fig4):
    s, batch, taken = fig4["paper-fig4b"]
    ep = episode(batch, SEED_FIG4B)
    statuses = np.asarray(ep.statuses)
    # 1. follows the planner's path first
    assert statuses[0] == Status.REFERENCE
    # 2.-3. its predicted ellipses hit obstacles (the optimum's reward < 0) and it turns:
    #       the planner's first left arc (ω = +1) is lengthened
    k = _fig4b_story(ep, s)
    assert isinstance(k, int), k
    d = decision_at(ep, k, s)
    np.testing.assert_allclose(float(d.first_arc), float(ep.first_arcs[k]), rtol=1e-9)
    assert float(d.reward) >= 0
    # 4. a cusp, 5. the wide passage, 6. the goal, without a collision
    assert int(ep.metrics.cusps) >= 1
    assert taken[SEED_FIG4B] == "wide"
    assert bool(ep.metrics.success) and not bool(ep.metrics.collision)


def test_fig4_first_decision_follows_the_planner_at_both_uncertainties():
    # From the start belief the wall (x >= 10.6) is beyond the 3-step ellipses even at
    # σ = 0.2 (step 3 ends at x ≈ 9.9, σ_x ≈ 0.44): the first decision is the optimum.
    for name in ("paper-fig4a", "paper-fig4b"):
        s = load(name)
        d = jaxnav.plan(s.belief, s, CONFIG)
        assert int(d.status) == Status.REFERENCE
        assert int(d.reference.steer[0]) == 1  # L+ S+ L+
        np.testing.assert_allclose(float(d.reference_first_arc), 0.245, atol=1e-3)


def test_fig5_fixed_seed_reaches_the_goal_through_a_neutral_goal_step(fig5):
    s, batch = fig5
    ep = episode(batch, SEED_FIG5)
    assert bool(ep.metrics.success) and not bool(ep.metrics.collision)
    n = int(ep.metrics.steps)
    assert int(ep.statuses[n]) == Status.AT_GOAL
    found = []
    for k in range(max(0, n - 3), n):
        d = decision_at(ep, k, s)
        in_goal, hits, r = goal_step_terms(d, s)
        neutral = (in_goal == 1) & (hits >= 1)
        if np.any(neutral):
            found.append(k)
            assert np.all(r[neutral] == 0)  # +1 - 1
            # without the goal term the decision would have been rejected
            assert float(d.reward) >= 0 and float(d.reward) - np.sum(in_goal) < 0
    assert found, "no executed decision had an obstacle inside its goal step's ellipse"


def test_fig2_first_decision_lengthens_the_planners_first_left_arc():
    s = load("paper-fig2")
    d = jaxnav.plan(s.belief, s, CONFIG)
    assert int(d.reference.steer[0]) == 1  # L+ S+ L+ (π/4, 5.66, π/4)
    assert reference_reward(s.belief, d, s) < 0  # the planner's ellipses hit the obstacles
    assert int(d.status) == Status.MODIFIED
    assert float(d.first_arc) > float(d.reference_first_arc) + 0.05
    assert float(d.reward) >= 0
    # the decision keeps the rest of the planner's path (only the first arc changes)
    np.testing.assert_allclose(
        np.asarray(d.path.lengths[1:3]), np.asarray(d.reference.lengths[1:3])
    )


# ---------------------------------------------------------------- Monte Carlo rates
# Measured on the keys above (KEY = key(2024); 200 episodes per σ for Fig. 4, 100 for Fig. 5),
# with /tmp/venv, jax x64, on the 2-core CPU machine:
#   fig4a σ=0.1: narrow 1.00, success 1.00, collision 0.00
#   fig4b σ=0.2: narrow 0.09, wide 0.15, success 0.18, collision 0.14, no feasible 0.68
#   fig5:        success 0.95, collision 0.05, neutral goal step in 87 of the 95 successes
# Each bound is p̂ ∓ 4·sqrt(p̂(1-p̂)/n) rounded outwards to a round number; where p̂ is 0 or 1
# the bound is that of p = 0.03 or 0.97 (4σ = 0.048 at n = 200).
NARROW_01_MIN = 0.90  # p̂ = 1.00 (200/200): 0.97 - 0.048 = 0.92
NARROW_02_MAX = 0.20  # p̂ = 0.09: 0.09 + 4·0.020 = 0.17
NARROW_GAP_MIN = 0.60  # the difference of the two shares: 0.91, less 4σ of both (0.11 together)
WIDE_02_MIN = 0.04  # p̂ = 0.15: 0.15 - 4·0.025 = 0.05
SUCCESS_01_MIN = 0.90  # p̂ = 1.00: as NARROW_01_MIN
COLLISION_01_MAX = 0.08  # p̂ = 0.00: 0.03 + 0.048 = 0.078
SUCCESS_02_MIN = 0.05  # p̂ = 0.18: 0.18 - 4·0.027 = 0.07
COLLISION_02_MAX = 0.25  # p̂ = 0.14: 0.14 + 4·0.025 = 0.24
SUCCESS_FIG5_MIN = 0.85  # p̂ = 0.95 (n = 100): 0.95 - 4·0.022 = 0.86
COLLISION_FIG5_MAX = 0.15  # p̂ = 0.05: 0.05 + 4·0.022 = 0.14
NEUTRAL_FIG5_MIN = 0.80  # p̂ = 87/95 = 0.916: 0.916 - 4·0.028 = 0.80


def test_fig4_monte_carlo_narrow_share_high_at_01_low_at_02(fig4):
    taken_a, taken_b = fig4["paper-fig4a"][2], fig4["paper-fig4b"][2]
    narrow_a = rate(taken_a == "narrow")
    narrow_b = rate(taken_b == "narrow")
    assert narrow_a >= NARROW_01_MIN
    assert narrow_b <= NARROW_02_MAX
    assert narrow_a - narrow_b >= NARROW_GAP_MIN
    assert rate(taken_b == "wide") >= WIDE_02_MIN


def test_fig4_monte_carlo_success_and_collision_rates(fig4):
    _, a, _ = fig4["paper-fig4a"]
    _, b, _ = fig4["paper-fig4b"]
    assert rate(a.metrics.success) >= SUCCESS_01_MIN
    assert rate(a.metrics.collision) <= COLLISION_01_MAX
    assert rate(b.metrics.success) >= SUCCESS_02_MIN
    assert rate(b.metrics.collision) <= COLLISION_02_MAX
    for m in (a.metrics, b.metrics):
        assert not np.any(np.asarray(m.success) & np.asarray(m.collision))


def test_fig5_monte_carlo_goal_next_to_obstacles(fig5):
    s, batch = fig5
    m = batch.metrics
    assert rate(m.success) >= SUCCESS_FIG5_MIN
    assert rate(m.collision) <= COLLISION_FIG5_MAX
    ok = np.flatnonzero(np.asarray(m.success))
    neutral = [neutral_goal_step(episode(batch, i), s) for i in ok]
    assert rate(neutral) >= NEUTRAL_FIG5_MIN
