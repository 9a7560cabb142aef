"""jaxnav benchmarks: every speed claim of the project, as ratios against a baseline run in
the same process (the machine is shared and noisy, so absolute figures drift; ratios hold).

Usage::

    python experiments/bench.py                 # every section
    python experiments/bench.py belief          # one or more named sections
    python experiments/bench.py plan --markdown bench.md   # the table as Markdown too

Every section prints its details and adds rows to one table (:func:`report`), printed at
the end as Markdown with the machine and the versions (and written to ``--markdown``).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable

import jax

# float64 rows need x64; float32 inputs stay float32 (every contract function keeps dtypes).
jax.config.update("jax_enable_x64", True)


def median_seconds(fn: Callable[[], object], repeats: int = 5) -> float:
    """Median wall time of ``fn()`` over ``repeats`` runs, blocking on JAX results."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def compile_seconds(jitted, *args) -> float:
    """Seconds to lower and compile ``jitted`` for ``args`` (no execution)."""
    t0 = time.perf_counter()
    jitted.lower(*args).compile()
    return time.perf_counter() - t0


SECTIONS: dict[str, Callable[[], None]] = {}
ROWS: list[tuple[str, str, str, str, str]] = []


def report(section: str, what: str, value: str, baseline: str = "–", ratio: str = "–") -> None:
    """One row of the performance table: what was timed, jaxnav's figure, the baseline's
    figure in the same run, and the ratio (with its target where there is one)."""
    ROWS.append((section, what, value, baseline, ratio))


def markdown_table() -> str:
    """The rows so far as a Markdown table, headed by the machine and the versions."""
    import numpy as np

    lines = [
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs;"
        f" Python {platform.python_version()}, JAX {jax.__version__}, NumPy {np.__version__};"
        f" devices {[str(d) for d in jax.devices()]}.",
        "",
        "| section | what | jaxnav | baseline in the same run | ratio |",
        "| --- | --- | --- | --- | --- |",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in ROWS]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------
# compile: how long a user waits before the first result, and the run time beside it


def bench_compile(poses: int = 1024, max_steps: int = 30, repeats: int = 5) -> None:
    """Compile seconds (lowering included) of the programs a user waits for, float32:
    ``rs.shortest`` vmapped over ``poses`` poses, the default ``plan`` on ``paper-fig4a``,
    and ``simulate`` at the default config; beside each its run time, which a smaller
    program must not make slower."""
    import jax.numpy as jnp

    import jaxnav
    from jaxnav import closed_loop, planner
    from jaxnav import reeds_shepp as rs

    starts = jax.random.uniform(jax.random.key(0), (poses, 3), jnp.float32, -5, 5)
    goal = jnp.array([1.0, 2.0, 0.5], jnp.float32)
    shortest = jax.jit(jax.vmap(lambda p: rs.shortest(p, goal, 1.0)))
    t_c = compile_seconds(shortest, starts)
    t_r = median_seconds(lambda: shortest(starts), repeats)
    print(f"rs.shortest x{poses}: compile {t_c:.2f} s (target ≤ 1.5 s), run {t_r * 1e3:.2f} ms")
    report(
        "compile",
        f"`rs.shortest` vmapped over {poses:,} poses, float32",
        f"{t_c:.1f} s (run {t_r * 1e3:.1f} ms)",
        ratio="target ≤ 1.5 s",
    )

    s = jaxnav.scenarios.load("paper-fig4a").astype(jnp.float32)
    config = jaxnav.PlannerConfig()
    args = planner.decision._boundary(s.belief, s, config)
    t_c = compile_seconds(planner.decision._plan_jit, *args)
    jaxnav.plan(s.belief, s, config)
    t_r = median_seconds(lambda: jaxnav.plan(s.belief, s, config), repeats)
    print(f"plan (default): compile {t_c:.2f} s (target ≤ 4 s), run {t_r * 1e3:.1f} ms")
    report(
        "compile",
        "default `plan`, paper-fig4a, float32",
        f"{t_c:.1f} s (run {t_r * 1e3:.1f} ms)",
        ratio="target ≤ 4 s",
    )

    table = planner.resolve_table(s, config, None, jnp.float32)
    key = jax.random.key(0)
    t_c = compile_seconds(
        closed_loop._simulate_jit,
        *(key, s.traced(), config, max_steps, True, table),
        closed_loop._history_size(max_steps),
    )
    jaxnav.simulate(key, s, config, max_steps=max_steps)
    t_r = median_seconds(lambda: jaxnav.simulate(key, s, config, max_steps=max_steps), repeats)
    print(
        f"simulate (default, {max_steps} steps): compile {t_c:.2f} s (target ≤ 8 s),"
        f" run {t_r:.2f} s"
    )
    report(
        "compile",
        f"`simulate`, default config, {max_steps} steps, float32",
        f"{t_c:.1f} s (run {t_r:.2f} s)",
        ratio="target ≤ 8 s",
    )
    _bench_suite_flags(repeats)


_CHILD_PLAN = """
import json, statistics, time, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)  # as in this process
import jaxnav
from jaxnav import planner
s = jaxnav.scenarios.load("paper-fig4a").astype(jnp.float32)
args = planner.decision._boundary(s.belief, s, jaxnav.PlannerConfig())
t0 = time.perf_counter()
plan = planner.decision._plan_jit.lower(*args).compile()
compile_s = time.perf_counter() - t0
times = []
for _ in range({repeats}):
    t0 = time.perf_counter()
    jax.block_until_ready(plan(*args))
    times.append(time.perf_counter() - t0)
print(json.dumps([compile_s, statistics.median(times)]))
"""


def _bench_suite_flags(repeats: int, pairs: int = 2) -> None:
    """The default ``plan``'s compile and run time with the test suite's XLA flags
    (``tests/xla_flags.py``) against XLA's defaults, each in fresh processes with no
    compilation cache, alternating (the faster of ``pairs`` runs each)."""
    import json
    import subprocess
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
    from xla_flags import with_suite_flags

    drop = ("JAX_COMPILATION_CACHE", "XLA_FLAGS")  # no cache; XLA's defaults, then the suite's
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    env["JAXNAV_CACHE_DIR"] = "off"
    runs: dict[str, list[list[float]]] = {"": [], with_suite_flags(""): []}
    script = _CHILD_PLAN.format(repeats=repeats + 10)
    for _ in range(pairs):
        for flags, got in runs.items():
            out = subprocess.run(
                [sys.executable, "-c", script],
                env={**env, "XLA_FLAGS": flags},
                check=True,
                capture_output=True,
                text=True,
            )
            got.append(json.loads(out.stdout.splitlines()[-1]))
    (c_base, r_base), (c_suite, r_suite) = (
        (min(c for c, _ in got), min(r for _, r in got)) for got in runs.values()
    )
    print(
        f"plan with the suite's XLA flags: compile {c_suite:.2f} s, run {r_suite * 1e3:.1f} ms;"
        f" XLA's defaults: {c_base:.2f} s, {r_base * 1e3:.1f} ms"
    )
    report(
        "compile",
        "default `plan` with the test suite's XLA flags (`tests/xla_flags.py`), float32",
        f"{c_suite:.1f} s (run {r_suite * 1e3:.1f} ms)",
        f"XLA's defaults: {c_base:.1f} s (run {r_base * 1e3:.1f} ms)",
        f"compiles {c_base / c_suite:.2f}× as fast, runs {r_suite / r_base:.2f}× as long",
    )


SECTIONS["compile"] = bench_compile


def random_maps(count: int, obstacles: int = 16, seed: int = 0):
    """``count`` random float32 worlds of ``obstacles`` disks each: the goal 4 to 9 m away in
    any direction, any start and goal heading, the disks in the box round them (none within
    0.9 m of start or goal), one noise level per world between 0.03 and 0.2."""
    import jax.numpy as jnp
    import numpy as np

    import jaxnav

    rng = np.random.default_rng(seed)
    worlds = []
    for _ in range(count):
        d, a = rng.uniform(4, 9), rng.uniform(-np.pi, np.pi)
        start = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        goal = np.array([d * np.cos(a), d * np.sin(a), rng.uniform(-np.pi, np.pi)])
        lo, hi = np.minimum(start[:2], goal[:2]) - 1.5, np.maximum(start[:2], goal[:2]) + 1.5
        points, radii = [], []
        while len(points) < obstacles:
            p, r = rng.uniform(lo, hi), rng.uniform(0.15, 0.5)
            if min(np.hypot(*(p - start[:2])), np.hypot(*(p - goal[:2]))) > r + 0.9:
                points.append(p)
                radii.append(r)
        sd = rng.uniform(0.03, 0.2)
        stds = dict(start_std=[sd, sd, sd / 2], actuator_std=[sd, sd], sensor_std=[sd, sd, sd / 2])
        worlds.append(
            jaxnav.scenarios.make_scenario(
                start, goal, obstacles=points, obstacle_radii=radii, dtype=jnp.float32, **stds
            )
        )
    return worlds


def bench_maps(count: int = 12, shapes_of: int = 40) -> None:
    """Programs compiled, and seconds, for the first default decision on each of ``count``
    random maps of one obstacle count: the lattice's sides rounded up to multiples of 16
    points (maps of about the same size share a table shape, so a program) against sides
    of exactly the map's points (a program per map); and the table shapes of ``shapes_of``
    such maps (no build). Run it with ``JAXNAV_CACHE_DIR=off`` (as the compile section), so
    that both compile afresh."""
    import jaxnav
    from jaxnav import costtogo as ctg
    from jaxnav import planner

    config = jaxnav.PlannerConfig()
    step = ctg._SHAPE_STEP
    figures = {}
    for label, shape_step in (("exact sides", 1), ("rounded", step)):
        ctg._SHAPE_STEP = shape_step
        lattice = ctg.Lattice()
        shapes = set()
        for w in random_maps(shapes_of, seed=1):
            extent = ctg._extent(w, lattice)
            shapes.add(ctg._grid(extent, ctg._cell_size(extent, lattice))[1])
        jax.clear_caches()
        t0 = time.perf_counter()
        for w in random_maps(count):
            jax.block_until_ready(jaxnav.plan(w.belief, w, config, table=ctg.build(w)))
        seconds = time.perf_counter() - t0
        programs = planner.decision._plan_jit._cache_size()
        figures[label] = (programs, seconds, len(shapes))
        print(
            f"{label:>11}: {count} maps, {programs} plan programs, {seconds:.0f} s;"
            f" {shapes_of} maps, {len(shapes)} table shapes"
        )
    ctg._SHAPE_STEP = step
    (p0, t0, n0), (p1, t1, n1) = figures["exact sides"], figures["rounded"]
    report(
        "maps",
        f"first default decision on each of {count} random maps (16 obstacles), float32;"
        f" table shapes of {shapes_of} more",
        f"{p1} programs, {t1:.0f} s; {n1} shapes",
        f"sides not rounded: {p0} programs, {t0:.0f} s; {n0} shapes",
        f"{t0 / t1:.1f}× faster",
    )


SECTIONS["maps"] = bench_maps


# ---------------------------------------------------------------------------------------
# belief: batched N-step belief rollout (paper eq. 12), against NumPy in the same run


def bench_belief(n_candidates: int = 49_152, horizon: int = 10, repeats: int = 7) -> None:
    """Million belief-steps per second (candidates × horizon / time) of a batched rollout,
    jaxnav (jit of vmap of ``belief.rollout``) against two NumPy versions of the same maths,
    vectorised over candidates: the paper's matrices with batched matmuls (what NumPy code
    looks like), and jaxnav's closed form on (B,) arrays (the strongest NumPy version)."""
    import jax.numpy as jnp
    import numpy as np

    from jaxnav import belief
    from jaxnav.belief import Belief

    upper = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

    def sinc_parts(h):  # sin h / h and its derivative, series near 0 (as jaxnav.dynamics)
        small = np.abs(h) < 0.1
        hs = np.where(small, 1.0, h).astype(h.dtype)
        sh, ch = np.sin(hs), np.cos(hs)
        h2 = h * h
        s = np.where(small, 1 - h2 / 6 + h2 * h2 / 120, sh / hs)
        d = np.where(small, h * (-1 / 3 + h2 / 30 - h2 * h2 / 840), (hs * ch - sh) / (hs * hs))
        return s.astype(h.dtype), d.astype(h.dtype)

    def arc_terms(th, v, w, dt):  # displacement and G of the exact arc step, per candidate
        h = 0.5 * w * dt
        s, ds = sinc_parts(h)
        ca, sa = np.cos(th + h), np.sin(th + h)
        k, m = dt * s, 0.5 * v * dt * dt * ds
        dx, dy = v * k * ca, v * k * sa
        return dx, dy, k * ca, m * ca - 0.5 * dt * dy, k * sa, m * sa + 0.5 * dt * dx

    def numpy_matrices(mean, cov, us, dt, Q):
        """Per step F (B, 3, 3), G (B, 3, 2) and P = F P Fᵀ + G Q Gᵀ by batched matmuls."""
        B, N = us.shape[:2]
        x, P = mean.copy(), cov.copy()
        means, covs = np.empty((B, N, 3), mean.dtype), np.empty((B, N, 3, 3), mean.dtype)
        F = np.broadcast_to(np.eye(3, dtype=mean.dtype), (B, 3, 3)).copy()
        G = np.zeros((B, 3, 2), mean.dtype)
        G[:, 2, 1] = dt
        for j in range(N):
            v, w = us[:, j, 0], us[:, j, 1]
            dx, dy, G[:, 0, 0], G[:, 0, 1], G[:, 1, 0], G[:, 1, 1] = arc_terms(x[:, 2], v, w, dt)
            F[:, 0, 2], F[:, 1, 2] = -dy, dx
            P = F @ P @ F.transpose(0, 2, 1) + G @ Q @ G.transpose(0, 2, 1)
            P = 0.5 * (P + P.transpose(0, 2, 1))
            x = x + np.stack([dx, dy, w * dt], axis=1)
            means[:, j], covs[:, j] = x, P
        return means, covs

    def numpy_closed_form(mean, cov, us, dt, Q):
        """jaxnav's closed form with NumPy: the six covariance entries as (B,) arrays."""
        B, N = us.shape[:2]
        x, y, th = (mean[:, i].copy() for i in range(3))
        p00, p01, p02, p11, p12, p22 = (cov[:, i, j].copy() for i, j in upper)
        q00, q01, q11 = Q[0, 0], Q[0, 1], Q[1, 1]
        means, covs = np.empty((B, N, 3), mean.dtype), np.empty((B, N, 3, 3), mean.dtype)
        for j in range(N):
            v, w = us[:, j, 0], us[:, j, 1]
            dx, dy, g00, g01, g10, g11 = arc_terms(th, v, w, dt)
            a, b = -dy, dx
            e02, e12 = p02 + a * p22, p12 + b * p22
            e00, e11 = p00 + a * (p02 + e02), p11 + b * (p12 + e12)
            e01 = p01 + a * p12 + b * e02
            r0x, r0y = q00 * g00 + q01 * g01, q01 * g00 + q11 * g01
            r1x, r1y = q00 * g10 + q01 * g11, q01 * g10 + q11 * g11
            p00, p01 = e00 + g00 * r0x + g01 * r0y, e01 + g10 * r0x + g11 * r0y
            p11, p02 = e11 + g10 * r1x + g11 * r1y, e02 + dt * r0y
            p12, p22 = e12 + dt * r1y, p22 + dt * dt * q11
            x, y, th = x + dx, y + dy, th + w * dt
            means[:, j] = np.stack([x, y, th], axis=1)
            for (r, c), p in zip(upper, (p00, p01, p02, p11, p12, p22), strict=True):
                covs[:, j, r, c] = covs[:, j, c, r] = p
        return means, covs

    B, N, dt = n_candidates, horizon, 1.0
    steps = B * N
    rng = np.random.default_rng(0)
    A = rng.normal(size=(B, 3, 3)) * 0.1
    mean0 = rng.normal(size=(B, 3)) * [5.0, 5.0, 1.0]
    cov0 = A @ A.transpose(0, 2, 1) + 0.01 * np.eye(3)
    us0 = np.stack([rng.choice([-1.0, 1.0], (B, N)), rng.uniform(-1, 1, (B, N))], axis=-1)
    Q0 = np.diag([0.2**2, 0.1**2])
    batched = jax.jit(jax.vmap(belief.rollout, in_axes=(0, 0, None, None)))
    print(f"{B} candidates × N = {N} steps, arc model, median of {repeats} runs after 3 warm-up")
    print(
        f"{'':>8} {'jaxnav':>13} {'numpy matmul':>13} {'numpy closed':>13}"
        f" {'ratio':>7} {'ratio':>7}  compile"
    )
    for dtype in (np.float32, np.float64):
        b = Belief(jnp.asarray(mean0, dtype), jnp.asarray(cov0, dtype))
        us, Q = jnp.asarray(us0, dtype), jnp.asarray(Q0, dtype)
        t_compile = compile_seconds(batched, b, us, dt, Q)
        for _ in range(3):  # warm-up (the first calls after compiling also pay page faults)
            out = jax.block_until_ready(batched(b, us, dt, Q))
        assert out.cov.dtype == dtype, out.cov.dtype
        t_jax = median_seconds(lambda b=b, us=us, Q=Q: batched(b, us, dt, Q), repeats)
        args = tuple(a.astype(dtype) for a in (mean0, cov0, us0, np.asarray(dt), Q0))
        ref = numpy_matrices(*args)
        err = max(float(np.max(np.abs(np.asarray(o) - r))) for o, r in zip(out, ref, strict=True))
        assert err < (1e-3 if dtype == np.float32 else 1e-9), f"jaxnav vs numpy: {err}"
        t_mat = median_seconds(lambda a=args: numpy_matrices(*a), max(3, repeats // 2))
        t_cf = median_seconds(lambda a=args: numpy_closed_form(*a), max(3, repeats // 2))
        print(
            f"{np.dtype(dtype).name:>8} {steps / t_jax / 1e6:9.1f} M/s"
            f" {steps / t_mat / 1e6:9.1f} M/s {steps / t_cf / 1e6:9.1f} M/s"
            f" {t_mat / t_jax:6.1f}× {t_cf / t_jax:6.1f}×  {t_compile:.2f} s"
        )
        report(
            "belief",
            f"batched EKF rollout, {B:,} candidates × {N} steps, {np.dtype(dtype).name}",
            f"{steps / t_jax / 1e6:.1f} M belief-steps/s",
            f"batched-matmul NumPy {steps / t_mat / 1e6:.1f} M/s",
            f"{t_mat / t_jax:.1f}×" + (" (target ≥ 40 M/s, ≥ 10×)" if dtype == np.float32 else ""),
        )
    pieces0 = rng.uniform(size=(B, N, 6, 3))
    pieces0[..., 0] = rng.choice([-1.0, 1.0], pieces0.shape[:3])
    pieces0[..., 1] = rng.choice([-1.0, 0.0, 1.0], pieces0.shape[:3])
    pieces0[..., 2] /= pieces0[..., 2].sum(axis=-1, keepdims=True)
    b = Belief(jnp.asarray(mean0, np.float32), jnp.asarray(cov0, np.float32))
    pieces, Q = jnp.asarray(pieces0, np.float32), jnp.asarray(Q0, np.float32)
    t_compile = compile_seconds(batched, b, pieces, dt, Q)
    for _ in range(3):
        jax.block_until_ready(batched(b, pieces, dt, Q))
    t_p = median_seconds(lambda: batched(b, pieces, dt, Q), repeats)
    print(
        f" float32 with (N, 6, 3) pieces: {steps / t_p / 1e6:.1f} M belief-steps/s"
        f" (compile {t_compile:.2f} s)"
    )
    print("ratio = NumPy time / jaxnav time (same inputs, same run)")
    print("targets: ≥ 40 M belief-steps/s in float32 and ≥ 10× NumPy")


SECTIONS["belief"] = bench_belief


# ---------------------------------------------------------------------------------------
# plan: one decision at the default config, against the sequential NumPy baseline


def bench_plan(repeats: int = 7) -> None:
    """Steady-state latency and compile time of ``plan`` on ``paper-fig4b`` at σ = 0.2:
    the default config (rule ``"chance"``, 64 durations × all families, N = 3) in float32
    and float64, and, side by side in float32, the paper's rule and ``"chance"`` at equal
    candidate counts (the default G and the paper reproduction's G = 1024), so that the cost of the
    collision bound is a ratio measured in one run; candidates scored per second, and the
    same for :mod:`jaxnav.baseline` (Algorithm 1, one candidate at a time)."""
    import dataclasses

    import jax.numpy as jnp

    import jaxnav
    from jaxnav import baseline, mppi, planner
    from jaxnav.status import Status

    s = jaxnav.scenarios.load("paper-fig4b").with_uncertainty(0.2)
    print(f"scenario {s.name} at σ = 0.2: {s.obstacles.shape[0]} obstacle points")
    default = jaxnav.PlannerConfig()
    runs = [
        ("default", jnp.float32, default),
        ("default", jnp.float64, default),
        ("paper G=default", jnp.float32, dataclasses.replace(default, rule="paper")),
        (
            "paper G=1024",
            jnp.float32,
            dataclasses.replace(default, rule="paper", num_durations=1024),
        ),
        ("chance G=1024", jnp.float32, dataclasses.replace(default, num_durations=1024)),
        ("default, bound all", jnp.float32, dataclasses.replace(default, risk_chunk=None)),
        ("default, 8 windows", jnp.float32, dataclasses.replace(default, risk_substeps=8)),
    ]
    rates, times = {}, {}
    for label, dtype, config in runs:
        sd = s.astype(dtype)
        t_compile = compile_seconds(
            planner.decision._plan_jit, *planner.decision._boundary(sd.belief, sd, config)
        )
        d = jax.block_until_ready(jaxnav.plan(sd.belief, sd, config))
        t = median_seconds(lambda sd=sd, config=config: jaxnav.plan(sd.belief, sd, config), repeats)
        count = planner.num_candidates(config)
        key = f"{label} {jnp.dtype(dtype).name}"
        rates[key], times[key] = count / t, t
        if label == "default":
            report(
                "plan",
                f"one decision, default config ({count:,} candidates), paper-fig4b σ 0.2,"
                f" {key.split()[-1]}",
                f"{t * 1e3:.1f} ms; compile {t_compile:.0f} s",
                ratio="target ≤ 10 ms" if dtype == jnp.float32 else "–",
            )
        print(
            f"{key:>22}: {t * 1e3:7.1f} ms per decision, {count:,} candidates,"
            f" {count / t / 1e6:6.2f} M candidates/s, compile {t_compile:.1f} s"
            f" (status {Status(int(d.status)).label}, risk {float(d.risk):.3g})"
        )
    for g in ("default", 1024):
        default_key = "default float32" if g == "default" else f"chance G={g} float32"
        ratio = times[default_key] / times[f"paper G={g} float32"]
        print(f"chance / paper decision time at G = {g}: {ratio:.2f}x (target: ≤ 2x)")
    ratio = times["default float32"] / times["paper G=1024 float32"]
    print(f"default / former default (paper, G = 1024) decision time: {ratio:.2f}x")
    ratio = times["default, bound all float32"] / times["default float32"]
    print(f"bounding every candidate / in progress order (the default): {ratio:.2f}x")
    report(
        "plan",
        "the same, the collision bound in order of progress (default) against all bounded",
        f"{times['default float32'] * 1e3:.1f} ms",
        f"`risk_chunk=None`: {times['default, bound all float32'] * 1e3:.1f} ms",
        f"{ratio:.1f}× faster",
    )
    ratio = times["default float32"] / times["paper G=default float32"]
    report(
        "plan",
        "the same against the paper's rule on the same candidates",
        f"{times['default float32'] * 1e3:.1f} ms",
        f"rule `paper`: {times['paper G=default float32'] * 1e3:.1f} ms",
        f"{ratio:.2f}× (target ≤ 2×)",
    )
    # The first decision is one state; the states of a closed-loop episode (paper-fig4b
    # at σ 0.2, seed 0) show the spread: near obstacles the search takes more passes.
    s32 = s.astype(jnp.float32)
    ep = jaxnav.simulate(jax.random.key(0), s32, default)
    states = [jaxnav.belief.Belief(ep.means[k], ep.covs[k]) for k in range(int(ep.metrics.steps))]
    for label in ("default", "default, bound all", "default, 8 windows"):
        config = dict((r[0], r[2]) for r in runs)[label]
        per = [median_seconds(lambda b=b, c=config: jaxnav.plan(b, s32, c), 3) for b in states]
        times[f"episode {label}"] = statistics.median(per)
        print(
            f"{label:>22}: over the {len(states)} decisions of an episode: median"
            f" {statistics.median(per) * 1e3:.1f} ms, max {max(per) * 1e3:.1f} ms"
        )
    ratio = times["episode default, bound all"] / times["episode default"]
    report(
        "plan",
        f"the {len(states)} decisions of one closed-loop episode (median), float32",
        f"{times['episode default'] * 1e3:.1f} ms",
        f"all bounded: {times['episode default, bound all'] * 1e3:.1f} ms",
        f"{ratio:.1f}× faster",
    )
    # The collision bound's windows per step: 8 inflate less (a tighter bound, docs/risk.md
    # §3) at the cost of twice the windows.
    ratio = times["episode default, 8 windows"] / times["episode default"]
    report(
        "plan",
        f"the same {len(states)} decisions, 4 windows per step (default) against 8",
        f"{times['episode default'] * 1e3:.1f} ms",
        f"`risk_substeps=8`: {times['episode default, 8 windows'] * 1e3:.1f} ms",
        f"8 take {ratio:.2f}× as long",
    )
    # The sampling baseline with the same cost-to-go table (built once, outside the timing).
    for rollouts in (256, 1024):
        config = mppi.MPPIConfig(rollouts=rollouts)
        table = mppi.resolve_table(s32, config, None, jnp.float32)
        nominal = mppi.initial_nominal(config, jnp.float32)
        decide = jax.jit(mppi.decide, static_argnames="config")

        def once(config=config, table=table, nominal=nominal, decide=decide):
            return decide(jax.random.key(0), s32.belief, nominal, s32.traced(), config, table)

        jax.block_until_ready(once())
        t = median_seconds(once, repeats)
        times[f"mppi {rollouts}"] = t
        print(f"MPPI, {rollouts} rollouts (float32): {t * 1e3:.1f} ms per decision")
    for rollouts in (256, 1024):
        ratio = times["default float32"] / times[f"mppi {rollouts}"]
        print(f"default / MPPI ({rollouts:,} rollouts) decision time: {ratio:.2f}x (target: ≤ 1x)")
        report(
            "plan",
            f"the default decision against MPPI, {rollouts:,} rollouts, same cost-to-go",
            f"{times['default float32'] * 1e3:.1f} ms",
            f"MPPI: {times[f'mppi {rollouts}'] * 1e3:.1f} ms",
            f"{ratio:.2f}× (target ≤ 1×)",
        )
    # The baseline scores candidates one by one until Algorithm 1 stops. Warm up its one
    # Reeds-Shepp call, then time decisions whose search is long (larger uncertainty).
    config = jaxnav.PlannerConfig(rule="sequential", num_durations=1024)
    baseline.decide(s.start, s.start_cov, s, config)
    evaluations, t_base = 0, 0.0
    for sigma in (0.2, 0.3, 0.4):
        ss = s.with_uncertainty(sigma)
        t0 = time.perf_counter()
        evaluations += baseline.decide(ss.start, ss.start_cov, ss, config).evaluations
        t_base += time.perf_counter() - t0
    base_rate = evaluations / t_base
    print(
        f"baseline: {evaluations} candidates in {t_base * 1e3:.0f} ms ="
        f" {base_rate:,.0f} candidates/s; plan / baseline (candidates/s):"
        f" float32 {rates['default float32'] / base_rate:,.0f}x,"
        f" float64 {rates['default float64'] / base_rate:,.0f}x"
    )
    print("targets: ≤ 10 ms per decision, ≥ 2,000× the baseline's candidates/s")
    report(
        "plan",
        "candidates considered per second, default, float32",
        f"{rates['default float32'] / 1e6:.2f} M/s",
        f"sequential NumPy Algorithm 1: {base_rate:,.0f}/s",
        f"{rates['default float32'] / base_rate:,.0f}× (target ≥ 2,000×)",
    )


SECTIONS["plan"] = bench_plan


# ---------------------------------------------------------------------------------------
# simulate: Monte Carlo episodes in one simulate_many call


def bench_simulate(max_steps: int = 30) -> None:
    """Episodes and decisions per second of ``simulate_many`` on ``paper-fig4a`` in
    float32, compilation timed apart: 1,000 episodes with the paper's Algorithm 1
    (``rule="sequential"``, 1,024 candidates per decision), and 200 at the default config
    (rule ``"chance"``, 3,840 candidates per decision, bounded in order of progress; the
    rate is per decision, so 200 measure it), with the time 1,000 would take; and the peak
    memory XLA plans for 1,000 episodes at the default config (arguments, outputs and
    temporaries of the programs of ``GROUP_THREADS`` groups, plus the outputs of the
    others); and each rate against one group at a time in the same run."""
    import jax.numpy as jnp

    import jaxnav
    from jaxnav import closed_loop, planner

    s = jaxnav.scenarios.load("paper-fig4a").astype(jnp.float32)
    for label, config, episodes in (
        ("sequential", jaxnav.PlannerConfig(rule="sequential", num_durations=1024), 1000),
        ("default", jaxnav.PlannerConfig(), 200),
    ):
        keys = jax.random.split(jax.random.key(0), episodes)
        table = planner.resolve_table(s, config, None, s.start.dtype)
        group = keys[: closed_loop._group_size(episodes)]  # the one program that runs
        t_compile = compile_seconds(
            closed_loop._simulate_group_jit,
            *(group, s.traced(), config, max_steps, True, table),
            closed_loop._history_size(max_steps),
        )

        def run(threads, keys=keys, config=config):
            closed_loop.GROUP_THREADS = threads
            t0 = time.perf_counter()
            eps = jaxnav.simulate_many(keys, s, config, max_steps=max_steps)
            return jax.block_until_ready(eps), time.perf_counter() - t0

        threads = closed_loop.GROUP_THREADS
        try:  # the baseline, one group at a time, alternating with it: the faster of two each
            runs = [run(n) for _ in range(2) for n in (1, threads)]
        finally:
            closed_loop.GROUP_THREADS = threads
        t_one = min(t for _, t in runs[0::2])
        eps, t = min(runs[1::2], key=lambda r: r[1])
        decisions = int(eps.metrics.steps.sum()) + episodes  # each episode's last decision
        print(
            f"{label:>10}: {episodes} episodes (float32) in {t:.1f} s after a {t_compile:.1f} s"
            f" compile: {episodes / t:.1f} episodes/s, {decisions / t:.0f} decisions/s;"
            f" 1,000 episodes ≈ {1000 * t / episodes:.0f} s"
        )
        report(
            "simulate",
            f"`simulate_many`, {episodes} episodes of paper-fig4a, {label} config, float32",
            f"{decisions / t:.0f} decisions/s (1,000 episodes ≈ {1000 * t / episodes:.0f} s)",
            ratio="target ≥ 200 decisions/s" if label == "default" else "–",
        )
        print(f"{label:>10}: one group at a time {decisions / t_one:.0f} decisions/s")
        report(
            "simulate",
            f"the same, {threads} groups at a time (`GROUP_THREADS`) against one",
            f"{decisions / t:.0f} decisions/s",
            f"one at a time: {decisions / t_one:.0f} decisions/s",
            f"{t_one / t:.2f}× faster",
        )
    # GROUP_THREADS groups' programs run at a time; the finished episodes are held besides
    keys = jax.random.split(jax.random.key(0), 1000)
    config = jaxnav.PlannerConfig()
    table = planner.resolve_table(s, config, None, s.start.dtype)
    group = keys[: closed_loop._group_size(len(keys))]
    args = (group, s.traced(), config, max_steps, True, table, closed_loop._history_size(max_steps))
    memory = closed_loop._simulate_group_jit.lower(*args).compile().memory_analysis()
    peak = sum(
        getattr(memory, f"{part}_size_in_bytes", 0) for part in ("argument", "output", "temp")
    )
    peak *= closed_loop.GROUP_THREADS
    peak += memory.output_size_in_bytes * (len(keys) / len(group) - closed_loop.GROUP_THREADS)
    print(f"peak memory of simulate_many over 1,000 episodes (default): {peak / 2**30:.2f} GiB")
    report(
        "simulate",
        "peak memory of `simulate_many`, 1,000 episodes, default config, float32",
        f"{peak / 2**30:.2f} GiB",
        ratio="target ≤ 4 GiB",
    )
    print("target: 1,000 episodes in ≤ 60 s after compilation (at the default config)")


SECTIONS["simulate"] = bench_simulate


# ---------------------------------------------------------------------------------------
# costtogo: building the table of a 20 m x 20 m map


def bench_costtogo(obstacles: int = 400, repeats: int = 3) -> None:
    """Build time (compile apart) and memory of :func:`jaxnav.costtogo.build` for a 20 m ×
    20 m map with ``obstacles`` random points (radius 0.1, vehicle radius 0.1), at the
    default lattice (cell 0.2, 32 headings) and at twice the resolution in each direction
    (cell 0.1, 64 headings), in float32; memory is the table's arrays and the build
    program's peak temporaries (XLA's memory analysis)."""
    import jax.numpy as jnp
    import numpy as np

    import jaxnav
    from jaxnav import costtogo as ctg

    rng = np.random.default_rng(0)
    points = rng.uniform(1.0, 19.0, (obstacles, 2))
    keep = np.linalg.norm(points - [1.0, 1.0], axis=1) > 1.0
    keep &= np.linalg.norm(points - [19.0, 19.0], axis=1) > 1.0
    s = jaxnav.scenarios.make_scenario(
        [1.0, 1.0, 0.0], [19.0, 19.0, 0.0], start_std=[0.1] * 3, actuator_std=[0.1] * 2,
        sensor_std=[0.1] * 3, goal_eps=0.09, obstacles=points[keep],
        obstacle_radii=np.full(int(keep.sum()), 0.1), vehicle_radius=0.1,
        bounds=(0.0, 20.0, 0.0, 20.0), dtype=jnp.float32,
    )  # fmt: skip
    for lattice in (ctg.Lattice(), ctg.Lattice(cell=0.1, headings=64)):
        t0 = time.perf_counter()
        table = jax.block_until_ready(ctg.build(s, lattice))
        first = time.perf_counter() - t0
        t = median_seconds(lambda lattice=lattice: ctg.build(s, lattice).values, repeats)
        table_mib = sum(a.nbytes for a in (table.values, table.clearance)) / 2**20
        args, kwargs = ctg._solve_args(s, lattice)
        memory = ctg._solve.lower(*args, **kwargs).compile().memory_analysis()
        temp_mib = getattr(memory, "temp_size_in_bytes", 0) / 2**20
        h, nx, ny = table.values.shape
        print(
            f"cell {table.cell:.2f}, {h} headings: {nx} x {ny} x {h} = {nx * ny * h:,} poses,"
            f" {int(table.sweeps)} sweeps, build {t:.2f} s ({first:.1f} s with compile),"
            f" table {table_mib:.1f} MiB, build temporaries {temp_mib:.0f} MiB"
        )
        report(
            "costtogo",
            f"table of a 20 m map, {obstacles} points, cell {table.cell:.2f}, {h} headings",
            f"{t:.2f} s ({int(table.sweeps)} sweeps), table {table_mib:.1f} MiB,"
            f" temporaries {temp_mib:.0f} MiB",
        )


SECTIONS["costtogo"] = bench_costtogo


# ---------------------------------------------------------------------------------------
# reeds_shepp: batched distance against a Python loop over OMPL in the same run


def bench_reeds_shepp(batch: int = 100_000, ompl_pairs: int = 20_000, repeats: int = 5) -> None:
    """Paths per second of ``jit(vmap(reeds_shepp.distance))`` on ``batch`` random pairs
    (after warm-up, float32 and float64) against a Python loop over OMPL's
    ``ReedsSheppStateSpace.distance`` on the first ``ompl_pairs`` of the same pairs (states
    built beforehand, so only ``distance`` calls are timed; the loop that also sets the
    states is shown too), and the compile time of the batched function. ``shortest`` and
    ``all_paths`` (what the planner calls) are timed too, for information."""
    import jax.numpy as jnp
    import numpy as np

    from jaxnav import reeds_shepp as rs

    try:
        from ompl import base as ob
    except ImportError:  # pragma: no cover - OMPL is a test dependency
        ob = None
    rng = np.random.default_rng(0)
    r = 1.0
    starts = np.column_stack([rng.uniform(-5, 5, (batch, 2)), rng.uniform(-np.pi, np.pi, batch)])
    goals = np.column_stack([rng.uniform(-5, 5, (batch, 2)), rng.uniform(-np.pi, np.pi, batch)])

    rates, ref = {}, None
    for dtype in (jnp.float32, jnp.float64):
        s, g = jnp.asarray(starts, dtype), jnp.asarray(goals, dtype)
        fn = jax.jit(jax.vmap(rs.distance, (0, 0, None)))
        t_compile = compile_seconds(fn, s, g, r)
        out = jax.block_until_ready(fn(s, g, r))  # warm-up
        t = median_seconds(lambda fn=fn, s=s, g=g: fn(s, g, r), repeats)
        rates[dtype] = batch / t
        if dtype == jnp.float64:
            ref = np.asarray(out)
        print(
            f"jaxnav distance {jnp.dtype(dtype).name:>7}: {batch / t / 1e6:6.2f} M paths/s"
            f" (batch {batch:,}), compile {t_compile:.2f} s"
        )
    for name, f in (("shortest", rs.shortest), ("all_paths", rs.all_paths)):
        s, g = jnp.asarray(starts), jnp.asarray(goals)
        fn = jax.jit(jax.vmap(f, (0, 0, None)))
        t_compile = compile_seconds(fn, s, g, r)
        jax.block_until_ready(fn(s, g, r))
        t = median_seconds(lambda fn=fn, s=s, g=g: fn(s, g, r), 3)
        print(
            f"jaxnav {name:>9} float64: {batch / t / 1e6:6.2f} M paths/s, compile"
            f" {t_compile:.2f} s (information)"
        )
    if ob is None:
        print("OMPL not installed: no baseline (pip install ompl)")
        return
    space = ob.ReedsSheppStateSpace(r)
    pairs = []
    for p, q in zip(starts[:ompl_pairs].tolist(), goals[:ompl_pairs].tolist(), strict=True):
        a, b = space.allocState(), space.allocState()
        a.setX(p[0]), a.setY(p[1]), a.setYaw(p[2])
        b.setX(q[0]), b.setY(q[1]), b.setYaw(q[2])
        pairs.append((a, b))
    dist = space.distance
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        ompl = [dist(a, b) for a, b in pairs]
        times.append(time.perf_counter() - t0)
    ompl_rate = ompl_pairs / statistics.median(times)
    a, b = space.allocState(), space.allocState()
    t0 = time.perf_counter()
    for p, q in zip(starts[:ompl_pairs].tolist(), goals[:ompl_pairs].tolist(), strict=True):
        a.setX(p[0]), a.setY(p[1]), a.setYaw(p[2])
        b.setX(q[0]), b.setY(q[1]), b.setYaw(q[2])
        dist(a, b)
    setter_rate = ompl_pairs / (time.perf_counter() - t0)
    diff = ref[:ompl_pairs] - np.asarray(ompl)
    print(
        f"OMPL loop: {ompl_rate / 1e6:6.3f} M paths/s ({ompl_pairs:,} pairs, states prebuilt);"
        f" {setter_rate / 1e6:.3f} M paths/s setting the states too"
    )
    print(
        f"agreement on those pairs: max(jaxnav - OMPL) = {diff.max():.1e}, min = {diff.min():.1e}"
    )
    f32, f64 = rates[jnp.float32] / ompl_rate, rates[jnp.float64] / ompl_rate
    print(f"ratio jaxnav / OMPL: float32 {f32:,.1f}x, float64 {f64:,.1f}x")
    for dtype, ratio, target in ((jnp.float32, f32, 10), (jnp.float64, f64, 5)):
        report(
            "reeds_shepp",
            f"`distance`, {batch:,} pose pairs, {jnp.dtype(dtype).name}",
            f"{rates[dtype] / 1e6:.1f} M paths/s",
            f"OMPL loop {ompl_rate / 1e6:.2f} M paths/s",
            f"{ratio:,.1f}× (target ≥ {target}×)",
        )
    print("targets: float32 ≥ 10x, float64 ≥ 5x OMPL; compile ≤ 5 s")


SECTIONS["reeds_shepp"] = bench_reeds_shepp


# ---------------------------------------------------------------------------------------
# sweep: the same grid in this process and on a local Dask cluster of two workers


def bench_sweep(seeds: int = 100, chunk: int = 10, max_steps: int = 30, tasks: int = 200) -> None:
    """Wall time and episodes/s of one sweep grid (float32, paper-fig4a and paper-fig5 at
    σ 0.1 and 0.2) in this process and on ``jaxnav.sweep.local_cluster(2)``, with the CPU
    seconds this process spent: for the paper's Algorithm 1 (1,024 candidates, a
    millisecond a decision) and for the default config (rule "chance", several).

    Each runs twice into fresh folders: "first" traces and compiles (the workers find the
    XLA programs that this process put in the persistent cache just before, so theirs is
    the cost of a cache hit), "again" runs compiled programs. The rows must be
    byte-identical. Then the overhead of a task on the cluster: ``tasks`` empty tasks, and
    one task's round trip."""
    import tempfile
    from pathlib import Path

    import distributed

    from jaxnav import sweep

    grid = dict(sigmas=[0.1, 0.2], seeds=seeds, chunk=chunk, max_steps=max_steps)
    episodes = 2 * 2 * seeds
    folder = Path(tempfile.mkdtemp(prefix="jaxnav-bench-sweep-"))

    def timed(name, variant, executor=None):
        t0, cpu0 = time.perf_counter(), time.process_time()
        scenarios = ["paper-fig4a", "paper-fig5"]
        sweep.run(folder / name, scenarios, [variant], **grid, progress=False, executor=executor)
        return time.perf_counter() - t0, time.process_time() - cpu0

    with (
        jax.enable_x64(False),
        sweep.local_cluster(2) as cluster,
        distributed.Client(cluster) as client,
        client.get_executor(pure=False) as executor,
    ):
        runs = {}
        for variant in ("algorithm1", "default"):
            for where, ex in (("here", None), ("dask", executor)):
                for when in ("first", "again"):
                    runs[variant, where, when] = timed(f"{variant}-{where}-{when}", variant, ex)
        t0 = time.perf_counter()
        for future in [executor.submit(int) for _ in range(tasks)]:
            future.result()
        per_task = (time.perf_counter() - t0) / tasks
        round_trip = median_seconds(lambda: executor.submit(int).result(), repeats=21)
    for variant in ("algorithm1", "default"):
        data = {
            (folder / f"{variant}-{w}-{n}" / sweep.EPISODES).read_bytes()
            for w in ("here", "dask")
            for n in ("first", "again")
        }
        assert len(data) == 1, f"the rows of {variant} differ between runs"
        print(f"grid: {episodes} episodes ({variant}, float32), chunks of {chunk}")
        for when in ("first", "again"):
            (t_here, cpu_here), (t_there, _) = (
                runs[variant, "here", when],
                runs[variant, "dask", when],
            )
            print(
                f"{when:>5}: in-process {t_here:.1f} s ({episodes / t_here:.1f} episodes/s, "
                f"{cpu_here / t_here:.2f} cores busy), 2 Dask workers {t_there:.1f} s "
                f"({episodes / t_there:.1f} episodes/s): {t_here / t_there:.2f}x"
            )
            report(
                "sweep",
                f"{episodes} episodes, `{variant}`, 2 Dask workers, {when}",
                f"{t_there:.1f} s",
                f"in-process {t_here:.1f} s ({cpu_here / t_here:.2f} cores busy)",
                f"{t_here / t_there:.2f}×",
            )
    print(
        f"overhead per task on the cluster: {per_task * 1e3:.2f} ms over {tasks} empty tasks, "
        f"{round_trip * 1e3:.2f} ms for one round trip; rows byte-identical: yes"
    )
    print("expectation: ≤ 2x from two cores, less the cores XLA already keeps busy in-process")


SECTIONS["sweep"] = bench_sweep


# ---------------------------------------------------------------------------------------
# cache: the persistent compilation cache, first process against the next


def bench_cache() -> None:
    """Wall time of ``jaxnav demo`` in a fresh process with an empty compilation cache
    folder (``JAXNAV_CACHE_DIR``), then in a second process that finds the first's
    programs there; the ratio is what compiling once per machine saves."""
    import os
    import subprocess
    import sys
    import tempfile

    folder = tempfile.mkdtemp(prefix="jaxnav-bench-cache-")
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env["JAXNAV_CACHE_DIR"] = os.path.join(folder, "xla")
    argv = [sys.executable, "-m", "jaxnav.cli", "demo", "--out", os.path.join(folder, "fig")]
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        subprocess.run(argv, env=env, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    entries = len(os.listdir(env["JAXNAV_CACHE_DIR"]))
    print(
        f"jaxnav demo: first process {times[0]:.1f} s (empty cache), second {times[1]:.1f} s "
        f"({entries} cached programs): {times[0] / times[1]:.1f}x; target: a few seconds"
    )
    report(
        "cache",
        "`jaxnav demo`, second process (programs in the persistent cache)",
        f"{times[1]:.1f} s",
        f"first process, empty cache: {times[0]:.1f} s",
        f"{times[0] / times[1]:.1f}×",
    )


SECTIONS["cache"] = bench_cache


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sections", nargs="*", help=f"any of {sorted(SECTIONS)}; default: all")
    parser.add_argument("--markdown", metavar="PATH", help="also write the table there")
    args = parser.parse_args(argv)
    unknown = set(args.sections) - set(SECTIONS)
    if unknown:
        parser.error(f"unknown section(s) {sorted(unknown)}; choose from {sorted(SECTIONS)}")
    print(
        f"machine: {platform.processor() or platform.machine()}, jax {jax.__version__}, "
        f"devices {jax.devices()}"
    )
    for name in args.sections or SECTIONS:
        print(f"\n== {name} ==")
        SECTIONS[name]()
    table = markdown_table()
    print("\n" + table, end="")
    if args.markdown:
        with open(args.markdown, "w", encoding="utf-8") as f:
            f.write(table)


if __name__ == "__main__":
    main()
