"""wall_follower over DDS: runtime parameters (spec test 2), bad and stale scans, clean shutdown (test 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ackermann_msgs.msg import AckermannDriveStamped
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float32
from visualization_msgs.msg import Marker, MarkerArray

from tests.ros_helpers import no_traceback, wait_for
from tests.scans import beam_angles, wall_scan

pytestmark = pytest.mark.ros

N_BEAMS = 100
ANGLES, A0, INC = beam_angles(N_BEAMS)
RIGHT, LEFT = 1.0, 1.5  # corridor: right wall 1.0 m, left wall 1.5 m from the LiDAR


class ScanFeed:
    """Publishes scans with unique stamps and finds the drive command that answers each."""

    def __init__(self, probe) -> None:
        self.probe = probe
        self.pub = probe.publisher(LaserScan, "/scan", qos_profile_sensor_data)
        self.drives = probe.subscribe(AckermannDriveStamped, "/drive")
        self.errors = probe.subscribe(Float32, "/wall_follower/distance_error")
        self.k = 0

    def corridor(self) -> LaserScan:
        r = np.minimum(wall_scan(ANGLES, RIGHT, 0.0, -1), wall_scan(ANGLES, LEFT, 0.0, 1))
        return self.message(r.astype(np.float32).tolist(), A0, INC)

    def message(self, ranges, angle_min, angle_increment, angle_max=None) -> LaserScan:
        msg = LaserScan()
        self.k += 1
        t = 1000.0 + 0.025 * self.k  # 40 Hz stamps (the MPC uses their differences)
        msg.header.stamp.sec = int(t)
        msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000
        msg.header.frame_id = "laser"
        msg.angle_min = float(angle_min)
        msg.angle_increment = float(angle_increment)
        n = len(ranges)
        msg.angle_max = float(angle_max) if angle_max is not None else float(angle_min + (n - 1) * angle_increment)
        msg.range_min = 0.02
        msg.range_max = 30.0
        msg.ranges = [float(x) for x in ranges]
        return msg

    def answer(self, msg: LaserScan, timeout: float = 10.0, repeat: float = 0.05) -> AckermannDriveStamped | None:
        """Publish msg (again every `repeat` s: best-effort QoS) until the drive that answers its stamp arrives."""
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)

        def find():
            return next((d for d in reversed(self.drives) if (d.header.stamp.sec, d.header.stamp.nanosec) == key),
                        None)

        end = self.probe.node.get_clock().now().nanoseconds + int(timeout * 1e9)
        while self.probe.node.get_clock().now().nanoseconds < end:
            self.pub.publish(msg)
            self.probe.spin(repeat)
            found = find()
            if found is not None:
                return found
        return None

    def steady(self, timeout: float = 20.0) -> AckermannDriveStamped | None:
        """A fresh corridor scan, answered."""
        return self.answer(self.corridor(), timeout)

    def cruising(self, speed: float, scans: int = 80) -> AckermannDriveStamped | None:
        """Corridor scans until the command reaches `speed` [m/s] (the last answer; None if it never does).

        Without odometry the follower estimates its speed from its own commands through the actuator limits,
        starting at rest: the MPC ramps its command up at the drive's acceleration (1 m/s in ~0.35 s), and after
        a stop it ramps up again."""
        for _ in range(scans):
            answer = self.steady()
            if answer is None or abs(answer.drive.speed - speed) < 1e-3:
                return answer
        return None

    def error_after(self, msg: LaserScan) -> float:
        """The distance error published right after the drive that answers msg."""
        self.errors.clear()
        assert self.answer(msg) is not None
        assert self.probe.spin_until(lambda: len(self.errors) > 0, 5.0)
        return self.errors[-1].data


def test_runtime_parameters_take_effect_and_invalid_values_are_rejected(start_node, probe):
    node = start_node("wall_follower", {"scan_timeout": 2.0, "controller": "pd"})
    feed = ScanFeed(probe)
    first = feed.steady(30.0)
    assert first is not None, node.output()
    assert first.drive.speed == pytest.approx(1.0)
    assert feed.error_after(feed.corridor()) == pytest.approx(RIGHT - 1.0, abs=0.03)

    # valid updates take effect on the next scan
    (result,) = probe.set_parameters("wall_follower", {"velocity": 2.0})
    assert result.successful, result.reason
    assert feed.steady().drive.speed == pytest.approx(2.0)
    (result,) = probe.set_parameters("wall_follower", {"desired_distance": 0.8})
    assert result.successful, result.reason
    assert feed.error_after(feed.corridor()) == pytest.approx(RIGHT - 0.8, abs=0.03)
    (result,) = probe.set_parameters("wall_follower", {"side": 1})
    assert result.successful, result.reason
    assert feed.error_after(feed.corridor()) == pytest.approx(LEFT - 0.8, abs=0.03)

    # invalid values are rejected with a reason; the old value stays
    invalid = [
        ("velocity", -1.0, ""),
        ("velocity", 9.0, ""),
        ("velocity", "fast", ""),
        ("desired_distance", 0.0, "desired_distance"),
        ("desired_distance", math.nan, ""),
        ("side", 0, ""),
        ("side", 2, ""),
        ("controller", "bang_bang", "controller"),
        ("pd.kp", -1.0, ""),
        ("perception.min_points", 1, "min_points"),
        ("scan_topic", "/other", ""),
    ]
    for name, value, needle in invalid:
        (result,) = probe.set_parameters("wall_follower", {name: value})
        assert not result.successful, (name, value)
        assert result.reason and needle in result.reason, (name, value, result.reason)
    values = probe.get_parameters("wall_follower", ["velocity", "desired_distance", "side", "controller", "pd.kp"])
    assert values == {"velocity": 2.0, "desired_distance": 0.8, "side": 1, "controller": "pd", "pd.kp": 2.0}
    assert feed.steady().drive.speed == pytest.approx(2.0)
    assert feed.error_after(feed.corridor()) == pytest.approx(LEFT - 0.8, abs=0.03)

    # an integer for a double parameter is taken as a double (`ros2 param set ... velocity 1`)
    (result,) = probe.set_parameters("wall_follower", {"velocity": 1})
    assert result.successful, result.reason
    assert probe.get_parameters("wall_follower", ["velocity"]) == {"velocity": 1.0}
    assert feed.steady().drive.speed == pytest.approx(1.0)

    # switching the law at runtime: the MPC is built in the parameter callback
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    markers = probe.subscribe(MarkerArray, "/wall_follower/markers")
    (result,) = probe.set_parameters("wall_follower", {"controller": "mpc"})
    assert result.successful, result.reason
    assert feed.steady().drive.speed > 0.0

    def law():
        feed.pub.publish(feed.corridor())
        for msg in reversed(diagnostics):
            values = {kv.key: kv.value for kv in msg.status[0].values}
            return values.get("controller") == "mpc" and values.get("active_law") == "mpc"
        return False

    assert probe.spin_until(law, 10.0), [m.status[0].values for m in diagnostics[-2:]]
    # RViz markers in the scan's frame: the fitted wall, the wall ahead (none here) and the MPC's path
    assert probe.spin_until(lambda: feed.answer(feed.corridor()) and markers, 10.0)
    by_ns = {m.ns: m for m in markers[-1].markers}
    assert set(by_ns) == {"wall", "front_wall", "mpc_path"}
    assert all(m.header.frame_id == "laser" for m in by_ns.values())
    assert by_ns["wall"].action == Marker.ADD and len(by_ns["wall"].points) == 2
    assert all(p.y == pytest.approx(LEFT, abs=0.05) for p in by_ns["wall"].points)  # side +1: the left wall
    assert by_ns["front_wall"].action == Marker.DELETE
    path = by_ns["mpc_path"]
    assert path.action == Marker.ADD and len(path.points) >= 3
    assert path.points[0].x == pytest.approx(-0.275, abs=0.1)  # rear axle -> laser frame
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


BAD_SCANS = {
    "all_nan": lambda f: f.message([math.nan] * N_BEAMS, A0, INC),
    "all_inf": lambda f: f.message([math.inf] * N_BEAMS, A0, INC),
    "mixed_nan_neg_inf": lambda f: f.message([math.nan, -math.inf, 0.0, -1.0] * (N_BEAMS // 4), A0, INC),
    "zero_length": lambda f: f.message([], A0, INC, angle_max=-A0),
    "angle_max_inconsistent": lambda f: f.message([1.0] * N_BEAMS, A0, INC, angle_max=A0 + 3.0 * N_BEAMS * INC),
    "increment_nan": lambda f: f.message([1.0] * N_BEAMS, A0, math.nan, angle_max=0.0),
    "increment_zero": lambda f: f.message([1.0] * N_BEAMS, A0, 0.0, angle_max=A0),
    "angle_min_inf": lambda f: f.message([1.0] * N_BEAMS, -math.inf, INC, angle_max=0.0),
    "huge_values": lambda f: f.message([1e30] * N_BEAMS, A0, INC),
}


@pytest.mark.parametrize("controller", ["mpc", "pd"])
def test_bad_and_stale_scans_give_zero_speed_and_the_node_survives(start_node, probe, controller):
    node = start_node("wall_follower", {"scan_timeout": 0.5, "controller": controller})
    feed = ScanFeed(probe)
    assert feed.steady(30.0) is not None, node.output()
    ok = feed.cruising(1.0)
    assert ok is not None and ok.drive.speed == pytest.approx(1.0, abs=1e-3), node.output()
    for name, make in BAD_SCANS.items():
        answer = feed.answer(make(feed))
        assert answer is not None, (name, node.output())
        assert answer.drive.speed == 0.0, name
        assert math.isfinite(answer.drive.steering_angle) and abs(answer.drive.steering_angle) <= 0.34, name
        assert node.alive(), node.output()
        assert feed.steady().drive.speed > 0.0, name  # drives again on the next good scan
        assert feed.cruising(1.0) is not None, name  # ... and is back at speed
    assert "unusable scan" in node.output()

    # stale: no scan for longer than scan_timeout -> zero speed, repeatedly (a late answer to a repeated good
    # scan may still arrive: wait for the first stop, then count from there)
    feed.drives.clear()
    assert probe.spin_until(lambda: any(d.drive.speed == 0.0 for d in feed.drives), 10.0), node.output()
    feed.drives.clear()
    assert probe.spin_until(lambda: len(feed.drives) >= 5, 10.0), node.output()
    assert all(d.drive.speed == 0.0 for d in feed.drives[-5:])
    # the warning is throttled to one per 2 s per kind (a "no scan yet" at start-up counts): wait past that
    assert probe.spin_until(lambda: "no scan for" in node.output(), 5.0), node.output()
    assert all(d.drive.speed == 0.0 for d in feed.drives[-5:])
    assert feed.steady().drive.speed > 0.0  # and drives again when scans return
    assert feed.cruising(1.0) is not None

    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


@pytest.mark.parametrize(
    ("params", "needle"),
    [
        ({"velocity": 9.0}, "velocity"),
        ({"velocity": "fast"}, "velocity"),
        ({"desired_distance": -1.0}, "desired_distance"),
        ({"side": 0}, "side"),
        ({"controller": "bang_bang"}, "controller"),
        ({"perception.min_points": 1}, "min_points"),
        ({"mpc.solver": "qpoases"}, "solver"),
    ],
)
def test_invalid_startup_parameters_exit_with_a_message_and_no_traceback(start_node, params, needle):
    node = start_node("wall_follower", params)
    assert node.proc.wait(30) == 1, node.output()
    err = node.stderr()
    assert "invalid configuration" in err and needle in err, err
    assert no_traceback(err), err


def test_without_odometry_the_speed_estimate_follows_what_the_drive_was_given(start_node, probe):
    """No odometry: the follower estimates its speed. While the mux's output (applied_topic) says the drive got
    0 m/s (a safety stop holding the car), the estimate stays 0 though the node keeps commanding the lane's speed;
    without that topic the estimate follows the node's own command up. Before, the node never told the library,
    and a car held downstream looked as if it drove (never judged stuck)."""
    node = start_node("wall_follower", {"controller": "pd"})
    feed = ScanFeed(probe)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    motors = probe.publisher(AckermannDriveStamped, "/vesc/low_level/ackermann_cmd")
    assert feed.steady(30.0) is not None, node.output()
    held = AckermannDriveStamped()  # what the mux forwards while the safety input holds the car
    held.drive.speed = 0.0

    def estimate(applied: AckermannDriveStamped | None, scans: int) -> tuple[float, float]:
        """(the last diagnostics' speed estimate [m/s], the node's last commanded speed [m/s]) after `scans`."""
        for _ in range(scans):
            if applied is not None:
                motors.publish(applied)
                probe.spin(0.01)
            answer = feed.steady()
            assert answer is not None, node.output()
        diagnostics.clear()  # the next report is of the state after these scans (no scan changes it meanwhile)
        assert probe.spin_until(lambda: len(diagnostics) > 0, 5.0)
        values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
        assert values["speed_source"].startswith("estimate"), values
        return float(values["speed_estimate [m/s]"]), answer.drive.speed

    est, commanded = estimate(held, 30)
    # held: the estimate believes the mux, not itself (< 0.1 m/s: a scan re-sent by the feed, or taken before the
    # held message that preceded it, lets it rise by one 25 ms step at the drive's acceleration; free, it reaches 1)
    assert est < 0.1 and commanded > 0.3, (est, commanded)
    est, commanded = estimate(None, 30)
    assert est > 0.3 and commanded > 0.3, (est, commanded)  # free: it follows its own command up
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


def test_integer_values_for_double_parameters_are_accepted_at_startup(start_node, probe):
    node = start_node("wall_follower", {"velocity": 2, "desired_distance": 1, "controller": "pd"})
    assert probe.get_parameters("wall_follower", ["velocity", "desired_distance"]) == {
        "velocity": 2.0, "desired_distance": 1.0}
    assert node.interrupt() == 0


def test_odometry_speed_reaches_the_follower_and_stale_or_broken_odometry_does_not(start_node, probe):
    node = start_node("wall_follower", {"controller": "pd", "odom_timeout": 0.3})
    feed = ScanFeed(probe)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    odom = probe.publisher(Odometry, "/odom", qos_profile_sensor_data)
    assert feed.steady(30.0) is not None, node.output()

    def report(speed: float | None) -> dict | None:
        """Publish odometry (speed [m/s], NaN, or none) and a scan; the latest diagnostics' values."""
        if speed is not None:
            msg = Odometry()
            msg.twist.twist.linear.x = speed
            odom.publish(msg)
        feed.pub.publish(feed.corridor())
        probe.spin(0.05)
        return {kv.key: kv.value for kv in diagnostics[-1].status[0].values} if diagnostics else None

    def shows(speed: float | None, source: str, value: str):
        return lambda: (lambda v: v is not None and v["speed_source"].startswith(source)
                        and v["measured_speed [m/s]"] == value)(report(speed))

    assert probe.spin_until(shows(0.7, "odometry", "0.700"), 15.0), diagnostics[-1:] and diagnostics[-1].status
    # odometry stops: after odom_timeout the follower gets no speed (the library default), not the stale value
    assert probe.spin_until(shows(None, "estimate", "n/a"), 15.0), node.output()
    # a broken driver (NaN speed) is ignored with a warning; the node keeps answering scans
    assert probe.spin_until(shows(math.nan, "estimate", "n/a"), 15.0), node.output()
    assert probe.spin_until(lambda: "odometry without a finite" in node.output(), 5.0), node.output()
    assert feed.steady() is not None and node.alive()
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


# -- runtime parameters: validated in the callback, applied after it, the same follower reconfigured -------------
def _inproc_node(**overrides):
    """A WallFollowerNode in this process (its own namespace), with parameter overrides."""
    from rclpy.parameter import Parameter

    from mpc_wall.nodes.wall_follower import WallFollowerNode

    return WallFollowerNode(namespace="inproc_reconfigure",
                            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


class _Feed(ScanFeed):
    """ScanFeed's corridor scans without a probe (the node's scan callback is called directly)."""

    def __init__(self) -> None:
        self.k = 0


def _drive(node, feed: _Feed, scans: int = 1) -> None:
    for _ in range(scans):
        node._on_scan(feed.corridor())


def _set(node, **values):
    from rclpy.parameter import Parameter

    return node.set_parameters_atomically([Parameter(k, value=v) for k, v in values.items()])


@pytest.mark.parametrize(("first", "second"), [("pd", "pp"), ("pp", "pd")])
def test_a_parameter_change_reconfigures_the_same_follower_and_keeps_its_state(rclpy_session, first, second):
    node = _inproc_node(controller=first, scan_timeout=5.0)
    try:
        feed = _Feed()
        _drive(node, feed, 60)  # no odometry: the speed estimate ramps from rest to the 1 m/s command
        follower = node.follower
        speed, wall = follower.speed_estimate, follower._prev_wall
        assert speed == pytest.approx(1.0, abs=1e-3) and wall is not None and wall.valid

        # the set-parameters callback only validates: nothing is applied inside it
        from rclpy.parameter import Parameter

        assert node._on_set_parameters([Parameter("pd.kp", value=5.0)]).successful
        assert node.config.pd.kp == 2.0 and follower.config.pd.kp == 2.0
        node._pending = None

        # applied after the callback, through reconfigure: the same object, its state kept
        result = _set(node, **{"pd.kp": 3.0, "velocity": 1.5})
        assert result.successful, result.reason
        assert node.follower is follower and node.config is follower.config
        assert (follower.config.pd.kp, follower.config.velocity) == (3.0, 1.5)
        assert follower.speed_estimate == speed and follower._prev_wall is wall

        # another law, the same follower: the next scan is answered by the new law, from the current speed
        result = _set(node, controller=second)
        assert result.successful, result.reason
        assert node.follower is follower and follower.config.controller == second
        assert follower.speed_estimate == speed and follower._prev_wall is wall
        cmd = follower.step(*_corridor_args(feed))
        assert cmd.source in ("pd", "pp") and cmd.source == second, cmd.source
        assert follower.speed_estimate == pytest.approx(speed)  # the step used the kept 1 m/s, not rest
        follower.step(*_corridor_args(feed))
        assert follower.speed_estimate > speed  # ramping on from 1 m/s towards 1.5 m/s
        assert node.get_parameter("controller").value == second

        # a rejected set changes nothing: the configuration, the follower, the parameter values
        before = node.config
        for values, needle in [({"desired_distance": 0.0}, "desired_distance"), ({"controller": "bang_bang"},
                                                                                "controller"),
                               ({"velocity": 1.0, "perception.min_points": 1}, "min_points")]:
            result = _set(node, **values)
            assert not result.successful and needle in result.reason, (values, result.reason)
            assert node.config is before and follower.config is before and node.follower is follower
            assert node._pending is None
        assert node.get_parameter("velocity").value == 1.5
        assert node.get_parameter("desired_distance").value == 1.0
    finally:
        node.destroy_node()


def _corridor_args(feed: _Feed):
    msg = feed.corridor()
    from mpc_wall.nodes.ros_common import scan_ranges, stamp_to_sec

    return scan_ranges(msg), msg.angle_min, msg.angle_increment, stamp_to_sec(msg.header.stamp)


def test_a_change_that_cannot_be_applied_is_set_back_and_the_follower_keeps_running(rclpy_session):
    from rclpy.executors import SingleThreadedExecutor

    node = _inproc_node(controller="pd", scan_timeout=5.0)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        feed = _Feed()
        _drive(node, feed, 5)
        follower, config = node.follower, node.config

        def fail(_config):
            raise RuntimeError("no law today")

        follower.reconfigure = fail  # the library could not build the law (e.g. a CasADi / OSQP failure)
        result = _set(node, **{"pd.kp": 7.0})
        assert result.successful  # validation passed; applying failed after the callback
        assert node.config is config and follower.config is config
        del follower.reconfigure  # the library's own again
        assert wait_for(lambda: node.get_parameter("pd.kp").value == 2.0, 5.0, lambda t: executor.spin_once(t))
        assert node.config is config and node.follower is follower
        _drive(node, feed, 1)  # still answering scans with the configuration in force
    finally:
        executor.remove_node(node)
        node.destroy_node()


def test_runtime_law_switch_over_dds_pp_to_pd(start_node, probe):
    node = start_node("wall_follower", {"scan_timeout": 2.0, "controller": "pp"})
    feed = ScanFeed(probe)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    assert feed.steady(30.0) is not None, node.output()
    assert feed.cruising(1.0) is not None, node.output()

    def shows(controller: str, laws: tuple[str, ...]):
        def check():
            feed.pub.publish(feed.corridor())
            if not diagnostics:
                return False
            values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
            return values.get("controller") == controller and values.get("active_law") in laws
        return check

    assert probe.spin_until(shows("pp", ("pp",)), 10.0), node.output()
    results = probe.set_parameters("wall_follower", {"controller": "pd", "velocity": 1.5})
    assert all(r.successful for r in results), [r.reason for r in results]
    assert probe.spin_until(shows("pd", ("pd",)), 10.0), node.output()
    # the speed estimate survived the change: the next answers ramp from 1 m/s to 1.5 m/s, never from rest
    answers = [feed.steady() for _ in range(3)]
    assert all(a is not None and a.drive.speed >= 1.0 - 1e-3 for a in answers), [a.drive.speed for a in answers]
    assert feed.cruising(1.5) is not None
    (result,) = probe.set_parameters("wall_follower", {"controller": "bang_bang"})
    assert not result.successful and "controller" in result.reason
    assert probe.get_parameters("wall_follower", ["controller", "velocity"]) == {"controller": "pd", "velocity": 1.5}
    assert probe.spin_until(shows("pd", ("pd",)), 10.0), node.output()
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


@pytest.mark.parametrize("executor", ["single", "multi"])
def test_the_executor_is_chosen_by_the_environment(start_node, probe, ros_install, monkeypatch, executor):
    # the default (events) runs every other test here; the other two answer scans and stop cleanly as well
    monkeypatch.setitem(ros_install.env, "MPC_WALL_EXECUTOR", executor)
    node = start_node("wall_follower", {"controller": "pd", "scan_timeout": 2.0})
    feed = ScanFeed(probe)
    assert feed.steady(30.0) is not None, node.output()
    (result,) = probe.set_parameters("wall_follower", {"velocity": 1.5})
    assert result.successful, result.reason
    assert feed.cruising(1.5) is not None, node.output()
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


def test_an_unknown_executor_name_exits_with_one_line(start_node, ros_install, monkeypatch):
    monkeypatch.setitem(ros_install.env, "MPC_WALL_EXECUTOR", "fastest")
    node = start_node("wall_follower", {"controller": "pd"})
    assert node.proc.wait(30) == 1, node.output()
    err = node.stderr()
    assert "invalid configuration: MPC_WALL_EXECUTOR must be one of events, single, multi, got 'fastest'" in err, err
    assert no_traceback(err), err
