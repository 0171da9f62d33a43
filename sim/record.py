"""Record a closed-loop run as a rosbag2 (MCAP storage) with the `rosbags` library.

Topics (ROS 2 Jazzy types, stamps = simulated time from 0 s):
    /scan   sensor_msgs/msg/LaserScan              every scan, frame "laser"
    /drive  ackermann_msgs/msg/AckermannDriveStamped  the command after the safety mux
    /odom   nav_msgs/msg/Odometry                  ground-truth rear-axle pose and speed, "map" -> "base_link"

`rosbags` is optional (pip install rosbags); it is imported only here. The bag is
a directory (metadata.yaml + <name>.mcap) as ros2 bag writes it; Foxglove and
PlotJuggler open the .mcap file directly.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mpc_wall.sim.env import RunLog

_ACKERMANN_DRIVE = """float32 steering_angle
float32 steering_angle_velocity
float32 speed
float32 acceleration
float32 jerk
"""
_ACKERMANN_STAMPED = """std_msgs/Header header
ackermann_msgs/AckermannDrive drive
"""


def write_bag(log: RunLog, path: str | Path, range_min: float, range_max: float) -> Path:
    """Write the run (needs a log made with SimConfig(keep_scans=True)) -> the bag directory."""
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        raise RuntimeError("recording needs the optional 'rosbags' package: pip install rosbags") from exc
    if len(log.scans) != len(log.t):
        raise ValueError("the run was not made with SimConfig(keep_scans=True)")
    path = Path(path)
    bag_dir = path.with_suffix("") if path.suffix == ".mcap" else path
    if bag_dir.exists():
        raise ValueError(f"{bag_dir} exists; rosbag2 will not overwrite it")
    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    types.update(get_types_from_msg(_ACKERMANN_DRIVE, "ackermann_msgs/msg/AckermannDrive"))
    types.update(get_types_from_msg(_ACKERMANN_STAMPED, "ackermann_msgs/msg/AckermannDriveStamped"))
    ts.register(types)
    LaserScan = ts.types["sensor_msgs/msg/LaserScan"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Drive = ts.types["ackermann_msgs/msg/AckermannDrive"]
    DriveStamped = ts.types["ackermann_msgs/msg/AckermannDriveStamped"]
    Odometry = ts.types["nav_msgs/msg/Odometry"]
    PoseWithCov = ts.types["geometry_msgs/msg/PoseWithCovariance"]
    TwistWithCov = ts.types["geometry_msgs/msg/TwistWithCovariance"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    Twist = ts.types["geometry_msgs/msg/Twist"]
    Vec3 = ts.types["geometry_msgs/msg/Vector3"]
    n = len(log.t)
    with Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c_scan = writer.add_connection("/scan", LaserScan.__msgtype__, typestore=ts)
        c_drive = writer.add_connection("/drive", DriveStamped.__msgtype__, typestore=ts)
        c_odom = writer.add_connection("/odom", Odometry.__msgtype__, typestore=ts)
        for k in range(n):
            t = float(log.t[k])
            ns = int(round(t * 1e9))
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            ranges = np.asarray(log.scans[k], dtype=np.float32)
            scan = LaserScan(header=Header(stamp=stamp, frame_id="laser"), angle_min=log.angle_min,
                             angle_max=log.angle_min + (ranges.size - 1) * log.angle_increment,
                             angle_increment=log.angle_increment, time_increment=0.0, scan_time=float(log.dt),
                             range_min=range_min, range_max=range_max, ranges=ranges,
                             intensities=np.zeros(0, dtype=np.float32))
            writer.write(c_scan, ns, ts.serialize_cdr(scan, LaserScan.__msgtype__))
            drive = DriveStamped(header=Header(stamp=stamp, frame_id="base_link"),
                                 drive=Drive(steering_angle=float(log.cmd_steering[k]), steering_angle_velocity=0.0,
                                             speed=float(log.drive_speed[k]), acceleration=0.0, jerk=0.0))
            writer.write(c_drive, ns, ts.serialize_cdr(drive, DriveStamped.__msgtype__))
            th = float(log.theta[k])
            pose = Pose(position=Point(x=float(log.x[k]), y=float(log.y[k]), z=0.0),
                        orientation=Quat(x=0.0, y=0.0, z=math.sin(0.5 * th), w=math.cos(0.5 * th)))
            twist = Twist(linear=Vec3(x=float(log.speed[k]), y=0.0, z=0.0),
                          angular=Vec3(x=0.0, y=0.0, z=0.0))
            odom = Odometry(header=Header(stamp=stamp, frame_id="map"), child_frame_id="base_link",
                            pose=PoseWithCov(pose=pose, covariance=np.zeros(36)),
                            twist=TwistWithCov(twist=twist, covariance=np.zeros(36)))
            writer.write(c_odom, ns, ts.serialize_cdr(odom, Odometry.__msgtype__))
    return bag_dir
