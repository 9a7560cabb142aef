"""Bad input is refused at the boundary: one table of every case, across all modules.

Each case is a call on concrete (not traced) input that must raise ``ValueError`` whose
message names the field and says what is wrong (the ``match`` regex), before any JAX tracing
or compilation starts (no frame of the raise lies inside JAX). The table is the one place
that lists jaxnav's input boundary: scenario files and ``make_scenario``, ``PlannerConfig``,
``plan`` / ``evaluate``, ``simulate`` / ``simulate_many``, Reeds-Shepp, dynamics, belief,
reward and candidates.
"""

import dataclasses
import os
import re
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tomli_w
from helpers import build

import jaxnav
from jaxnav import belief, dynamics, planner, scenarios
from jaxnav import closed_loop as sim
from jaxnav import reeds_shepp as rs
from jaxnav.belief import Belief
from jaxnav.planner import PlannerConfig, RefineConfig
from jaxnav.planner import candidates as cand
from jaxnav.planner import reward as rw

NAN, INF = float("nan"), float("inf")


def field(name: str, fragment: str = "") -> str:
    """Regex: a message that starts with ``name:`` and then says ``fragment``."""
    return f"^{re.escape(name)}: .*{re.escape(fragment)}"


# ---------------------------------------------------------------------------------------
# Scenario files

GOOD_DOC = {
    "name": "bad-input",
    "start": {"pose": [0.0, 0.0, 0.0], "std": [0.1, 0.1, 0.1]},
    "goal": {"pose": [3.0, 1.0, 0.0], "eps": 0.25},
    "vehicle": {"v_max": 1.0, "omega_max": 1.0, "radius": 0.1},
    "noise": {"actuator_std": [0.1, 0.1], "sensor_std": [0.1, 0.1, 0.1]},
    "obstacles": {"points": [[1.5, 0.5]], "radii": [0.0]},
}


def load_text(text: str | bytes):
    """``scenarios.load`` on a temporary .toml file holding ``text``."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scenario.toml"
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
        return scenarios.load(path)


DROP = object()  # marks a key to remove from GOOD_DOC


def load_doc(changes: dict):
    """Load ``GOOD_DOC`` as TOML with ``changes``: ``{"table.key" or "key": value or DROP}``."""
    doc = {k: dict(v) if isinstance(v, dict) else v for k, v in GOOD_DOC.items()}
    for where, value in changes.items():
        table, _, key = where.rpartition(".")
        target = doc.setdefault(table, {}) if table else doc
        if value is DROP:
            target.pop(key)
        else:
            target[key] = value
    return load_text(tomli_w.dumps(doc))


def file_case(case_id, where, value, match, **also):
    """A file like GOOD_DOC with ``where = value`` (and ``also``: "table__key" = value)."""
    changes = {where: value, **{k.replace("__", "."): v for k, v in also.items()}}
    return pytest.param(lambda: load_doc(changes), match, id=f"file-{case_id}")


FILE_CASES = [
    pytest.param(lambda: load_text("name = ["), "not valid TOML", id="file-not-toml"),
    pytest.param(
        lambda: load_text("[start]\npose = 1\n[start]\n"), "not valid TOML", id="file-dup"
    ),
    pytest.param(lambda: load_text(b"\xff\xfe\x00"), "cannot read scenario file", id="file-binary"),
    pytest.param(lambda: load_text(""), r"missing field start\.pose", id="file-empty"),
    pytest.param(
        lambda: scenarios.load("no-such-scenario"),
        "neither a built-in.*paper-fig4a",
        id="file-name",
    ),
    pytest.param(lambda: scenarios.load(tempfile.gettempdir()), "existing file", id="file-dir"),
    file_case("no-start-pose", "start.pose", DROP, r"missing field start\.pose"),
    file_case("no-goal-pose", "goal.pose", DROP, r"missing field goal\.pose"),
    file_case(
        "no-start-std",
        "start.std",
        DROP,
        r"give exactly one of start\.std \(3,\) or start\.cov \(3, 3\), got neither",
    ),
    file_case("no-noise", "noise", DROP, r"give exactly one of noise\.actuator_std"),
    file_case(
        "std-and-cov",
        "start.cov",
        np.eye(3).tolist(),
        r"give exactly one of start\.std \(3,\) or start\.cov \(3, 3\), got both",
    ),
    file_case("unknown-key", "speed", 3, r"unknown key\(s\) \['speed'\]"),
    file_case("typo-in-table", "vehicle.vmax", 2.0, r"unknown key\(s\) \['vmax'\] in \[vehicle\]"),
    file_case("typo-in-noise", "noise.sensor_sd", [0.1] * 3, r"\['sensor_sd'\] in \[noise\]"),
    file_case("table-not-table", "start", 3, r"\[start\] must be a table"),
    file_case(
        "pose-shape", "goal.pose", [1.0, 1.0], r"goal\.pose must have shape \(3,\), got \(2,\)"
    ),
    file_case(
        "pose-nested", "start.pose", [[0.0, 0.0, 0.0]], r"start\.pose must have shape \(3,\)"
    ),
    file_case("pose-text", "start.pose", "origin", r"start\.pose must be numeric"),
    file_case("pose-text-numbers", "start.pose", ["0", "0", "0"], r"start\.pose must be numeric"),
    file_case("pose-bools", "start.pose", [True, False, True], r"start\.pose must be numeric"),
    file_case("pose-ragged", "start.pose", [0.0, [1.0], 0.0], r"start\.pose must be numeric"),
    file_case("pose-nan", "start.pose", [NAN, 0.0, 0.0], r"start\.pose must be finite"),
    file_case("pose-inf", "goal.pose", [3.0, INF, 0.0], r"goal\.pose must be finite"),
    file_case("std-shape", "start.std", [0.1, 0.1], r"start\.std must have shape \(3,\)"),
    file_case("std-negative", "start.std", [0.1, -0.1, 0.1], r"start\.std must be > 0"),
    file_case("std-zero", "noise.sensor_std", [0.1, 0.0, 0.1], r"noise\.sensor_std must be > 0"),
    file_case("std-nan", "noise.actuator_std", [0.1, NAN], r"noise\.actuator_std must be finite"),
    file_case(
        "cov-not-pd",
        "noise.actuator_cov",
        [[1.0, 2.0], [2.0, 1.0]],
        r"noise\.actuator_cov: not positive definite",
        noise__actuator_std=DROP,
    ),
    file_case(
        "cov-asym",
        "noise.sensor_cov",
        [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        r"noise\.sensor_cov: not symmetric",
        noise__sensor_std=DROP,
    ),
    file_case(
        "cov-ragged",
        "noise.sensor_cov",
        [[1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        r"noise\.sensor_cov must be numeric",
        noise__sensor_std=DROP,
    ),
    file_case(
        "cov-shape",
        "noise.actuator_cov",
        [[1.0]],
        r"noise\.actuator_cov must have shape \(2, 2\)",
        noise__actuator_std=DROP,
    ),
    file_case("eps-zero", "goal.eps", 0.0, r"goal\.eps must be finite and > 0"),
    file_case("eps-negative", "goal.eps", -0.5, r"goal\.eps must be finite and > 0"),
    file_case("eps-nan", "goal.eps", NAN, r"goal\.eps must be finite and > 0"),
    file_case("eps-bool", "goal.eps", True, r"goal\.eps must be numeric"),
    file_case("eps-text", "goal.eps", "big", r"goal\.eps must be numeric"),
    file_case("eps-list", "goal.eps", [0.1], r"goal\.eps must be a number"),
    file_case("v-max-zero", "vehicle.v_max", 0.0, r"vehicle\.v_max must be finite and > 0"),
    file_case("v-max-bool", "vehicle.v_max", True, r"vehicle\.v_max must be numeric"),
    file_case(
        "omega-max-negative",
        "vehicle.omega_max",
        -1.0,
        r"vehicle\.omega_max must be finite and > 0",
    ),
    file_case(
        "omega-max-inf", "vehicle.omega_max", INF, r"vehicle\.omega_max must be finite and > 0"
    ),
    file_case(
        "radius-negative", "vehicle.radius", -0.1, r"vehicle\.radius must be finite and >= 0"
    ),
    file_case("radius-text", "vehicle.radius", "wide", r"vehicle\.radius must be numeric"),
    file_case(
        "points-flat", "obstacles.points", [1.5, 0.5], r"obstacles\.points must have shape \(M, 2\)"
    ),
    file_case(
        "points-3d",
        "obstacles.points",
        [[1.5, 0.5, 1.0]],
        r"obstacles\.points .*\(M, 2\), got \(1, 3\)",
    ),
    file_case(
        "points-empty-row", "obstacles.points", [[]], r"obstacles\.points must have shape \(M, 2\)"
    ),
    file_case(
        "points-scalar", "obstacles.points", 3, r"obstacles\.points must have shape \(M, 2\)"
    ),
    file_case("points-text", "obstacles.points", "none", r"obstacles\.points must be numeric"),
    file_case("points-nan", "obstacles.points", [[NAN, 0.5]], r"obstacles\.points must be finite"),
    file_case(
        "radii-length", "obstacles.radii", [0.0, 0.1], r"obstacles\.radii .*\(1,\), got \(2,\)"
    ),
    file_case("radii-scalar", "obstacles.radii", 0.5, r"obstacles\.radii must have shape \(1,\)"),
    file_case("radii-2d", "obstacles.radii", [[0.1]], r"obstacles\.radii must have shape \(1,\)"),
    file_case("radii-negative", "obstacles.radii", [-0.1], r"obstacles\.radii must be >= 0"),
    file_case("bounds-shape", "map.bounds", [0.0, 1.0, 2.0], r"map\.bounds must have shape \(4,\)"),
    file_case("bounds-order", "map.bounds", [1.0, 0.0, 0.0, 1.0], r"map\.bounds must be"),
    file_case("map-typo", "map.bound", [0.0, 1.0, 0.0, 1.0], r"\['bound'\] in \[map\]"),
    file_case("name-not-text", "name", 3, "name must be a non-empty string"),
]


# ---------------------------------------------------------------------------------------
# make_scenario keywords and Scenario methods


def make_case(case_id, changes, match):
    return pytest.param(lambda: build(**changes), match, id=f"make-{case_id}")


MAKE_CASES = [
    make_case("start-shape", dict(start=[0.0, 0.0]), r"start must have shape \(3,\)"),
    make_case("start-none", dict(start=None), "start must be numeric"),
    make_case("start-complex", dict(start=[1j, 0, 0]), "start must be numeric"),
    make_case("goal-nan", dict(goal=[0.0, NAN, 0.0]), "goal must be finite"),
    make_case("start-std-negative", dict(start_std=[0.1, -0.1, 0.1]), "start_std must be > 0"),
    make_case("start-std-and-cov", dict(start_cov=np.eye(3)), "exactly one"),
    make_case("start-neither", dict(start_std=None), "exactly one"),
    make_case(
        "start-cov-not-pd",
        dict(start_std=None, start_cov=[[1, 2, 0], [2, 1, 0], [0, 0, 1]]),
        "start_cov: not positive definite",
    ),
    make_case(
        "start-cov-slightly-negative",
        dict(start_std=None, start_cov=np.diag([1.0, 1.0, -1e-12])),
        "start_cov: not positive definite",
    ),
    make_case(
        "start-cov-zero",
        dict(start_std=None, start_cov=np.zeros((3, 3))),
        "start_cov: not positive definite",
    ),
    make_case("actuator-std-shape", dict(actuator_std=[0.1]), "actuator_std must have shape"),
    make_case("sensor-std-inf", dict(sensor_std=[0.1, 0.1, INF]), "sensor_std must be finite"),
    make_case("goal-eps-zero", dict(goal_eps=0.0), "goal_eps must be finite and > 0"),
    make_case("goal-eps-bool", dict(goal_eps=True), "goal_eps must be numeric"),
    make_case("v-max-negative", dict(v_max=-1.0), "v_max must be finite and > 0"),
    make_case("v-max-text", dict(v_max="fast"), "v_max must be numeric"),
    make_case("omega-max-inf", dict(omega_max=INF), "omega_max must be finite and > 0"),
    make_case("omega-max-zero", dict(omega_max=0.0), "omega_max must be finite and > 0"),
    make_case("vehicle-radius-negative", dict(vehicle_radius=-0.1), "vehicle_radius"),
    make_case(
        "obstacles-3-columns", dict(obstacles=[[1.0, 2.0, 3.0]]), "obstacles must have shape"
    ),
    make_case("obstacles-empty-3-columns", dict(obstacles=np.zeros((0, 3))), r"\(M, 2\)"),
    make_case("obstacles-flat", dict(obstacles=[1.0, 2.0]), r"obstacles .*\(M, 2\), got \(2,\)"),
    make_case("obstacles-3d", dict(obstacles=np.zeros((1, 1, 2))), "obstacles must have shape"),
    make_case("obstacles-scalar", dict(obstacles=3.0), r"obstacles .*\(M, 2\), got \(\)"),
    make_case("radii-shape", dict(obstacle_radii=[0.1]), r"obstacle_radii must have shape \(2,\)"),
    make_case("radii-scalar", dict(obstacle_radii=0.5), "obstacle_radii must have shape"),
    make_case("radii-negative", dict(obstacle_radii=[0.1, -0.1]), "obstacle_radii must be >= 0"),
    make_case("bounds-order", dict(bounds=[1, 0, 0, 1]), "bounds must be"),
    make_case("bounds-nan", dict(bounds=[0, NAN, 0, 1]), "bounds must be finite"),
    make_case("name-empty", dict(name=""), "name must be a non-empty string"),
    make_case("dtype-int", dict(dtype=jnp.int32), "dtype must be float32 or float64"),
    make_case("dtype-float16", dict(dtype="float16"), "dtype must be float32 or float64"),
    make_case("dtype-nonsense", dict(dtype="fast"), "dtype must be float32 or float64"),
    pytest.param(lambda: build().with_uncertainty(0.0), "sigma must be", id="sigma-zero"),
    pytest.param(lambda: build().with_uncertainty(True), "sigma must be numeric", id="sigma-bool"),
    pytest.param(lambda: build().with_uncertainty(NAN), "sigma must be finite", id="sigma-nan"),
]


# ---------------------------------------------------------------------------------------
# PlannerConfig


def config_case(case_id, changes, match):
    return pytest.param(lambda: PlannerConfig(**changes), match, id=f"config-{case_id}")


def config_field(name, what):
    return rf"^PlannerConfig\.{name} {what}"


def refine_case(case_id, changes, match):
    return pytest.param(lambda: RefineConfig(**changes), match, id=f"refine-{case_id}")


def refine_field(name, what):
    return rf"^RefineConfig\.{name}:? ?{what}"


CONFIG_CASES = [
    config_case("horizon-zero", dict(horizon=0), config_field("horizon", "must be an int >= 1")),
    config_case("horizon-float", dict(horizon=2.5), config_field("horizon", "must be an int")),
    config_case("horizon-bool", dict(horizon=True), config_field("horizon", "must be an int")),
    config_case("horizon-negative", dict(horizon=-3), config_field("horizon", "must be an int")),
    config_case("grid-zero", dict(num_durations=0), config_field("num_durations", "must be")),
    config_case("grid-bool", dict(num_durations=True), config_field("num_durations", "must be")),
    config_case("grid-odd", dict(num_durations=33), "num_durations must be even"),
    config_case("dt-zero", dict(dt=0.0), config_field("dt", r"must be finite and > 0")),
    config_case("dt-negative", dict(dt=-1.0), config_field("dt", r"must be finite and > 0")),
    config_case("dt-nan", dict(dt=NAN), config_field("dt", "must be finite")),
    config_case("dt-inf", dict(dt=INF), config_field("dt", "must be finite")),
    config_case("dt-bool", dict(dt=True), config_field("dt", "must be a number, got True")),
    config_case("dt-text", dict(dt="1"), config_field("dt", "must be a number")),
    config_case("span-negative", dict(first_arc_span=-1.0), config_field("first_arc_span", "")),
    config_case("k-sigma-zero", dict(k_sigma=0.0), config_field("k_sigma", "must be finite and")),
    config_case("k-sigma-bool", dict(k_sigma=True), config_field("k_sigma", "must be a number")),
    config_case("rule", dict(rule="greedy"), config_field("rule", "must be one of")),
    config_case("rule-none", dict(rule=None), config_field("rule", "must be one of")),
    config_case("fallback", dict(fallback="panic"), config_field("fallback", "must be one of")),
    config_case("model", dict(model="rk4"), config_field("model", "must be one of")),
    config_case("model-case", dict(model="ARC"), config_field("model", "must be one of")),
    config_case("ellipse", dict(ellipse="box"), config_field("ellipse", "must be one of")),
    config_case("families-empty", dict(families=()), config_field("families", "must be")),
    config_case("families-text", dict(families="words"), config_field("families", "must be")),
    config_case("families-unknown", dict(families=("words", "spline")), "families must be"),
    config_case("families-empty-list", dict(families=[]), config_field("families", "must be")),
    config_case("families-int", dict(families=3), config_field("families", "must be")),
    config_case(
        "risk-negative", dict(risk_weight=-1.0), config_field("risk_weight", "must be finite")
    ),
    config_case("risk-bool", dict(risk_weight=True), config_field("risk_weight", "must be a num")),
    config_case("risk-nan", dict(risk_weight=NAN), config_field("risk_weight", "must be finite")),
    config_case("refine-bool", dict(refine=True), config_field("refine", "must be a RefineConf")),
    config_case("refine-text", dict(refine="yes"), config_field("refine", "must be a RefineConf")),
    refine_case(
        "temperature-bool", dict(temperature=False), refine_field("temperature", "must be a")
    ),
    refine_case(
        "time-weight-bool", dict(time_weight=True), refine_field("time_weight", "must be a")
    ),
    refine_case(
        "time-weight-neg", dict(time_weight=-1.0), refine_field("time_weight", "must be fin")
    ),
    refine_case(
        "time-weight-nan", dict(time_weight=NAN), refine_field("time_weight", "must be fin")
    ),
    refine_case(
        "goal-weight-neg", dict(goal_weight=-1.0), refine_field("goal_weight", "must be fin")
    ),
    refine_case(
        "goal-weight-nan", dict(goal_weight=NAN), refine_field("goal_weight", "must be fin")
    ),
    refine_case(
        "goal-weight-bool", dict(goal_weight=False), refine_field("goal_weight", "must be a")
    ),
    refine_case("optimizer", dict(optimizer="newton"), "optimizer: unknown optax"),
    refine_case("optimizer-2", dict(optimizer="no_such_optimiser"), refine_field("optimizer", "")),
    refine_case("steps-zero", dict(steps=0), refine_field("steps", "must be an int")),
    refine_case("steps-bool", dict(steps=False), refine_field("steps", "must be")),
    refine_case("rate-zero", dict(learning_rate=0.0), refine_field("learning_rate", "must be fin")),
]


# ---------------------------------------------------------------------------------------
# plan / evaluate / simulate / simulate_many

WORLD = scenarios.load("paper-fig4a")
CONFIG = PlannerConfig(num_durations=8, rule="sequential")
KEY = jax.random.key(0)
KEYS = jax.random.split(KEY, 2)
M, P = WORLD.start, WORLD.start_cov


OBS = WORLD.obstacles.shape[0]
BAD_EPS = dataclasses.replace(WORLD, goal_eps=jnp.asarray(-1.0))
BAD_V = dataclasses.replace(WORLD, v_max=jnp.asarray(0.0))
BAD_Q = dataclasses.replace(WORLD, Q=-WORLD.Q)
BAD_RADII = dataclasses.replace(WORLD, obstacle_radii=WORLD.obstacle_radii[:-1])
BAD_POINTS = dataclasses.replace(WORLD, obstacles=WORLD.obstacles[:, :1])
BAD_GOAL = dataclasses.replace(WORLD, goal=WORLD.goal.at[0].set(NAN))
BAD_START_COV = dataclasses.replace(WORLD, start_cov=jnp.zeros((3, 3)))


def plan_case(case_id, b, match, scenario=WORLD, config=CONFIG, fn=None):
    fn = fn or jaxnav.plan
    return pytest.param(lambda: fn(b, scenario, config), match, id=f"plan-{case_id}")


PLAN_CASES = [
    plan_case("scenario-dict", WORLD.belief, "scenario must be a Scenario, got dict", {"a": 1}),
    plan_case("scenario-belief", WORLD.belief, "scenario must be a Scenario", WORLD.belief),
    plan_case("config-dict", WORLD.belief, "config must be a PlannerConfig", config={"h": 3}),
    plan_case("config-class", WORLD.belief, "config must be a PlannerConfig", config=PlannerConfig),
    plan_case("belief-tuple", (M, P), r"b must be a Belief\(mean, cov\), got tuple"),
    plan_case("belief-none", None, "b must be a Belief"),
    plan_case("belief-array", M, "b must be a Belief"),
    plan_case("mean-shape", Belief(M[:2], P), field("mean", "expected shape (3,), got (2,)")),
    plan_case("mean-batched", Belief(M[None], P), field("mean", "expected shape (3,)")),
    plan_case("mean-nan", Belief(M.at[0].set(NAN), P), field("mean", "non-finite")),
    plan_case("mean-inf", Belief(M.at[1].set(INF), P), field("mean", "non-finite")),
    plan_case("mean-bool", Belief(jnp.array([True, False, True]), P), field("mean", "real")),
    plan_case("cov-shape", Belief(M, P[:2, :2]), field("cov", "expected shape (3, 3)")),
    plan_case("cov-batched", Belief(M, P[None]), field("cov", "expected shape (3, 3)")),
    plan_case("cov-negative", Belief(M, -P), field("cov", "not positive definite")),
    plan_case(
        "cov-indefinite", Belief(M, jnp.diag(jnp.array([1.0, -1, 1]))), field("cov", "posit")
    ),
    plan_case("cov-zero", Belief(M, jnp.zeros((3, 3))), field("cov", "not positive definite")),
    plan_case("cov-asym", Belief(M, P + jnp.triu(jnp.ones((3, 3)), 1)), field("cov", "symmetric")),
    plan_case("cov-nan", Belief(M, P.at[0, 0].set(NAN)), field("cov", "non-finite")),
    plan_case("evaluate-cov", Belief(M, -P), field("cov", "positive"), fn=planner.evaluate),
    # a Scenario changed after validation (dataclasses.replace) is checked again
    plan_case("scenario-eps", WORLD.belief, "scenario.goal_eps must be finite and > 0", BAD_EPS),
    plan_case("scenario-v-max", WORLD.belief, "scenario.v_max must be finite and > 0", BAD_V),
    plan_case("scenario-Q", WORLD.belief, r"^scenario\.Q: not positive definite", BAD_Q),
    plan_case(
        "scenario-radii", WORLD.belief, rf"radii .*\({OBS},\), got \({OBS - 1},\)", BAD_RADII
    ),
    plan_case("scenario-points", WORLD.belief, rf"obstacles .*\({OBS}, 2\), got", BAD_POINTS),
    plan_case("scenario-nan", WORLD.belief, "scenario.goal must be finite", BAD_GOAL),
    plan_case("evaluate-scenario", WORLD.belief, "scenario", {}, fn=planner.evaluate),
]


def sim_case(case_id, match, key=KEY, scenario=WORLD, config=CONFIG, many=False, **kw):
    fn = sim.simulate_many if many else jaxnav.simulate
    prefix = "simulate_many" if many else "simulate"
    return pytest.param(lambda: fn(key, scenario, config, **kw), match, id=f"{prefix}-{case_id}")


SIMULATE_CASES = [
    sim_case("scenario-dict", "scenario must be a Scenario, got dict", scenario={"a": 1}),
    sim_case(
        "config-text", "config must be a PlannerConfig or an MPPIConfig, got str", config="fast"
    ),
    sim_case("scenario-eps", "scenario.goal_eps must be finite and > 0", scenario=BAD_EPS),
    sim_case("scenario-R", r"^scenario\.start_cov: not positive", scenario=BAD_START_COV),
    sim_case("max-steps-zero", "max_steps must be an int >= 1, got 0", max_steps=0),
    sim_case("max-steps-negative", "max_steps must be an int >= 1", max_steps=-1),
    sim_case("max-steps-float", "max_steps must be an int >= 1", max_steps=2.0),
    sim_case("max-steps-bool", "max_steps must be an int >= 1, got True", max_steps=True),
    sim_case("stop-text", "stop_on_infeasible must be a bool", stop_on_infeasible="yes"),
    sim_case("stop-int", "stop_on_infeasible must be a bool", stop_on_infeasible=1),
    sim_case("key-int", r"key must be one PRNG key \(jax.random.key\(seed\)\)", key=0),
    sim_case("key-none", "key must be one PRNG key", key=None),
    sim_case("key-batch", "key must be one PRNG key.*shape \\(2,\\)", key=KEYS),
    sim_case("key-float", "key must be one PRNG key", key=jnp.zeros(2)),
    sim_case("scenario", "scenario must be a Scenario, got Belief", KEYS, WORLD.belief, many=True),
    sim_case(
        "max-steps-false",
        "max_steps must be an int >= 1, got False",
        KEYS,
        many=True,
        max_steps=False,
    ),
    sim_case("max-steps-zero", "max_steps must be an int >= 1", KEYS, many=True, max_steps=0),
    sim_case("keys-empty", "keys: an empty batch", KEYS[:0], many=True),
    sim_case("keys-raw-empty", "keys: an empty batch", jnp.zeros((0, 2), jnp.uint32), many=True),
    sim_case("one-key", r"keys must be a batch of PRNG keys .*shape \(\)", KEY, many=True),
    sim_case("int-keys", "keys must be a batch of PRNG keys", jnp.arange(3), many=True),
    sim_case("raw-key", "keys must be a batch", jax.random.PRNGKey(0), many=True),
]


# ---------------------------------------------------------------------------------------
# Reeds-Shepp

Z3, G3 = np.zeros(3), np.ones(3)
PATH = ([1, 0], [0.5, 1.0])
FAR = np.array([1e153, 0.0, 0.0])  # beyond sqrt(finfo(float64).max) / 16 turning radii


def rs_cases():
    cases = []
    bad_pose_pairs = [
        ("start-short", np.zeros(2), G3, 1.0, r"^start must have shape \(3,\)"),
        ("start-batched", np.zeros((1, 3)), G3, 1.0, r"^start must have shape \(3,\)"),
        ("start-text", "origin", G3, 1.0, "^start must be real numbers"),
        ("start-none", None, G3, 1.0, "^start must be real numbers"),
        ("start-bool", np.array([True, False, True]), G3, 1.0, "^start must be real numbers"),
        ("goal-nan", Z3, np.array([0.0, NAN, 0.0]), 1.0, "^goal must be finite"),
        ("goal-inf", Z3, np.array([0.0, INF, 0.0]), 1.0, "^goal must be finite"),
        ("radius-zero", Z3, G3, 0.0, "^turning_radius must be > 0"),
        ("radius-negative", Z3, G3, -1.0, "^turning_radius must be > 0"),
        ("radius-inf", Z3, G3, INF, "^turning_radius must be finite"),
        ("radius-nan", Z3, G3, NAN, "^turning_radius must be finite"),
        ("radius-bool", Z3, G3, True, "^turning_radius must be real numbers"),
        ("radius-array", Z3, G3, np.array([1.0]), r"^turning_radius must have shape \(\)"),
        ("goal-overflows", Z3, FAR, 1.0, "^turning_radius too small for the distance"),
        ("radius-underflows", Z3, G3, 1e-160, "^turning_radius too small.*limit of float64"),
        (
            "float32-overflows",
            np.zeros(3, np.float32),
            np.array([2e18, 0.0, 0.0], np.float32),
            np.float32(1.0),
            "^turning_radius too small.*limit of float32",
        ),
    ]
    for fn in (rs.distance, rs.shortest, rs.all_paths):
        for case_id, start, goal, r, match in bad_pose_pairs:
            cases.append(
                pytest.param(
                    lambda fn=fn, a=start, b=goal, r=r: fn(a, b, r),
                    match,
                    id=f"rs-{fn.__name__}-{case_id}",
                )
            )
    cases += [
        pytest.param(
            lambda: rs.integrate(Z3, ([1, 0], [0.5, NAN]), 1.0), r"path\.lengths", id="rs-nan-path"
        ),
        pytest.param(
            lambda: rs.integrate(Z3, ([2, 0], [0.5, 1.0]), 1.0), r"path\.steer", id="rs-k"
        ),
        pytest.param(
            lambda: rs.integrate(Z3, ([0.5, 0], [0.5, 1.0]), 1.0), "steer", id="rs-k-frac"
        ),
        pytest.param(
            lambda: rs.integrate(Z3, ([1, 0, 1], [0.5, 1.0]), 1.0), "must match", id="rs-n"
        ),
        pytest.param(lambda: rs.integrate(Z3, None, 1.0), "path must be a Path", id="rs-path-none"),
        pytest.param(
            lambda: rs.integrate(Z3, ([[1, 0]], [[0.5, 1.0]]), 1.0), "1 dimension", id="rs-path-2d"
        ),
        pytest.param(lambda: rs.integrate(Z3, PATH, 0.0), "turning_radius", id="rs-integrate-r"),
        pytest.param(
            lambda: rs.integrate([NAN, 0, 0], PATH, 1.0), "start must be finite", id="rs-int-start"
        ),
        pytest.param(lambda: rs.controls(PATH, 1.0, 1.0, 0.0, 3), "^dt must be > 0", id="rs-dt"),
        pytest.param(lambda: rs.controls(PATH, 1.0, 1.0, True, 3), "^dt must be real", id="rs-dtb"),
        pytest.param(lambda: rs.controls(PATH, 1.0, -1.0, 0.1, 3), "^v_max must be", id="rs-vmax"),
        pytest.param(lambda: rs.controls(PATH, 1.0, 1.0, 0.1, 0), "^horizon must be", id="rs-N0"),
        pytest.param(lambda: rs.controls(PATH, 1.0, 1.0, 0.1, 2.0), "^horizon must be", id="rs-Nf"),
        pytest.param(lambda: rs.sample(Z3, PATH, 1.0, 0), "^num must be >= 1", id="rs-num"),
        pytest.param(lambda: rs.sample(Z3, PATH, 1.0, True), "^num must be a Python", id="rs-numb"),
        pytest.param(lambda: rs.pose_at(Z3, PATH, 1.0, NAN), "^s must be finite", id="rs-s"),
        pytest.param(lambda: rs.pose_at(Z3, PATH, 1.0, [0.1, 0.2]), "^s must have", id="rs-s-vec"),
        pytest.param(lambda: rs.length(([1, 0], [NAN, 1.0])), r"^path\.lengths", id="rs-length"),
    ]
    return cases


# ---------------------------------------------------------------------------------------
# Dynamics and belief

B = Belief(jnp.zeros(3), jnp.eye(3))
U, US, Q2, R3 = jnp.ones(2), jnp.ones((2, 2)), jnp.eye(2), jnp.eye(3)
GOOD3 = [[0.04, 0.01, 0.0], [0.01, 0.04, 0.0], [0.0, 0.0, 0.01]]


def case(case_id, call, match):
    return pytest.param(call, match, id=case_id)


DYNAMICS_CASES = [
    case("step-u-3", lambda: dynamics.step(jnp.zeros(3), jnp.ones(3), 1.0), field("u", "shape")),
    case("step-u-2x2", lambda: dynamics.step(jnp.zeros(3), US, 1.0), field("u", "shape")),
    case("step-u-empty", lambda: dynamics.step(jnp.zeros(3), jnp.ones((0, 3)), 1.0), field("u")),
    case("step-x", lambda: dynamics.step(jnp.zeros(2), U, 1.0), field("x", "shape (3,)")),
    case("step-dt-vec", lambda: dynamics.step(jnp.zeros(3), U, jnp.ones(2)), field("dt", "scalar")),
    case("step-dt-zero", lambda: dynamics.step(jnp.zeros(3), U, 0.0), field("dt", "> 0 s")),
    case("step-dt-neg", lambda: dynamics.step(jnp.zeros(3), U, -1.0), field("dt", "> 0 s")),
    case("jac-dt-nan", lambda: dynamics.jacobians(jnp.zeros(3), U, NAN), field("dt", "finite")),
    case("step-model", lambda: dynamics.step(jnp.zeros(3), U, 1.0, model="rk4"), field("model")),
    case("jac-model", lambda: dynamics.jacobians(jnp.zeros(3), U, 1.0, model="rk4"), "^model"),
]

BELIEF_CASES = [
    # check_covariance / make_belief / check_dt / check_controls
    case("Q-shape", lambda: belief.check_covariance("Q", np.eye(3), 2), field("Q", "shape")),
    case(
        "Q-nan", lambda: belief.check_covariance("Q", [[1.0, 0], [0, NAN]], 2), field("Q", "non-f")
    ),
    case("Q-inf", lambda: belief.check_covariance("Q", [[INF, 0], [0, 1]], 2), field("Q", "non-f")),
    case(
        "Q-asym",
        lambda: belief.check_covariance("Q", [[1.0, 0.5], [0.4, 1]], 2),
        field("Q", "symm"),
    ),
    case(
        "Q-not-pd", lambda: belief.check_covariance("Q", [[1.0, 2], [2, 1]], 2), field("Q", "pos")
    ),
    case("Q-zero", lambda: belief.check_covariance("Q", np.zeros((2, 2)), 2), field("Q", "posit")),
    case(
        "Q-text",
        lambda: belief.check_covariance("Q", [["a", "b"], ["c", "d"]], 2),
        field("Q", "re"),
    ),
    case("R-shape", lambda: belief.check_covariance("R", np.eye(2), 3), field("R", "shape")),
    case("R-not-pd", lambda: belief.check_covariance("R", -np.eye(3), 3), field("R", "positive")),
    case(
        "R-asym",
        lambda: belief.check_covariance("R", np.triu(np.ones((3, 3))), 3),
        field("R", "symmetric"),
    ),
    case("cov-shape", lambda: belief.make_belief(np.zeros(3), np.eye(2)), field("cov", "shape")),
    case(
        "cov-nan",
        lambda: belief.make_belief(np.zeros(3), np.full((3, 3), NAN)),
        field("cov", "non-finite"),
    ),
    case(
        "cov-asym",
        lambda: belief.make_belief(np.zeros(3), np.triu(np.ones((3, 3)))),
        field("cov", "symm"),
    ),
    case(
        "cov-not-pd",
        lambda: belief.make_belief(np.zeros(3), np.diag([1.0, -1, 1])),
        field("cov", "positive"),
    ),
    case("mean-shape", lambda: belief.make_belief(np.zeros(2), GOOD3), field("mean", "shape")),
    case("mean-nan", lambda: belief.make_belief([0.0, NAN, 0.0], GOOD3), field("mean", "non-fin")),
    case("dt-zero", lambda: belief.check_dt(0.0), field("dt", "> 0")),
    case("dt-negative", lambda: belief.check_dt(-0.1), field("dt", "> 0")),
    case("dt-nan", lambda: belief.check_dt(NAN), field("dt", "finite")),
    case("dt-inf", lambda: belief.check_dt(INF), field("dt", "finite")),
    case("dt-array", lambda: belief.check_dt([0.1, 0.2]), field("dt", "scalar")),
    case("dt-bool", lambda: belief.check_dt(True), field("dt", "real numbers")),
    case("us-shape", lambda: belief.check_controls(np.ones((4, 3))), field("us", "shape")),
    case("us-empty", lambda: belief.check_controls(np.ones((0, 2))), field("us", "shape")),
    case("us-nan", lambda: belief.check_controls([[1.0, NAN]]), field("us", "non-finite")),
    case(
        "us-frac-neg",
        lambda: belief.check_controls([[[1, 0, 1.5], [1, 0, -0.5]]]),
        field("us", "≥ 0"),
    ),
    case(
        "us-frac-sum",
        lambda: belief.check_controls([[[1, 0, 0.5], [1, 0, 0.4]]]),
        field("us", "sum"),
    ),
    case(
        "u-shape", lambda: belief.check_controls(np.ones(3), "u", steps=False), field("u", "shape")
    ),
    case(
        "u-frac-sum",
        lambda: belief.check_controls([[1, 0, 0.9]], "u", steps=False),
        field("u", "sum to 1"),
    ),
    # predict / update / rollout: shapes, model, dt, the belief itself
    case("predict-Q", lambda: belief.predict(B, U, 1.0, jnp.eye(3)), field("Q", "shape (2, 2)")),
    case("predict-cov", lambda: belief.predict(Belief(jnp.zeros(3), Q2), U, 1.0, Q2), field("cov")),
    case("predict-mean", lambda: belief.predict(Belief(jnp.zeros(2), R3), U, 1.0, Q2), "^mean"),
    case(
        "predict-batched",
        lambda: belief.predict(Belief(jnp.zeros((4, 3)), R3), U, 1.0, Q2),
        field("mean", "vmap for batches"),
    ),
    case("predict-u", lambda: belief.predict(B, jnp.ones(3), 1.0, Q2), field("u", "shape (3,)")),
    case("predict-dt-zero", lambda: belief.predict(B, U, 0.0, Q2), field("dt", "> 0 s")),
    case("predict-dt-neg", lambda: belief.predict(B, U, -1.0, Q2), field("dt", "> 0 s")),
    case("predict-dt-nan", lambda: belief.predict(B, U, NAN, Q2), field("dt", "finite")),
    case("predict-model", lambda: belief.predict(B, U, 1.0, Q2, "rk"), field("model", "unknown")),
    case(
        "predict-tuple", lambda: belief.predict((B.mean, B.cov), U, 1.0, Q2), field("b", "Belief")
    ),
    case("update-z", lambda: belief.update(B, jnp.ones(2), R3), field("z", "shape (3,)")),
    case("update-R", lambda: belief.update(B, jnp.ones(3), Q2), field("R", "shape (3, 3)")),
    case("update-H", lambda: belief.update(B, jnp.ones(2), Q2, Q2), field("H", "(m, 3)")),
    case("update-H-1d", lambda: belief.update(B, jnp.ones(3), R3, jnp.ones(3)), field("H")),
    case(
        "update-mean",
        lambda: belief.update(Belief(jnp.zeros(4), R3), jnp.ones(3), R3),
        field("mean, cov", "expected shapes"),
    ),
    case("update-none", lambda: belief.update(None, jnp.ones(3), R3), field("b", "got NoneType")),
    case("rollout-us-2x3", lambda: belief.rollout(B, jnp.ones((2, 3)), 1.0, Q2), field("us")),
    case("rollout-us-1d", lambda: belief.rollout(B, jnp.ones(2), 1.0, Q2), field("us", "shape")),
    case("rollout-us-empty", lambda: belief.rollout(B, jnp.ones((0, 2)), 1.0, Q2), field("us")),
    case("rollout-P-zero", lambda: belief.rollout(B, jnp.ones((2, 0, 3)), 1.0, Q2), field("us")),
    case("rollout-cov", lambda: belief.rollout(Belief(jnp.zeros(3), G3), US, 1.0, Q2), "^cov"),
    case("rollout-Q", lambda: belief.rollout(B, US, 1.0, jnp.ones(2)), field("Q", "shape")),
    case("rollout-dt-zero", lambda: belief.rollout(B, US, 0.0, Q2), field("dt", "> 0 s")),
    case("rollout-dt-neg", lambda: belief.rollout(B, US, -0.5, Q2), field("dt", "> 0 s")),
    case("rollout-dt-inf", lambda: belief.rollout(B, US, INF, Q2), field("dt", "finite")),
    case("rollout-dt-vec", lambda: belief.rollout(B, US, jnp.ones(2), Q2), field("dt", "scalar")),
    case("rollout-model", lambda: belief.rollout(B, US, 1.0, Q2, "x"), field("model", "unknown")),
    case("rollout-tuple", lambda: belief.rollout((B.mean, B.cov), US, 1.0, Q2), field("b")),
]


# ---------------------------------------------------------------------------------------
# Reward parameters and reward functions; candidates

GOOD_PARAMS = dict(goal=[1.0, 2.0], goal_eps=0.5, obstacles=[[0.0, 0.0], [1.0, 1.0]])


def params_case(case_id, changes, name):
    return pytest.param(
        lambda: rw.make_reward_params(**{**GOOD_PARAMS, **changes}),
        f"^{name}:",
        id=f"reward-params-{case_id}",
    )


REWARD_PARAMS = rw.make_reward_params(goal=[1.0, 2.0], goal_eps=0.5, obstacles=[[1.0, 1.0]])
MEANS, COVS = jnp.zeros((1, 3)), jnp.eye(3)[None]

REWARD_CASES = [
    params_case("goal-shape", dict(goal=[1.0, 2.0, 3.0]), "goal"),
    params_case("goal-nan", dict(goal=[NAN, 0.0]), "goal"),
    params_case("goal-text", dict(goal="here"), "goal"),
    params_case("eps-zero", dict(goal_eps=0.0), "goal_eps"),
    params_case("eps-negative", dict(goal_eps=-1.0), "goal_eps"),
    params_case("eps-inf", dict(goal_eps=INF), "goal_eps"),
    params_case("eps-vector", dict(goal_eps=[0.5, 0.5]), "goal_eps"),
    params_case("obstacles-flat", dict(obstacles=[1.0, 2.0]), "obstacles"),
    params_case("obstacles-3", dict(obstacles=[[1.0, 2.0, 3.0]]), "obstacles"),
    params_case("obstacles-inf", dict(obstacles=[[INF, 0.0]]), "obstacles"),
    params_case("radii-negative", dict(obstacle_radii=[0.1, -0.1]), "obstacle_radii"),
    params_case("radii-length", dict(obstacle_radii=[0.1, 0.1, 0.1]), "obstacle_radii"),
    params_case("radii-nan", dict(obstacle_radii=[0.1, NAN]), "obstacle_radii"),
    params_case("vehicle-radius-negative", dict(vehicle_radius=-0.5), "vehicle_radius"),
    params_case("vehicle-radius-vector", dict(vehicle_radius=[0.1]), "vehicle_radius"),
    params_case("k-sigma-zero", dict(k_sigma=0.0), "k_sigma"),
    params_case("k-sigma-negative", dict(k_sigma=-1.0), "k_sigma"),
    params_case("k-sigma-nan", dict(k_sigma=NAN), "k_sigma"),
    params_case("dtype-int", dict(dtype=np.int32), "dtype"),
]
for _fn in (rw.step_rewards, rw.reward, rw.obstacle_margin):
    _name = f"reward-{_fn.__name__}"
    REWARD_CASES += [
        case(
            f"{_name}-ellipse",
            lambda f=_fn: f(MEANS, COVS, REWARD_PARAMS, ellipse="mahalanobis"),
            field("ellipse", "expected one of"),
        ),
        case(f"{_name}-means", lambda f=_fn: f(MEANS[0], COVS, REWARD_PARAMS), field("means")),
        case(
            f"{_name}-covs",
            lambda f=_fn: f(MEANS, COVS[:, :2, :2], REWARD_PARAMS),
            field("covs", "to match means"),
        ),
    ]
REWARD_CASES.append(
    case(
        "reward-smooth-ellipse",
        lambda: rw.smooth_reward(MEANS, COVS, REWARD_PARAMS, 0.1, ellipse="Full"),
        field("ellipse"),
    )
)

CANDIDATE_CASES = [
    case(
        "candidates-family",
        lambda: cand.generate(Z3, G3, 1.0, 1.0, 8, 0.1, ("words", "spline")),
        "families must be a non-empty subset",
    ),
]


CASES = (
    FILE_CASES
    + MAKE_CASES
    + CONFIG_CASES
    + PLAN_CASES
    + SIMULATE_CASES
    + rs_cases()
    + DYNAMICS_CASES
    + BELIEF_CASES
    + REWARD_CASES
    + CANDIDATE_CASES
)


@pytest.fixture
def full_tracebacks():
    """JAX hides its own frames from tracebacks by default; show them, to see tracing."""
    old = jax.config.jax_traceback_filtering
    jax.config.update("jax_traceback_filtering", "off")
    yield
    jax.config.update("jax_traceback_filtering", old)


def _jax_frames(excinfo) -> list[str]:
    """Frames between the call and the raise that lie inside the jax package."""
    jax_dir = os.path.dirname(jax.__file__) + os.sep
    return [str(entry.path) for entry in excinfo.traceback if str(entry.path).startswith(jax_dir)]


@pytest.mark.parametrize(("call", "match"), CASES)
def test_bad_input_is_refused_at_the_boundary(call, match, full_tracebacks):
    """Refused with a ValueError naming the field, and before JAX traces anything."""
    with pytest.raises(ValueError, match=match) as excinfo:
        call()
    assert not _jax_frames(excinfo), f"raised while tracing: {_jax_frames(excinfo)}"


def test_the_tracing_check_can_fail(full_tracebacks):
    """The frame check above sees a ValueError raised inside jit (so it is not vacuous)."""

    def traced(x):
        raise ValueError("inside")

    with pytest.raises(ValueError, match="inside") as excinfo:
        jax.jit(traced)(jnp.ones(3))
    assert _jax_frames(excinfo)


def test_case_ids_are_unique():
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids))


@pytest.mark.parametrize("shape", [(3, 7), (0, 7, 3), (3, 7, 2)])
def test_reward_and_risk_refuses_controls_of_the_wrong_shape(shape):
    """Rule "chance"'s per-candidate scoring names ``us`` when its controls are not (N, P, 3)."""
    s = jaxnav.scenarios.load("paper-fig4a")
    with pytest.raises(ValueError, match=r"^us: "):
        jaxnav.planner.scoring.reward_and_risk(
            s.belief, jnp.zeros(shape), s, jaxnav.PlannerConfig()
        )
