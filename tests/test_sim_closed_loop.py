"""Closed-loop smoke tests per scenario, the safety stop, metrics and the grid table."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from mpc_wall.safety import SafetyConfig
from mpc_wall.sim.env import SimConfig, grader_distance, run_episode
from mpc_wall.sim.metrics import settling_time, summarise
from mpc_wall.sim.report import compare
from mpc_wall.sim.scenarios import SUITE, Scenario, grid_names, make_scenario


@pytest.mark.parametrize("name", list(SUITE) + ["grid_d0.25_v2.0"])
def test_smoke_each_scenario(name):
    scenario = make_scenario(name)
    log = run_episode(scenario, "pd", max_time=2.0)
    assert log.t.size >= 70 and not log.collided
    assert np.all(np.isfinite(log.x)) and np.all(np.abs(log.steering) <= 0.34 + 1e-12)
    m = summarise(log, scenario)
    assert m["mean_abs_error"] is not None and m["min_clearance"] > 0.0
    json.dumps(m, allow_nan=False)


def test_deterministic_with_seed():
    sc = make_scenario("irregular")
    a = run_episode(sc, "pd", SimConfig(seed=5), max_time=3.0)
    b = run_episode(sc, "pd", SimConfig(seed=5), max_time=3.0)
    c = run_episode(sc, "pd", SimConfig(seed=6), max_time=3.0)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.y, c.y)


def test_obstacle_safety_stop_fires_without_collision():
    sc = make_scenario("obstacle")
    log = run_episode(sc, "pd")
    m = summarise(log, sc)
    assert m["safety_stops"] >= 1 and not m["collision"] and m["completed"] and not m["failed"]
    assert m["min_clearance"] > 0.1


def test_straight_pd_converges_to_desired_distance():
    sc = make_scenario("straight")
    log = run_episode(sc, "pd")
    m = summarise(log, sc)
    assert m["completed"] and m["safety_stops"] == 0
    tail = np.abs(log.true_distance[log.t > 8.0] - sc.desired_distance)
    assert tail.max() < 0.05


def test_safety_overrides_autonomy():
    # a wall right ahead and an autonomy that would drive into it (the laws here cap their own speed by the
    # monitor's zone, so a stand-in that does not): the mux must command speed 0
    class Reckless:
        config = SimpleNamespace(safety=SafetyConfig())

        def step(self, *args, **kwargs):
            return SimpleNamespace(steering_angle=0.34, speed=1.0, source="probe", distance_error=0.0,
                                   solve_time=0.0)

    sc = replace(make_scenario("grid_d1.00_v1.0"), start=(-0.7, 1.0, 0.0))
    log = run_episode(sc, "pd", max_time=0.5, follower=Reckless())
    assert log.safety_stop[0] and log.drive_speed[0] == 0.0 and log.cmd_speed[0] > 0.0
    # the seed's law itself asks for no speed there: its free arc is shorter than standstill's distance
    log = run_episode(sc, "pd", max_time=0.5)
    assert log.cmd_speed[0] == 0.0 and not log.collided


def test_settling_time_and_grader():
    t = np.arange(0, 5, 0.5)
    e = np.array([0.5, 0.3, 0.2, 0.05, 0.2, 0.05, 0.01, 0.0, 0.0, 0.0])
    assert settling_time(t, e, 0.0, 5.0) == pytest.approx(2.5)
    assert settling_time(t, np.full(10, 0.5), 0.0, 5.0) == math.inf
    # a right wall at y = -1: points with 0 < x < 1.5 have |y| = 1
    a = np.linspace(-2.3, 2.3, 200)
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(a) < 0, -1.0 / np.sin(a), np.inf)
    assert grader_distance(r, a, -1) == pytest.approx(1.0)
    assert math.isnan(grader_distance(r, a, 1))


def test_scenario_validation():
    with pytest.raises(ValueError, match="side"):
        replace(make_scenario("straight"), side=0)
    with pytest.raises(ValueError, match="unknown scenario"):
        make_scenario("moon")
    assert isinstance(make_scenario("grid_d0.75_v1.5"), Scenario)
    assert len(grid_names()) == 24


def test_grid_produces_table(tmp_path):
    cells = ["grid_d0.50_v1.0", "grid_d1.50_v2.0"]
    payload = compare(tmp_path, scenarios=cells, controllers=["pd"], jobs=1, progress=False)
    runs = {m["scenario"]: m for m in payload["runs"]}
    assert set(runs) == set(cells)
    for m in runs.values():
        assert m["group"] == "grid" and "cumulative_abs_error" in m and isinstance(m["failed"], bool)
    md = (tmp_path / "report.md").read_text()
    assert "Front-turn grid" in md and "| 0.5 |" in md
    assert (tmp_path / "plots" / "grid_error_pd.png").exists()
    assert (tmp_path / "plots" / "grid_failures.png").exists()
