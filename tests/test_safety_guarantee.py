"""Safety stop guarantee (issue 6): an obstacle appearing across the lane exactly the configured stopping
distance ahead of the front bumper, the car at 0.5 .. 4.0 m/s driving straight along a wall, both
controllers, the safety check last in the command path: the car stops without touching it."""

from __future__ import annotations

import pytest

from mpc_wall.sim.campaign import STOP_TEST_SPEEDS, stop_run
from mpc_wall.sim.cli import main

CASES = [(c, v) for c in ("pd", "mpc") for v in STOP_TEST_SPEEDS]


@pytest.mark.parametrize("controller, speed", CASES)
def test_stops_without_contact(controller, speed):
    r = stop_run(controller, speed)
    assert abs(r["speed_at_t0"] - speed) < 0.05 * speed      # the car is at the test speed when the box appears
    assert r["detect_delay"] is not None and r["stop_reason"] == "front"  # the safety stop fired
    assert not r["contact"]
    assert r["min_clearance"] >= 0.0 and r["final_clearance"] >= 0.0


def test_stop_test_cli_prints_the_table(capsys):
    assert main(["stop-test", "--speeds", "1.0", "--controllers", "pd"]) == 0
    out = capsys.readouterr().out
    assert "final clearance" in out and "| pd | 1.0 |" in out
