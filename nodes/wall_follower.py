"""ROS 2 node `wall_follower`: LaserScan -> WallFollower.step -> AckermannDriveStamped.

Topics:
  in   scan_topic (default /scan)   sensor_msgs/LaserScan, sensor-data QoS
  in   odom_topic (default /odom)   nav_msgs/Odometry (MIT car: /vesc/odom; F1TENTH gym bridge: /odom): the
                                    measured forward speed twist.twist.linear.x [m/s] goes to WallFollower.step;
                                    none newer than odom_timeout [s] -> step gets no speed (the library default)
  in   applied_topic (default /vesc/low_level/ackermann_cmd)  AckermannDriveStamped, what the drive was given
                                    (the mux's output: a safety stop or teleop may override this node's
                                    command): WallFollower.applied(speed, steering), so that without odometry
                                    the speed estimate (and the dead reckoning: the steering a stop brakes on)
                                    follows what the motors got, not this node's own command ('' = none)
  out  drive_topic (default /drive) ackermann_msgs/AckermannDriveStamped, reliable depth 5
  out  ~/distance_error             std_msgs/Float32 (measured - desired [m], NaN without a wall)
  out  ~/markers                    visualization_msgs/MarkerArray in the scan's frame
                                    (fitted wall, wall ahead, predicted MPC path)
  out  /diagnostics                 diagnostic_msgs/DiagnosticArray (1 Hz: law, solve time, fallback counts)

Parameters (MIT RSS compatible): side (+1 left / -1 right), velocity [m/s],
desired_distance [m], scan_topic, drive_topic; controller ("mpc" | "pd" | "pp"); and every
scalar field of FollowerConfig as a dotted name (pd.kp, front_turn.c_v, perception.*,
safety.stopping.*, mpc.*). A drive command answers each scan (header.stamp = the scan's
stamp); no scan for scan_timeout [s] -> zero speed.

Runtime parameter changes follow the ros2 demos' pattern (validate in the set-parameters
callback, apply after it):
  * `_on_set_parameters` only validates: it builds the new FollowerConfig with `rebuild`
    (ValueError on a bad value) and checks the node's own values. A rejected set changes
    nothing (successful=False, reason = the library's message) and the old values stay.
  * The validated configuration is applied in the post-set-parameters callback, which
    rclpy calls once the values are stored, still inside the same set_parameters request:
    `self.follower.reconfigure(config)`. It is the same follower, reconfigured: its speed
    estimate, previous wall (the next fit's prior) and the law's warm start survive; a
    new law is built only when its set-up depends on the change.
  * Where the cost of a new law goes: building an MPC (CasADi + the QP solver's set-up) takes about
    0.1-0.3 s. It is paid in the post-set callback, i.e. on the parameter request, between
    two scan callbacks, never inside one: a scan callback only steps the follower. A scan
    that arrives meanwhile waits in the subscription's queue and is answered right after
    the build (once late; no scan is dropped or answered by a half-built law), and the
    caller's `ros2 param set` returns when the new law is in force. Building it at the start
    of the next scan callback would delay that scan's answer by the same time and hide it
    from the caller; a background thread cannot build it, as reconfigure mutates the follower
    that the scan callback uses.
  * If applying fails after all (the library could not build the law: ImportError /
    RuntimeError / ValueError), the follower keeps its old configuration, an error is logged
    and the changed parameters are set back to the values in force (one-shot timer).
"""

from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np
from ackermann_msgs.msg import AckermannDriveStamped
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float32
from visualization_msgs.msg import Marker, MarkerArray

from mpc_wall import DriveCommand, FollowerConfig, WallFollower
from mpc_wall.models.params import preset
from mpc_wall.nodes.config_params import ParamSpec, flatten, rebuild
from mpc_wall.nodes.ros_common import (
    COMMAND_QOS,
    Throttle,
    checked_odometry,
    declare_specs,
    drive_msg,
    int_to_double_pre_set,
    main_for,
    scan_ranges,
    stamp_to_sec,
)

NOMINAL = {"pd": ("pd", "front_turn", "no_wall"), "mpc": ("mpc", "mpc_wait"),
           "pp": ("pp", "pp_no_path", "front_turn", "no_wall")}
DEGRADED = ("mpc_shifted", "pd_fallback", "stop", "free_arc", "invalid_scan", "no_returns", "exception", "stale_scan")

# Ranges for the descriptors of the MIT-compatible parameters (the library validates the rest;
# velocity's range is the vehicle's max_speed, set in the node).
RANGES = {
    "side": (-1, 1, 2),
    "desired_distance": (0.0, 10.0),
    "pd.kp": (0.0, 100.0),
    "pd.kd": (0.0, 100.0),
}


def base_config(vehicle_preset: str) -> FollowerConfig:
    """Library defaults (MPC settings included) for a named vehicle."""
    return FollowerConfig(vehicle=preset(vehicle_preset))


def node_specs() -> list[ParamSpec]:
    """Parameters of the node itself (topics, frames, timeouts)."""
    return [
        ParamSpec("scan_topic", "/scan", "LaserScan input topic (read-only)"),
        ParamSpec("drive_topic", "/drive", "AckermannDriveStamped output topic (read-only)"),
        ParamSpec("drive_frame_id", "base_link", "frame_id of the drive commands (read-only)"),
        ParamSpec("vehicle_preset", "mit_racecar", "vehicle geometry and limits: mit_racecar or f1tenth (read-only)"),
        ParamSpec("scan_timeout", 0.15, "no scan for this long -> zero speed [s] (6 scans at 40 Hz; 0.6 m at 4 m/s)"),
        ParamSpec("odom_topic", "/odom", "nav_msgs/Odometry input: the measured speed (MIT car: /vesc/odom) "
                  "(read-only)"),
        ParamSpec("applied_topic", "/vesc/low_level/ackermann_cmd",
                  "the command the drive was given (the mux's output): without odometry the speed estimate follows "
                  "its speed, not this node's own command; '' = none (read-only)"),
        ParamSpec("odom_timeout", 0.2, "odometry older than this is not used: the follower gets no speed [s]"),
        ParamSpec("marker_length", 3.0, "length of the drawn wall lines [m]"),
    ]


READ_ONLY = ("scan_topic", "drive_topic", "drive_frame_id", "vehicle_preset", "odom_topic", "applied_topic")


class WallFollowerNode(Node):
    """Wires the scan to `WallFollower.step` and the command to the drive topic."""

    def __init__(self, **kwargs) -> None:
        super().__init__("wall_follower", **kwargs)
        own = declare_specs(self, node_specs(), ranges={"scan_timeout": (0.01, 60.0), "odom_timeout": (0.01, 60.0)},
                            read_only=READ_ONLY)
        base = base_config(own["vehicle_preset"])
        specs = flatten(base, exclude=("vehicle",))
        self._config_names = {s.name for s in specs}
        values = declare_specs(self, specs, ranges=dict(RANGES, velocity=(0.0, base.vehicle.max_speed)))
        self.config = rebuild(base, values)  # ValueError -> main() reports the bad params file
        self.follower = WallFollower(self.config)
        self._scan_timeout = float(own["scan_timeout"])
        self._odom_timeout = float(own["odom_timeout"])
        self._odom_speed: float | None = None  # last measured speed [m/s] and when it came (monotonic [s])
        self._odom_time = -math.inf
        self._speed_used: float | None = None
        self._marker_length = float(own["marker_length"])
        self._frame_id = own["drive_frame_id"]
        self._pending: tuple[FollowerConfig | None, dict[str, float]] | None = None  # validated, not applied yet
        self._revert_timer = None
        self.add_pre_set_parameters_callback(int_to_double_pre_set(self))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._drive_pub = self.create_publisher(AckermannDriveStamped, own["drive_topic"], COMMAND_QOS)
        self._error_pub = self.create_publisher(Float32, "~/distance_error", 10)
        self._marker_pub = self.create_publisher(MarkerArray, "~/markers", 1)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(LaserScan, own["scan_topic"], self._on_scan, qos_profile_sensor_data)
        self.create_subscription(Odometry, own["odom_topic"], self._on_odom, qos_profile_sensor_data)
        if own["applied_topic"]:
            self.create_subscription(AckermannDriveStamped, own["applied_topic"], self._on_applied, COMMAND_QOS)
        self.create_timer(min(0.05, self._scan_timeout / 2.0), self._check_stale)
        self.create_timer(1.0, self._publish_diagnostics)

        self._started = time.monotonic()
        self._last_scan: float | None = None
        self._counts: Counter[str] = Counter()
        self._last_source = "none"
        self._solve_times: list[float] = []
        self._warn = Throttle(2.0)
        self.get_logger().info(
            f"following the {'left' if self.config.side > 0 else 'right'} wall at {self.config.desired_distance} m, "
            f"{self.config.velocity} m/s, controller={self.config.controller}; "
            f"{own['scan_topic']} -> {own['drive_topic']}"
        )

    # -- parameters ------------------------------------------------------------
    _OWN_MUTABLE = ("scan_timeout", "marker_length", "odom_timeout")

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate the whole set (nothing is applied here; see the module docstring): the new FollowerConfig
        and the node's own values are kept as pending for `_after_set_parameters`."""
        self._pending = None
        updates = {p.name: p.value for p in params if p.name in self._config_names}
        own = {p.name: p.value for p in params if p.name in self._OWN_MUTABLE}
        for name, unit in (("marker_length", "m"), ("odom_timeout", "s"), ("scan_timeout", "s")):
            value = own.get(name)
            if value is not None and not (isinstance(value, float) and math.isfinite(value) and value > 0.0):
                return SetParametersResult(successful=False, reason=f"{name} must be > 0 [{unit}]")
        config = None
        if updates:
            try:
                config = rebuild(self.config, updates)
            except ValueError as exc:
                self.get_logger().warn(f"rejected {updates}: {exc}")
                return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (config, {k: float(v) for k, v in own.items()})
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params) -> None:
        """Apply what `_on_set_parameters` validated (rclpy calls this after storing the values)."""
        pending, self._pending = self._pending, None
        if pending is None:
            return
        config, own = pending
        self._scan_timeout = own.get("scan_timeout", self._scan_timeout)
        self._odom_timeout = own.get("odom_timeout", self._odom_timeout)
        self._marker_length = own.get("marker_length", self._marker_length)
        if config is None or config == self.config:
            return
        names = [p.name for p in params if p.name in self._config_names]
        try:
            self.follower.reconfigure(config)  # the same follower: speed estimate, wall and warm start kept
        except (ValueError, ImportError, RuntimeError) as exc:
            self.get_logger().error(f"could not apply {names}: {type(exc).__name__}: {exc}; keeping the "
                                    f"configuration in force and setting the parameters back")
            self._revert_later(names)
            return
        self.config = config
        self.get_logger().info(f"parameters updated: {', '.join(names)}")

    def _revert_later(self, names: list[str]) -> None:
        """Set `names` back to the values of the configuration in force, from a one-shot timer (not from
        inside a parameter callback)."""
        current = {s.name: s.default for s in flatten(self.config, exclude=("vehicle",)) if s.name in names}

        def revert() -> None:
            if self._revert_timer is not None:
                self.destroy_timer(self._revert_timer)
                self._revert_timer = None
            self.set_parameters([Parameter(k, value=v) for k, v in current.items()])

        if self._revert_timer is not None:
            self.destroy_timer(self._revert_timer)
        self._revert_timer = self.create_timer(0.0, revert)

    # -- odometry and scans --------------------------------------------------------
    def _on_odom(self, msg: Odometry) -> None:
        v = checked_odometry(msg, self.get_logger(), self._warn)
        if v is not None:
            self._odom_speed, self._odom_time = v, time.monotonic()

    def _on_applied(self, msg: AckermannDriveStamped) -> None:
        # signed (a reverse one: teleop or the supervisor's back-up); the library ignores a non-finite one
        self.follower.applied(msg.drive.speed, msg.drive.steering_angle)

    def measured_speed(self) -> float | None:
        """The odometry's speed [m/s] if it is fresher than odom_timeout, else None."""
        if self._odom_speed is None or time.monotonic() - self._odom_time > self._odom_timeout:
            return None
        return self._odom_speed

    def _on_scan(self, msg: LaserScan) -> None:
        self._last_scan = time.monotonic()
        speed = self.measured_speed()
        self._speed_used = speed
        try:
            cmd = self.follower.step(
                scan_ranges(msg), msg.angle_min, msg.angle_increment, stamp_to_sec(msg.header.stamp),
                angle_max=msg.angle_max, range_min=msg.range_min, range_max=msg.range_max, speed=speed,
            )
        except Exception as exc:  # the library should not raise; never let a scan kill the node
            self._publish_stop("exception", msg.header.stamp)
            if self._warn("exception"):
                self.get_logger().warn(f"WallFollower.step raised {type(exc).__name__}: {exc}; commanding zero speed")
            return
        self._drive_pub.publish(drive_msg(cmd.steering_angle, cmd.speed, self._frame_id, msg.header.stamp))
        self._record(cmd.source, cmd.solve_time)
        if cmd.source in ("invalid_scan", "no_returns") and self._warn(cmd.source):
            self.get_logger().warn(f"unusable scan ({cmd.source}, {len(msg.ranges)} beams): commanding zero speed")
        self._error_pub.publish(Float32(data=float(cmd.distance_error)))
        if self._marker_pub.get_subscription_count() > 0:
            self._marker_pub.publish(self.markers(cmd, msg))

    def _check_stale(self) -> None:
        since = self._last_scan if self._last_scan is not None else self._started
        age = time.monotonic() - since
        if age > self._scan_timeout:
            self._publish_stop("stale_scan", self.get_clock().now().to_msg())
            if self._warn("stale"):
                what = "no scan yet" if self._last_scan is None else f"no scan for {age:.2f} s"
                self.get_logger().warn(f"{what} (timeout {self._scan_timeout} s): commanding zero speed")

    def _publish_stop(self, source: str, stamp) -> None:
        self._drive_pub.publish(drive_msg(0.0, 0.0, self._frame_id, stamp))
        self._record(source, 0.0)

    def _record(self, source: str, solve_time: float) -> None:
        self._counts[source] += 1
        self._last_source = source
        if solve_time > 0.0 and math.isfinite(solve_time):
            self._solve_times.append(solve_time)

    # -- output for the user -----------------------------------------------------
    def markers(self, cmd: DriveCommand, scan: LaserScan) -> MarkerArray:
        """Fitted wall (id 0), wall ahead (id 1), predicted path (id 2) in the scan's frame."""
        out = MarkerArray()
        half = 0.5 * self._marker_length
        wall = cmd.wall
        pts = None
        if wall is not None and wall.valid:
            xs = np.array([-0.25 * self._marker_length, 0.75 * self._marker_length])
            pts = np.column_stack([xs, wall.slope * xs + wall.intercept])
        out.markers.append(_line_marker(scan, 0, "wall", pts, (0.1, 0.4, 1.0)))
        front = cmd.front
        pts = None
        if front is not None and front.valid:
            c = np.array([front.normal_x, front.normal_y]) * front.offset
            t = np.array([-front.normal_y, front.normal_x])
            pts = np.vstack([c - half * t, c + half * t])
        out.markers.append(_line_marker(scan, 1, "front_wall", pts, (1.0, 0.3, 0.1)))
        path = cmd.predicted_path
        pts = None
        if path is not None:
            arr = np.asarray(path, dtype=float)
            if arr.ndim == 2 and arr.shape[0] >= 2 and arr.shape[1] >= 2 and np.all(np.isfinite(arr[:, :2])):
                v = self.config.vehicle
                pts = arr[:, :2] - np.array([v.lidar_x, v.lidar_y])  # rear-axle frame -> laser frame
        out.markers.append(_line_marker(scan, 2, "mpc_path", pts, (0.1, 0.9, 0.2)))
        return out

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(name="wall_follower: controller", hardware_id="mpc_wall")
        nominal = NOMINAL[self.config.controller]
        fallbacks = sum(n for s, n in self._counts.items() if s not in nominal)
        if self._last_source in DEGRADED:
            status.level, status.message = DiagnosticStatus.WARN, f"degraded: {self._last_source}"
        else:
            status.level, status.message = DiagnosticStatus.OK, f"active law: {self._last_source}"
        st = np.array(self._solve_times[-1000:]) * 1e3
        self._solve_times.clear()
        values = {
            "controller": self.config.controller,
            "active_law": self._last_source,
            "side": str(self.config.side),
            "velocity [m/s]": f"{self.config.velocity:g}",
            "desired_distance [m]": f"{self.config.desired_distance:g}",
            "solve_time_median [ms]": f"{np.median(st):.3f}" if st.size else "n/a",
            "solve_time_max [ms]": f"{st.max():.3f}" if st.size else "n/a",
            "fallbacks_total": str(fallbacks),
            "speed_source": "odometry" if self._speed_used is not None else "estimate (no fresh odometry)",
            "measured_speed [m/s]": f"{self._speed_used:.3f}" if self._speed_used is not None else "n/a",
            "speed_estimate [m/s]": f"{self.follower.speed_estimate:.3f}",
        }
        for source, n in sorted(self._counts.items()):
            values[f"count.{source}"] = str(n)
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)


def _line_marker(scan: LaserScan, marker_id: int, ns: str, pts, rgb) -> Marker:
    m = Marker()
    m.header = scan.header
    m.ns = ns
    m.id = marker_id
    if pts is None:
        m.action = Marker.DELETE
        return m
    m.type = Marker.LINE_STRIP
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = 0.03
    m.color.r, m.color.g, m.color.b, m.color.a = (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)
    m.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in pts]
    return m


main = main_for(WallFollowerNode)

if __name__ == "__main__":
    main()
