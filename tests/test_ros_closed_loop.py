"""End to end over DDS: sim_bridge + drive_mux + wall_follower (+ safety_controller), judged by /odom
and the simulator's geometry (spec tests 1 and 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ackermann_msgs.msg import AckermannDriveStamped
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Bool

from mpc_wall.models.params import mit_racecar
from mpc_wall.safety import SafetyConfig
from tests.ros_helpers import no_traceback

pytestmark = pytest.mark.ros

VEHICLE = mit_racecar()
TIME_SCALE = 1.0  # simulated seconds per wall second: real time, as on the car


def lidar_xy(odom: Odometry) -> tuple[float, float, float]:
    """LiDAR position [m] and heading [rad] from the rear-axle odometry."""
    p, q = odom.pose.pose.position, odom.pose.pose.orientation
    theta = 2.0 * math.atan2(q.z, q.w)
    return p.x + VEHICLE.lidar_x * math.cos(theta), p.y + VEHICLE.lidar_x * math.sin(theta), theta


def start_car(start_node, probe, odom: list, controller: str, scenario: str, velocity: float, desired: float,
              **sim):
    """sim_bridge first; once the probe hears its /odom (the car waits: no command = zero speed), the mux
    and the wall follower, so the whole track is recorded however slow discovery is."""
    bridge = start_node("sim_bridge", {"scenario": scenario, "time_scale": TIME_SCALE, **sim})
    assert probe.spin_until(lambda: len(odom) > 0, 30.0), bridge.output()
    odom.clear()
    return [
        bridge,
        start_node("drive_mux"),
        # a generous solver cap (OSQP's, if mpc.solver is osqp): four node processes share 2 cores with pytest here
        start_node("wall_follower", {"controller": controller, "velocity": velocity, "desired_distance": desired,
                                     "side": -1, "mpc.time_limit": 1.0}),
    ]


def stop_all(nodes) -> None:
    for node in nodes:
        assert node.interrupt() == 0, node.output()
        assert no_traceback(node.stderr()), (node.executable, node.stderr())


@pytest.mark.parametrize("controller", ["mpc", "pd"])
def test_converges_on_the_straight_wall_and_takes_the_inside_corner(start_node, probe, controller):
    """inside_corner (sim.scenarios): right wall y = 0 for x < 0, then a wall ahead at x = 0 going up.
    The car starts 0.6 m too far from its wall (LiDAR at y = 1.6, desired 1.0), must settle on it before the
    corner, turn left and then follow the wall x = 0 (distance = -x of the LiDAR) heading +y."""
    desired = 1.0
    odom = probe.subscribe(Odometry, "/odom")
    collision = probe.subscribe(Bool, "/sim_bridge/collision")
    nodes = start_car(start_node, probe, odom, controller, "inside_corner", 1.5, desired, start_y=1.6)

    def past_corner():
        return odom and lidar_xy(odom[-1])[1] > 7.0

    done = probe.spin_until(lambda: past_corner() or (collision and collision[-1].data), 60.0)
    track = np.array([lidar_xy(m) for m in odom])
    assert done, ("car did not get round the corner", track[-1] if len(track) else None,
                  [n.output()[-2000:] for n in nodes])
    assert not any(m.data for m in collision), track[-1]
    # converged on the straight wall before the corner: |distance - desired| small over the last metres
    before = track[(track[:, 0] > -4.5) & (track[:, 0] < -3.0) & (track[:, 1] < 2.5)]
    assert before.shape[0] > 5
    assert np.max(np.abs(before[:, 1] - desired)) < 0.15, before[:, 1]
    # after the corner: following the new wall x = 0 at the desired distance, heading +y
    after = track[track[:, 1] > 5.0]
    assert after.shape[0] > 5
    assert np.max(np.abs(-after[:, 0] - desired)) < 0.25, after[:, 0]
    assert np.max(np.abs(after[:, 2] - math.pi / 2)) < 0.35, after[:, 2]
    stop_all(nodes)


def test_safety_controller_stops_before_an_obstacle_at_2_m_s(start_node, probe):
    """A corridor with a wall across it at x = 7 m; a plain 2 m/s straight command on the navigation
    input. safety_controller (through the mux's higher-priority safety input) must stop the car before
    the wall: speed 0, body not touching, and it stays stopped while the wall is there."""
    wall_x = 7.0
    segments = [-3.0, 0.0, 20.0, 0.0, -3.0, 3.0, 20.0, 3.0, wall_x, 0.0, wall_x, 3.0]
    odom = probe.subscribe(Odometry, "/odom")
    collision = probe.subscribe(Bool, "/sim_bridge/collision")
    stops = probe.subscribe(Bool, "/safety_controller/stop")
    bridge = start_node("sim_bridge", {"scenario": "", "segments": segments, "start_x": 0.0, "start_y": 1.5,
                                       "start_yaw": 0.0, "time_scale": 1.0})
    assert probe.spin_until(lambda: len(odom) > 0, 30.0), bridge.output()
    nodes = [bridge, start_node("drive_mux"), start_node("safety_controller")]
    # the safety controller answers scans (clear at rest; its stale-scan timer only ever says stop)
    assert probe.spin_until(lambda: any(not m.data for m in stops), 30.0), nodes[2].output()
    nav = probe.publisher(AckermannDriveStamped, "/drive")
    cmd = AckermannDriveStamped()
    cmd.drive.speed = 2.0
    top_speed = [0.0]

    def stopped_near_wall():
        nav.publish(cmd)
        if not odom:
            return False
        speed = odom[-1].twist.twist.linear.x
        top_speed[0] = max(top_speed[0], speed)
        return top_speed[0] > 1.9 and speed < 1e-3

    assert probe.spin_until(lambda: stopped_near_wall() or (collision and collision[-1].data), 40.0), (
        odom[-1].pose.pose.position if odom else None, [n.output()[-1500:] for n in nodes])
    assert top_speed[0] >= 1.9  # it was really going 2 m/s
    assert any(m.data for m in stops)
    # keeps commanding 2 m/s for another second: the stop holds (hysteresis), no creeping
    x_stop = odom[-1].pose.pose.position.x
    end = probe.node.get_clock().now().nanoseconds + int(1.0e9)
    while probe.node.get_clock().now().nanoseconds < end:
        nav.publish(cmd)
        probe.spin(0.02)
    assert abs(odom[-1].pose.pose.position.x - x_stop) < 0.02
    assert not any(m.data for m in collision)
    bumper = odom[-1].pose.pose.position.x + VEHICLE.front_overhang
    # the stop fires once the clearance ahead is below d(v) at the commanded speed, then the car brakes:
    # it ends closer than d(v) (1.17 m at 2 m/s) but short of the wall
    d_stop = SafetyConfig().stopping.distance(max(cmd.drive.speed, top_speed[0]))
    assert 0.0 < wall_x - bumper < d_stop, (wall_x - bumper, d_stop)

    # RViz's /initialpose puts the car back at the start, at rest; the obstacle is far again, the safety stop
    # releases (hysteresis: clearance above d(2 m/s) + margin for release_time) and the car drives off
    reset = PoseWithCovarianceStamped()
    reset.header.frame_id = "odom"
    reset.pose.pose.position.x, reset.pose.pose.position.y = 0.0, 1.5
    reset.pose.pose.orientation.w = 1.0
    probe.publisher(PoseWithCovarianceStamped, "/initialpose").publish(reset)

    def driving_again():
        nav.publish(cmd)
        p = odom[-1].pose.pose.position
        return p.x < 3.0 and odom[-1].twist.twist.linear.x > 0.5

    assert probe.spin_until(driving_again, 10.0), odom[-1].pose.pose.position
    assert not any(m.data for m in collision)
    stop_all(nodes)
