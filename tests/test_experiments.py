"""Pure pieces of the experiment scripts (the scripts themselves run for minutes)."""

import importlib.util
from pathlib import Path

import pytest

from jaxnav import sweep

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_candidate_curve_pools_the_worlds_per_candidate_count():
    curve = _load("candidate_curve").curve
    rows = [
        {"variant": "G=16", "success": True, "collision": False, "time": 9.0},
        {"variant": "G=16", "success": False, "collision": True, "time": 3.0},
        {"variant": "G=32", "success": True, "collision": False, "time": 8.0},
        {"variant": "G=32", "success": True, "collision": False, "time": 10.0},
        {"variant": "G=32", "success": False, "collision": False, "time": 60.0},
        {"variant": "G=64", "success": True, "collision": False, "time": 1.0},  # not asked
    ]
    table = curve(rows, [16, 32], {16: 1.5, 32: 3.0})
    assert [e["durations"] for e in table] == [16, 32]
    assert [e["episodes"] for e in table] == [2, 3]
    assert table[0]["success"] == 0.5 and table[0]["collision"] == 0.5
    assert table[1]["success"] == pytest.approx(2 / 3) and table[1]["collision"] == 0.0
    assert (table[1]["success_lo"], table[1]["success_hi"]) == sweep.wilson_interval(2, 3)
    assert table[1]["decision_ms"] == 3.0
    # time to the goal over the successful episodes only; one success has no interval
    assert (table[0]["time"], table[0]["time_ci"]) == (9.0, None)
    assert table[1]["time"] == 9.0 and table[1]["time_ci"] > 0
