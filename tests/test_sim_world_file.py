"""One's own world: the world-file format (sim.world_file), the end area (Scenario.finish_area) in the closed
loop and the metrics, and RunSettings (vehicle, plant, real-time solver cap)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from mpc_wall.models.params import f1tenth
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.sim.env import SIM_SOLVER_TIME_LIMIT, RunSettings, _enters, run_episode, start_clearance
from mpc_wall.sim.metrics import summarise
from mpc_wall.sim.scenarios import Scenario, make_scenario
from mpc_wall.sim.world import Scene, SegmentWorld
from mpc_wall.sim.world_file import DEFAULT_END_RADIUS, WorldFile, WorldFileError, load_world

FULL = """\
segments:
  - [-3, 0, 30, 0]
polylines:
  - [[-3, 4], [20, 4], [20, 10]]
polygons:
  - [[10, 1.5], [11, 1.5], [11, 2.5]]
boxes:
  - [15, 3.0, 0.4, 0.6]
people:
  - path: [[1, 12, 3], [3, 12, 1]]
  - path: [[0, 5, 3], [2, 6, 3]]
    size: [0.5, 0.3]
start: [0, 1, 0.1]
end: [25, 2]
"""


def _write(tmp_path, text: str, name: str = "w.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_full_format_loads(tmp_path):
    w = load_world(_write(tmp_path, FULL, "my hall.yaml"))
    assert w.name == "my_hall"
    seg = w.scene.static.segments
    # 1 segment + 2 polyline pieces + a closed triangle (3 pieces)
    assert seg.shape == (6, 4)
    np.testing.assert_array_equal(seg[0], [-3, 0, 30, 0])
    np.testing.assert_array_equal(seg[1:3], [[-3, 4, 20, 4], [20, 4, 20, 10]])
    np.testing.assert_array_equal(seg[5], [11, 2.5, 10, 1.5])  # the polygon closes
    box, p1, p2 = w.scene.movers
    assert box.size == (0.4, 0.6) and box.active(0.0) and box.active(1e6) and box.center_at(50.0) == (15.0, 3.0)
    assert p1.size == (0.4, 0.4) and not p1.active(0.5) and p1.center_at(2.0) == (12.0, 2.0)
    assert p2.size == (0.5, 0.3)
    assert w.start == (0.0, 1.0, 0.1)
    assert w.end == (25.0, 2.0, DEFAULT_END_RADIUS)


def test_json_world_and_end_radius(tmp_path):
    data = {"polylines": [[[0, 0], [5, 0]]], "end": [4, 1, 0.25]}
    w = load_world(_write(tmp_path, json.dumps(data), "w.json"))
    assert w.scene.static.segments.shape == (1, 4) and w.end == (4.0, 1.0, 0.25) and w.start is None


@pytest.mark.parametrize(("text", "needle"), [
    ("segments: [[0, 0, 1, 0]]\nwalls: []\n", "unknown key(s) 'walls'"),
    ("segments: [[0, 0, 1]]\n", "segments[0] must be [x0, y0, x1, y1]"),
    ("segments: [[0, 0, 1, .nan]]\n", "segments[0] must be"),
    ("segments: [[0, 0, true, 1]]\n", "segments[0] must be"),
    ("segments: [0, 0, 1, 1]\n", "segments[0] must be"),
    ("segments: {a: 1}\n", "segments must be a list"),
    ("polylines: [[[0, 0]]]\n", "polylines[0] needs at least 2 vertices"),
    ("polylines: [[[0, 0], [1, 2, 3]]]\n", "polylines[0][1] must be [x, y]"),
    ("polygons: [[[0, 0], [1, 0]]]\n", "polygons[0] needs at least 3 vertices"),
    ("segments: [[0, 0, 0, 0]]\n", "no walls"),
    ("boxes: [[1, 1, 0.4, 0.4]]\n", "no walls"),
    ("segments: [[0, 0, 1, 0]]\nboxes: [[1, 1, 0.4]]\n", "boxes[0] must be [cx, cy, length, width]"),
    ("segments: [[0, 0, 1, 0]]\nboxes: [[1, 1, 0.4, -0.4]]\n", "boxes[0] length and width must be > 0"),
    ("segments: [[0, 0, 1, 0]]\npeople: [[1, 2]]\n", "people[0] must be a mapping with path"),
    ("segments: [[0, 0, 1, 0]]\npeople: [{path: [[0, 1, 1]]}]\n", "people[0].path needs >= 2 waypoints"),
    ("segments: [[0, 0, 1, 0]]\npeople: [{path: [[1, 1, 1], [1, 2, 2]]}]\n", "increasing t"),
    ("segments: [[0, 0, 1, 0]]\npeople: [{path: [[0, 1, 1], [1, 2]]}]\n", "people[0].path[1] must be [t, x, y]"),
    ("segments: [[0, 0, 1, 0]]\npeople: [{path: [[0, 1, 1], [1, 2, 2]], size: [0, 1]}]\n", "people[0].size"),
    ("segments: [[0, 0, 1, 0]]\npeople: [{path: [[0, 1, 1], [1, 2, 2]], speed: 1}]\n", "people[0] must be"),
    ("segments: [[0, 0, 1, 0]]\nstart: [0, 1]\n", "start must be [x, y, yaw]"),
    ("segments: [[0, 0, 1, 0]]\nend: [0, 1, 0]\n", "end radius must be > 0"),
    ("segments: [[0, 0, 1, 0]]\nend: [0]\n", "end must be [x, y] or [x, y, radius]"),
    ("- [0, 0, 1, 0]\n", "a world file is a mapping"),
    ("segments: [[0, 0, 1, 0]\n", "not valid YAML at line"),
])
def test_malformed_world_files_give_one_line_naming_the_entry(tmp_path, text, needle):
    path = _write(tmp_path, text)
    with pytest.raises(WorldFileError) as exc:
        load_world(path)
    msg = str(exc.value)
    assert needle in msg and msg.startswith(str(path)) and "\n" not in msg, msg


def test_missing_and_bad_json_files(tmp_path):
    with pytest.raises(WorldFileError, match="cannot read the world file"):
        load_world(tmp_path / "nope.yaml")
    with pytest.raises(WorldFileError, match="not valid JSON at line 1"):
        load_world(_write(tmp_path, '{"segments": [[0, 0, 1, 0]],}', "w.json"))
    assert issubclass(WorldFileError, ValueError)


def test_world_file_dataclass_validates_its_fields():
    scene = Scene(SegmentWorld([[0.0, 0.0, 1.0, 0.0]]))
    with pytest.raises(ValueError, match="WorldFile.name"):
        WorldFile("", scene)
    with pytest.raises(ValueError, match="WorldFile.end radius"):
        WorldFile("w", scene, end=(1.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="WorldFile.start"):
        WorldFile("w", scene, start=(1.0, 1.0))


# -- the end area in the closed loop ------------------------------------------------------------------
def _corridor(**kw) -> Scenario:
    walls = SegmentWorld([[-3.0, 0.0, 40.0, 0.0], [-3.0, 3.0, 40.0, 3.0]])
    kw.setdefault("max_time", 30.0)
    return Scenario("corridor", "test corridor", Scene(walls), (0.0, 1.0, 0.0), -1, 1.0, 1.5, **kw)


@pytest.mark.parametrize("bad", [(1.0, 2.0), (1.0, 2.0, math.nan), (1.0, 2.0, True), "abc", (1.0, 2.0, 0.0),
                                 (1.0, 2.0, -1.0)])
def test_scenario_finish_area_is_validated(bad):
    with pytest.raises(ValueError, match=r"Scenario\.finish_area"):
        _corridor(finish_area=bad)


def test_run_finishes_on_entering_the_end_area():
    area = (10.0, 0.9, 0.5)
    sc = _corridor(finish_area=area)
    log = run_episode(sc, "pd")
    assert log.end_reason == "finished" and math.isfinite(log.finished_at)
    # the last logged pose is one step short of the area; the step after it entered the circle
    d_last = math.hypot(log.x[-1] - area[0], log.y[-1] - area[1])
    assert area[2] < d_last < area[2] + 0.1
    assert 9.3 < log.travelled < 9.7
    m = summarise(log, sc)
    assert m["completed"] and not m["failed"] and m["finish_time"] == pytest.approx(log.finished_at)


def test_an_end_area_not_reached_is_not_completed():
    sc = _corridor(finish_area=(35.0, 1.0, 0.5), max_time=3.0)
    log = run_episode(sc, "pd")
    m = summarise(log, sc)
    assert log.end_reason == "timeout" and not m["completed"] and m["failed"]
    free = summarise(run_episode(replace(sc, finish_area=None), "pd"), replace(sc, finish_area=None))
    assert free["completed"]  # the same run without an end area only has to survive its time limit


def test_a_start_inside_the_end_area_must_leave_it_first():
    # the hallway loop with an end area around its start: a lap, not the first scan
    sc = make_scenario("loop_right")
    sc = replace(sc, finish=None, min_travel=0.0, finish_area=(sc.start[0], sc.start[1], 0.5))
    log = run_episode(sc, "pd")
    assert log.end_reason == "finished"
    assert log.travelled > 30.0  # one lap of the 16 x 10 m loop's centre line is ~ 37 m
    assert math.hypot(log.x[-1] - sc.start[0], log.y[-1] - sc.start[1]) < 0.6


def test_a_step_through_a_small_area_counts():
    assert _enters((0.0, 0.0), (1.0, 0.0), (0.5, 0.05, 0.1))  # both ends outside, the motion crosses it
    assert not _enters((0.0, 0.0), (1.0, 0.0), (0.5, 0.5, 0.1))
    assert _enters((0.0, 0.0), (0.0, 0.0), (0.05, 0.0, 0.1))


# -- run settings -----------------------------------------------------------------------------------------
@pytest.mark.parametrize(("kw", "field"), [({"vehicle": "boat"}, "vehicle"), ({"plant": "rail"}, "plant"),
                                           ({"realtime": 1}, "realtime")])
def test_run_settings_are_validated(kw, field):
    with pytest.raises(ValueError, match=rf"RunSettings\.{field}"):
        RunSettings(**kw)


def test_run_settings_wire_vehicle_plant_and_solver_cap():
    sc = _corridor()
    fast = RunSettings(vehicle="f1tenth", plant="single_track", realtime=True)
    cfg = fast.sim_config(seed=3, keep_scans=True)
    assert cfg.vehicle == f1tenth() and cfg.dynamics.plant == "single_track" and cfg.seed == 3 and cfg.keep_scans
    assert fast.follower_config(sc, "mpc").mpc.time_limit == MPCConfig().time_limit
    assert fast.follower_config(sc, "mpc").vehicle == f1tenth()
    assert RunSettings().follower_config(sc, "mpc").mpc.time_limit == SIM_SOLVER_TIME_LIMIT
    assert RunSettings().sim_config().dynamics.plant == "kinematic"


def test_start_clearance_sees_walls_and_boxes():
    sc = _corridor()
    assert start_clearance(sc, f1tenth()) > 0.5
    assert start_clearance(replace(sc, start=(0.0, 0.05, 0.0)), f1tenth()) <= 0.0
    assert start_clearance(replace(sc, start=(5.0, 1.0, math.pi / 2)), f1tenth()) > 0.0
