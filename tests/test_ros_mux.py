"""drive_mux: the selection rule without ROS, and the node over DDS (spec test 4)."""

from __future__ import annotations

import math

import pytest
from ackermann_msgs.msg import AckermannDriveStamped
from std_msgs.msg import String

from mpc_wall.nodes.mux_logic import MuxInput, PriorityMux, make_inputs
from tests.ros_helpers import no_traceback

INPUTS = make_inputs(["teleop", "safety", "navigation"], ["/t", "/s", "/n"], [100, 50, 10], [0.2, 0.2, 0.5])


def test_nothing_published_selects_none():
    assert PriorityMux(INPUTS).select(0.0) is None


def test_highest_live_priority_wins_and_timeouts_release():
    mux = PriorityMux(INPUTS)
    mux.update("navigation", "nav", 0.0)
    assert mux.select(0.1) == ("navigation", "nav")
    mux.update("safety", "stop", 0.1)
    assert mux.select(0.15) == ("safety", "stop")
    mux.update("teleop", "joy", 0.2)
    assert mux.select(0.25) == ("teleop", "joy")
    assert mux.select(0.35) == ("teleop", "joy")  # safety timed out, teleop still live
    assert mux.select(0.41) == ("navigation", "nav")  # teleop timed out at 0.4
    assert mux.select(0.5) == ("navigation", "nav")  # navigation lives until 0.5 (inclusive)
    assert mux.select(0.51) is None
    mux.update("navigation", "nav2", 0.6)
    assert mux.select(0.6) == ("navigation", "nav2")


def test_equal_priorities_go_to_the_most_recent():
    mux = PriorityMux(make_inputs(["a", "b"], ["/a", "/b"], [1, 1], [1.0, 1.0]))
    mux.update("a", 1, 0.0)
    mux.update("b", 2, 0.1)
    assert mux.select(0.2) == ("b", 2)
    mux.update("a", 3, 0.3)
    assert mux.select(0.4) == ("a", 3)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([], [], [], []), "at least one input"),
        ((["a"], ["/a", "/b"], [1], [1.0]), "same length"),
        ((["a", "a"], ["/a", "/b"], [1, 2], [1.0, 1.0]), "names must be unique"),
        ((["a", "b"], ["/a", "/a"], [1, 2], [1.0, 1.0]), "topics must be unique"),
        ((["a"], ["/a"], [1], [0.0]), "timeout"),
        ((["a"], ["/a"], [1], [math.inf]), "timeout"),
        ((["a"], [""], [1], [1.0]), "topic"),
    ],
)
def test_invalid_inputs_are_rejected(args, match):
    with pytest.raises(ValueError, match=match):
        make_inputs(*args)


def test_unknown_input_name():
    with pytest.raises(KeyError):
        PriorityMux([MuxInput("a", "/a", 1, 1.0)]).update("b", 0, 0.0)


def _cmd(speed: float) -> AckermannDriveStamped:
    msg = AckermannDriveStamped()
    msg.drive.speed = speed
    return msg


@pytest.mark.ros
def test_mux_node_priorities_and_timeouts_over_dds(start_node, probe):
    params = {
        "input_names": ["teleop", "safety", "navigation"],
        "input_topics": ["/mux_test/teleop", "/mux_test/safety", "/mux_test/navigation"],
        "input_priorities": [100, 50, 10],
        "input_timeouts": [1.0, 1.0, 1.5],  # long enough that a stalled probe on a loaded CI cannot lapse them
        "output_topic": "/mux_test/out",
        "rate": 50.0,
    }
    node = start_node("drive_mux", params)
    out = probe.subscribe(AckermannDriveStamped, "/mux_test/out")
    active = probe.subscribe(String, "/drive_mux/active")
    pubs = {name: probe.publisher(AckermannDriveStamped, f"/mux_test/{name}") for name in params["input_names"]}

    def drive(sources: dict[str, float], duration: float) -> None:
        """Publish the given inputs at 50 Hz for duration [s]."""
        end = probe.node.get_clock().now().nanoseconds + int(duration * 1e9)
        while probe.node.get_clock().now().nanoseconds < end:
            for name, speed in sources.items():
                pubs[name].publish(_cmd(speed))
            probe.spin(0.02)

    def settles(name: str, speed: float, sources: dict[str, float], timeout: float = 10.0) -> bool:
        end = probe.node.get_clock().now().nanoseconds + int(timeout * 1e9)
        while probe.node.get_clock().now().nanoseconds < end:
            drive(sources, 0.05)
            if active and out and active[-1].data == name and out[-1].drive.speed == pytest.approx(speed):
                return True
        return False

    # nobody publishes: zero speed, "none"
    assert probe.spin_until(lambda: len(out) > 5 and len(active) > 0, 30.0), node.output()
    assert out[-1].drive.speed == 0.0 and active[-1].data == "none"
    # navigation alone drives
    assert settles("navigation", 1.0, {"navigation": 1.0})
    # safety beats navigation
    assert settles("safety", 0.0, {"navigation": 1.0, "safety": 0.0})
    # teleop beats both
    assert settles("teleop", 0.5, {"navigation": 1.0, "safety": 0.0, "teleop": 0.5})
    drive({"navigation": 1.0, "safety": 0.0, "teleop": 0.5}, 0.2)
    assert all(m.drive.speed == pytest.approx(0.5) for m in out[-5:])
    # teleop and safety stop publishing: after their 1.0 s timeout navigation is back
    assert settles("navigation", 1.0, {"navigation": 1.0})
    drive({"navigation": 1.0}, 0.3)
    assert active[-1].data == "navigation"
    # navigation stops too: zero speed after its 1.5 s timeout
    n0 = len(out)
    assert probe.spin_until(lambda: active[-1].data == "none", 5.0)
    assert out[-1].drive.speed == 0.0
    assert len(out) > n0  # the output keeps coming at the fixed rate
    # a NaN command is never passed on
    assert settles("navigation", 0.0, {"navigation": math.nan})
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()
