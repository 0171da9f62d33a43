"""The `mpc-wall` command line on a tiny subset."""

from __future__ import annotations

import json

from sim.cli import main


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
    assert "wrote" in capsys.readouterr().out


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
