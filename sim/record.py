"""Record a closed-loop run as a rosbag2 (MCAP storage) with the `rosbags` library.

Topics (ROS 2 Jazzy types, stamps = simulated time from 0 s):
    /scan   sensor_msgs/msg/LaserScan              every scan, frame "laser"
    /drive  ackermann_msgs/msg/AckermannDriveStamped  the command after the safety mux
    /odom   nav_msgs/msg/Odometry                  ground-truth rear-axle pose and speed, "map" -> "base_link"

`rosbags` is optional (pip install rosbags); it is imported only here. The bag is
the one file asked for, NAME.mcap (rosbag2's MCAP storage: the file carries its own
schemas and channels). rosbags writes a directory (metadata.yaml + NAME.mcap) as
`ros2 bag record` does; it is written in a temporary directory next to the target and
its .mcap file moved to the path asked for. Foxglove, PlotJuggler, `ros2 bag info/play
NAME.mcap` (rosbag2 opens a single storage file) and rosbags >= 0.11 read it as it is.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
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


def check_bag_path(path: str | Path) -> Path:
    """The bag file a run may be recorded to -> Path; ValueError (one line) unless it ends in .mcap, does not
    exist yet (never overwritten), its directory exists, and rosbags is installed. Cheap: call it before the run."""
    path = Path(path)
    if path.suffix != ".mcap":
        raise ValueError(f"the bag must be a .mcap file, got {str(path)!r}")
    if path.exists() or path.is_symlink():
        raise ValueError(f"{path} exists; a recording never overwrites one")
    parent = path.parent
    if not parent.is_dir():
        raise ValueError(f"the directory of {path} does not exist ({parent})")
    if not os.access(parent, os.W_OK):
        raise ValueError(f"cannot write to {parent}")
    try:
        import rosbags.rosbag2  # noqa: F401
    except ImportError:
        raise ValueError("recording needs the optional 'rosbags' package: pip install rosbags") from None
    return path


def write_bag(log: RunLog, path: str | Path, range_min: float, range_max: float) -> Path:
    """Write the run (needs a log made with SimConfig(keep_scans=True)) to the file `path` (NAME.mcap; see
    check_bag_path) -> path."""
    if len(log.scans) != len(log.t):
        raise ValueError("the run was not made with SimConfig(keep_scans=True)")
    path = check_bag_path(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.stem}.", dir=path.parent))  # same file system: a rename
    try:
        bag_dir = tmp / path.stem
        _write(log, bag_dir, range_min, range_max)
        files = sorted(bag_dir.glob("*.mcap"))
        if len(files) != 1:
            raise RuntimeError(f"rosbags wrote {len(files)} .mcap files, expected one")
        if path.exists():
            raise ValueError(f"{path} appeared while recording; a recording never overwrites one")
        os.replace(files[0], path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def _write(log: RunLog, bag_dir: Path, range_min: float, range_max: float) -> None:
    """The rosbag2 directory bag_dir (metadata.yaml + bag_dir.name.mcap)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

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
