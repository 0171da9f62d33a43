"""Shared ROS 2 plumbing of the nodes: parameter declaration, message helpers, main().

Executor: every node's main loop spins one executor chosen by the environment variable MPC_WALL_EXECUTOR:
"events" (default: rclpy.experimental.EventsExecutor, the C++ events executor; the fastest in
benchmarks/bench_ros.py, see README "ROS latency"), "single" (rclpy's SingleThreadedExecutor, the Python wait-set
executor) or "multi" (MultiThreadedExecutor, 2 threads; the nodes keep one mutually exclusive callback group, so
their callbacks still run one at a time). An rclpy without rclpy.experimental.EventsExecutor falls back to
"single" with a warning; an unknown name ends the node at start-up with one line (exit code 1).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
import rclpy
from ackermann_msgs.msg import AckermannDriveStamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from mpc_wall.nodes.config_params import ParamSpec

# Commands: reliable, shallow (a stale command is worthless).
COMMAND_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)


def descriptor(description: str, *, float_range: tuple[float, float] | None = None,
               int_range: tuple[int, int, int] | None = None, read_only: bool = False) -> ParameterDescriptor:
    """A ParameterDescriptor with an optional range (int_range = (from, to, step))."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if float_range is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(float_range[0]),
                                                     to_value=float(float_range[1]), step=0.0)]
    if int_range is not None:
        d.integer_range = [IntegerRange(from_value=int(int_range[0]), to_value=int(int_range[1]),
                                        step=int(int_range[2]))]
    return d


def declare_specs(node: Node, specs: Iterable[ParamSpec],
                  ranges: Mapping[str, tuple] | None = None,
                  read_only: Iterable[str] = ()) -> dict[str, Any]:
    """Declare each spec with a descriptor; returns name -> value (overrides applied)."""
    ranges = ranges or {}
    ro = set(read_only)
    out: dict[str, Any] = {}
    overrides = getattr(node, "_parameter_overrides", {})  # rclpy keeps no public accessor
    for s in specs:
        ov = overrides.get(s.name)
        if isinstance(s.default, float) and ov is not None and ov.type_ == Parameter.Type.INTEGER:
            # `-p velocity:=2` or `velocity: 2` in a params file means 2.0
            overrides[s.name] = Parameter(s.name, Parameter.Type.DOUBLE, float(ov.value))
        r = ranges.get(s.name)
        kwargs: dict[str, Any] = {}
        if r is not None and isinstance(s.default, float):
            kwargs["float_range"] = r
        elif r is not None and isinstance(s.default, int) and not isinstance(s.default, bool):
            kwargs["int_range"] = r
        p = node.declare_parameter(s.name, s.default, descriptor(s.description, read_only=s.name in ro, **kwargs))
        out[s.name] = p.value
    return out


def int_to_double_pre_set(node: Node) -> Callable[[list[Parameter]], list[Parameter]]:
    """A pre-set callback that turns an integer into a double for double parameters
    (so `ros2 param set /wall_follower velocity 2` works like `... velocity 2.0`)."""

    def callback(params: list[Parameter]) -> list[Parameter]:
        out = []
        for p in params:
            if (p.type_ == Parameter.Type.INTEGER and node.has_parameter(p.name)
                    and node.get_parameter(p.name).type_ == Parameter.Type.DOUBLE):
                out.append(Parameter(p.name, Parameter.Type.DOUBLE, float(p.value)))
            else:
                out.append(p)
        return out

    return callback


def stamp_to_sec(stamp: Any) -> float:
    """builtin_interfaces/Time -> seconds [s]."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def scan_ranges(msg: Any) -> np.ndarray:
    """LaserScan.ranges as a new float64 array (read straight from the float32 buffer when possible)."""
    r = msg.ranges
    try:
        return np.frombuffer(r, dtype=np.float32).astype(np.float64)
    except (TypeError, ValueError):
        return np.asarray(list(r), dtype=np.float64)


def odometry_speed(msg: Any) -> float | None:
    """The forward speed [m/s] of an Odometry message (twist.twist.linear.x in the child frame, REP 105), or None
    when it is not a finite number (a broken driver must not become a speed)."""
    try:
        v = float(msg.twist.twist.linear.x)
    except (AttributeError, TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def checked_odometry(msg: Any, logger: Any, warn: Throttle) -> float | None:
    """odometry_speed(msg), with a throttled warning (key "odom") on the node's logger when it is not usable."""
    v = odometry_speed(msg)
    if v is None and warn("odom"):
        logger.warn("odometry without a finite twist.linear.x: ignored")
    return v


def drive_msg(steering: float, speed: float, frame_id: str, stamp: Any | None = None) -> AckermannDriveStamped:
    """An AckermannDriveStamped with the given steering [rad] and speed [m/s]."""
    msg = AckermannDriveStamped()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.drive.steering_angle = float(steering) if math.isfinite(steering) else 0.0
    msg.drive.speed = float(speed) if math.isfinite(speed) else 0.0
    return msg


class Throttle:
    """True at most once per period [s] (steady clock) per key."""

    def __init__(self, period: float) -> None:
        self.period = period
        self._last: dict[str, float] = {}

    def __call__(self, key: str = "") -> bool:
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self.period:
            self._last[key] = now
            return True
        return False


#: how often the main loop looks at the stop flag [s] (the longest wait for a Ctrl-C to take effect)
_STOP_POLL = 0.1

#: the environment variable naming the executor of a node's main loop, its values, and the default
EXECUTOR_ENV = "MPC_WALL_EXECUTOR"
EXECUTORS = ("events", "single", "multi")
DEFAULT_EXECUTOR = "events"


def executor_name(name: str | None = None) -> str:
    """The executor to use: `name`, else $MPC_WALL_EXECUTOR, else DEFAULT_EXECUTOR (ValueError if unknown)."""
    chosen = (name if name is not None else os.environ.get(EXECUTOR_ENV, "")).strip().lower() or DEFAULT_EXECUTOR
    if chosen not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV} must be one of {', '.join(EXECUTORS)}, got {chosen!r}")
    return chosen


def make_executor(name: str | None = None) -> Executor:
    """A new executor (rclpy initialised): see executor_name; "events" without rclpy's EventsExecutor -> "single"."""
    chosen = executor_name(name)
    if chosen == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # pragma: no cover - rclpy before Jazzy
            print(f"warning: {EXECUTOR_ENV}=events: this rclpy has no rclpy.experimental.EventsExecutor; "
                  "using the SingleThreadedExecutor", file=sys.stderr)
            return SingleThreadedExecutor()
        return EventsExecutor()
    if chosen == "multi":
        return MultiThreadedExecutor(num_threads=2)
    return SingleThreadedExecutor()


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """The Jazzy main loop: init, spin, clean shutdown on Ctrl-C / SIGTERM (exit 0, no traceback).

    SIGINT and SIGTERM only set a flag that the loop checks between callbacks: a KeyboardInterrupt raised
    asynchronously can land inside rclpy's own constructors (an executor, a task) and leave them half
    built, which rclpy then reports as an ignored AttributeError at exit.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = None
    try:
        try:
            executor = make_executor()
            node = node_factory()
        except (ValueError, ImportError, ParameterException) as exc:  # bad params file: say why, no traceback
            print(f"error: invalid configuration: {exc}", file=sys.stderr)
            return 1
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=_STOP_POLL)
    except ExternalShutdownException:
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def main_for(node_cls: type) -> Callable[[list[str] | None], None]:
    """A console-script entry point for a node class."""

    def main(args: list[str] | None = None) -> None:
        sys.exit(run(node_cls, args))

    return main
