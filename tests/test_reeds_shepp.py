"""Reeds-Shepp paths: closure of every word, optimality against OMPL and against constructed
paths, invariants, degenerate goals, float32, controls driven by the belief rollout.

Oracles: a returned path must reach its goal (integrated in closed form, and independently
in NumPy); a goal built by driving a known path bounds the distance from above; OMPL 2.0.1
(``ompl.base.ReedsSheppStateSpace``) on generic pairs. Batched checks run in one vmapped
call per shape; the compiled functions are module level and reused.
"""

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import RS_CLOSURE, RS_FLOAT32, RS_LENGTH, assert_close
from hypothesis import given
from hypothesis import strategies as st

from jaxnav import reeds_shepp as rs

ob = pytest.importorskip("ompl.base")

N = 2048  # batch of every vmapped call (one compilation per function and dtype)
R_VALUES = (0.01, 1.0, 100.0)

_distance = jax.jit(jax.vmap(rs.distance, (0, 0, None)))
_all_paths = jax.jit(jax.vmap(rs.all_paths, (0, 0, None)))
_shortest = jax.jit(jax.vmap(rs.shortest, (0, 0, None)))
_integrate = jax.jit(jax.vmap(rs.integrate, (0, 0, None)))
# every word of every pair: starts (N, 3), steer (N, 48, 5), lengths (N, 48, 5)
_integrate_words = jax.jit(
    jax.vmap(
        jax.vmap(lambda s, k, ell, r: rs.integrate(s, (k, ell), r), (None, 0, 0, None)),
        (0, 0, 0, None),
    )
)


# ---------------------------------------------------------------------------------------
# helpers


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def scale_of(start, goal, r):
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    rel = np.linalg.norm(goal[..., :2] - start[..., :2], axis=-1)
    return r + rel + np.linalg.norm(start[..., :2], axis=-1), 1 + rel / r


def assert_reaches(start, goal, end, r, dtype, mask=None):
    """``end`` (…, 3) equals ``goal`` within the closure tolerance (heading mod 2π)."""
    start, goal, end = (np.asarray(a, np.float64) for a in (start, goal, end))
    pos_scale, yaw_scale = scale_of(start, goal, r)
    pos = np.linalg.norm(end[..., :2] - goal[..., :2], axis=-1) / pos_scale
    yaw = np.abs(wrap(end[..., 2] - goal[..., 2])) / yaw_scale
    err = np.maximum(pos, yaw)
    if mask is not None:
        err = np.where(mask, err, 0.0)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err[worst] <= RS_CLOSURE[np.dtype(dtype)], (
        f"misses the goal by {err[worst]:.3g} (scaled) at {worst}: end {end[worst]}, "
        f"goal {goal[worst]}"
    )


def random_poses(rng, n, extent, yaw=7.0):
    xy = rng.uniform(-extent, extent, (n, 2))
    return np.column_stack([xy, rng.uniform(-yaw, yaw, n)])


def random_segments(rng, n, r, max_segments=5):
    """Random 1..max_segments segment paths, lengths over 7 decades, with zero and near-zero
    (±1e-14 r) segments and short straights. Returns steer (n, 5), lengths (n, 5)."""
    count = rng.integers(1, max_segments + 1, n)
    steer = rng.integers(-1, 2, (n, 5))
    mag = rng.choice([1.0, 0.3, 1e-2, 1e-4, 1e-7], (n, 5)) * rng.uniform(0, 1.6, (n, 5))
    lengths = rng.choice([-1.0, 1.0], (n, 5)) * mag * r
    special = rng.random((n, 5))
    lengths[special < 0.1] = 0.0
    lengths[(special >= 0.1) & (special < 0.15)] = 1e-14 * r * rng.choice([-1.0, 1.0])
    lengths[np.arange(5)[None, :] >= count[:, None]] = 0.0
    return steer, lengths


def ompl_distances(starts, goals, r):
    space = ob.ReedsSheppStateSpace(float(r))
    a, b = space.allocState(), space.allocState()
    out = np.empty(len(starts))
    for i, (p, q) in enumerate(
        zip(np.asarray(starts).tolist(), np.asarray(goals).tolist(), strict=True)
    ):
        a.setX(p[0]), a.setY(p[1]), a.setYaw(p[2])
        b.setX(q[0]), b.setY(q[1]), b.setYaw(q[2])
        out[i] = space.distance(a, b)
    return out


def numpy_integrate(start, steer, lengths, r):
    """Independent reference: arcs about their centres, straights along the heading."""
    x, y, th = (float(v) for v in start)
    for k, ell in zip(steer, lengths, strict=True):
        if k == 0:
            x, y = x + ell * math.cos(th), y + ell * math.sin(th)
        else:
            cx, cy = x - k * r * math.sin(th), y + k * r * math.cos(th)
            th2 = th + k * ell / r
            x, y = cx + k * r * math.sin(th2), cy - k * r * math.cos(th2)
            th = th2
    return np.array([x, y, th])


def word_signs(name):
    return np.array([1 if name[i + 1] == "+" else -1 for i in range(0, len(name), 2)])


@pytest.fixture(scope="module")
def generic_pairs():
    rng = np.random.default_rng(0)
    starts = random_poses(rng, N, 5.0)
    goals = random_poses(rng, N, 5.0)
    goals[: N // 4, :2] = starts[: N // 4, :2] + rng.uniform(-1.5, 1.5, (N // 4, 2))  # close
    return starts, goals


@pytest.fixture(scope="module")
def constructed():
    """Goals reached by driving random 1–5 segment paths, for three turning radii."""
    rng = np.random.default_rng(1)
    out = {}
    for r in R_VALUES:
        starts = random_poses(rng, N, 5.0 * r)
        steer, lengths = random_segments(rng, N, r)
        goals = np.asarray(_integrate(starts, (steer, lengths), r))
        out[r] = starts, goals, steer, lengths
    return out


# ---------------------------------------------------------------------------------------
# the plain-arithmetic numerics


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_plain_arithmetic_atan2_is_numpys_within_two_ulp(dtype):
    """The solver's atan2 against NumPy's, on every octant, the axes, (0, 0) (defined as 0),
    tiny and huge magnitudes and a scalar broadcast against an array, and its derivative
    against the closed form. (XLA:CPU flushes subnormal results to 0: the error allowed is
    at least the smallest normal number.)"""
    from jaxnav.reeds_shepp._numerics import atan2

    rng = np.random.default_rng(7)
    mags = 10.0 ** rng.uniform(-30 if dtype == np.float32 else -200, 30, (2, 4000))
    y, x = (rng.choice([-1, 1], (2, 4000)) * mags).astype(dtype)
    axes = np.array([(0, 0), (0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (-1, -1)], dtype).T
    y, x = np.concatenate([y, axes[0]]), np.concatenate([x, axes[1]])
    for (a, b), want in (((y, x), np.arctan2(y, x)), ((y, 2), np.arctan2(y, dtype(2)))):
        got = jax.jit(atan2)(a, b)
        assert got.dtype == dtype and got.shape == y.shape
        ulp = np.maximum(np.spacing(np.abs(want).astype(dtype)), np.finfo(dtype).tiny)
        assert np.all(np.abs(np.asarray(got) - want) <= 2 * ulp)
    got = atan2(axes[0], axes[1])
    assert got[0] == 0 and got[3] == dtype(np.pi)  # (0, 0) and (0, -1)
    yx = jnp.asarray([0.3, -1.2], dtype)
    grad = jax.grad(lambda a: atan2(a[0], a[1]))(yx)
    np.testing.assert_allclose(grad, np.array([-1.2, -0.3]) / (0.09 + 1.44), rtol=1e-6)


# ---------------------------------------------------------------------------------------
# the word table


def test_word_table():
    assert len(rs.WORDS) == rs.NUM_WORDS == 48 and len(set(rs.WORDS)) == 48
    assert len(rs.FAMILIES) == 9
    counts = np.bincount(rs.WORD_FAMILY, minlength=9)
    assert counts.tolist() == [8, 4, 4, 4, 4, 4, 8, 8, 4]
    assert list(rs.WORD_FAMILY) == sorted(rs.WORD_FAMILY)  # grouped by family
    letters = {"L": 1, "S": 0, "R": -1}
    for w, name in enumerate(rs.WORDS):
        steer = [letters[c] for c in name[::2]]
        assert rs.WORD_STEER[w].tolist() == steer + [0] * (5 - len(steer))
        family = rs.FAMILIES[rs.WORD_FAMILY[w]]
        assert family.replace("|", "").count("C") + family.count("S") == len(steer)
        assert family.count("|") == int(np.sum(np.diff(word_signs(name)) != 0))  # cusps
        assert int(rs.word_family(w)) == rs.WORD_FAMILY[w]
    assert int(jax.jit(rs.word_family)(jnp.int32(47))) == 8


# ---------------------------------------------------------------------------------------
# closure: every word of every returned path reaches its goal


def _check_all_words(starts, goals, r, dtype):
    paths, totals = _all_paths(starts, goals, r)
    lengths, totals = np.asarray(paths.lengths), np.asarray(totals)
    assert lengths.dtype == totals.dtype == dtype
    assert not np.isnan(lengths).any() and not np.isnan(totals).any()
    feasible = np.isfinite(totals)
    assert feasible[:, 0].all()  # L+S+L+ always exists
    assert (lengths[~feasible] == 0).all()
    np.testing.assert_array_equal(
        np.asarray(paths.steer), np.broadcast_to(rs.WORD_STEER, lengths.shape)
    )
    np.testing.assert_array_equal(
        np.asarray(paths.word), np.broadcast_to(np.arange(48), totals.shape)
    )
    total_tol = RS_LENGTH[np.dtype(dtype)] * scale_of(starts, goals, r)[0]
    gap = np.abs(np.where(feasible, np.abs(lengths).sum(-1) - totals, 0.0))
    assert (gap <= total_tol[:, None]).all()
    for w, name in enumerate(rs.WORDS):  # segment directions as the word says
        signs = word_signs(name)
        ell = lengths[:, w, : len(signs)]
        assert (ell * signs >= 0).all(), name
    ends = _integrate_words(starts, paths.steer, paths.lengths, r)
    assert_reaches(starts[:, None], goals[:, None], ends, r, dtype, mask=feasible)
    return feasible


def test_closure_every_word_generic(generic_pairs):
    starts, goals = generic_pairs
    for r in R_VALUES:
        feasible = _check_all_words(starts * r, goals * r, r, np.float64)
        assert feasible.any(axis=0).all()  # every word feasible somewhere


def test_closure_every_word_constructed(constructed):
    for r, (starts, goals, _, _) in constructed.items():
        _check_all_words(starts, goals, r, np.float64)


def test_closure_every_word_float32(generic_pairs, constructed):
    starts, goals = generic_pairs
    _check_all_words(starts.astype(np.float32), goals.astype(np.float32), 1.0, np.float32)
    starts, goals, _, _ = constructed[1.0]
    _check_all_words(starts.astype(np.float32), goals.astype(np.float32), 1.0, np.float32)


# Parameters (units of r) that each family's formula accepts; signs come from the name.
_FAMILY_ARCS = {
    "CSC": (0.6, 1.0, 0.8),
    "C|C|C": (0.6, 1.2, 0.5),
    "C|CC": (0.6, 1.2, 0.5),
    "CC|C": (0.5, 1.2, 0.6),
    "CC|CC": (0.4, 0.5, 0.5, 0.4),
    "C|CC|C": (0.4, 0.8, 0.8, 0.4),
    "C|CSC": (0.5, math.pi / 2, 0.7, 0.6),
    "CSC|C": (0.6, 0.7, math.pi / 2, 0.5),
    "C|CSC|C": (0.5, math.pi / 2, 0.8, math.pi / 2, 0.6),
}


def test_every_word_feasible_on_its_own_path():
    """For every word, drive a path of that word: all_paths finds that word, it closes, and it
    is no longer than the path driven."""
    r = 1.0
    steer, lengths = np.zeros((N, 5), int), np.zeros((N, 5))
    for w, name in enumerate(rs.WORDS):
        arcs = np.array(_FAMILY_ARCS[rs.FAMILIES[rs.WORD_FAMILY[w]]])
        steer[w] = rs.WORD_STEER[w]
        lengths[w, : len(arcs)] = arcs * word_signs(name)
    starts = random_poses(np.random.default_rng(2), N, 3.0)
    goals = np.asarray(_integrate(starts, (steer, lengths), r))
    paths, totals = _all_paths(starts, goals, r)
    words = np.arange(48)
    mine = np.asarray(totals)[words, words]
    assert np.isfinite(mine).all(), [rs.WORDS[w] for w in words[~np.isfinite(mine)]]
    assert (mine <= np.abs(lengths[:48]).sum(1) + 1e-12).all()
    ends = _integrate(starts[:48], (paths.steer[words, words], paths.lengths[words, words]), r)
    assert_reaches(starts[:48], goals[:48], ends, r, np.float64)


def test_every_word_is_optimal_somewhere(generic_pairs):
    """Each of the 48 words is a shortest word (first or tied) for some goal."""
    rng = np.random.default_rng(3)
    starts = np.zeros((N, 3))
    hits = np.zeros(48, bool)
    for _ in range(6):
        goals = random_poses(rng, N, 4.0, yaw=np.pi)
        totals = np.asarray(_all_paths(starts, goals, 1.0)[1])
        hits |= (totals <= totals.min(1, keepdims=True) + 1e-9).any(0)
        if hits.all():
            break
    assert hits.all(), [rs.WORDS[w] for w in np.flatnonzero(~hits)]


# ---------------------------------------------------------------------------------------
# optimality


def test_against_ompl_generic(generic_pairs):
    """Never longer than OMPL; where shorter, the path reaches the goal."""
    starts, goals = generic_pairs
    for r in (0.5, 2.0):
        s, g = starts * r, goals * r
        mine = np.asarray(_distance(s, g, r))
        ompl = ompl_distances(s, g, r)
        tol = RS_LENGTH[np.dtype("float64")] * scale_of(s, g, r)[0]
        assert (mine <= ompl + tol).all(), np.max(mine - ompl)
        shorter = mine < ompl - tol
        assert shorter.mean() < 0.01
        p = _shortest(s, g, r)
        assert_reaches(s, g, _integrate(s, (p.steer, p.lengths), r), r, np.float64)
        assert_close(np.abs(np.asarray(p.lengths)).sum(1), mine, rtol=1e-12, atol=1e-12)


def test_against_ompl_and_constructed_upper_bounds(constructed):
    """Goals driven by random 1–5 segment paths: the distance never exceeds the driven length
    nor OMPL's, and the path reaches the goal (OMPL returns longer paths for about 1 % of
    these, up to 2.4x: an arc rounding to -1e-14 rejects its CSC words)."""
    for r, (starts, goals, _, lengths) in constructed.items():
        mine = np.asarray(_distance(starts, goals, r))
        driven = np.abs(lengths).sum(1)
        tol = RS_LENGTH[np.dtype("float64")] * scale_of(starts, goals, r)[0]
        assert (mine <= driven + tol).all(), np.max((mine - driven) / tol)
        ompl = ompl_distances(starts, goals, r)
        assert (mine <= ompl + tol).all(), np.max((mine - ompl) / tol)
        p = _shortest(starts, goals, r)
        assert_reaches(starts, goals, _integrate(starts, (p.steer, p.lengths), r), r, np.float64)


def test_single_segments_are_optimal():
    """One segment (a straight of any length or an arc up to π/2): distance = its length."""
    rng = np.random.default_rng(4)
    for r in R_VALUES:
        starts = random_poses(rng, N, 5.0 * r)
        steer = np.zeros((N, 5), int)
        steer[:, 0] = rng.integers(-1, 2, N)
        mag = rng.choice([1.0, 1e-3, 1e-6, 1e-9], N) * rng.uniform(0, 1, N)
        lengths = np.zeros((N, 5))
        lengths[:, 0] = (
            rng.choice([-1.0, 1.0], N) * r * np.where(steer[:, 0] == 0, mag * 20, mag * math.pi / 2)
        )
        goals = np.asarray(_integrate(starts, (steer, lengths), r))
        mine = np.asarray(_distance(starts, goals, r))
        tol = RS_LENGTH[np.dtype("float64")] * scale_of(starts, goals, r)[0]
        np.testing.assert_array_less(np.abs(mine - np.abs(lengths[:, 0])), tol)


def test_reverse_straights_where_ompl_fails():
    """A pure reverse straight from random poses: OMPL 2.0.1 returns 1 + √2 times its length
    for a few percent of them (e.g. 0.0517 for 0.0214); jaxnav returns the length."""
    rng = np.random.default_rng(5)
    starts = random_poses(rng, N, 5.0)
    ell = -rng.uniform(1e-3, 0.1, N)
    goals = starts + np.column_stack(
        [ell * np.cos(starts[:, 2]), ell * np.sin(starts[:, 2]), np.zeros(N)]
    )
    mine = np.asarray(_distance(starts, goals, 1.0))
    tol = RS_LENGTH[np.dtype("float64")] * scale_of(starts, goals, 1.0)[0]
    np.testing.assert_array_less(np.abs(mine + ell), tol)
    p = _shortest(starts, goals, 1.0)
    assert_reaches(starts, goals, _integrate(starts, (p.steer, p.lengths), 1.0), 1.0, np.float64)
    # The example, kept as a regression case (OMPL: 0.0517).
    start = np.array([-2.0508323796650227, 4.387002646052332, 0.3674878893636082])
    goal = np.array([-2.0708215214362524, 4.379307307376269, 0.3674878893636082])
    assert_close(rs.distance(start, goal, 1.0), 0.02141924429314982, rtol=1e-12)


# ---------------------------------------------------------------------------------------
# degenerate goals


def _cases():
    r = 1.0
    z = np.zeros(3)
    cases = [  # (start, goal, r, expected distance or None)
        (z, z, r, 0.0),
        (np.array([1.0, -2.0, 3 * np.pi]), np.array([1.0, -2.0, -np.pi]), r, 0.0),
        (np.array([3.0, 4.0, 0.7]), np.array([3.0, 4.0, 0.7 + 4 * np.pi]), r, 0.0),
        (z, np.array([2.5, 0.0, 0.0]), r, 2.5),
        (z, np.array([-2.5, 0.0, 0.0]), r, 2.5),
        (z, np.array([1e-9, 0.0, 0.0]), r, 1e-9),
        (z, np.array([-1e-9, 0.0, 0.0]), r, 1e-9),
        (z, np.array([1e4, 0.0, 0.0]), r, 1e4),
        (z, np.array([-1e4, 0.0, 2 * np.pi]), r, 1e4),
        (z, np.array([0.0, 2.0, np.pi]), r, np.pi),  # L+ π, yaw difference exactly π
        (z, np.array([0.0, 2.0, -np.pi]), r, np.pi),
        (z, np.array([0.0, 2.0, 3 * np.pi]), r, np.pi),
        (z, np.array([0.0, -2.0, np.pi]), r, np.pi),  # R+ π
        (z, np.array([np.sin(0.5), 1 - np.cos(0.5), 0.5]), r, 0.5),  # L+ 0.5
        (z, np.array([-np.sin(0.5), 1 - np.cos(0.5), -0.5]), r, 0.5),  # L- 0.5
        (z, np.array([np.sin(1e-9), 1 - np.cos(1e-9), 1e-9]), r, 1e-9),
        (np.array([5.0, 5.0, np.pi]), np.array([5.0 - 1e-9, 5.0, np.pi]), r, 1e-9),
        (z, np.array([0.0, 0.0, np.pi]), r, None),  # rotations in place
        (z, np.array([0.0, 0.0, -np.pi]), r, None),
        (z, np.array([0.0, 0.0, np.pi / 2]), r, None),
        (z, np.array([0.0, 0.0, 1e-6]), r, None),
        (z, np.array([0.0, 1e-6, 0.0]), r, None),  # sideways shift
        (z, np.array([0.0, 2.0, 0.0]), r, None),
        (z, np.array([4.0, 0.0, np.pi]), r, None),
    ]
    scaled = []
    for r2 in (0.01, 100.0):  # the same cases at other turning radii (scaled)
        for s, g, _, d in cases:
            f = np.array([r2, r2, 1.0])
            scaled.append((s * f, g * f, r2, None if d is None else d * r2))
    return cases + scaled


def test_degenerate_goals():
    """Start = goal, pure straights and arcs, yaw differences of exactly ±π and wrapped
    forms, rotations in place, sideways shifts, 1e-9 and 1e4 distances, r = 0.01 … 100."""
    cases = _cases()
    for r in sorted({c[2] for c in cases}):
        mine = [c for c in cases if c[2] == r]
        starts, goals = np.zeros((N, 3)), np.zeros((N, 3))
        starts[: len(mine)] = [c[0] for c in mine]
        goals[: len(mine)] = [c[1] for c in mine]
        n = len(mine)
        d = np.asarray(_distance(starts, goals, r))[:n]
        p = _shortest(starts, goals, r)
        paths, totals = _all_paths(starts, goals, r)
        assert np.isfinite(d).all() and not np.isnan(np.asarray(paths.lengths)).any()
        assert_close(np.asarray(totals)[:n].min(1), d, rtol=1e-12, atol=1e-15)
        assert_close(np.abs(np.asarray(p.lengths)[:n]).sum(1), d, rtol=1e-12, atol=1e-15)
        ends = _integrate(starts, (p.steer, p.lengths), r)
        assert_reaches(starts, goals, ends, r, np.float64)
        ompl = ompl_distances(starts[:n], goals[:n], r)
        scale = scale_of(starts[:n], goals[:n], r)[0]
        assert (d <= ompl + RS_LENGTH[np.dtype("float64")] * scale).all(), np.max(d - ompl)
        for i, (_, _, _, expected) in enumerate(mine):
            if expected is not None:
                assert_close(d[i], expected, rtol=1e-9, atol=1e-13 * scale[i])


def test_near_zero_arcs_do_not_reject_words():
    """Goals whose optimum has an arc of ±1e-14 r (a rounding-level arc): same distance as
    with the arc set to 0, within rounding."""
    rng = np.random.default_rng(6)
    starts = random_poses(rng, N, 5.0)
    steer = np.tile([1, 0, -1, 0, 0], (N, 1))
    steer[:, 2] = rng.choice([-1, 1], N)
    lengths = np.column_stack(
        [
            rng.choice([-1e-14, 0.0, 1e-14], N),
            rng.uniform(-2, 2, N),
            rng.uniform(-1, 1, N),
            np.zeros(N),
            np.zeros(N),
        ]
    )
    goals = np.asarray(_integrate(starts, (steer, lengths), 1.0))
    mine = np.asarray(_distance(starts, goals, 1.0))
    tol = RS_LENGTH[np.dtype("float64")] * scale_of(starts, goals, 1.0)[0]
    assert (mine <= np.abs(lengths).sum(1) + tol).all()


# ---------------------------------------------------------------------------------------
# invariants


def test_symmetry_and_rigid_motion(generic_pairs):
    starts, goals = generic_pairs
    d = np.asarray(_distance(starts, goals, 1.0))
    tol = RS_LENGTH[np.dtype("float64")] * scale_of(starts, goals, 1.0)[0]
    np.testing.assert_array_less(np.abs(np.asarray(_distance(goals, starts, 1.0)) - d), tol)
    rng = np.random.default_rng(7)
    a, t = rng.uniform(-np.pi, np.pi), rng.uniform(-20, 20, 2)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])

    def move(p):
        return np.column_stack(
            [p[:, :2] @ rot.T + t, p[:, 2] + a + 2 * np.pi * rng.integers(-3, 4, len(p))]
        )

    moved = np.asarray(_distance(move(starts), move(goals), 1.0))
    np.testing.assert_array_less(np.abs(moved - d), 4 * tol)
    scaled = np.asarray(_distance(starts * [3.0, 3.0, 1.0], goals * [3.0, 3.0, 1.0], 3.0))
    np.testing.assert_array_less(np.abs(scaled - 3 * d), 4 * tol)


def test_sub_paths_of_optimal_paths_are_optimal(generic_pairs):
    starts, goals = generic_pairs
    p = _shortest(starts, goals, 1.0)
    total = np.abs(np.asarray(p.lengths)).sum(1)
    frac = np.random.default_rng(8).uniform(0, 1, N)
    mids = np.asarray(
        jax.vmap(rs.pose_at, (0, 0, None, 0))(starts, (p.steer, p.lengths), 1.0, frac * total)
    )
    first = np.asarray(_distance(starts, mids, 1.0))
    second = np.asarray(_distance(mids, goals, 1.0))
    tol = 10 * RS_LENGTH[np.dtype("float64")] * scale_of(starts, goals, 1.0)[0]
    np.testing.assert_array_less(np.abs(first - frac * total), tol)
    np.testing.assert_array_less(np.abs(second - (1 - frac) * total), tol)


def test_continuity_under_tiny_goal_perturbations(generic_pairs):
    """A 1e-9 perturbation of a generic goal changes the distance by at most ~1e-9 times a
    modest Lipschitz factor (the optimal word may switch there; the distance is continuous)."""
    starts, goals = generic_pairs
    d = np.asarray(_distance(starts, goals, 1.0))
    rng = np.random.default_rng(9)
    for _ in range(2):
        delta = rng.normal(size=goals.shape)
        delta *= 1e-9 / np.linalg.norm(delta, axis=1, keepdims=True)
        moved = np.asarray(_distance(starts, goals + delta, 1.0))
        assert np.max(np.abs(moved - d)) <= 1e-7


@given(
    st.lists(st.floats(-4, 4), min_size=3, max_size=3),
    st.floats(0.05, 20.0),
    st.integers(-3, 3),
)
def test_hypothesis_pairs(goal, r, turns):
    """Random single pairs (one eager call each, compiled once): closure, total = Σ|ℓ|,
    wrap and scale invariance."""
    start = np.array([0.3, -0.2, 0.1])
    goal = np.array(goal) * [r, r, 1.0]
    p = rs.shortest(start, goal, r)
    d = float(rs.distance(start, goal, r))
    assert_reaches(start, goal, rs.integrate(start, p, r), r, np.float64)
    assert_close(np.abs(np.asarray(p.lengths)).sum(), d, rtol=1e-12, atol=1e-14)
    wrapped = goal + np.array([0.0, 0.0, 2 * np.pi * turns])
    assert_close(float(rs.distance(start, wrapped, r)), d, rtol=1e-11, atol=1e-12 * r)


# ---------------------------------------------------------------------------------------
# float32


def test_float32_against_float64(generic_pairs):
    """Relative error of the float32 distance ≤ 1e-4 on generic goals (the float64 reference
    is evaluated at the float32-rounded poses)."""
    starts, goals = (a.astype(np.float32) for a in generic_pairs)
    d32 = np.asarray(_distance(starts, goals, np.float32(1.0)))
    assert d32.dtype == np.float32
    d64 = np.asarray(_distance(starts.astype(np.float64), goals.astype(np.float64), 1.0))
    assert_close(d32, d64, dtype=np.float32, **RS_FLOAT32)
    paths, totals = _all_paths(starts, goals, np.float32(1.0))  # compiled for float32 above
    w = np.argmin(np.asarray(totals), axis=1)
    assert_close(np.asarray(totals)[np.arange(N), w], d32, dtype=np.float32, **RS_FLOAT32)
    best = (np.asarray(paths.steer)[np.arange(N), w], np.asarray(paths.lengths)[np.arange(N), w])
    assert best[1].dtype == np.float32
    end = _integrate(starts, best, np.float32(1.0))
    assert_reaches(starts, goals, end, 1.0, np.float32)


# ---------------------------------------------------------------------------------------
# following a path: integrate, pose_at, sample, controls


def test_integrate_matches_numpy_reference():
    rng = np.random.default_rng(10)
    for segments in (1, 5, 6):
        for _ in range(20):
            r = float(rng.choice(R_VALUES))
            start = random_poses(rng, 1, 5 * r)[0]
            steer = rng.integers(-1, 2, segments)
            lengths = rng.uniform(-3, 3, segments) * r
            end = rs.integrate(start, (steer, lengths), r)
            ref = numpy_integrate(start, steer, lengths, r)
            assert_close(end, ref, rtol=1e-12, atol=1e-12 * (r + 5 * r))


def test_pose_at_and_sample():
    start = np.array([1.0, 2.0, 0.3])
    path = rs.Path(
        jnp.array([1, 0, -1, 1, 0, -1]), jnp.array([0.7, -1.0, 0.0, 2.0, 0.5, -0.3]), jnp.int32(0)
    )
    total = float(rs.length(path))
    assert_close(total, 4.5)
    xs = np.asarray(rs.sample(start, path, 0.8, 10))
    assert xs.shape == (10, 3)
    assert_close(xs[0], start)
    assert_close(xs[-1], rs.integrate(start, path, 0.8))
    assert_close(rs.pose_at(start, path, 0.8, 0.7), rs.integrate(start, ([1], [0.7]), 0.8))
    assert_close(rs.pose_at(start, path, 0.8, -1.0), start)
    assert_close(rs.pose_at(start, path, 0.8, 99.0), xs[-1])
    assert_close(np.asarray(rs.sample(start, path, 0.8, 1)), start[None])
    steps = np.linalg.norm(np.diff(xs[:, :2], axis=0), axis=1)
    assert (steps <= total / 9 + 1e-12).all()  # chords of equal arc lengths


def _planner_like_paths(rng, n):
    """6-segment paths like the planner's: an extra first arc, then a shortest RS path."""
    starts = random_poses(rng, n, 3.0)
    goals = random_poses(rng, n, 3.0)
    tails = _shortest(starts, goals, 1.0)
    first_steer = rng.integers(-1, 2, n)
    first = rng.choice([-1.0, 1.0], n) * rng.uniform(0, 1.5, n)
    steer = np.column_stack([first_steer, np.asarray(tails.steer)])
    lengths = np.column_stack([first, np.asarray(tails.lengths)])
    return starts, steer, lengths


_HORIZON, _R, _V_MAX = 24, 0.8, 1.5


def _rollout_vs_pose_at(start, k, ell, dt):
    from jaxnav import belief

    us = rs.controls((k, ell), _R, _V_MAX, dt, _HORIZON)
    b = belief.Belief(start, 0.01 * jnp.eye(3, dtype=start.dtype))
    means = belief.rollout(b, us, dt, jnp.zeros((2, 2), start.dtype)).mean
    total = jnp.sum(jnp.abs(ell))
    s = jnp.minimum((jnp.arange(_HORIZON) + 1.0) * dt * _V_MAX, total)
    expect = jax.vmap(lambda si: rs.pose_at(start, (k, ell), _R, si))(s)
    return means, expect, us


_rollout_check = jax.jit(jax.vmap(_rollout_vs_pose_at, (0, 0, 0, None)))


def test_controls_exact_through_belief_rollout():
    """The zero-noise belief rollout of ``controls`` lands where ``pose_at`` says at every
    step boundary, to 1e-9 in float64, for any dt: segment ends inside steps and exactly on
    them (lengths that are multiples of dt·v_max)."""
    pytest.importorskip("jaxnav.belief")
    rng = np.random.default_rng(11)
    starts, steer, lengths = _planner_like_paths(rng, 256)
    for dt in (0.25, 0.37, 1.0 / 3.0, 1.0):
        ell = lengths * _R
        ell[:64, :3] = np.round(ell[:64, :3] / (dt * _V_MAX)) * (dt * _V_MAX)  # on boundaries
        means, expect, us = (np.asarray(a) for a in _rollout_check(starts, steer, ell, dt))
        np.testing.assert_allclose(means[..., :2], expect[..., :2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(wrap(means[..., 2] - expect[..., 2]), 0, atol=1e-9)
        _check_controls(us, steer, ell, _R, _V_MAX)


def _check_controls(us, steer, lengths, r, v_max):
    v, w, f = us[..., 0], us[..., 1], us[..., 2]
    assert (f >= 0).all() and (f <= 1).all()
    assert_close(f.sum(-1), 1.0, rtol=0, atol=1e-12)
    assert (v[..., -1] == 0).all() and (w[..., -1] == 0).all()  # the idle piece
    sign = np.sign(lengths)[:, None, :]
    assert_close(v[..., :-1], np.broadcast_to(sign * v_max, v[..., :-1].shape))
    assert_close(
        w[..., :-1], np.broadcast_to(steer[:, None, :] * sign * v_max / r, w[..., :-1].shape)
    )


_controls = jax.jit(jax.vmap(rs.controls, (0, None, None, None, None)), static_argnums=4)


def test_controls_exact_own_composition():
    """Self-contained composition check (no jaxnav.belief): driving the pieces with a
    closed-form constant-twist step in NumPy reproduces the path at every step boundary;
    an L- piece has v < 0 and ω < 0."""
    rng = np.random.default_rng(12)
    n, horizon, r, v_max, dt = 32, 20, 1.3, 0.9, 0.3
    starts, steer, lengths = _planner_like_paths(rng, n)
    us = np.asarray(_controls((steer, lengths), r, v_max, dt, horizon))
    _check_controls(us, steer, lengths, r, v_max)
    for i in range(n):
        x = starts[i].copy()
        before = np.concatenate([[0.0], np.cumsum(np.abs(lengths[i]))])
        for k in range(horizon):
            for v, w, f in us[i, k]:
                x = _arc(x, v, w, f * dt)
            s = min((k + 1) * dt * v_max, before[-1])
            part = np.clip(s - before[:-1], 0, np.abs(lengths[i])) * np.sign(lengths[i])
            expect = numpy_integrate(starts[i], steer[i], part, r)
            assert_close(x[:2], expect[:2], rtol=0, atol=1e-9)
            assert abs(wrap(x[2] - expect[2])) <= 1e-9
    one = np.asarray(rs.controls(([1], [-0.5]), r, v_max, dt, 4))
    assert one[0, 0, 0] < 0 and one[0, 0, 1] < 0


def _arc(x, v, w, tau):
    """Constant-twist step (v, ω) for tau seconds, closed form (chord of the arc)."""
    h = 0.5 * w * tau
    chord = v * tau * np.sinc(h / np.pi)
    return np.array(
        [x[0] + chord * np.cos(x[2] + h), x[1] + chord * np.sin(x[2] + h), x[2] + 2 * h]
    )


def test_controls_shapes_and_edges():
    us = rs.controls(([1, 0, -1], [0.5, -1.0, 0.0]), 1.0, 2.0, 0.25, 8)
    assert us.shape == (8, 4, 3)
    f = np.asarray(us[..., 2])
    assert_close(f[0], [1.0, 0.0, 0.0, 0.0])  # 0.5 m at 2 m/s: exactly one step
    assert_close(f[1], [0.0, 1.0, 0.0, 0.0])
    assert_close(f[3], [0.0, 0.0, 0.0, 1.0])  # finished: idle
    us1 = rs.controls(([1], [0.1]), 1.0, 1.0, 1.0, 1)
    assert_close(np.asarray(us1[0, :, 2]), [0.1, 0.9])


# ---------------------------------------------------------------------------------------
# batching, compilation, dtypes, gradients, validation


def test_vmap_equals_loop(generic_pairs):
    starts, goals = (a[:8] for a in generic_pairs)
    batched = _shortest(np.resize(starts, (N, 3)), np.resize(goals, (N, 3)), 1.0)
    dist = _distance(np.resize(starts, (N, 3)), np.resize(goals, (N, 3)), 1.0)
    for i in range(8):
        one = rs.shortest(starts[i], goals[i], 1.0)
        assert int(one.word) == int(batched.word[i])
        assert_close(one.lengths, batched.lengths[i], rtol=1e-12, atol=1e-13)
        assert_close(rs.distance(starts[i], goals[i], 1.0), dist[i], rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_words_and_shortest_is_all_paths_and_shortest_bit_for_bit(dtype):
    """One evaluation over B + 1 starts gives what the two functions give apart, exactly:
    random starts and the degenerate ones (the goal itself, its heading ± π, 1e-9 away)."""
    rng = np.random.default_rng(21)
    for start, goal, r, _ in _cases()[::3]:
        others = np.concatenate(
            [
                random_poses(rng, 12, 3.0 * r),
                goal[None] + np.array([[0, 0, 0], [0, 0, np.pi], [0, 0, -np.pi], [1e-9, 0, 0]]),
                start[None],
            ]
        ).astype(dtype)
        start, goal = start.astype(dtype), goal.astype(dtype)
        (paths, totals), best = rs.words_and_shortest(start, others, goal, dtype(r))
        want_paths, want_totals = rs.all_paths(start, goal, dtype(r))
        want = jax.vmap(lambda p, g=goal, r=r: rs.shortest(p, g, dtype(r)))(others)
        for got, expected in [(paths, want_paths), (totals, want_totals), (best, want)]:
            for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(expected), strict=True):
                assert a.dtype == b.dtype and np.array_equal(a, b), (start, goal, r)


def test_words_and_shortest_refuses_bad_others():
    for others, what in [
        (np.zeros(3), "have 2 dimension(s)"),
        (np.zeros((0, 3)), "have shape (B, 3) with B >= 1, got (0, 3)"),
        (np.zeros((2, 2)), "have shape (B, 3) with B >= 1, got (2, 2)"),
    ]:
        with pytest.raises(ValueError, match=re.escape(f"others must {what}")):
            rs.words_and_shortest(np.zeros(3), others, np.ones(3), 1.0)
    with pytest.raises(ValueError, match="turning_radius too small"):  # an end far away
        rs.words_and_shortest(np.zeros(3), np.array([[1e160, 0.0, 0.0]]), np.ones(3), 1.0)


def test_compiles_once():
    """Second calls with new values (and a new Python float radius) compile nothing."""
    starts = jnp.zeros((N, 3))
    goals = jnp.asarray(random_poses(np.random.default_rng(13), N, 2.0))
    _distance(starts, goals, 1.0)
    size = _distance._cache_size()
    _distance(starts + 1.0, goals, 2.5)
    assert _distance._cache_size() == size
    # each public function: warm up once, then new values of the same types compile nothing
    calls = [
        (rs.distance, rs.distance_jit),
        (rs.shortest, rs.shortest_jit),
        (rs.all_paths, rs.all_paths_jit),
    ]
    for public, jitted in calls:
        public(np.zeros(3), np.ones(3), 1.0)
        size = jitted._cache_size()
        public(np.ones(3), np.zeros(3), 3.0)
        assert jitted._cache_size() == size, public.__name__


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_dtypes_are_kept(dtype):
    """Every function returns the dtype of the poses / lengths it is given (traced by
    eval_shape: nothing compiles; the values are checked in the float32 tests)."""
    start, goal = jnp.zeros(3, dtype), jnp.array([1.0, 2.0, 3.0], dtype)
    lengths = jnp.ones(6, dtype)
    steer = jnp.array([1, 0, -1, 1, 0, -1])
    shapes = [
        jax.eval_shape(rs.distance, start, goal, 1.0),
        *jax.eval_shape(rs.all_paths, start, goal, 1.0),
        jax.eval_shape(rs.shortest, start, goal, dtype(1.0)),
        jax.eval_shape(lambda s, ell: rs.integrate(s, (steer, ell), 1.0), start, lengths),
        jax.eval_shape(lambda s, ell: rs.pose_at(s, (steer, ell), 1.0, 0.5), start, lengths),
        jax.eval_shape(lambda s, ell: rs.sample(s, (steer, ell), 1.0, 5), start, lengths),
        jax.eval_shape(lambda ell: rs.controls((steer, ell), 1.0, 1.0, 0.5, 4), lengths),
        jax.eval_shape(lambda ell: rs.length((steer, ell)), lengths),
    ]
    leaves = jax.tree_util.tree_leaves(shapes)
    floats = [x.dtype for x in leaves if jnp.issubdtype(x.dtype, jnp.floating)]
    ints = [x.dtype for x in leaves if not jnp.issubdtype(x.dtype, jnp.floating)]
    assert all(d == dtype for d in floats), floats
    assert all(d == jnp.int32 for d in ints), ints


_grad = jax.jit(jax.vmap(jax.grad(rs.distance, argnums=(0, 1, 2)), (0, 0, None)))
_jvp_lengths = jax.jit(
    jax.vmap(lambda s, g, t: jax.jvp(lambda gg: rs.shortest(s, gg, 1.0).lengths, (g,), (t,)))
)


def test_gradients_finite_and_match_finite_differences(generic_pairs):
    """Derivatives (implicit function theorem on the optimal word) against central finite
    differences on generic pairs; finite (0 where undefined) at degenerate goals."""
    starts, goals = (a.copy() for a in generic_pairs)
    degenerate = [
        np.zeros(3),
        [1.0, 0, 0],
        [-1.0, 0, 0],
        [0, 2.0, np.pi],
        [0, 0, np.pi],
        [1e-9, 0, 0],
        [0, 1e-6, 0],
        [np.sin(0.5), 1 - np.cos(0.5), 0.5],
    ]
    starts[: len(degenerate)] = 0.0
    goals[: len(degenerate)] = degenerate
    generic = slice(len(degenerate), None)
    gs, gg, gr = (np.asarray(a) for a in _grad(starts, goals, 1.0))
    assert np.isfinite(gs).all() and np.isfinite(gg).all() and np.isfinite(gr).all()
    assert_close(gg[1], [1.0, 0.0, 0.0], rtol=0, atol=1e-9)  # a straight: ∂d/∂x = 1
    assert_close(gs[1], [-1.0, 0.0, 0.0], rtol=0, atol=1e-9)
    # the lengths of shortest: tangents against central differences along a direction
    t = np.random.default_rng(14).normal(size=goals.shape)
    _, d_lengths = (np.asarray(a) for a in _jvp_lengths(starts, goals, t))
    assert np.isfinite(d_lengths).all()
    h = 1e-6
    up = np.asarray(_shortest(starts, goals + h * t, 1.0).lengths)
    down = np.asarray(_shortest(starts, goals - h * t, 1.0).lengths)
    same = np.asarray(_shortest(starts, goals + h * t, 1.0).word) == np.asarray(
        _shortest(starts, goals - h * t, 1.0).word
    )
    fd = (up - down) / (2 * h)
    ok = (np.abs(fd - d_lengths) <= 1e-5 * (1 + np.abs(fd))).all(1)
    assert ok[generic][same[generic]].mean() > 0.99
    d0 = np.asarray(_distance(starts, goals, 1.0))
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        fd = (
            np.asarray(_distance(starts, goals + e, 1.0))
            - np.asarray(_distance(starts, goals - e, 1.0))
        ) / (2 * h)
        close = np.abs(fd - gg[:, i]) <= 1e-5 * (1 + np.abs(fd))
        assert close[generic].mean() > 0.99  # an optimal word switching within h: a few
        fs = (
            np.asarray(_distance(starts + e, goals, 1.0))
            - np.asarray(_distance(starts - e, goals, 1.0))
        ) / (2 * h)
        assert (np.abs(fs - gs[:, i]) <= 1e-5 * (1 + np.abs(fs)))[generic].mean() > 0.99
    # d is homogeneous of degree 1 in (positions, r): Euler's identity for the gradient
    euler = gr + (gs[:, :2] * starts[:, :2]).sum(1) + (gg[:, :2] * goals[:, :2]).sum(1)
    assert_close(euler[generic], d0[generic], rtol=1e-8, atol=1e-8)


def test_traced_inputs_skip_validation():
    """Bad concrete input is refused (tests/test_bad_input.py); traced input is not checked."""
    z, g = np.zeros(3), np.ones(3)
    # traced inputs skip validation and stay jit-safe
    assert np.isfinite(jax.jit(rs.distance)(z, g, 1.0))


def test_materialised_keeps_every_value_and_is_stored_even_with_a_literal_radius():
    """The division by a runtime 1 is the identity, bit for bit (signed zeros, infinities,
    NaN, booleans), and it survives XLA's constant folding when the radius is a literal:
    the compiled program still divides, so the prepared values are stored once."""
    from jaxnav.reeds_shepp._formulas import materialised, prepare

    x = jnp.array([0.0, -0.0, 1.5, -2.5e-300, jnp.inf, -jnp.inf, jnp.nan])
    flags = jnp.array([True, False])
    y, f = jax.jit(materialised)((x, flags))
    np.testing.assert_array_equal(np.asarray(y), np.asarray(x))
    np.testing.assert_array_equal(np.signbit(np.asarray(y)), np.signbit(np.asarray(x)))
    assert f.dtype == bool and f.tolist() == [True, False]
    goal = jnp.array([1.0, 2.0, 0.5])
    hlo = jax.jit(lambda s: materialised(prepare(s, goal, 1.0))).lower(jnp.zeros(3)).compile()
    assert " divide(" in hlo.as_text()
