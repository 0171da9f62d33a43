"""safety_controller over DDS without the simulator: malformed and stale scans stop, a clear scan releases."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from ackermann_msgs.msg import AckermannDriveStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool

from tests.ros_helpers import no_traceback
from tests.scans import beam_angles, ray_to_line

pytestmark = pytest.mark.ros

ANGLES, A0, INC = beam_angles(100)


def scan(ranges, angle_min=A0, angle_increment=INC, k=[0]) -> LaserScan:  # noqa: B006 - a stamp counter
    k[0] += 1  # stamps 25 ms apart (40 Hz), as from the LiDAR: the release hysteresis runs on them
    msg = LaserScan()
    msg.header.stamp.sec = 2000 + k[0] // 40
    msg.header.stamp.nanosec = (k[0] % 40) * 25_000_000
    msg.header.frame_id = "laser"
    msg.angle_min, msg.angle_increment = float(angle_min), float(angle_increment)
    msg.angle_max = float(angle_min + (len(ranges) - 1) * angle_increment) if len(ranges) else float(angle_min)
    msg.range_min, msg.range_max = 0.02, 30.0
    msg.ranges = [float(r) for r in ranges]
    return msg


def drive(speed: float) -> AckermannDriveStamped:
    """A drive command at speed [m/s]."""
    m = AckermannDriveStamped()
    m.drive.speed = speed
    return m


def test_safety_controller_verdicts_over_dds(start_node, probe):
    node = start_node("safety_controller", {"scan_timeout": 0.5})
    scans = probe.publisher(LaserScan, "/scan", qos_profile_sensor_data)
    command = probe.publisher(AckermannDriveStamped, "/vesc/low_level/ackermann_cmd")
    safety = probe.subscribe(AckermannDriveStamped, "/vesc/low_level/input/safety")
    stop = probe.subscribe(Bool, "/safety_controller/stop")
    moving = AckermannDriveStamped()
    moving.drive.speed = 2.0
    corridor = np.minimum(ray_to_line(ANGLES, 0.0, -1.0, 1.0), ray_to_line(ANGLES, 0.0, 1.0, 1.0))

    def verdict(make, expect: bool, timeout: float = 20.0) -> bool:
        """Publish fresh scans (the release hysteresis runs on scan stamps) until the verdict is `expect`."""
        def check():
            command.publish(moving)
            scans.publish(make())
            return stop and stop[-1].data == expect

        stop.clear()
        return probe.spin_until(check, timeout)

    clear = lambda: scan(corridor)  # noqa: E731
    assert verdict(clear, False, 30.0), node.output()  # clear corridor at 2 m/s
    wall_ahead = np.minimum(corridor, ray_to_line(ANGLES, 1.0, 0.0, 0.9))  # 0.725 m ahead of the bumper < d(2 m/s) = 1 m
    assert verdict(lambda: scan(wall_ahead), True)
    safety.clear()
    assert probe.spin_until(lambda: scans.publish(scan(wall_ahead)) or len(safety) >= 3, 5.0)
    assert all(m.drive.speed == 0.0 for m in safety)
    # a wall 1.2 m ahead of the bumper: clear at 2 m/s (d = 1.17 m) but inside the release margin (1.27 m); a
    # runtime parameter change keeps the held stop (the node used to build a fresh, released monitor)
    band = np.minimum(corridor, ray_to_line(ANGLES, 1.0, 0.0, 1.375))
    for _ in range(10):
        command.publish(moving)
        scans.publish(scan(band))
        probe.spin(0.05)
    assert stop[-1].data
    (result,) = probe.set_parameters("safety_controller", {"safety.release_time": 0.3})
    assert result.successful, result.reason
    stop.clear()
    for _ in range(20):
        command.publish(moving)
        scans.publish(scan(band))
        probe.spin(0.05)
    assert stop and all(m.data for m in stop), [m.data for m in stop]
    assert verdict(clear, False)  # released after the hysteresis
    bad_scans = {
        "all_nan": lambda: scan([math.nan] * 100),
        "empty": lambda: scan([]),
        "increment_nan": lambda: scan([1.0] * 100, A0, math.nan),
        "too_close": lambda: scan([-math.inf] * 100),
    }
    for name, bad in bad_scans.items():
        assert verdict(bad, True), name
        assert node.alive()
        assert verdict(clear, False), name
    # no scans at all: blind -> stop, repeatedly
    safety.clear()
    assert probe.spin_until(lambda: len(safety) >= 3, 10.0), node.output()
    assert all(m.drive.speed == 0.0 for m in safety)
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


def test_a_stop_at_rest_is_released_for_the_autonomys_speed_over_dds(start_node, probe):
    """The node reads the autonomy's command (autonomy_topic, the mux's navigation input): a car stopped at 2 m/s
    0.8 m before a wall and now at rest (the motors' command is the stop's 0) is released for a 0.5 m/s command
    (d(0.5) + 0.1 m = 0.42 m fits), held for a 2 m/s one, and without any autonomy command judged for the speed
    at the stop (held). Before, the node never passed it: a capped command was held for ever on the car."""
    start_node("safety_controller", {"scan_timeout": 0.5})
    scans = probe.publisher(LaserScan, "/scan", qos_profile_sensor_data)
    motors = probe.publisher(AckermannDriveStamped, "/vesc/low_level/ackermann_cmd")
    autonomy = probe.publisher(AckermannDriveStamped, "/drive")
    stop = probe.subscribe(Bool, "/safety_controller/stop")
    corridor = np.minimum(ray_to_line(ANGLES, 0.0, -1.0, 1.0), ray_to_line(ANGLES, 0.0, 1.0, 1.0))
    wall = np.minimum(corridor, ray_to_line(ANGLES, 1.0, 0.0, 0.975))  # 0.8 m ahead of the bumper

    def run(motor_speed: float, autonomy_speed: float | None, n: int) -> list[bool]:
        stop.clear()
        for _ in range(n):
            motors.publish(drive(motor_speed))
            if autonomy_speed is not None:
                autonomy.publish(drive(autonomy_speed))
            scans.publish(scan(wall))
            probe.spin(0.04)
        return [m.data for m in stop]

    # the monitor answers the scans first (a clear verdict at rest: the stale-scan timer only ever says stop, and
    # before discovery completes it does, so a stop alone proves nothing; CI once took that stop for the 2 m/s one)
    assert probe.spin_until(lambda: False in run(0.0, None, 1), 30.0)
    assert probe.spin_until(lambda: run(2.0, None, 1) and stop and stop[-1].data, 30.0)  # stopped at 2 m/s
    held = run(0.0, None, 20)
    assert held and all(held[-5:])  # no autonomy command: judged for the speed at the stop
    held = run(0.0, 2.0, 20)
    assert held and all(held[-5:])  # 2 m/s needs 1.07 m: held
    released = run(0.0, 0.5, 30)
    assert released and not any(released[-5:]), released


def test_a_reverse_command_is_judged_on_the_rear_zone_over_dds(start_node, probe):
    """The node passes the command's sign: a car that has not driven (nothing seen behind its 270 deg LiDAR) is
    stopped for a reverse command (the rear is unknown) and not for a forward one in the same clear corridor."""
    start_node("safety_controller", {"scan_timeout": 0.5})
    scans = probe.publisher(LaserScan, "/scan", qos_profile_sensor_data)
    motors = probe.publisher(AckermannDriveStamped, "/vesc/low_level/ackermann_cmd")
    autonomy = probe.publisher(AckermannDriveStamped, "/drive")
    stop = probe.subscribe(Bool, "/safety_controller/stop")
    corridor = np.minimum(ray_to_line(ANGLES, 0.0, -1.0, 1.0), ray_to_line(ANGLES, 0.0, 1.0, 1.0))

    def run(speed: float, n: int) -> list[bool]:
        stop.clear()
        for _ in range(n):
            motors.publish(drive(0.0))  # at rest: the drive's speed
            autonomy.publish(drive(speed))
            scans.publish(scan(corridor))
            probe.spin(0.04)
        return [m.data for m in stop]

    assert probe.spin_until(lambda: False in run(0.5, 1), 30.0)  # forwards: clear (the monitor answers)
    assert probe.spin_until(lambda: (v := run(-0.3, 5)) and all(v[-3:]), 30.0)  # backwards, nothing known: stop
    released = run(0.5, 30)
    assert released and not any(released[-5:]), released  # forwards again: released


def _box_ranges(angles, x0, x1, y0, y1, lidar_x):
    """Exact ranges from a LiDAR at (lidar_x, 0) of the rear-axle frame to an axis-aligned box there [m]."""
    c, s = np.cos(angles), np.sin(angles)
    best = np.full(angles.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for xe in (x0, x1):
            t = (xe - lidar_x) / c
            best = np.where((t > 0) & (t * s >= y0) & (t * s <= y1), np.minimum(best, t), best)
        for ye in (y0, y1):
            t = ye / s
            xx = lidar_x + t * c
            best = np.where((t > 0) & (xx >= x0) & (xx <= x1), np.minimum(best, t), best)
    return best


def test_a_stop_at_speed_brakes_on_the_arc_it_can_stop_short_on_over_dds(start_node, probe):
    """The law turns full lock left at 3 m/s towards a box 0.8 m beyond the bumper that the straight lane passes:
    the node's stop keeps the wheels off it (brake_steering). As on the car, the motors' command then is the
    node's own echo (speed 0, the held angle): without odometry the node bounds the speed by braking (it does not
    take the echo's 0 for rest), with odometry it uses the measured speed; at rest it gives the autonomy's
    steering (the command judged while it holds the stop), not its own echo."""
    from nav_msgs.msg import Odometry

    from mpc_wall.models import VehicleParams

    car = VehicleParams()
    full = car.max_steering_angle
    start_node("safety_controller", {"scan_timeout": 5.0})  # (a late scan on a busy machine must not interleave)
    scans = probe.publisher(LaserScan, "/scan", qos_profile_sensor_data)
    motors = probe.publisher(AckermannDriveStamped, "/vesc/low_level/ackermann_cmd")
    autonomy = probe.publisher(AckermannDriveStamped, "/drive")
    odom = probe.publisher(Odometry, "/odom", qos_profile_sensor_data)
    safety = probe.subscribe(AckermannDriveStamped, "/vesc/low_level/input/safety")
    stop = probe.subscribe(Bool, "/safety_controller/stop")
    box = _box_ranges(ANGLES, car.front_overhang + 0.8, car.front_overhang + 1.3, 0.3, 1.5, car.lidar_x)

    def cmd(speed: float, steering: float) -> AckermannDriveStamped:
        m = drive(speed)
        m.drive.steering_angle = steering
        return m

    def run(motor: tuple[float, float] | None, n: int, measured: float | None = None) -> list[bool]:
        """n scans; motor None: the mux's output is the node's own last stop (its echo), the autonomy at full lock.
        In lock step: each scan's verdict is awaited before the next motor command goes out (at the 0.04 s
        cadence), so the node's wheel estimate has followed the motors' full lock for one step, not for as many
        as a busy machine's DDS delivers before the node judges a scan (the wheels then reached full lock before
        the first stop: a flake)."""
        stop.clear()
        for _ in range(n):
            echo = motor is None
            m = (0.0, safety[-1].drive.steering_angle if safety else 0.0) if echo else motor
            seen = len(stop)
            t0 = time.monotonic()
            motors.publish(cmd(*m))
            autonomy.publish(cmd(3.0, full if echo or m[1] != 0.0 else 0.0))
            if measured is not None:
                o = Odometry()
                o.twist.twist.linear.x = measured
                odom.publish(o)
            scans.publish(scan(box))
            probe.spin_until(lambda seen=seen: len(stop) > seen, 2.0)
            rest = 0.04 - (time.monotonic() - t0)
            if rest > 0.0:
                probe.spin(rest)
        return [m.data for m in stop]

    assert probe.spin_until(lambda: False in run((3.0, 0.0), 1), 30.0)  # straight at 3 m/s: beside the lane
    assert run((3.0, 0.0), 10)[-1] is False
    safety.clear()
    assert probe.spin_until(lambda: (v := run((3.0, full), 1)) and v[-1], 30.0)  # full lock into the box: stop
    assert safety and safety[-1].drive.speed == 0.0
    held = safety[-1].drive.steering_angle
    assert held < full - 0.05, [m.drive.steering_angle for m in safety]
    # the mux's output is now the node's own stop: speed 0, the held angle; no odometry yet: still rolling
    run(None, 1)
    assert safety and safety[-1].drive.steering_angle < full - 0.05
    # measured: still at 2.5 m/s -> still held off the box; then at rest -> the autonomy's full lock
    n0 = len(safety)
    run(None, 5, measured=2.5)
    assert len(safety) > n0 and max(m.drive.steering_angle for m in safety[n0:]) < full - 0.05
    run(None, 10, measured=0.0)
    assert safety and safety[-1].drive.steering_angle == pytest.approx(full)
    # teleop takes the motors (the mux's top priority) while the stop holds: its command is judged, not the
    # autonomy's, and a stop publishes teleop's steering (not the autonomy's full lock)
    n0 = len(safety)
    run((0.3, -0.2), 8)
    later = [m.drive.steering_angle for m in safety[n0 + 2:]]
    assert later and all(a == pytest.approx(-0.2) for a in later), later
