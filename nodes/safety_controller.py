"""ROS 2 node `safety_controller`: stop the car before it hits something.

  in   scan_topic (/scan)                              sensor_msgs/LaserScan, sensor-data QoS
  in   command_topic (/vesc/low_level/ackermann_cmd)   the command going to the motors (its speed
                                                       sets the stopping distance)
  in   autonomy_topic (/drive)                         the autonomy's command (the mux's navigation
                                                       input): a stop at rest is released for its speed
                                                       ('' or none for AUTONOMY_TIMEOUT s: for the
                                                       speed at the stop); its sign says which way the car
                                                       goes (a reverse command: the rear zone, safety.rear);
                                                       while the motors' command is the node's own stop's
                                                       echo (not teleop's), its steering is the one judged
  in   odom_topic (/odom; MIT car /vesc/odom)          nav_msgs/Odometry: the measured speed; none fresher
                                                       than odom_timeout (0.2 s) or '': the motors' command
                                                       bounded by braking (safety.stopping.speed_bound, after
                                                       reaction_time at brake_decel: after the node's own stop
                                                       the command reads 0 while the car still rolls)
  out  safety_topic (/vesc/low_level/input/safety)     zero-speed AckermannDriveStamped while stopped (the
                                                       steering: the command's, or while the car still rolls
                                                       the arc it can stop short on, brake_steering)
  out  ~/stop                                          std_msgs/Bool, the verdict of every scan

Each scan goes through safety.SafetyMonitor.check at the commanded speed and steering
(the velocity-dependent stopping distance along the steering arc, side clearance,
release hysteresis). While it says stop, a zero-speed
command is published on the mux's safety input on every scan; the mux's safety
timeout releases the car once the monitor clears. No scan for scan_timeout [s] also
publishes the stop (the car is blind). Parameters: the topics, vehicle_preset and
every field of SafetyConfig as safety.* (safety.stopping.model, .time_gain, ...).
"""

from __future__ import annotations

import math
import time

from ackermann_msgs.msg import AckermannDriveStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool

from mpc_wall.models.lidar import beam_angles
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
from mpc_wall.safety import SafetyConfig, SafetyMonitor
from mpc_wall.safety.stopping import speed_bound

#: [s] an autonomy command older than this no longer says what the car will be driven at
AUTONOMY_TIMEOUT = 0.5


def safety_specs() -> list[ParamSpec]:
    """Parameters of the safety controller."""
    return [
        ParamSpec("scan_topic", "/scan", "LaserScan input topic (read-only)"),
        ParamSpec("command_topic", "/vesc/low_level/ackermann_cmd",
                  "the command actually going to the motors, for the speed (read-only)"),
        ParamSpec("autonomy_topic", "/drive",
                  "the autonomy's command, for the speed a stop at rest is released for; '' = none (read-only)"),
        ParamSpec("safety_topic", "/vesc/low_level/input/safety", "the mux's safety input (read-only)"),
        ParamSpec("drive_frame_id", "base_link", "frame_id of the stop commands (read-only)"),
        ParamSpec("vehicle_preset", "mit_racecar", "vehicle geometry: mit_racecar or f1tenth (read-only)"),
        ParamSpec("odom_topic", "/odom", "nav_msgs/Odometry input: the measured speed (MIT car: /vesc/odom); "
                  "'' = none (read-only)"),
        ParamSpec("odom_timeout", 0.2, "odometry older than this is not used [s] (read-only)"),
        ParamSpec("scan_timeout", 0.15, "no scan for this long -> stop [s] (6 scans at 40 Hz)"),
    ]


class SafetyControllerNode(Node):
    """Wires scans and the motor command to `SafetyMonitor.check`."""

    def __init__(self, **kwargs) -> None:
        super().__init__("safety_controller", **kwargs)
        own = safety_specs()
        p = declare_specs(self, own, ranges={"scan_timeout": (0.01, 60.0), "odom_timeout": (0.01, 60.0)},
                          read_only=[s.name for s in own if s.name != "scan_timeout"])
        self.vehicle = preset(p["vehicle_preset"])
        specs = flatten(SafetyConfig(), prefix="safety.")
        self._config_names = {s.name for s in specs}
        values = declare_specs(self, specs)
        config = rebuild(SafetyConfig(), {k.removeprefix("safety."): v for k, v in values.items()})
        self.monitor = SafetyMonitor(self.vehicle, config)
        self._scan_timeout = float(p["scan_timeout"])
        self._frame_id = p["drive_frame_id"]
        self.add_pre_set_parameters_callback(int_to_double_pre_set(self))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._pub = self.create_publisher(AckermannDriveStamped, p["safety_topic"], COMMAND_QOS)
        self._stop_pub = self.create_publisher(Bool, "~/stop", 10)
        self.create_subscription(LaserScan, p["scan_topic"], self._on_scan, qos_profile_sensor_data)
        self.create_subscription(AckermannDriveStamped, p["command_topic"], self._on_command, COMMAND_QOS)
        self._autonomy: tuple[float, float, float] | None = None  # (speed [m/s], steering [rad], monotonic [s])
        if p["autonomy_topic"]:
            self.create_subscription(AckermannDriveStamped, p["autonomy_topic"], self._on_autonomy, COMMAND_QOS)
        self._odom_timeout = float(p["odom_timeout"])
        self._odom: tuple[float, float] | None = None  # (speed [m/s], monotonic time [s]) of the last odometry
        self.speed_measured = False  # was the last speed judged fresh odometry (else the commands' bound)?
        if p["odom_topic"]:
            self.create_subscription(Odometry, p["odom_topic"], self._on_odom, qos_profile_sensor_data)
        self.create_timer(min(0.05, self._scan_timeout / 2.0), self._check_stale)
        self.speed = 0.0  # the motors' command [m/s]
        self.steering = 0.0  # ... and its steering [rad]
        self._seen_command = False  # a motors' command has come (the wheel estimate can follow it)
        self._bound = 0.0  # speed_bound of the motors' command [m/s] and when (monotonic [s])
        self._bound_time: float | None = None
        self._slowing_since: float | None = None  # since when the command is below the bound (monotonic [s])
        self._published: float | None = None  # the steering of the node's last stop command [rad]
        self._started = time.monotonic()
        self._last_scan: float | None = None
        self._reason = "clear"
        self._warn = Throttle(2.0)
        d = config.stopping
        self.get_logger().info(
            f"stopping distance model {d.model!r}: {d.distance(1.0):.2f} m at 1 m/s, {d.distance(2.0):.2f} m at 2 m/s; "
            f"{p['scan_topic']} + {p['command_topic']} -> {p['safety_topic']}"
        )

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Validate the whole set first, then apply it (a rejected set changes nothing)."""
        updates = {p.name.removeprefix("safety."): p.value for p in params if p.name in self._config_names}
        timeout = next((float(p.value) for p in params if p.name == "scan_timeout"), self._scan_timeout)
        if updates:
            try:
                config = rebuild(self.monitor.config, updates)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.monitor.configure(config)  # a held stop stays held
        self._scan_timeout = timeout
        return SetParametersResult(successful=True)

    def _clip_steering(self, delta: float) -> float:
        return max(-self.vehicle.max_steering_angle, min(self.vehicle.max_steering_angle, float(delta)))

    def _on_command(self, msg: AckermannDriveStamped) -> None:
        v, delta = msg.drive.speed, msg.drive.steering_angle
        self._update_bound()
        self.speed = float(v) if math.isfinite(v) else self.vehicle.max_speed
        if math.isfinite(delta):
            self.steering = self._clip_steering(delta)
            self._seen_command = True

    def _on_autonomy(self, msg: AckermannDriveStamped) -> None:
        v, delta = msg.drive.speed, msg.drive.steering_angle
        # a bad speed is no evidence of a slow command: the speed at the stop then decides (None)
        if math.isfinite(v):
            steer = self._clip_steering(delta) if math.isfinite(delta) else self.steering
            self._autonomy = (float(v), steer, time.monotonic())
        else:
            self._autonomy = None

    def _on_odom(self, msg: Odometry) -> None:
        v = checked_odometry(msg, self.get_logger(), self._warn)
        if v is not None:
            self._odom = (v, time.monotonic())

    def _fresh_autonomy(self) -> tuple[float, float, float] | None:
        a = self._autonomy
        if a is None or time.monotonic() - a[2] > AUTONOMY_TIMEOUT:
            return None
        return a

    def command_speed(self) -> float | None:
        """The autonomy's speed [m/s] if its last command is fresh (AUTONOMY_TIMEOUT), else None."""
        a = self._fresh_autonomy()
        return None if a is None else a[0]

    def _echo(self) -> bool:
        """Is the motors' last command the node's own stop (speed 0 at the angle it last published)? Under teleop
        (the mux's highest priority) it is teleop's, not an echo."""
        last = self._published
        return (last is not None and self.speed == 0.0 and abs(self.steering - last) <= 1e-6
                and self.monitor.stopped)

    def judged_steering(self) -> tuple[float | None, bool]:
        """(steering [rad] the monitor judges, whether the servo already has it): the motors' command (it has);
        while the motors' command is the node's own stop echo, the autonomy's fresh one (what the mux passes on
        once the stop releases; the servo has the node's own angle, not it). None before any motors' command has
        come (the wheel estimate is then a guess)."""
        a = self._fresh_autonomy()
        if a is not None and self._echo():
            return a[1], False
        return (self.steering if self._seen_command else None), True

    def _update_bound(self) -> None:
        now = time.monotonic()
        dt = 0.0 if self._bound_time is None else now - self._bound_time
        st = self.monitor.config.stopping
        if self.speed * self._bound >= 0.0 and abs(self.speed) >= abs(self._bound):
            self._slowing_since = None
        elif self._slowing_since is None:
            self._slowing_since = now
        # the car brakes no harder than the stopping model's brake_decel, and only after its reaction_time
        braking = 0.0 if self._slowing_since is None else max(
            0.0, now - max(now - dt, self._slowing_since + st.reaction_time))  # [s] of this interval spent braking
        self._bound = speed_bound(self._bound, self.speed, braking, min(self.vehicle.max_decel, st.brake_decel))
        self._bound_time = now

    def current_speed(self) -> float:
        """The speed [m/s] the monitor judges: fresh odometry (odom_timeout), else the motors' command bounded by
        braking (speed_bound: a slower command lowers it only after the stopping model's reaction_time, at its
        brake_decel)."""
        o = self._odom
        now = time.monotonic()
        if o is not None and now - o[1] <= self._odom_timeout:
            self._bound, self._bound_time, self._slowing_since = o[0], now, None  # a fallback starts from it
            self.speed_measured = True
            return o[0]
        self._update_bound()
        self.speed_measured = False
        return self._bound

    def _on_scan(self, msg: LaserScan) -> None:
        self._last_scan = time.monotonic()
        try:
            ranges = scan_ranges(msg)
            n = ranges.shape[0]
            angles = beam_angles(msg.angle_min, msg.angle_increment, n)  # cached per scan geometry
            judged, sent = self.judged_steering()
            speed = self.current_speed()
            verdict = self.monitor.check(ranges, angles, speed, stamp_to_sec(msg.header.stamp),
                                         steering=judged, command_speed=self.command_speed(),
                                         scan_time=float(msg.scan_time), steering_sent=sent,
                                         speed_measured=self.speed_measured)
            stop, reason = verdict.stop, verdict.reason
            steering = verdict.drive_steering(self.steering if judged is None else judged)
        except Exception as exc:  # never die on a scan; an unreadable scan stops the car
            stop, reason, steering, speed = True, f"exception: {type(exc).__name__}", self.steering, self.speed
        if stop:  # zero speed; the steering as commanded, or the arc the monitor brakes on (brake_steering)
            self._pub.publish(drive_msg(steering, 0.0, self._frame_id, msg.header.stamp))
            self._published = steering if math.isfinite(steering) else 0.0
        if reason != self._reason:
            if stop and reason != "hold":
                self.get_logger().warn(f"STOP ({reason}) at {speed:.2f} m/s")
            elif not stop:
                self.get_logger().info("clear: releasing")
            self._reason = reason
        self._stop_pub.publish(Bool(data=bool(stop)))

    def _check_stale(self) -> None:
        since = self._last_scan if self._last_scan is not None else self._started
        age = time.monotonic() - since
        if age > self._scan_timeout:
            self._pub.publish(drive_msg(self.steering, 0.0, self._frame_id, self.get_clock().now().to_msg()))
            self._stop_pub.publish(Bool(data=True))
            if self._warn("stale"):
                self.get_logger().warn(f"no scan for {age:.2f} s: STOP (blind)")


main = main_for(SafetyControllerNode)

if __name__ == "__main__":
    main()
