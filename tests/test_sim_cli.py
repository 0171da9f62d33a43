"""The `mpc-wall` command line on a tiny subset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mpc_wall.sim.cli import build_parser, main


def _fails(argv, capsys) -> str:
    """Run the command line expecting a refusal: exit code 2 and exactly one line on stderr -> that line."""
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert rc == 2, (rc, captured.err)
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err and not captured.out
    return lines[0]


@pytest.fixture
def no_work(monkeypatch):
    """Every way a command starts its work raises: a refusal must come before any of them."""
    import mpc_wall.sim.bench as bench
    import mpc_wall.sim.campaign as faults
    import mpc_wall.sim.env as env
    import mpc_wall.sim.report as report

    def started(*args, **kwargs):
        raise AssertionError("the work started before the arguments were checked")

    for module, name in ((env, "run_episode"), (report, "run_scenario"), (report, "compare"),
                         (report, "compare_world"), (report, "run_all"), (faults, "campaign"),
                         (faults, "stop_test"), (bench, "main")):
        monkeypatch.setattr(module, name, started)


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


def test_sim_record_mcap_writes_the_file_asked_for(tmp_path):
    from rosbags.rosbag2 import Reader  # a dependency of the sim extra: never skipped

    bag = tmp_path / "run.mcap"
    assert main(["sim", "--scenario", "grid_d1.00_v2.0", "--record", str(bag)]) == 0
    assert bag.is_file() and sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]  # no run/, no temp dir
    with Reader(bag) as reader:  # a single MCAP file (rosbags >= 0.11, ros2 bag, Foxglove)
        topics = {c.topic: c.msgcount for c in reader.connections}
    assert set(topics) == {"/scan", "/drive", "/odom", "/tf", "/tf_static"} and topics["/scan"] > 50
    assert topics["/tf"] == topics["/odom"] == topics["/scan"] and topics["/tf_static"] == 1  # tests/test_sim_record.py


def test_bad_scenario_and_list(capsys):
    assert "unknown scenario 'nope'" in _fails(["sim", "--scenario", "nope"], capsys)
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


# -- item 4: strict input, one line, exit 2, before any work ----------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["compare", "--jobs", "0"], ["compare", "--jobs", "-2"], ["compare", "--jobs", "two"],
    ["faults", "--jobs", "0"], ["faults", "--jobs", "-1"],
])
def test_jobs_must_be_at_least_one(argv, tmp_path, capsys, no_work):
    line = _fails([*argv, "--out", str(tmp_path / "r")], capsys)
    assert "--jobs" in line and "whole number >= 1" in line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(("argv", "needle"), [
    (["compare", "--controllers", "foo"], "unknown controller(s) foo"),
    (["compare", "--controllers", "pd,foo"], "unknown controller(s) foo"),
    (["faults", "--controllers", "foo"], "unknown controller(s) foo"),
    (["stop-test", "--controllers", "foo"], "unknown controller(s) foo"),
    (["compare", "--scenarios", "step,nope"], "unknown scenario 'nope'"),
    (["compare", "--scenarios", "grid_dx_v1"], "unknown scenario 'grid_dx_v1'"),
    (["compare", "--seed", "-1"], "whole number >= 0"),
    (["sim", "--scenario", "step", "--seed", "-3"], "whole number >= 0"),
    (["stop-test", "--speeds", "1,-1"], "speeds > 0"),
    (["stop-test", "--speeds", "fast"], "speeds > 0"),
])
def test_bad_names_and_numbers_are_refused(argv, needle, tmp_path, capsys, no_work):
    out = ["--out", str(tmp_path / "r")] if argv[0] in ("compare", "faults") else []
    assert needle in _fails([*argv, *out], capsys)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(("plot", "needle"), [
    ("missing/run.png", "does not exist"), ("run.pdf", "must name a .png file"), ("adir.png", "is a directory"),
])
def test_plot_path_is_checked_before_the_run(plot, needle, tmp_path, capsys, no_work):
    (tmp_path / "adir.png").mkdir()
    assert needle in _fails(["sim", "--scenario", "step", "--plot", str(tmp_path / plot)], capsys)


@pytest.mark.parametrize(("name", "needle"), [
    ("run", "must be a .mcap file"), ("exists.mcap", "exists; a recording never overwrites one"),
    ("missing/run.mcap", "does not exist"),
])
def test_record_path_is_checked_before_the_run(name, needle, tmp_path, capsys, no_work):
    (tmp_path / "exists.mcap").write_bytes(b"")
    line = _fails(["sim", "--scenario", "step", "--record", str(tmp_path / name)], capsys)
    assert line.startswith("mpc-wall: error: --record") and needle in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists.mcap"]


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "abc"])
def test_bench_sim_time_is_checked_before_handing_over(value, capsys, no_work):
    assert "--time" in _fails(["bench-sim", "--time", value], capsys)
    assert "--time" in _fails(["bench-sim", f"--time={value}"], capsys)


def test_bench_sim_gets_its_arguments_as_given(monkeypatch):
    import mpc_wall.sim.bench as bench

    seen = []
    monkeypatch.setattr(bench, "main", lambda argv: seen.append(argv) or 0)
    assert main(["bench-sim", "--time", "0.5", "--no-map"]) == 0
    assert seen == [["--time", "0.5", "--no-map"]]


def _fake_report(out, pairs) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"runs": [{"scenario": s, "controller": c} for s, c in pairs]}))


FULL_PLAN = [(s, c) for s in ("straight", "step", "inside_corner") for c in ("pd", "mpc")]


def test_a_subset_does_not_overwrite_a_report_of_another_plan(tmp_path, capsys, no_work):
    out = tmp_path / "report"
    _fake_report(out, FULL_PLAN)
    before = (out / "results.json").read_text()
    line = _fails(["compare", "--scenarios", "step", "--controllers", "pd", "--out", str(out)], capsys)
    assert "holds a report of another plan" in line and "--force" in line and "--out" in line
    assert (out / "results.json").read_text() == before
    (out / "results.json").write_text("{not json")
    assert "not a report's results.json" in _fails(["compare", "--scenarios", "step", "--controllers", "pd",
                                                    "--out", str(out)], capsys)
    (tmp_path / "file").write_text("")
    assert "not a directory" in _fails(["compare", "--out", str(tmp_path / "file"), "--controllers", "pd"], capsys)


def test_the_same_plan_reruns_and_force_replaces(tmp_path, monkeypatch, capsys):
    import mpc_wall.sim.report as report

    calls = []

    def fake_compare(out, **kw):
        calls.append((out, kw["scenarios"], kw["controllers"]))
        return {"runs": []}

    monkeypatch.setattr(report, "compare", fake_compare)
    out = tmp_path / "report"
    _fake_report(out, [("step", "pd")])
    assert main(["compare", "--scenarios", "step", "--controllers", "pd", "--out", str(out)]) == 0  # same plan
    _fake_report(out, FULL_PLAN)
    (out / "plots").mkdir()
    for name in ("path_straight.png", "error_straight.png", "grid_error_pd.png", "keep.txt"):
        (out / "plots" / name).write_text("")
    assert main(["compare", "--scenarios", "step", "--controllers", "pd", "--out", str(out), "--force"]) == 0
    assert [c[1:] for c in calls] == [(("step",), ("pd",)), (("step",), ("pd",))]
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["keep.txt"]  # the old plan's plots are gone


def test_start_accepts_negative_numbers():
    args = build_parser().parse_args(["sim", "--world", "w.yaml", "--start", "-1.5,2,-0.1", "--end", "-3,-4"])
    assert args.start == (-1.5, 2.0, -0.1) and args.end == (-3.0, -4.0, 0.5)
    assert build_parser().parse_args(["sim", "--world", "w", "--start=-1,-2,3"]).start == (-1.0, -2.0, 3.0)


# -- item 3: one's own world ---------------------------------------------------------------------------------
WORLD = """\
segments:
  - [-3, 0, 30, 0]
polylines:
  - [[-3, 3], [30, 3]]
start: [0, 1, 0]
end: [10, 1]
"""


def _corridor_map(tmp_path, **meta) -> str:
    """A 20 x 4 m corridor at 0.05 m/px: walls 0.25 m thick along the image's top and bottom, origin (0, 0, 0)."""
    from PIL import Image

    px = np.full((80, 400), 254, dtype=np.uint8)
    px[:5] = 0
    px[-5:] = 0
    Image.fromarray(px).save(tmp_path / "corridor.pgm")
    fields = {"image": "corridor.pgm", "resolution": 0.05, "origin": "[0.0, 0.0, 0.0]", "negate": 0,
              "occupied_thresh": 0.65, "free_thresh": 0.196}
    fields.update(meta)
    (tmp_path / "corridor.yaml").write_text("".join(f"{k}: {v}\n" for k, v in fields.items()))
    return str(tmp_path / "corridor.yaml")


def test_sim_on_a_world_file_finishes_in_its_end_area(tmp_path, capsys):
    (tmp_path / "hall.yaml").write_text(WORLD)
    png = tmp_path / "hall.png"
    assert main(["sim", "--world", str(tmp_path / "hall.yaml"), "--plot", str(png)]) == 0
    m = json.loads(capsys.readouterr().out.split("\n", 1)[1])
    assert m["scenario"] == "hall" and m["group"] == "world" and m["end_reason"] == "finished" and m["completed"]
    assert 9.3 < m["distance_travelled"] < 9.7  # from x = 0 to the circle of 0.5 m around x = 10
    assert png.stat().st_size > 1000 and (tmp_path / "hall_error.png").exists()


def test_sim_on_a_map_with_start_end_and_settings(tmp_path, capsys, monkeypatch):
    import mpc_wall.sim.env as env

    seen = []
    real = env.run_episode

    def spy(scenario, controller, config=None, follower=None, **kw):
        seen.append((scenario, config, follower))
        return real(scenario, controller, config, follower, **kw)

    monkeypatch.setattr(env, "run_episode", spy)
    yaml_path = _corridor_map(tmp_path)
    assert main(["sim", "--map", yaml_path, "--start", "1,2.75,0", "--end", "12,2.75,0.4", "--side", "left",
                 "--velocity", "2", "--desired-distance", "1.0", "--vehicle", "f1tenth", "--plant", "single_track",
                 "--lidar", "hokuyo_ust10lx", "--time-limit", "20", "--controller", "mpc", "--realtime"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["scenario"] == "corridor" and m["end_reason"] == "finished" and not m["collision"]
    (scenario, config, follower), = seen
    from mpc_wall.models.params import f1tenth
    from mpc_wall.mpc_config import MPCConfig
    from mpc_wall.sim.lidar import LIDAR_PRESETS

    assert scenario.scene.is_grid and scenario.start == (1.0, 2.75, 0.0) and scenario.finish_area == (12.0, 2.75, 0.4)
    assert scenario.side == 1 and scenario.max_time == 20.0 and scenario.lidar == LIDAR_PRESETS["hokuyo_ust10lx"]
    assert config.vehicle == f1tenth() and config.dynamics.plant == "single_track"
    fc = follower.config
    assert (fc.side, fc.velocity, fc.desired_distance, fc.controller) == (1, 2.0, 1.0, "mpc")
    assert fc.vehicle == f1tenth() and fc.mpc.time_limit == MPCConfig().time_limit


def test_builtin_scenario_overrides(capsys):
    # straight: finish gate at x = 25 m; an end area at x = 10 replaces it, the car goes 2 m/s
    assert main(["sim", "--scenario", "straight", "--end", "10,1", "--velocity", "2", "--vehicle", "f1tenth"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["end_reason"] == "finished" and m["completed"] and m["velocity"] == 2.0
    assert 9.0 < m["distance_travelled"] < 10.0
    assert main(["sim", "--scenario", "straight", "--time-limit", "2"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["end_reason"] == "timeout" and m["duration"] == pytest.approx(2.0, abs=0.03)


def test_compare_on_one_world_runs_both_controllers(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "hall.yaml").write_text(WORLD)
    assert main(["compare", "--world", "hall.yaml", "--no-progress", "--velocity", "2"]) == 0
    out = tmp_path / "report" / "world_hall"  # own worlds default to their own directory
    data = json.loads((out / "results.json").read_text())
    assert [(m["scenario"], m["controller"]) for m in data["runs"]] == [("hall", "pd"), ("hall", "mpc")]
    assert all(m["completed"] and m["velocity"] == 2.0 for m in data["runs"])
    assert data["world"]["end_area"] == [10.0, 1.0, 0.5]
    assert "| hall | pd |" in (out / "report.md").read_text() and (out / "plots" / "path_hall.png").exists()
    assert f"wrote {out.relative_to(tmp_path)}/report.md" in capsys.readouterr().out


@pytest.mark.parametrize(("meta", "needle"), [
    ({"origin": "[0.0, 0.0]"}, "origin must be [x, y, yaw]"),
    ({"image": "gone.pgm"}, "image 'gone.pgm' not found"),
    ({"resolution": "[0.05"}, "not valid YAML"),
    ({"resolution": "fine"}, "resolution must be a finite number"),
])
def test_bad_maps_give_one_line(meta, needle, tmp_path, capsys, no_work):
    yaml_path = _corridor_map(tmp_path, **meta)
    for cmd in ("sim", "compare"):
        assert needle in _fails([cmd, "--map", yaml_path, "--start", "1,2,0"], capsys)
    assert "cannot read the map YAML" in _fails(["sim", "--map", str(tmp_path / "none.yaml"), "--start", "1,2,0"],
                                                capsys)


@pytest.mark.parametrize(("argv", "needle"), [
    (["--start", "1,0.1,0"], "puts the mit_racecar's body into a wall or unknown/outside cells of the map"),
    (["--start", "-0.5,2,0"], "into a wall"),  # off the map
    ([], "--start x,y,yaw is needed with --map"),
    (["--start", "1,2"], "x,y,yaw"),
    (["--start", "1,2,0", "--end", "3,2,0"], "radius must be > 0"),
    (["--start", "1,2,0", "--velocity", "5"], "above the mit_racecar's top speed"),
    (["--start", "1,2,0", "--vehicle", "truck"], "invalid choice"),
    (["--start", "1,2,0", "--plant", "boat"], "invalid choice"),
    (["--start", "1,2,0", "--lidar", "velodyne"], "unknown LiDAR preset"),
    (["--start", "1,2,0", "--time-limit", "0"], "number > 0"),
    (["--start", "1,2,0", "--desired-distance", "-1"], "number > 0"),
    (["--start", "1,2,0", "--side", "up"], "invalid choice"),
    (["--start", "1,2,0", "--scenario", "step"], "give one of --scenario"),
    (["--start", "1,2,0", "--end", "5,2", "--no-finish"], "contradict"),
])
def test_bad_world_options_give_one_line(argv, needle, tmp_path, capsys, no_work):
    assert needle in _fails(["sim", "--map", _corridor_map(tmp_path), *argv], capsys)


@pytest.mark.parametrize(("argv", "needle"), [
    (["sim"], "give one of --scenario"),
    (["sim", "--scenario", "step", "--side", "left"], "--side applies to --map/--world"),
    (["sim", "--scenario", "grid_d1.00_v1.0", "--velocity", "2"], "a grid cell's name sets"),
    (["sim", "--scenario", "step", "--start", "0,0,0"], "into a wall"),
    (["sim", "--world", "WORLD", "--start", "0,0.05,0"], "into a wall"),
    (["sim", "--world", "NONE"], "cannot read the world file"),
    (["compare", "--world", "WORLD", "--scenarios", "step"], "--scenarios, --quick and --no-grid"),
    (["compare", "--world", "WORLD", "--map", "x.yaml"], "give one of --map and --world"),
    (["compare", "--start", "0,1,0", "--velocity", "2"], "--start, --velocity: only with --map/--world"),
    (["compare", "--world", "WORLD", "--controllers", "pd", "--start", "0,0,0"], "into a wall"),
])
def test_bad_world_combinations_give_one_line(argv, needle, tmp_path, capsys, no_work, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "w.yaml").write_text(WORLD)
    argv = [{"WORLD": "w.yaml", "NONE": "none.yaml"}.get(a, a) for a in argv]
    assert needle in _fails(argv, capsys)
    assert not (tmp_path / "report").exists()
