"""Record a closed-loop run as a rosbag2 (MCAP storage) with the `rosbags` library.

Topics (ROS 2 Jazzy types, stamps = simulated time from 0 s):
    /scan        sensor_msgs/msg/LaserScan              every scan, frame "laser"
    /drive       ackermann_msgs/msg/AckermannDriveStamped  the command after the safety mux, frame "base_link"
    /odom        nav_msgs/msg/Odometry                  ground-truth rear-axle pose and speed, "odom" -> "base_link"
    /tf          tf2_msgs/msg/TFMessage                 "odom" -> "base_link" every step (= /odom's pose)
    /tf_static   tf2_msgs/msg/TFMessage                 once at t = 0, offered transient-local (as a static
                                                        broadcaster's): "map" -> "odom" (identity) and
                                                        "base_link" -> "laser" (the vehicle's LiDAR mount)

Frames (REP 105), shared with nodes/sim_bridge.py: map -> odom -> base_link -> laser. base_link is the rear
axle (the simulator's pose); laser is the LiDAR at (VehicleParams.lidar_x, lidar_y) from it, not rotated. The
simulator's odometry is exact, so map -> odom is the identity; the world's coordinates are map's. With these
RViz or Foxglove show the scans over the world with the fixed frame `map` (or `odom`).

`rosbags` is optional (pip install rosbags); it is imported only here. The bag is
the one file asked for, NAME.mcap (rosbag2's MCAP storage: the file carries its own
schemas and channels). rosbags writes a directory (metadata.yaml + NAME.mcap) as
`ros2 bag record` does; it is written in a temporary directory next to the target and
its .mcap file moved to the path asked for. Foxglove, PlotJuggler, `ros2 bag info/play
NAME.mcap` (rosbag2 opens a single storage file) and rosbags >= 0.11 read it as it is.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from mpc_wall.models.params import VehicleParams
from mpc_wall.sim.env import RunLog
from mpc_wall.sim.frames import BASE_FRAME, LASER_FRAME, MAP_FRAME, ODOM_FRAME, laser_mount, yaw_quaternion  # noqa: F401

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


def write_bag(log: RunLog, path: str | Path, range_min: float, range_max: float,
              vehicle: VehicleParams | None = None) -> Path:
    """Write the run (needs a log made with SimConfig(keep_scans=True)) to the file `path` (NAME.mcap; see
    check_bag_path) -> path. range_min / range_max [m] of the LiDAR; `vehicle` gives the base_link -> laser
    transform (default VehicleParams(): the MIT racecar's mount)."""
    vehicle = VehicleParams() if vehicle is None else vehicle
    if not isinstance(vehicle, VehicleParams):
        raise ValueError("write_bag: vehicle must be a VehicleParams")
    if len(log.scans) != len(log.t):
        raise ValueError("the run was not made with SimConfig(keep_scans=True)")
    path = check_bag_path(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.stem}.", dir=path.parent))  # same file system: a rename
    try:
        bag_dir = tmp / path.stem
        _write(log, bag_dir, range_min, range_max, vehicle)
        files = sorted(bag_dir.glob("*.mcap"))
        if len(files) != 1:
            raise RuntimeError(f"rosbags wrote {len(files)} .mcap files, expected one")
        if path.exists():
            raise ValueError(f"{path} appeared while recording; a recording never overwrites one")
        os.replace(files[0], path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def _static_qos():
    """The QoS a tf2 static broadcaster offers (reliable, transient local, keep last 1): `ros2 bag play` replays
    /tf_static with it, so an RViz started later still gets the static transforms."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(sec=0, nsec=0)
    return Qos(history=QosHistory.KEEP_LAST, depth=1, reliability=QosReliability.RELIABLE,
               durability=QosDurability.TRANSIENT_LOCAL, deadline=never, lifespan=never,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=never,
               avoid_ros_namespace_conventions=False)


def _write(log: RunLog, bag_dir: Path, range_min: float, range_max: float, vehicle: VehicleParams) -> None:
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
    Transform = ts.types["geometry_msgs/msg/Transform"]
    TransformStamped = ts.types["geometry_msgs/msg/TransformStamped"]
    TFMessage = ts.types["tf2_msgs/msg/TFMessage"]

    def transform(stamp, parent: str, child: str, x: float, y: float, yaw: float):
        qx, qy, qz, qw = yaw_quaternion(yaw)
        return TransformStamped(header=Header(stamp=stamp, frame_id=parent), child_frame_id=child,
                                transform=Transform(translation=Vec3(x=float(x), y=float(y), z=0.0),
                                                    rotation=Quat(x=qx, y=qy, z=qz, w=qw)))

    n = len(log.t)
    with Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c_scan = writer.add_connection("/scan", LaserScan.__msgtype__, typestore=ts)
        c_drive = writer.add_connection("/drive", DriveStamped.__msgtype__, typestore=ts)
        c_odom = writer.add_connection("/odom", Odometry.__msgtype__, typestore=ts)
        c_tf = writer.add_connection("/tf", TFMessage.__msgtype__, typestore=ts)
        c_static = writer.add_connection("/tf_static", TFMessage.__msgtype__, typestore=ts,
                                         offered_qos_profiles=[_static_qos()])
        for k in range(n):
            t = float(log.t[k])
            ns = int(round(t * 1e9))
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            if k == 0:
                lx, ly, lyaw = laser_mount(vehicle)
                static = TFMessage(transforms=[transform(stamp, MAP_FRAME, ODOM_FRAME, 0.0, 0.0, 0.0),
                                               transform(stamp, BASE_FRAME, LASER_FRAME, lx, ly, lyaw)])
                writer.write(c_static, ns, ts.serialize_cdr(static, TFMessage.__msgtype__))
            ranges = np.asarray(log.scans[k], dtype=np.float32)
            scan = LaserScan(header=Header(stamp=stamp, frame_id=LASER_FRAME), angle_min=log.angle_min,
                             angle_max=log.angle_min + (ranges.size - 1) * log.angle_increment,
                             angle_increment=log.angle_increment, time_increment=0.0, scan_time=float(log.dt),
                             range_min=range_min, range_max=range_max, ranges=ranges,
                             intensities=np.zeros(0, dtype=np.float32))
            writer.write(c_scan, ns, ts.serialize_cdr(scan, LaserScan.__msgtype__))
            drive = DriveStamped(header=Header(stamp=stamp, frame_id=BASE_FRAME),
                                 drive=Drive(steering_angle=float(log.cmd_steering[k]), steering_angle_velocity=0.0,
                                             speed=float(log.drive_speed[k]), acceleration=0.0, jerk=0.0))
            writer.write(c_drive, ns, ts.serialize_cdr(drive, DriveStamped.__msgtype__))
            th = float(log.theta[k])
            qx, qy, qz, qw = yaw_quaternion(th)
            pose = Pose(position=Point(x=float(log.x[k]), y=float(log.y[k]), z=0.0),
                        orientation=Quat(x=qx, y=qy, z=qz, w=qw))
            twist = Twist(linear=Vec3(x=float(log.speed[k]), y=0.0, z=0.0),
                          angular=Vec3(x=0.0, y=0.0, z=0.0))
            odom = Odometry(header=Header(stamp=stamp, frame_id=ODOM_FRAME), child_frame_id=BASE_FRAME,
                            pose=PoseWithCov(pose=pose, covariance=np.zeros(36)),
                            twist=TwistWithCov(twist=twist, covariance=np.zeros(36)))
            writer.write(c_odom, ns, ts.serialize_cdr(odom, Odometry.__msgtype__))
            tf = TFMessage(transforms=[transform(stamp, ODOM_FRAME, BASE_FRAME, log.x[k], log.y[k], th)])
            writer.write(c_tf, ns, ts.serialize_cdr(tf, TFMessage.__msgtype__))
