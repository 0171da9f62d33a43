"""Safety stop guarantee (issue 6, issue 13): an obstacle appearing exactly the configured stopping distance ahead
of the front bumper, the car at 0.5 .. 4.0 m/s driving straight along a wall, both controllers, the safety check
last in the command path: the car stops without touching it. The obstacle is a box across the lane, or a 2 x 2 cm
pole on the car's line (the narrowest object the monitor's size rule must stop for, SafetyConfig.min_object_width),
seen with the Hokuyo's 0.25 deg beams."""

from __future__ import annotations

import pytest

from mpc_wall.sim.campaign import STOP_TEST_OBSTACLES, STOP_TEST_SPEEDS, stop_run
from mpc_wall.sim.cli import main

CASES = [(c, v, o) for o in STOP_TEST_OBSTACLES for c in ("pd", "mpc") for v in STOP_TEST_SPEEDS]


@pytest.mark.parametrize("controller, speed, obstacle", CASES)
def test_stops_without_contact(controller, speed, obstacle):
    r = stop_run(controller, speed, obstacle)
    assert abs(r["speed_at_t0"] - speed) < 0.05 * speed      # the car is at the test speed when the box appears
    if r["detect_delay"] is None:
        # only the corridor MPC, which plans with the monitor's own front zone (it brakes for the obstacle or plans
        # around a pole before the safety zone meets it), may do without the stop, and then well clear of it
        assert controller == "mpc" and r["min_clearance"] > 0.3
    else:
        assert r["stop_reason"] == "front"  # the safety stop fired
    assert not r["contact"]
    assert r["min_clearance"] >= 0.0 and r["final_clearance"] >= 0.0


def test_stop_test_cli_prints_the_table(capsys):
    assert main(["stop-test", "--speeds", "1.0", "--controllers", "pd"]) == 0
    out = capsys.readouterr().out
    assert "final clearance" in out and "| pd | 1.0 |" in out
    assert "| no | box |" in out and "| no | pole |" in out
