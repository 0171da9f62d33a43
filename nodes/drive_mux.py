"""ROS 2 node `drive_mux`: priority multiplexer of AckermannDriveStamped inputs.

The ackermann_mux rule (nodes.mux_logic): the highest-priority input that published
within its timeout wins; no live input -> zero speed. The output is published at a
fixed rate on output_topic (default /vesc/low_level/ackermann_cmd), for the simulator
and for cars without a mux. Inputs are parallel list parameters; the defaults are the
MIT car's order teleop > safety > navigation:

  input_names      [teleop, safety, navigation]
  input_topics     [/vesc/low_level/input/teleop, /vesc/low_level/input/safety, /drive]
  input_priorities [100, 50, 10]
  input_timeouts   [0.2, 0.2, 0.2]   [s]

Also publishes the winning input's name on ~/active (std_msgs/String, "none" when idle).
"""

from __future__ import annotations

import math
import time

from ackermann_msgs.msg import AckermannDriveStamped
from rclpy.node import Node
from std_msgs.msg import String

from mpc_wall.nodes.config_params import ParamSpec
from mpc_wall.nodes.mux_logic import PriorityMux, make_inputs
from mpc_wall.nodes.ros_common import COMMAND_QOS, declare_specs, drive_msg, int_to_double_pre_set, main_for


def mux_specs() -> list[ParamSpec]:
    """Parameters of the mux."""
    return [
        ParamSpec("input_names", ["teleop", "safety", "navigation"], "input names, unique (read-only)"),
        ParamSpec("input_topics", ["/vesc/low_level/input/teleop", "/vesc/low_level/input/safety", "/drive"],
                  "input topics, one per name (read-only)"),
        ParamSpec("input_priorities", [100, 50, 10], "input priorities, higher wins [-] (read-only)"),
        ParamSpec("input_timeouts", [0.2, 0.2, 0.2], "an input is live this long after its last message [s] "
                  "(read-only)"),
        ParamSpec("output_topic", "/vesc/low_level/ackermann_cmd", "output topic (read-only)"),
        ParamSpec("output_frame_id", "base_link", "frame_id of the output when no input is live (read-only)"),
        ParamSpec("rate", 50.0, "output rate [Hz] (read-only)"),
    ]


class DriveMuxNode(Node):
    """Subscribes every input, publishes the winner at a fixed rate."""

    def __init__(self, **kwargs) -> None:
        super().__init__("drive_mux", **kwargs)
        specs = mux_specs()
        p = declare_specs(self, specs, ranges={"rate": (0.1, 1000.0)}, read_only=[s.name for s in specs])
        self.add_pre_set_parameters_callback(int_to_double_pre_set(self))
        inputs = make_inputs(p["input_names"], p["input_topics"], p["input_priorities"], p["input_timeouts"])
        self.mux = PriorityMux(inputs)
        self._frame_id = p["output_frame_id"]
        self._pub = self.create_publisher(AckermannDriveStamped, p["output_topic"], COMMAND_QOS)
        self._active_pub = self.create_publisher(String, "~/active", 10)
        for inp in inputs:
            self.create_subscription(AckermannDriveStamped, inp.topic,
                                     lambda msg, name=inp.name: self.mux.update(name, msg, time.monotonic()),
                                     COMMAND_QOS)
        self.create_timer(1.0 / p["rate"], self._publish)
        self._active = "none"
        self.get_logger().info(
            "inputs: " + ", ".join(f"{i.name} ({i.topic}, priority {i.priority}, {i.timeout:g} s)" for i in inputs)
            + f" -> {p['output_topic']} at {p['rate']:g} Hz"
        )

    def _publish(self) -> None:
        selected = self.mux.select(time.monotonic())
        now = self.get_clock().now().to_msg()
        if selected is None:
            name, out = "none", drive_msg(0.0, 0.0, self._frame_id, now)
        else:
            name, msg = selected
            out = AckermannDriveStamped(header=msg.header, drive=msg.drive)
            out.header.stamp = now
            if not (math.isfinite(out.drive.speed) and math.isfinite(out.drive.steering_angle)):
                out = drive_msg(0.0, 0.0, msg.header.frame_id or self._frame_id, now)  # never pass NaN on
        if name != self._active:
            self.get_logger().info(f"active input: {name}")
            self._active = name
        self._pub.publish(out)
        self._active_pub.publish(String(data=name))


main = main_for(DriveMuxNode)

if __name__ == "__main__":
    main()
