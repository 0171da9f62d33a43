"""Fault injection in the simulator (sim.faults; the campaign: sim.campaign): validation, each fault kind, the fallback chain, scan loss,
and a small campaign subset with zero collisions and zero unsafe commands. Deterministic seeds, no wall clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_wall.sim.campaign import run_fault_task, totals, unsafe_commands
from mpc_wall.sim.env import SimConfig, run_episode
from mpc_wall.sim.faults import CAMPAIGN_FAULTS, SOLVER_FAILURE_KINDS, FaultConfig
from mpc_wall.sim.lidar import Lidar
from mpc_wall.sim.scenarios import make_scenario


# -- validation -----------------------------------------------------------------------
@pytest.mark.parametrize("field, value", [
    ("seed", -1), ("seed", 1.5), ("seed", True),
    ("beam_dropout_prob", -0.1), ("beam_dropout_prob", 1.5), ("beam_dropout_prob", math.nan),
    ("sector_prob", 2.0), ("sector_width", 0.0), ("sector_width", 7.0), ("sector_duration", 0.0),
    ("scan_loss_prob", -1.0), ("scan_loss_duration", math.inf), ("scan_timeout", 0.0), ("scan_timeout", "0.5"),
    ("spike_prob", None), ("solver_failure_prob", 1.01), ("solver_failure_steps", 0),
    ("solver_failure_steps", 2.0), ("solver_failure_kinds", ()), ("solver_failure_kinds", ("segfault",)),
    ("solver_failure_kinds", "infeasible"), ("scan_latency", -0.01), ("scan_jitter", 2.0),
    ("steering_time_constant", -0.1), ("steering_time_constant", math.nan),
    ("scan_loss_windows", ((1.0, 0.5),)), ("scan_loss_windows", ((1.0,),)), ("scan_loss_windows", 3),
    ("solver_failure_windows", ((0.0, 1.0, "oops"),)), ("solver_failure_windows", ((0.0, 1.0),)),
])
def test_fault_config_rejects_invalid_values(field, value):
    with pytest.raises(ValueError, match=f"FaultConfig.{field}"):
        FaultConfig(**{field: value})


def test_fault_config_defaults_are_off_and_campaign_is_valid():
    f = FaultConfig()
    assert f.beam_dropout_prob == f.spike_prob == f.scan_loss_prob == f.solver_failure_prob == 0.0
    assert not f.delays and f.steering_time_constant is None
    assert CAMPAIGN_FAULTS.solver_failure_steps > 43  # bursts long enough to reach "stop" (3 shifted + 40 PD)


def test_no_faults_leaves_the_run_unchanged():
    sc = make_scenario("straight")
    a = run_episode(sc, "pd", SimConfig(seed=0), max_time=3.0)
    b = run_episode(sc, "pd", SimConfig(seed=0), max_time=3.0, faults=FaultConfig())
    for name in ("x", "y", "theta", "speed", "cmd_steering", "drive_speed"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.faults == {} and b.faults["beam_dropout"] == 0


# -- each kind alters what the follower sees --------------------------------------------
def _delivered_vs_true(log, sc):
    """(delivered scans, true scans at the logged poses) for the rows where a scan was delivered."""
    lidar = Lidar(sc.lidar, 0.275, 0.0)
    got, true = [], []
    for k, src in enumerate(log.source):
        if src in ("scan_lost", "stale_scan"):
            continue
        got.append(log.scans[k])
        true.append(lidar.true_ranges(np.array([log.x[k], log.y[k], log.theta[k]]), sc.scene, log.t[k]))
    return np.array(got), np.array(true)


@pytest.mark.parametrize("kind", ["beam_dropout", "sector", "spike"])
def test_sensor_faults_alter_the_scan(kind):
    sc = make_scenario("straight")
    f = {"beam_dropout": FaultConfig(beam_dropout_prob=0.05, seed=3),
         "sector": FaultConfig(sector_prob=0.2, seed=3),
         "spike": FaultConfig(spike_prob=0.05, seed=3)}[kind]
    log = run_episode(sc, "pd", SimConfig(seed=0, keep_scans=True), max_time=1.0, faults=f)
    got, true = _delivered_vs_true(log, sc)
    assert not np.isnan(true).any()  # no NaN in the world: every NaN was injected
    changed = ~np.isclose(got, true, rtol=0.0, atol=1e-9)  # (a fault turning an inf beam into inf changes nothing)
    if kind == "beam_dropout":
        assert np.isnan(got).any() and np.isposinf(got).any()
        assert 0.6 * log.faults["beam_dropout"] <= np.count_nonzero(changed) <= log.faults["beam_dropout"]
    elif kind == "sector":
        assert log.faults["sector_blackout_periods"] >= 1
        rows = np.flatnonzero(np.isnan(got).any(axis=1))
        assert rows.size == log.faults["sector_blackout_scans"]
        width = np.isnan(got[rows[0]]).sum() * sc.lidar.angle_increment
        assert math.radians(25) < width < math.radians(33)  # one contiguous 30 deg sector
        nan_idx = np.flatnonzero(np.isnan(got[rows[0]]))
        assert np.all(np.diff(nan_idx) == 1)
    else:
        short = got < true - 1e-9
        long = got > true + 0.999
        assert short.any() and long.any()
        assert 0.6 * log.faults["noise_spike"] <= np.count_nonzero(changed) <= log.faults["noise_spike"]


def test_scan_loss_withholds_scans_from_the_follower_and_the_safety_check():
    sc = make_scenario("straight")
    seen = []

    from mpc_wall import WallFollower
    from mpc_wall.sim.env import follower_config

    class Spy(WallFollower):
        def step(self, ranges, *a, **kw):
            seen.append(a[2] if len(a) > 2 else kw.get("stamp"))
            return super().step(ranges, *a, **kw)

    fol = Spy(follower_config(sc, "pd", SimConfig().vehicle))
    log = run_episode(sc, "pd", SimConfig(seed=0), follower=fol, max_time=2.0,
                      faults=FaultConfig(scan_loss_windows=((1.0, 1.25),), scan_timeout=0.5))
    lost = np.array([s == "scan_lost" for s in log.source])
    assert lost.sum() == 10 == log.faults["scan_lost"] and log.faults["scan_loss_windows"] == 1
    assert len(seen) == log.t.size - 10
    assert all(r == "no_scan" for r, m in zip(log.safety_reason, lost, strict=True) if m)
    k = np.flatnonzero(lost)
    assert np.all(log.drive_speed[k] == log.drive_speed[k[0] - 1])  # the car keeps its last command


def test_latency_and_steering_lag_change_the_response():
    sc = make_scenario("straight")
    base = run_episode(sc, "pd", SimConfig(seed=0), max_time=2.0)
    late = run_episode(sc, "pd", SimConfig(seed=0), max_time=2.0, faults=FaultConfig(scan_latency=0.05,
                                                                                       scan_jitter=0.02))
    lag = run_episode(sc, "pd", SimConfig(seed=0), max_time=2.0, faults=FaultConfig(steering_time_constant=0.3))
    assert late.faults["delayed_command"] == late.t.size
    assert lag.faults["steering_lag"] == 1
    # the speed ramp starts later by the extra latency (>= 2 scans of 25 ms), the wheels follow the command slower
    assert np.argmax(late.speed > 0.0) >= np.argmax(base.speed > 0.0) + 2
    assert np.max(np.abs(lag.steering[:20] - base.steering[:20])) > 0.01


# -- forced solver failures walk the chain ------------------------------------------------
def _runs(seq):
    out = []
    for s in seq:
        if not out or out[-1] != s:
            out.append(s)
    return out


@pytest.mark.parametrize("kind", SOLVER_FAILURE_KINDS)
def test_forced_solver_failures_walk_the_fallback_chain(kind):
    sc = make_scenario("straight")
    f = FaultConfig(solver_failure_windows=((1.0, 3.0, kind),))
    log = run_episode(sc, "mpc", SimConfig(seed=0), max_time=4.0, faults=f)
    t = log.t
    src = np.array(log.source, dtype=object)
    inside = (t >= 1.0 - 1e-6) & (t < 3.0 - 1e-6)
    assert set(src[t < 1.0 - 1e-6]) == {"mpc"}
    assert _runs(list(src[inside])) == ["mpc_shifted", "pd_fallback", "stop"]
    assert list(src[inside][:3]) == ["mpc_shifted"] * 3 and list(src[inside][3:43]) == ["pd_fallback"] * 40
    assert np.all(log.cmd_speed[inside][43:] == 0.0) and log.speed[np.flatnonzero(inside)[-1]] < 0.05
    assert "mpc" in set(src[t >= 3.0 - 1e-6])  # recovers once the solver works again
    assert log.faults["solver_failure_scans"][kind] == inside.sum()
    assert log.faults["solver_failed_solves"][kind] >= inside.sum()
    assert unsafe_commands(log, sc.velocity) == 0 and not log.collided


def test_scan_loss_stops_the_car_after_the_timeout():
    sc = make_scenario("straight")
    f = FaultConfig(scan_loss_windows=((2.0, 4.0),), scan_timeout=0.5)
    log = run_episode(sc, "pd", SimConfig(seed=0), max_time=4.5, faults=f)
    t = log.t
    src = np.array(log.source, dtype=object)
    # the last scan arrives at 1.975 s: the command is held while its age is <= 0.5 s (up to 2.475 s)
    held = (t >= 2.0 - 1e-6) & (t < 2.5 - 1e-6)
    stale = (t >= 2.5 - 1e-6) & (t < 4.0 - 1e-6)
    assert held.sum() == 20
    assert set(src[held]) == {"scan_lost"} and set(src[stale]) == {"stale_scan"}
    assert np.all(log.drive_speed[held] == sc.velocity) and np.all(log.drive_speed[stale] == 0.0)
    assert log.speed[np.flatnonzero(held)[-1]] > 1.0
    k_stop = np.flatnonzero(stale)[0] + 20  # 0.5 s after the timeout: braking from 1.5 m/s at 4 m/s^2 + latency
    assert log.speed[k_stop] == 0.0
    assert log.faults["stale_scan_stops"] == 1
    assert unsafe_commands(log, sc.velocity) == 0


def test_faulted_runs_are_deterministic():
    a = run_fault_task(("grid_d1.00_v1.0", "pd", 0))
    b = run_fault_task(("grid_d1.00_v1.0", "pd", 0))
    a.pop("wall_time"), b.pop("wall_time")
    assert a == b


# -- a campaign subset: zero collisions, zero unsafe commands ------------------------------
def test_campaign_subset_no_collisions_no_unsafe_commands():
    rows = [run_fault_task((n, c, 0)) for n in ("straight", "grid_d0.50_v2.0") for c in ("pd", "mpc")]
    tot = totals(rows)["all"]
    assert tot["errors"] == 0
    assert tot["collisions"] == 0
    assert tot["unsafe_commands"] == 0
    fl = tot["faults"]
    for kind in ("beam_dropout", "noise_spike", "sector_blackout_scans", "scan_lost", "delayed_command"):
        assert fl[kind] > 0, kind
    assert sum(v for k, v in fl.items() if k.startswith("solver_failure_scans.")) > 0
    src = totals(rows)["mpc"]["sources"]
    assert src.get("mpc_shifted", 0) > 0 and src.get("pd_fallback", 0) > 0 and src.get("stop", 0) > 0


# -- the report's Totals table ----------------------------------------------------------------
def _row(controller: str, end_reason: str, dropouts: int, lost: int, solver: int, delayed: int) -> dict:
    """A hand-made run_fault_task row: `dropouts + lost + solver + delayed` faults injected (+ 5 spikes, 2 sector
    scans; the steering lag flag and the window / period / burst counters are not fault events)."""
    return {"scenario": f"s_{end_reason}", "controller": controller, "group": "suite", "seed": 0, "fault_seed": 1,
            "scans": 100, "duration": 2.5, "end_reason": end_reason, "collision": False, "min_clearance": 0.5,
            "unsafe_commands": 0, "sources": {"pd": 100}, "safety_stops": 0, "safety_stop_scans": 0,
            "faults": {"beam_dropout": dropouts, "sector_blackout_scans": 2, "sector_blackout_periods": 1,
                       "scan_lost": lost, "scan_loss_windows": 1, "stale_scan_stops": 1, "noise_spike": 5,
                       "solver_failure_scans": {"infeasible": solver, "exception": 0, "time_limit": 1},
                       "solver_failure_bursts": 2, "delayed_command": delayed, "steering_lag": 1,
                       "solver_failed_solves": {"infeasible": 99, "exception": 0, "time_limit": 99}},
            "travelled": 3.0, "wall_time": 0.1}


def test_totals_table_counts_faults_injected_and_finished_runs(tmp_path):
    from mpc_wall.sim.campaign import write_faults_report

    rows = [_row("pd", "finished", 10, 3, 0, 100), _row("pd", "timeout", 1, 0, 0, 50),
            _row("pd", "finished", 0, 0, 0, 0),
            _row("mpc", "finished", 20, 0, 4, 100), _row("mpc", "collision", 2, 1, 0, 0),
            {"scenario": "broken", "controller": "mpc", "group": "suite", "seed": 0, "fault_seed": 1,
             "error": "RuntimeError: boom", "collision": None, "unsafe_commands": None}]  # counts in runs / errors only
    # faults per run: beams + spikes (5) + sector scans (2) + lost scans + solver scans (+1 time_limit) + delayed
    pd_inj = (10 + 5 + 2 + 3 + 1 + 100) + (1 + 5 + 2 + 0 + 1 + 50) + (0 + 5 + 2 + 0 + 1 + 0)
    mpc_inj = (20 + 5 + 2 + 0 + 5 + 100) + (2 + 5 + 2 + 1 + 1 + 0)
    payload = write_faults_report(tmp_path, rows, [], {"notes": [], "faults": "FaultConfig()"})
    md = (tmp_path / "faults.md").read_text().splitlines()
    head = md.index("## Totals") + 2
    cols = [c.strip() for c in md[head].strip("|").split("|")]
    table = {}
    for line in md[head + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        table[cells[0]] = dict(zip(cols, cells, strict=True))
    assert set(table) == {"pd", "mpc", "all"}
    assert (table["pd"]["faults injected"], table["mpc"]["faults injected"], table["all"]["faults injected"]) == \
        (str(pd_inj), str(mpc_inj), str(pd_inj + mpc_inj))
    assert (table["pd"]["finished"], table["mpc"]["finished"], table["all"]["finished"]) == ("2", "1", "3")
    assert (table["pd"]["runs"], table["mpc"]["runs"], table["mpc"]["errors"]) == ("3", "3", "1")
    assert payload["totals"]["mpc"]["faults_injected"] == mpc_inj and payload["faults_injected"] == pd_inj + mpc_inj
    assert f"Faults injected in total: {pd_inj + mpc_inj} " in "\n".join(md)


# ------------------------------------------------------------------ issue 13: the time limit and failure modes
def test_the_time_limit_adds_only_the_downtime_scan_losses_force():
    from mpc_wall.models import VehicleParams
    from mpc_wall.sim.campaign import time_limit

    veh = VehicleParams()
    per = 2.0 / veh.max_decel + 2.0 / veh.max_accel  # brake from 2 m/s and regain it
    assert time_limit(30.0, [], 2.0) == 30.0
    assert time_limit(30.0, [(5.0, 0.5), (12.0, 0.5)], 2.0) == pytest.approx(30.0 + 2 * (0.5 + per))
    # a window after the limit adds nothing; one the first allowance moved inside the limit does
    assert time_limit(30.0, [(10.0, 0.5), (40.0, 0.5)], 2.0) == pytest.approx(30.0 + 0.5 + per)
    assert time_limit(30.0, [(10.0, 0.5), (30.5, 0.5)], 2.0) == pytest.approx(30.0 + 2 * (0.5 + per))


def _log(t, x, y=None, theta=None, stop=None, source=None):
    from types import SimpleNamespace

    n = len(t)
    return SimpleNamespace(t=np.asarray(t, float), x=np.asarray(x, float),
                           y=np.zeros(n) if y is None else np.asarray(y, float),
                           theta=np.zeros(n) if theta is None else np.asarray(theta, float),
                           safety_stop=np.zeros(n, bool) if stop is None else np.asarray(stop, bool),
                           source=["pd"] * n if source is None else source, dt=0.025)


def test_each_timeout_gets_its_failure_mode():
    from mpc_wall.sim.campaign import loss_windows, timeout_mode

    t = np.arange(0.0, 20.0, 0.025)
    n = t.size
    moving = 0.5 * t
    assert timeout_mode(_log(t, moving, stop=t > 14.0), 20.0) == "held"
    assert timeout_mode(_log(t, moving, source=["no_wall" if s > 14.0 else "pd" for s in t]), 20.0) == "lost_wall"
    r = 0.5
    circle = _log(t, r * np.sin(t), r * (1 - np.cos(t)), theta=t)  # 1 rad/s: 10 rad in the last 10 s
    assert timeout_mode(circle, 20.0) == "circling"
    assert timeout_mode(_log(t, np.minimum(moving, 5.0)), 20.0) == "stalled"
    assert timeout_mode(_log(t, moving), 20.0) == "slowed"
    # the mode is judged before the limit, not after it
    assert timeout_mode(_log(t, moving, stop=t > 14.0), 12.0) == "slowed"
    src = ["pd"] * n
    for k in list(range(40, 60)) + list(range(200, 220)):
        src[k] = "scan_lost" if k % 2 else "stale_scan"
    assert loss_windows(_log(t, moving, source=src)) == [(pytest.approx(1.0), pytest.approx(0.5)),
                                                         (pytest.approx(5.0), pytest.approx(0.5))]


def test_a_fault_row_names_its_time_limit_and_failure_mode():
    row = run_fault_task(("grid_d0.25_v2.0", "pd", 0))
    assert row["time_limit"] >= row["nominal_time_limit"]
    assert row["duration"] <= row["time_limit"] + 1e-9
    if row["end_reason"] == "timeout":
        assert row["timeout_mode"] in ("held", "lost_wall", "circling", "stalled", "slowed")
    else:
        assert row["timeout_mode"] is None
