"""sim_bridge over DDS: LaserScan and Odometry fields against the world's geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan

from mpc_wall.models.params import mit_racecar
from mpc_wall.sim.lidar import lidar_preset
from tests.ros_helpers import no_traceback

pytestmark = pytest.mark.ros


def test_scan_and_odom_match_the_world(start_node, probe):
    # walls: y = 0 (right of the car) and x = 5 (ahead); car at (0, 1) heading +x; a static 0.4 x 0.4 m box
    # left of the LiDAR, its near face at y = 2.8
    lidar_x = mit_racecar().lidar_x
    segments = [-5.0, 0.0, 5.0, 0.0, 5.0, 0.0, 5.0, 5.0]
    boxes = [lidar_x, 3.0, 0.4, 0.4]
    scans = probe.subscribe(LaserScan, "/scan", qos_profile_sensor_data)
    odom = probe.subscribe(Odometry, "/odom")
    node = start_node("sim_bridge", {"scenario": "", "segments": segments, "boxes": boxes, "start_x": 0.0,
                                     "start_y": 1.0, "start_yaw": 0.0, "lidar_preset": "hokuyo_ust10lx",
                                     "noise_std": 0.0})
    assert probe.spin_until(lambda: len(scans) >= 3 and len(odom) >= 3, 30.0), node.output()
    msg = scans[-1]
    cfg = lidar_preset("hokuyo_ust10lx")
    n = len(msg.ranges)
    assert n == cfg.n_beams == 1081
    assert msg.header.frame_id == "laser"
    assert msg.angle_min == pytest.approx(cfg.angle_min, abs=1e-6)
    assert msg.angle_max == pytest.approx(msg.angle_min + (n - 1) * msg.angle_increment, abs=1e-5)  # REP 117
    assert msg.angle_increment == pytest.approx(cfg.angle_increment, rel=1e-6)
    assert (msg.range_min, msg.range_max) == pytest.approx((cfg.range_min, cfg.range_max))
    assert msg.scan_time == pytest.approx(1.0 / cfg.rate)
    t0, t1 = (s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in scans[-2:])
    assert t1 > t0
    r = np.asarray(msg.ranges, dtype=float)
    angles = msg.angle_min + msg.angle_increment * np.arange(n)
    right = int(np.argmin(np.abs(angles + math.pi / 2)))
    ahead = int(np.argmin(np.abs(angles)))
    assert r[right] == pytest.approx(1.0 / math.cos(angles[right] + math.pi / 2), abs=1e-3)  # d / cos(theta)
    assert r[ahead] == pytest.approx((5.0 - lidar_x) / math.cos(angles[ahead]), abs=1e-3)
    left = int(np.argmin(np.abs(angles - math.pi / 2)))
    assert r[left] == pytest.approx(1.8 / math.cos(angles[left] - math.pi / 2), abs=1e-3)  # the box
    back_left = int(np.argmin(np.abs(angles - 2.0)))
    assert math.isinf(r[back_left])  # no return: +inf (REP 117)
    o = odom[-1]
    assert (o.header.frame_id, o.child_frame_id) == ("odom", "base_link")
    assert (o.pose.pose.position.x, o.pose.pose.position.y) == pytest.approx((0.0, 1.0), abs=1e-6)
    assert o.twist.twist.linear.x == 0.0  # no command: at rest
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


def test_occupancy_map_scenario(start_node, probe):
    scans = probe.subscribe(LaserScan, "/scan", qos_profile_sensor_data)
    node = start_node("sim_bridge", {"scenario": "stata"})
    assert probe.spin_until(lambda: len(scans) >= 2, 30.0), node.output()
    r = np.asarray(scans[-1].ranges, dtype=float)
    assert np.isfinite(r).sum() > 0.5 * r.size and np.nanmin(r) > 0.0
    assert node.interrupt() == 0


def test_command_timeout_can_be_changed_at_runtime(start_node, probe):
    # command_timeout is the bridge's one writable parameter: a command older than it counts as zero speed
    from ackermann_msgs.msg import AckermannDriveStamped

    from mpc_wall.nodes.ros_common import COMMAND_QOS

    odom = probe.subscribe(Odometry, "/odom")
    drive = probe.publisher(AckermannDriveStamped, "/vesc/low_level/ackermann_cmd", COMMAND_QOS)
    node = start_node("sim_bridge", {"scenario": "", "segments": [-5.0, -6.0, 100.0, -6.0], "start_x": 0.0,
                                     "start_y": 0.0, "start_yaw": 0.0, "command_timeout": 0.5})
    msg = AckermannDriveStamped()
    msg.drive.speed = 1.0

    def speed() -> float:
        return odom[-1].twist.twist.linear.x if odom else 0.0

    def drive_until_moving() -> bool:
        return probe.spin_until(lambda: drive.publish(msg) or speed() > 0.5, 30.0)

    assert drive_until_moving(), node.output()
    assert probe.spin_until(lambda: speed() == 0.0, 5.0), node.output()  # 0.5 s after the last command: stopped
    results = probe.set_parameters("sim_bridge", {"command_timeout": 30.0})
    assert results[0].successful, results[0].reason
    assert drive_until_moving(), node.output()
    probe.spin(2.0)  # no command for 2 s: within the new 30 s timeout the last one still holds
    assert speed() > 0.5
    assert node.interrupt() == 0


@pytest.mark.parametrize(
    ("params", "needle"),
    [
        ({"scenario": "", "segments": [0.0, 0.0, 1.0]}, "segments needs a multiple of 4"),
        ({"scenario": "", "segments": [0.0, 0.0, 5.0, 0.0], "boxes": [1.0, 2.0, 0.4]}, "boxes needs a multiple of 4"),
        ({"scenario": "", "segments": [0.0, 0.0, 5.0, 0.0], "boxes": [1.0, 2.0, 0.4, -0.4]}, "MovingBox.size"),
        ({"scenario": "no_such_scenario"}, "no_such_scenario"),
        ({"scenario": "", "segments": [-5.0, 0.0, 5.0, 0.0], "start_x": 0.0, "start_y": 0.05, "start_yaw": 0.0},
         "start pose (0, 0.05, 0) puts the mit_racecar's body into an obstacle"),
        ({"scenario": "stata", "start_x": 0.0, "start_y": -20.0}, "start pose (0, -20,"),  # off the map
    ],
)
def test_invalid_world_exits_with_a_message_and_no_traceback(start_node, params, needle):
    node = start_node("sim_bridge", params)
    assert node.proc.wait(30) == 1, node.output()
    err = node.stderr()
    assert "invalid configuration" in err and needle in err, err
    assert no_traceback(err), err


def _map(tmp_path, **meta) -> str:
    """A 10 x 4 m corridor map (0.05 m/px, walls along the image's top and bottom); meta overrides YAML fields."""
    from PIL import Image

    px = np.full((80, 200), 254, dtype=np.uint8)
    px[:5] = 0
    px[-5:] = 0
    Image.fromarray(px).save(tmp_path / "corridor.pgm")
    fields = {"image": "corridor.pgm", "resolution": 0.05, "origin": "[0.0, 0.0, 0.0]"}
    fields.update(meta)
    (tmp_path / "corridor.yaml").write_text("".join(f"{k}: {v}\n" for k, v in fields.items()))
    return str(tmp_path / "corridor.yaml")


@pytest.mark.parametrize(
    ("meta", "needle"),
    [
        ({"origin": "[0.0, 0.0]"}, "origin must be [x, y, yaw]"),
        ({"image": "gone.pgm"}, "image 'gone.pgm' not found"),
        ({"resolution": "[0.05"}, "not valid YAML"),
        (None, "cannot read the map YAML"),
    ],
)
def test_bad_map_exits_with_one_line(start_node, tmp_path, meta, needle):
    path = _map(tmp_path, **meta) if meta is not None else str(tmp_path / "none.yaml")
    node = start_node("sim_bridge", {"scenario": "", "map": path, "start_x": 1.0, "start_y": 2.0, "start_yaw": 0.0})
    assert node.proc.wait(30) == 1, node.output()
    err = node.stderr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: invalid configuration: parameter map: "), err
    assert needle in lines[0], err


def test_own_map_yaml_runs(start_node, probe, tmp_path):
    scans = probe.subscribe(LaserScan, "/scan", qos_profile_sensor_data)
    node = start_node("sim_bridge", {"scenario": "", "map": _map(tmp_path), "start_x": 1.0, "start_y": 2.0,
                                     "start_yaw": 0.0})
    assert probe.spin_until(lambda: len(scans) >= 2, 30.0), node.output()
    r = np.asarray(scans[-1].ranges, dtype=float)
    right = int(np.argmin(np.abs(scans[-1].angle_min + scans[-1].angle_increment * np.arange(r.size) + math.pi / 2)))
    assert r[right] == pytest.approx(1.75, abs=0.06)  # LiDAR at y = 2, the wall's face at y = 0.25 (one cell)
    assert node.interrupt() == 0
    assert no_traceback(node.stderr()), node.stderr()


def test_frames_follow_rep105_and_match_the_recorder(rclpy_session):
    # in this process (the PyPI wheels have no tf2_msgs, so /tf itself cannot be published here): the transforms
    # the node publishes on /tf and /tf_static where tf2_msgs exists, against the recorder's convention
    import dataclasses

    from rclpy.parameter import Parameter

    from mpc_wall.nodes import sim_bridge
    from mpc_wall.sim import record
    from mpc_wall.sim.dynamics import CarState

    overrides = {"scenario": "", "segments": [-5.0, 0.0, 5.0, 0.0], "start_x": 0.0, "start_y": 1.0,
                 "start_yaw": 0.0, "vehicle_preset": "f1tenth"}
    node = sim_bridge.SimBridgeNode(namespace="inproc_frames",
                                    parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    try:
        frames = {n: node.get_parameter(n).value for n in ("map_frame_id", "odom_frame_id", "base_frame_id",
                                                            "laser_frame_id")}
        assert frames == {"map_frame_id": record.MAP_FRAME, "odom_frame_id": record.ODOM_FRAME,
                          "base_frame_id": record.BASE_FRAME, "laser_frame_id": record.LASER_FRAME}
        assert tuple(frames.values()) == ("map", "odom", "base_link", "laser")
        stamp = node.get_clock().now().to_msg()
        static = {(t.header.frame_id, t.child_frame_id): t.transform for t in node.static_transforms(stamp)}
        assert set(static) == {("map", "odom"), ("base_link", "laser")}
        ident = static[("map", "odom")]
        assert (ident.translation.x, ident.translation.y, ident.rotation.z, ident.rotation.w) == (0.0, 0.0, 0.0, 1.0)
        laser = static[("base_link", "laser")]
        f1 = node.vehicle
        assert f1.lidar_x == 0.27  # the f1tenth preset's mount, not the MIT car's 0.275
        assert (laser.translation.x, laser.translation.y) == record.laser_mount(f1)[:2] == (0.27, 0.0)
        # a non-zero lateral mount goes into the transform too
        node.vehicle = dataclasses.replace(f1, lidar_y=-0.04)
        laser = {t.child_frame_id: t for t in node.static_transforms(stamp)}["laser"].transform
        assert (laser.translation.x, laser.translation.y) == (0.27, -0.04)
        node.vehicle = f1
        # odom -> base_link = the odometry message's pose, same frames
        state = CarState(1.5, -0.25, 2.5, 0.8, 0.1, 3.0)
        tf = node.odom_transform(state, stamp)
        odom = node.odom_msg(state, stamp)
        assert (tf.header.frame_id, tf.child_frame_id) == (odom.header.frame_id, odom.child_frame_id) == (
            "odom", "base_link")
        assert (tf.transform.translation.x, tf.transform.translation.y) == (1.5, -0.25)
        assert tf.transform.rotation == odom.pose.pose.orientation
        assert 2.0 * math.atan2(tf.transform.rotation.z, tf.transform.rotation.w) == pytest.approx(2.5)
        assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == (1.5, -0.25)
    finally:
        node.destroy_node()
