"""The `mpc-wall` command line on a tiny subset."""

from __future__ import annotations

import json

import pytest

from mpc_wall.sim.cli import main


def test_compare_writes_report(tmp_path, capsys):
    out = tmp_path / "rep"
    rc = main(["compare", "--scenarios", "step,grid_d1.00_v1.0", "--controllers", "pd", "--jobs", "2",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert {m["scenario"] for m in data["runs"]} == {"step", "grid_d1.00_v1.0"}
    md = (out / "report.md").read_text()
    assert "| step | pd |" in md
    for name in ("path_step.png", "error_step.png", "path_grid_d1.00_v1.0.png", "grid_error_pd.png"):
        assert (out / "plots" / name).stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "wrote" in printed and "(2 runs; pd: 0 failed;" in printed  # both pass with the PD


def test_compare_names_the_failed_runs(tmp_path, capsys):
    # the PD stops for safety at d = 0.5 m, 2 m/s (README: one of the 4 grid cells it fails)
    rc = main(["compare", "--scenarios", "grid_d0.50_v2.0", "--controllers", "pd", "--out", str(tmp_path),
               "--no-progress"])
    assert rc == 0
    run = json.loads((tmp_path / "results.json").read_text())["runs"][0]
    assert run["failed"] and run["safety_stops"] > 0
    assert "pd: 1 failed (grid_d0.50_v2.0)" in capsys.readouterr().out


def test_sim_with_plot(tmp_path, capsys):
    png = tmp_path / "run.png"
    assert main(["sim", "--scenario", "inside_corner", "--controller", "pd", "--plot", str(png)]) == 0
    assert png.exists() and (tmp_path / "run_error.png").exists()
    metrics = json.loads(capsys.readouterr().out.split("\n", 1)[1])
    assert metrics["scenario"] == "inside_corner" and metrics["completed"]


def test_sim_record_mcap(tmp_path):
    from rosbags.rosbag2 import Reader  # a dependency of the sim extra: never skipped

    bag = tmp_path / "run.mcap"
    assert main(["sim", "--scenario", "grid_d1.00_v2.0", "--record", str(bag)]) == 0
    with Reader(tmp_path / "run") as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
    assert set(topics) == {"/scan", "/drive", "/odom"} and topics["/scan"] > 50


def test_bad_scenario_and_list(capsys):
    assert main(["sim", "--scenario", "nope"]) == 2
    assert main(["list"]) == 0
    assert "stata" in capsys.readouterr().out


def test_sim_no_finish_runs_to_the_time_limit(capsys):
    from mpc_wall.sim.scenarios import make_scenario

    name = "grid_d1.50_v2.0"  # crosses its finish gate after ~2.5 s of a 13 s limit
    sc = make_scenario(name)
    max_time, dt = sc.max_time, sc.lidar.period  # [s]
    assert main(["sim", "--scenario", name]) == 0
    gated = json.loads(capsys.readouterr().out)
    assert main(["sim", "--scenario", name, "--no-finish"]) == 0
    free = json.loads(capsys.readouterr().out)
    assert gated["end_reason"] == "finished" and gated["duration"] < 0.5 * max_time
    assert free["end_reason"] == "timeout" and free["finish_time"] is None
    assert free["duration"] == pytest.approx(max_time, abs=dt)
    assert free["distance_travelled"] > 2.0 * gated["distance_travelled"]
    assert not free["collision"]
