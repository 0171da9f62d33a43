"""The generalisation suite (`mpc-wall generalise`): plan, outcome classification, loops, CPU load, CLI, quick run."""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from mpc_wall.sim import generalise as gen
from mpc_wall.sim.cli import main
from mpc_wall.sim.env import run_episode
from mpc_wall.sim.scenarios import make_scenario


def test_plan_is_deterministic_and_pairs_controllers():
    a = gen.plan(10, seed=3)
    b = gen.plan(10, seed=3)
    assert a == b
    assert len(a) == 10 * gen.RUNS_PER_WORLD * len(gen.PLANTS) * len(gen.CONTROLLERS)
    assert gen.plan(10, seed=4) != a
    by_key = {}
    for spec in a:
        by_key.setdefault(spec.key, []).append(spec)
    for specs in by_key.values():  # every controller gets the same draw
        assert {s.controller for s in specs} == set(gen.CONTROLLERS)
        assert len({replace(s, controller="pd") for s in specs}) == 1
    v = [s.velocity for s in a]
    d = [s.desired_distance for s in a]
    assert gen.SPEED_RANGE[0] <= min(v) and max(v) <= gen.SPEED_RANGE[1]
    assert gen.DISTANCE_RANGE[0] <= min(d) and max(d) <= gen.DISTANCE_RANGE[1]
    assert {s.family for s in a} == set(__import__("mpc_wall.sim.generator", fromlist=["x"]).FAMILIES)


def test_plan_draws_of_one_plant_do_not_depend_on_the_others():
    both = [s for s in gen.plan(6, seed=1) if s.plant == "single_track"]
    alone = gen.plan(6, seed=1, plants=("single_track",))
    assert both == alone


def test_default_suite_has_at_least_300_runs_per_controller_and_quick_at_least_60():
    full = gen.plan(gen.DEFAULT_WORLDS)
    assert sum(s.controller == "mpc" for s in full) >= 300
    assert len(gen.plan(gen.QUICK_WORLDS)) >= 60


@pytest.mark.parametrize("bad", [0, -3])
def test_plan_rejects_no_worlds(bad):
    with pytest.raises(ValueError, match="worlds"):
        gen.plan(bad)


def _circle(n: int = 400, turns: float = 1.0, r: float = 2.0):
    phi = np.linspace(0.0, 2 * math.pi * turns, n)
    return r * np.sin(phi), r * (1 - np.cos(phi)), phi


def test_heading_excess_zero_for_a_car_on_the_route_even_around_a_lap():
    x, y, th = _circle(600, 1.0, 3.0)
    path = np.column_stack([x, y])
    assert gen.heading_excess(path, x, y, th) < 0.2  # one lap that the route needs is no loop


def test_heading_excess_flags_a_full_circle_on_a_straight_route():
    path = np.column_stack([np.linspace(0.0, 30.0, 300), np.zeros(300)])
    x, y, th = _circle(400, 1.2, 1.0)  # a 1.2-turn circle near the route's start
    assert gen.heading_excess(path, x, y, th) > gen.LOOP_ANGLE
    assert gen.heading_excess(path, np.linspace(0, 10, 50), np.zeros(50), np.zeros(50)) < 1e-9


def _log(t, x, y, stop, end="timeout", collided=False, contact_speed=math.nan):
    return SimpleNamespace(t=np.asarray(t, float), x=np.asarray(x, float), y=np.asarray(y, float),
                           safety_stop=np.asarray(stop, bool), end_reason=end, collided=collided,
                           contact_speed=contact_speed)


@pytest.mark.parametrize(("kwargs", "excess", "expected"), [
    ({"collided": True, "end": "collision", "contact_speed": 0.8}, 0.0, "collision"),
    ({"collided": True, "end": "collision", "contact_speed": 0.0}, 0.0, "struck"),
    ({"collided": True, "end": "collision", "contact_speed": 0.05}, 0.0, "struck"),
    ({"collided": True, "end": "collision", "contact_speed": 0.06}, 0.0, "collision"),
    ({"end": "finished"}, 7.0, "finished"),
    ({}, 7.0, "circling"),
    ({"stop_all": True}, 0.0, "held"),
    ({"still": True}, 0.0, "stalled"),
    ({}, 0.0, "timeout"),
])
def test_classify(kwargs, excess, expected):
    t = np.arange(0, 20, 0.025)
    x = np.zeros_like(t) if kwargs.get("still") else t * 1.0
    stop = np.ones_like(t) if kwargs.get("stop_all") else np.zeros_like(t)
    log = _log(t, x, np.zeros_like(t), stop, kwargs.get("end", "timeout"), kwargs.get("collided", False),
               kwargs.get("contact_speed", math.nan))
    assert gen.classify(log, None, excess) == expected


def test_summary_counts_and_changed_outcomes():
    rows = [{"key": "a", "controller": "mpc", "family": "track", "plant": "kinematic", "outcome": "finished",
             "loops": False, "mean_abs_error_m": 0.1, "abs_errors": [0.1, 0.2]},
            {"key": "b", "controller": "mpc", "family": "corridor", "plant": "kinematic", "outcome": "collision",
             "loops": True, "mean_abs_error_m": 0.3, "abs_errors": [0.3]},
            {"key": "a", "controller": "pd", "family": "track", "plant": "kinematic", "outcome": "held",
             "loops": False, "mean_abs_error_m": None, "abs_errors": []}]
    s = gen.summarise(rows)
    assert s["mpc"]["runs"] == 2 and s["mpc"]["finished"] == 1 and s["mpc"]["collisions"] == 1
    assert s["mpc"]["loops"] == 1 and s["pd"]["safety_stops"] == 1 and s["pd"]["timeouts"] == 0
    assert s["pd"]["not_finished"] == 1
    assert s["mpc"]["mean_abs_error_m"] == pytest.approx(0.2)
    assert s["mpc"]["by_family"]["track"]["finished"] == 1
    rt = [dict(rows[0], outcome="timeout"), dict(rows[2])]
    assert gen.changed_outcomes(rows, rt) == [{"key": "a", "controller": "mpc", "deterministic": "finished",
                                               "realtime": "timeout"}]
    assert gen.worst(rows, "mpc", 1)[0]["key"] == "b"


def _cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / 100.0  # utime + stime [clock ticks]


def test_cpu_load_keeps_a_core_busy_and_stops():
    with gen.CpuLoad() as load:
        pid = load.process.pid
        assert load.process.is_alive()
        time.sleep(1.0)
        busy = _cpu_seconds(pid)
    assert busy > 0.2  # [s] of CPU in ~1 s (a busy loop takes ~1 s; generous for a shared machine)
    assert not load.process.is_alive()


def test_measured_speed_switch_reaches_the_follower():
    seen = []

    class Probe:
        config = SimpleNamespace(safety=__import__("mpc_wall.safety", fromlist=["x"]).SafetyConfig())

        def step(self, *args, speed=None, **kwargs):
            seen.append(speed)
            return SimpleNamespace(steering_angle=0.0, speed=1.0, source="probe", distance_error=0.0, solve_time=0.0)

    scenario = make_scenario("straight")
    run_episode(scenario, "pd", follower=Probe(), max_time=0.2)
    assert seen and all(s is not None for s in seen)
    seen.clear()
    run_episode(scenario, "pd", follower=Probe(), max_time=0.2, measured_speed=False)
    assert seen and all(s is None for s in seen)


def test_scenario_start_state_reaches_the_plant():
    scenario = replace(make_scenario("straight"), start_speed=1.2, start_steering=0.1)
    log = run_episode(scenario, "pd", max_time=0.05)
    assert log.speed[0] == pytest.approx(1.2)
    assert log.steering[0] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="start_speed"):
        replace(scenario, start_speed=-1.0)
    with pytest.raises(ValueError, match="start_steering"):
        replace(scenario, start_steering=math.nan)


@pytest.mark.parametrize(("args", "message"), [
    (["--worlds", "0"], "whole number >= 1"),
    (["--worlds", "-2"], "whole number >= 1"),
    (["--jobs", "0"], "whole number >= 1"),
    (["--seed", "-1"], "whole number >= 0"),
    (["--controllers", "foo"], "unknown controller"),
    (["--plant", "boat"], "invalid choice"),
])
def test_cli_rejects_bad_arguments_in_one_line(args, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["generalise", "--out", str(tmp_path / "g"), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1]
    assert not (tmp_path / "g").exists()  # checked before any work


def test_quick_suite_runs_and_writes_its_report(tmp_path):
    out = tmp_path / "g"
    code = main(["generalise", "--quick", "--out", str(out), "--no-progress"])
    assert code == 0
    payload = json.loads((out / "results.json").read_text())
    assert payload["settings"]["runs"] >= 60
    for controller in gen.CONTROLLERS:
        s = payload["summary"][controller]
        assert set(s) >= {"runs", "finished", "collisions", "safety_stops", "timeouts", "loops", "mean_abs_error_m",
                          "p95_abs_error_m", "by_family"}
        assert s["runs"] == payload["settings"]["runs"] // len(gen.CONTROLLERS)
        o = s["outcomes"]
        assert sum(o.values()) == s["runs"] and s["not_finished"] == s["runs"] - s["finished"]
        assert s["timeouts"] == o.get("timeout", 0) and s["safety_stops"] == o.get("held", 0)
        assert s["errors"] == 0
    assert len(payload["runs"]) == payload["settings"]["runs"]
    assert all(r["outcome"] in gen.OUTCOMES for r in payload["runs"])
    text = (out / "generalise.md").read_text()
    assert text.index("## Verdict") < text.index("## All runs")
    pngs = list((out / "plots").glob("*.png"))
    assert len(pngs) == sum(len(v) for v in payload["worst"].values())


def _constant_follower(speed: float):
    class Constant:
        config = SimpleNamespace(safety=__import__("mpc_wall.safety", fromlist=["x"]).SafetyConfig())

        def step(self, *args, **kwargs):
            return SimpleNamespace(steering_angle=0.0, speed=speed, source="probe", distance_error=0.0,
                                   solve_time=0.0)

    return Constant()


def test_a_standing_car_ends_the_run_early_and_a_moving_one_does_not():
    scenario = make_scenario("straight")
    log = run_episode(scenario, "pd", follower=_constant_follower(0.0), max_time=10.0, max_standstill=2.0)
    assert log.end_reason == "standstill"
    assert 2.0 <= log.t[-1] + log.dt <= 2.2
    log = run_episode(scenario, "pd", follower=_constant_follower(0.5), max_time=3.0, max_standstill=2.0)
    assert log.end_reason == "timeout" and log.t[-1] > 2.9
    assert run_episode(scenario, "pd", follower=_constant_follower(0.0), max_time=3.0).end_reason == "timeout"


def test_classify_prefers_circling_to_held_and_reads_an_early_standstill():
    t = np.arange(0, 20, 0.025)
    held = _log(t, np.zeros_like(t), np.zeros_like(t), np.ones_like(t), "standstill")
    assert gen.classify(held, None, 7.0) == "circling"
    assert gen.classify(held, None, 0.0) == "held"
    still = _log(t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t), "standstill")
    assert gen.classify(still, None, 0.0) == "stalled"


def test_paired_error_uses_only_the_draws_both_finished():
    rows = [{"key": "a", "controller": "mpc", "outcome": "finished", "mean_abs_error_m": 0.1},
            {"key": "a", "controller": "pd", "outcome": "finished", "mean_abs_error_m": 0.3},
            {"key": "b", "controller": "mpc", "outcome": "finished", "mean_abs_error_m": 0.9},
            {"key": "b", "controller": "pd", "outcome": "held", "mean_abs_error_m": 0.05}]
    assert gen.paired_error(rows, "mpc", "pd") == (1, pytest.approx(0.1), pytest.approx(0.3))
    assert gen.paired_error(rows[2:], "mpc", "pd") == (0, None, None)


@pytest.mark.parametrize(("field", "value"), [("plant", "boat"), ("controller", "foo"), ("vehicle", "truck"),
                                              ("lidar", "radar"), ("velocity", 0.0), ("dropout_prob", 2.0),
                                              ("sim_seed", -1), ("use_map", 1)])
def test_run_spec_is_validated(field, value):
    spec = gen.plan(1)[0]
    with pytest.raises(ValueError, match=field):
        replace(spec, **{field: value})


def test_plan_rejects_unknown_plants_and_controllers():
    with pytest.raises(ValueError, match="boat"):
        gen.plan(2, plants=("boat",))
    with pytest.raises(ValueError, match="foo"):
        gen.plan(2, controllers=("foo",))


def test_a_run_repeats_exactly_and_its_noise_follows_its_seed():
    spec = next(s for s in gen.plan(3) if s.controller == "pd" and s.family == "track")
    spec = replace(spec, noise_std=0.02, velocity=1.0)
    a, b = gen.run_spec(spec), gen.run_spec(spec)
    drop = ("wall_time", "latency_ms_p99")  # measured wall-clock times: the only non-deterministic numbers
    assert {k: v for k, v in a.items() if k not in drop} == {k: v for k, v in b.items() if k not in drop}
    _, scenario, sim_config, _ = gen.build_run(spec)
    _, _, other, _ = gen.build_run(replace(spec, sim_seed=spec.sim_seed + 1))
    assert sim_config.seed != other.seed  # the sensor noise is drawn from the run's own seed


@pytest.mark.parametrize(("speed", "expected"), [(0.0, "struck"), (1.0, "collision")])
def test_a_person_walking_into_a_standing_car_struck_it_a_moving_car_collided(speed, expected):
    """The outcome tells who moved: a person (the simulator's people keep their schedule) walking into a car at
    rest is "struck", a moving car that touches something collided. The contact speed is the car's own."""
    from mpc_wall.sim.world import MovingBox, Scene

    base = make_scenario("straight")
    x0, y0, _ = base.start
    # a person crossing the lane from the left through the point the car is at 1 s later (at `speed`)
    xp = x0 + 0.3 + speed * 1.0
    person = MovingBox(path=((0.0, xp, y0 + 3.0), (1.5, xp, y0 - 1.5)), size=(0.4, 0.4))
    scenario = replace(base, scene=Scene(base.scene.static, (person,)), start_speed=speed)
    log = run_episode(scenario, "pd", follower=_constant_follower(speed), max_time=3.0)
    assert log.collided
    assert (log.contact_speed > gen.STRUCK_SPEED) == (speed > 0.0)  # (the monitor brakes the moving car a bit)
    assert gen.classify(log, scenario, 0.0) == expected
