"""ROS 2 node `sim_bridge`: the offline simulator (sim.env.Simulator) as a car with a LiDAR.

Every tick (one LiDAR period of simulated time; time_scale simulated seconds per wall
second) `Simulator.step(steering, speed)` advances the car with the latest command
from drive_topic and scans the scene:

  out  scan_topic (/scan)        sensor_msgs/LaserScan, frame laser_frame_id, REP 117 ranges
  out  odom_topic (/odom)        nav_msgs/Odometry, rear-axle pose in odom_frame_id, child base_frame_id
  out  /tf                       tf2_msgs/TFMessage odom -> base_link every tick (= the odometry's pose)
  out  /tf_static                tf2_msgs/TFMessage, transient local: map -> odom (identity) and
                                 base_link -> laser (the vehicle's LiDAR mount lidar_x, lidar_y)
  out  ~/collision               std_msgs/Bool, True once the body touched something (until a reset)
  out  ~/clearance               std_msgs/Float32, body-to-obstacle distance [m]
  in   drive_topic (/vesc/low_level/ackermann_cmd)  ackermann_msgs/AckermannDriveStamped
  in   /initialpose              geometry_msgs/PoseWithCovarianceStamped: reset the car there, at rest

Frames (REP 105; the same as the simulator's recordings, sim/frames.py): map -> odom ->
base_link -> laser. base_link is the rear axle (the simulator's pose); the simulator's
odometry is exact, so map -> odom is the identity and the world's coordinates are both
map's and odom's. /tf and /tf_static need tf2_msgs (apt: ros-jazzy-tf2-msgs); the PyPI
ROS wheels do not ship it, and without it the node says so once at start-up and publishes
no TF (scans and odometry are unaffected; `static_transforms` / `odom_transform` still
give the transforms).

World: `scenario` (a name from sim.scenarios, e.g. "inside_corner", "loop_right",
"obstacle", "stata") or, when scenario is "", `map` (a map shipped in sim/maps or a
map_server YAML path) or the wall segments `segments` (flat list x0, y0, x1, y1, ... [m]);
plus static boxes `boxes` (flat list cx, cy, length, width, ... [m]). The start pose is
the scenario's unless start_x/start_y/start_yaw are given (NaN = the scenario's). A
command older than command_timeout [s] (wall clock) counts as zero speed, like the
VESC's own timeout. A collision freezes the car until a reset.

A world that cannot be built (a map YAML that is missing, not YAML, lacks a field or
has a 2-element origin, a missing image, bad segments or boxes) or a start pose whose
footprint touches an obstacle at t = 0 ends the node at start-up with one line on
stderr ("error: invalid configuration: ...") and exit code 1.
"""

from __future__ import annotations

import array
import dataclasses
import math
import time

import numpy as np
from ackermann_msgs.msg import AckermannDriveStamped
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool, Float32

from mpc_wall.models.params import preset
from mpc_wall.nodes.config_params import ParamSpec
from mpc_wall.nodes.ros_common import COMMAND_QOS, declare_specs, int_to_double_pre_set, main_for
from mpc_wall.sim.collision import Footprint
from mpc_wall.sim.dynamics import CarState, DynamicsConfig
from mpc_wall.sim.env import Observation, SimConfig, Simulator
from mpc_wall.sim.frames import BASE_FRAME, LASER_FRAME, MAP_FRAME, ODOM_FRAME, laser_mount, yaw_quaternion
from mpc_wall.sim.lidar import lidar_preset
from mpc_wall.sim.occupancy import MapError, builtin_map, load_map
from mpc_wall.sim.scenarios import make_scenario
from mpc_wall.sim.world import MovingBox, Scene, SegmentWorld

try:  # TF for RViz where tf2_msgs exists (apt ROS 2); the PyPI wheels used in CI do not ship it
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

NAN = float("nan")


def bridge_specs() -> list[ParamSpec]:
    """Parameters of the simulator node."""
    return [
        ParamSpec("scan_topic", "/scan", "LaserScan output topic (read-only)"),
        ParamSpec("odom_topic", "/odom", "Odometry output topic (read-only)"),
        ParamSpec("drive_topic", "/vesc/low_level/ackermann_cmd", "AckermannDriveStamped command input (read-only)"),
        ParamSpec("initialpose_topic", "/initialpose", "PoseWithCovarianceStamped reset input (read-only)"),
        ParamSpec("laser_frame_id", LASER_FRAME, "frame of the scans (read-only)"),
        ParamSpec("map_frame_id", MAP_FRAME, "the world frame; map -> odom is the identity (REP 105) (read-only)"),
        ParamSpec("odom_frame_id", ODOM_FRAME, "frame of the odometry pose (REP 105) (read-only)"),
        ParamSpec("base_frame_id", BASE_FRAME, "child frame of the odometry (rear axle) (read-only)"),
        ParamSpec("vehicle_preset", "mit_racecar", "vehicle: mit_racecar or f1tenth (read-only)"),
        ParamSpec("scenario", "loop_right", "world and start from sim.scenarios; empty = map / segments (read-only)"),
        ParamSpec("map", "", "without a scenario: shipped map name or map YAML path (read-only)"),
        ParamSpec("segments", [0.0], "without scenario and map: walls, flat x0, y0, x1, y1, ... [m] (read-only)"),
        ParamSpec("boxes", [0.0], "extra static boxes: flat cx, cy, length, width, ... [m] (read-only)"),
        ParamSpec("lidar_preset", "", "LiDAR: mit_sim or hokuyo_ust10lx; empty = the scenario's (read-only)"),
        ParamSpec("noise_std", -1.0, "range noise standard deviation [m]; < 0 = the preset's (read-only)"),
        ParamSpec("start_x", NAN, "start x of the rear axle [m]; NaN = the scenario's (read-only)"),
        ParamSpec("start_y", NAN, "start y of the rear axle [m]; NaN = the scenario's (read-only)"),
        ParamSpec("start_yaw", NAN, "start heading [rad]; NaN = the scenario's (read-only)"),
        ParamSpec("time_scale", 1.0, "simulated seconds per wall-clock second [-] (read-only)"),
        ParamSpec("latency", 0.02, "command -> actuator delay [s] (read-only)"),
        ParamSpec("command_timeout", 0.5, "a command older than this counts as zero speed [s] (wall clock)"),
        ParamSpec("seed", 0, "random seed of the measurement noise (read-only)"),
        ParamSpec("publish_tf", True, "publish odom -> base_link on /tf, map -> odom and base_link -> laser on "
                  "/tf_static (needs tf2_msgs) (read-only)"),
    ]


MUTABLE = ("command_timeout",)


def _rows(values, width: int, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.size == 1 and a[0] == 0.0:  # the "empty" default (a ROS array parameter needs a type)
        return np.zeros((0, width))
    if a.size % width:
        raise ValueError(f"{name} needs a multiple of {width} numbers, got {a.size}")
    return a.reshape(-1, width)


def build_world(scenario: str, map_name: str, segments, boxes):
    """(scene, start pose (x, y, theta), scenario LiDAR or None) from the node's world parameters."""
    lidar = None
    start = (0.0, 0.0, 0.0)
    if scenario:
        sc = make_scenario(scenario)
        static, movers, start, lidar = sc.scene.static, sc.scene.movers, sc.start, sc.lidar
    elif map_name:
        try:
            static = load_map(map_name) if map_name.lower().endswith((".yaml", ".yml")) else builtin_map(map_name)
        except MapError as exc:  # missing / malformed YAML, 2-element origin, missing image: one line, no traceback
            raise ValueError(f"parameter map: {exc}") from None
        movers = ()
    else:
        seg = _rows(segments, 4, "segments")
        if seg.shape[0] == 0:
            raise ValueError("sim_bridge needs a scenario, a map or at least one wall segment")
        static, movers = SegmentWorld(seg), ()
    extra = tuple(MovingBox.static(cx, cy, size=(length, width))
                  for cx, cy, length, width in _rows(boxes, 4, "boxes").tolist())
    return Scene(static, tuple(movers) + extra), start, lidar


def yaw_of(q) -> float:
    """Yaw [rad] of a geometry_msgs/Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


class SimBridgeNode(Node):
    """Steps sim.env.Simulator on a timer; ROS in, ROS out."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sim_bridge", **kwargs)
        ro = [s.name for s in bridge_specs() if s.name not in MUTABLE]
        p = declare_specs(self, bridge_specs(), read_only=ro,
                          ranges={"time_scale": (0.01, 100.0), "command_timeout": (0.0, 60.0)})
        self.add_pre_set_parameters_callback(int_to_double_pre_set(self))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.vehicle = preset(p["vehicle_preset"])
        scene, start, lidar = build_world(p["scenario"], p["map"], p["segments"], p["boxes"])
        if p["lidar_preset"] or lidar is None:
            lidar = lidar_preset(p["lidar_preset"] or "mit_sim")
        if p["noise_std"] >= 0.0:
            lidar = dataclasses.replace(lidar, noise_std=float(p["noise_std"]))
        given = (p["start_x"], p["start_y"], p["start_yaw"])
        start = tuple(float(g) if math.isfinite(g) else float(s) for g, s in zip(given, start, strict=True))
        if Footprint(self.vehicle).clearance(np.asarray(start), scene, 0.0) <= 0.0:
            raise ValueError(f"start pose ({start[0]:g}, {start[1]:g}, {start[2]:g}) puts the {p['vehicle_preset']}'s "
                             f"body into an obstacle (a wall, a box, or unknown/outside cells of a map) at t = 0: "
                             f"set start_x/start_y/start_yaw")
        config = SimConfig(lidar=lidar, dynamics=DynamicsConfig(latency=float(p["latency"])), vehicle=self.vehicle,
                           seed=int(p["seed"]))
        self.sim = Simulator(scene, CarState(*start), config)
        self.p = p
        self._command_timeout = float(p["command_timeout"])  # MUTABLE: updated by _on_set_parameters
        self._frames = (p["laser_frame_id"], p["odom_frame_id"], p["base_frame_id"], p["map_frame_id"])
        self._command: tuple[float, float] | None = None
        self._command_time = -math.inf
        self.collided = False
        self._t0 = self.get_clock().now()
        self.sim.reset()

        self._scan_pub = self.create_publisher(LaserScan, p["scan_topic"], qos_profile_sensor_data)
        self._odom_pub = self.create_publisher(Odometry, p["odom_topic"], 10)
        self._collision_pub = self.create_publisher(Bool, "~/collision", 10)
        self._clearance_pub = self.create_publisher(Float32, "~/clearance", 10)
        self.create_subscription(AckermannDriveStamped, p["drive_topic"], self._on_drive, COMMAND_QOS)
        self.create_subscription(PoseWithCovarianceStamped, p["initialpose_topic"], self._on_initialpose, 10)
        self._tf_pub = None
        if p["publish_tf"] and TFMessage is not None:
            self._tf_pub = self.create_publisher(TFMessage, "/tf", 10)
            static = self.create_publisher(TFMessage, "/tf_static",
                                           QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
            static.publish(TFMessage(transforms=self.static_transforms(self._t0.to_msg())))
            self._static_tf_pub = static  # keep it alive for late subscribers
        elif p["publish_tf"]:
            self.get_logger().warn("publish_tf: tf2_msgs is not installed (apt: ros-jazzy-tf2-msgs; the PyPI ROS "
                                   "wheels lack it): no /tf, /tf_static")
        self.create_timer(self.sim.dt / float(p["time_scale"]), self._tick)
        world = p["scenario"] or p["map"] or "segments"
        self.get_logger().info(
            f"simulating {p['vehicle_preset']} in {world!r} from {tuple(round(v, 3) for v in start)}, "
            f"{lidar.n_beams} beams at {lidar.rate:g} Hz (x{p['time_scale']:g}); commands from {p['drive_topic']}"
        )

    def reset(self, x: float, y: float, yaw: float) -> None:
        """Put the car at (x, y, yaw) [m, m, rad], at rest."""
        t = self.sim.car.state.t
        self.sim.car.reset(CarState(float(x), float(y), float(yaw), 0.0, 0.0, t))
        self._command = None
        self.collided = False

    def _on_drive(self, msg: AckermannDriveStamped) -> None:
        d = msg.drive
        if math.isfinite(d.steering_angle) and math.isfinite(d.speed):
            self._command = (float(d.steering_angle), float(d.speed))
            self._command_time = time.monotonic()

    def _on_initialpose(self, msg: PoseWithCovarianceStamped) -> None:
        pose = msg.pose.pose
        self.reset(pose.position.x, pose.position.y, yaw_of(pose.orientation))
        self.get_logger().info(f"reset to ({pose.position.x:.2f}, {pose.position.y:.2f}, "
                               f"{yaw_of(pose.orientation):.2f} rad)")

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Runtime changes of the MUTABLE parameters (the read-only ones and the ranges are enforced by rclpy)."""
        for prm in params:
            if prm.name == "command_timeout":
                self._command_timeout = float(prm.value)
        return SetParametersResult(successful=True)

    def _tick(self) -> None:
        if self.collided:  # frozen at the contact until a reset
            st = self.sim.car.state
            self.sim.car.reset(CarState(st.x, st.y, st.theta, 0.0, st.steering, st.t))
            obs = self.sim.step(None, None)
        else:
            steering, speed = 0.0, 0.0
            if self._command is not None and time.monotonic() - self._command_time <= self._command_timeout:
                steering, speed = self._command
            obs = self.sim.step(steering, speed)
        if obs.collision and not self.collided:
            self.collided = True
            st = obs.state
            self.get_logger().warn(f"collision at ({st.x:.2f}, {st.y:.2f}), speed {st.speed:.2f} m/s")
        stamp = (self._t0 + Duration(nanoseconds=int(round(obs.t * 1e9)))).to_msg()
        self._scan_pub.publish(self.scan_msg(obs, stamp))
        self._odom_pub.publish(self.odom_msg(obs.state, stamp))
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=[self.odom_transform(obs.state, stamp)]))
        self._collision_pub.publish(Bool(data=self.collided))
        self._clearance_pub.publish(Float32(data=float(min(obs.clearance, 1e9))))

    def scan_msg(self, obs: Observation, stamp) -> LaserScan:
        cfg = self.sim.lidar_config
        msg = LaserScan()
        msg.header.stamp = stamp
        msg.header.frame_id = self._frames[0]
        msg.angle_min = float(cfg.angle_min)
        msg.angle_max = float(cfg.angle_max)
        msg.angle_increment = float(cfg.angle_increment)
        msg.time_increment = 0.0
        msg.scan_time = float(self.sim.dt)
        msg.range_min = float(cfg.range_min)
        msg.range_max = float(cfg.range_max)
        msg.ranges = array.array("f", np.asarray(obs.ranges, dtype=np.float32).tobytes())
        return msg

    @staticmethod
    def _transform(parent: str, child: str, x: float, y: float, yaw: float, stamp) -> TransformStamped:
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = parent
        t.child_frame_id = child
        t.transform.translation.x, t.transform.translation.y = float(x), float(y)
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = yaw_quaternion(yaw)
        return t

    def static_transforms(self, stamp) -> list[TransformStamped]:
        """/tf_static: map -> odom (identity: exact odometry) and base_link -> laser (the LiDAR mount [m])."""
        laser, odom, base, world = self._frames
        return [self._transform(world, odom, 0.0, 0.0, 0.0, stamp),
                self._transform(base, laser, *laser_mount(self.vehicle), stamp)]

    def odom_transform(self, state: CarState, stamp) -> TransformStamped:
        """/tf: odom -> base_link, the rear axle's pose (x, y [m], heading [rad]) = the odometry's."""
        return self._transform(self._frames[1], self._frames[2], state.x, state.y, state.theta, stamp)

    def odom_msg(self, state: CarState, stamp) -> Odometry:
        msg = Odometry()
        msg.header.stamp = stamp
        msg.header.frame_id = self._frames[1]
        msg.child_frame_id = self._frames[2]
        msg.pose.pose.position.x = state.x
        msg.pose.pose.position.y = state.y
        q = msg.pose.pose.orientation
        q.x, q.y, q.z, q.w = yaw_quaternion(state.theta)
        msg.twist.twist.linear.x = state.speed
        msg.twist.twist.angular.z = state.speed * math.tan(state.steering) / self.vehicle.wheelbase
        return msg


main = main_for(SimBridgeNode)

if __name__ == "__main__":
    main()
