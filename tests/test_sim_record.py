"""sim/record.py: the bag's frames (REP 105: map -> odom -> base_link -> laser) and transforms, read back."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mpc_wall.models.params import mit_racecar
from mpc_wall.sim.dynamics import CarState
from mpc_wall.sim.env import RunLog, SimConfig, Simulator
from mpc_wall.sim.lidar import lidar_preset
from mpc_wall.sim.record import laser_mount, write_bag
from mpc_wall.sim.world import Scene, SegmentWorld

WALL_Y = 0.0  # a wall along y = 0 [m], right of the car
WALL_X = 6.0  # and one across the way at x = 6 [m]


def _run(vehicle, steps: int = 30) -> tuple[RunLog, object]:
    """A short drive beside the wall (turning slightly), logged as run_episode logs it (keep_scans)."""
    lidar = dataclasses.replace(lidar_preset("hokuyo_ust10lx"), noise_std=0.0, dropout_prob=0.0)
    scene = Scene(SegmentWorld(np.array([[-5.0, WALL_Y, WALL_X, WALL_Y], [WALL_X, WALL_Y, WALL_X, 20.0]])), ())
    sim = Simulator(scene, CarState(0.0, 1.2, 0.15, 0.0, 0.0, 0.0), SimConfig(lidar=lidar, vehicle=vehicle))
    obs = sim.reset()
    cfg = sim.lidar_config
    log = RunLog(scenario="record_test", controller="none", dt=sim.dt, angle_min=cfg.angle_min,
                 angle_increment=cfg.angle_increment)
    for _ in range(steps):
        st = obs.state
        log.t.append(obs.t)
        log.x.append(st.x)
        log.y.append(st.y)
        log.theta.append(st.theta)
        log.speed.append(st.speed)
        log.cmd_steering.append(-0.1)
        log.drive_speed.append(1.0)
        log.scans.append(np.asarray(obs.true_ranges, dtype=float))
        obs = sim.step(-0.1, 1.0)
    return log.finish(), cfg


def _read(path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list] = {}
    with Reader(path) as reader:
        connections = {c.topic: c for c in reader.connections}
        for conn, t_ns, raw in reader.messages():
            if conn.msgtype.startswith("ackermann_msgs/"):
                out.setdefault(conn.topic, []).append((t_ns, None))
                continue
            out.setdefault(conn.topic, []).append((t_ns, ts.deserialize_cdr(raw, conn.msgtype)))
    return connections, out


def _matrix(tf) -> np.ndarray:
    """A planar TransformStamped (z rotation only) as a 3x3 homogeneous matrix."""
    q, p = tf.transform.rotation, tf.transform.translation
    assert (q.x, q.y, p.z) == (0.0, 0.0, 0.0)
    assert q.z**2 + q.w**2 == pytest.approx(1.0)
    yaw = 2.0 * math.atan2(q.z, q.w)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, p.x], [s, c, p.y], [0.0, 0.0, 1.0]])


def test_bag_has_the_rep105_tree_and_the_transforms_place_the_scans_in_the_world(tmp_path):
    vehicle = dataclasses.replace(mit_racecar(), lidar_x=0.30, lidar_y=0.05)  # an off-centre mount
    log, cfg = _run(vehicle)
    bag = write_bag(log, tmp_path / "run.mcap", cfg.range_min, cfg.range_max, vehicle=vehicle)
    connections, msgs = _read(bag)
    assert set(connections) == {"/scan", "/drive", "/odom", "/tf", "/tf_static"}
    assert connections["/tf"].msgtype == connections["/tf_static"].msgtype == "tf2_msgs/msg/TFMessage"
    n = len(log.t)
    assert [len(msgs[t]) for t in ("/scan", "/drive", "/odom", "/tf")] == [n, n, n, n]
    # /tf_static: once, at the start, offered like a static broadcaster's (transient local) for ros2 bag play
    assert len(msgs["/tf_static"]) == 1
    (qos,) = connections["/tf_static"].ext.offered_qos_profiles
    assert (qos.durability.name, qos.reliability.name, qos.depth) == ("TRANSIENT_LOCAL", "RELIABLE", 1)
    t_static, static = msgs["/tf_static"][0]
    assert t_static == msgs["/scan"][0][0]
    by_child = {tf.child_frame_id: tf for tf in static.transforms}
    assert set(by_child) == {"odom", "laser"}
    assert by_child["odom"].header.frame_id == "map"
    np.testing.assert_allclose(_matrix(by_child["odom"]), np.eye(3), atol=1e-12)  # exact odometry: identity
    assert by_child["laser"].header.frame_id == "base_link"
    lt = by_child["laser"].transform
    assert (lt.translation.x, lt.translation.y) == pytest.approx((0.30, 0.05)) == laser_mount(vehicle)[:2]
    assert (lt.rotation.z, lt.rotation.w) == (0.0, 1.0)

    map_odom, base_laser = _matrix(by_child["odom"]), _matrix(by_child["laser"])
    checked = 0
    for k in range(n):
        (t_scan, scan), (t_odom, odom), (t_tf, tfm) = msgs["/scan"][k], msgs["/odom"][k], msgs["/tf"][k]
        assert t_scan == t_odom == t_tf
        (tf,) = tfm.transforms
        assert (tf.header.frame_id, tf.child_frame_id) == ("odom", "base_link")
        assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
        assert scan.header.frame_id == "laser"
        assert (tf.header.stamp.sec, tf.header.stamp.nanosec) == (scan.header.stamp.sec, scan.header.stamp.nanosec)
        # the transform is the odometry's pose is the simulator's rear-axle pose
        p = tf.transform.translation
        assert (p.x, p.y) == pytest.approx((log.x[k], log.y[k]), abs=1e-12)
        assert (p.x, p.y) == (odom.pose.pose.position.x, odom.pose.pose.position.y)
        assert tf.transform.rotation == odom.pose.pose.orientation
        yaw = 2.0 * math.atan2(tf.transform.rotation.z, tf.transform.rotation.w)
        assert math.remainder(yaw - log.theta[k], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        # oracle: map -> laser composed from the bag casts every beam onto the two walls as the scan saw them
        m = map_odom @ _matrix(tf) @ base_laser
        ox, oy, laser_yaw = m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])
        ranges = np.asarray(scan.ranges, dtype=float)
        angles = scan.angle_min + scan.angle_increment * np.arange(ranges.size)
        c, s = np.cos(laser_yaw + angles), np.sin(laser_yaw + angles)
        with np.errstate(divide="ignore", invalid="ignore"):
            to_y = np.where(s < -1e-9, (WALL_Y - oy) / s, np.inf)
            to_x = np.where(c > 1e-9, (WALL_X - ox) / c, np.inf)
            corner = np.abs(to_y - to_x) <= 1e-3  # the beam into the corner itself (inf - inf: not one)
        expected = np.minimum(to_y, to_x)
        expected[expected > scan.range_max] = np.inf
        near = np.isfinite(expected) & ~corner
        assert near.sum() > 400 and np.isfinite(ranges[near]).all()
        np.testing.assert_allclose(ranges[near], expected[near], atol=2e-4)
        checked += 1
    assert checked == n


def test_the_default_vehicle_is_the_mit_racecar_and_a_wrong_one_is_refused(tmp_path):
    log, cfg = _run(mit_racecar(), steps=3)
    _, msgs = _read(write_bag(log, tmp_path / "a.mcap", cfg.range_min, cfg.range_max))
    laser = next(tf for tf in msgs["/tf_static"][0][1].transforms if tf.child_frame_id == "laser")
    assert (laser.transform.translation.x, laser.transform.translation.y) == (mit_racecar().lidar_x, 0.0)
    with pytest.raises(ValueError, match="VehicleParams"):
        write_bag(log, tmp_path / "b.mcap", cfg.range_min, cfg.range_max, vehicle="f1tenth")
    assert not (tmp_path / "b.mcap").exists()
