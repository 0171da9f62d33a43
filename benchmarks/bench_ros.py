"""ROS latency benchmark: `python -m benchmarks.bench_ros [--scans N] [--quick] [--executor events,single,multi]`.

Scan published -> drive received, over loopback Fast DDS, through a real `wall_follower`
process (python -m mpc_wall.nodes.wall_follower; own ROS_DOMAIN_ID, localhost-only discovery).
The benchmark closes the loop itself: each scan comes from sim.env.Simulator on the
inside_corner scenario (straight wall, then a 90 deg corner, 1 m/s), is published, the
answering AckermannDriveStamped (header.stamp = the scan's stamp) is awaited, and the
simulator is stepped with it, at the LiDAR's 40 Hz. Latency = receive time in the
benchmark's subscription callback - time just before publish [ms] (so it includes both
DDS hops, the node's executor and WallFollower.step). Prints median / p99 / max per
controller (mpc, pd) and LiDAR (100-beam MIT simulator scan, 1081-beam Hokuyo UST-10LX).

Variants (each a comma list; every combination is one case):
  --executor        the node's executor (MPC_WALL_EXECUTOR of the wall_follower process: events, single, multi;
                    default: all three)
  --bench-executor  the benchmark's own executor (same names; default single, as before the executor option, so
                    the node's executors are compared against the same receiving side)
  --drive-qos       QoS of the benchmark's /drive subscription: reliable (depth 10, as a mux) or best_effort
                    (depth 1: the node's reliable writer then sends best effort, no acknowledgements)
  --controllers, --lidars
"""

from __future__ import annotations

import argparse
import array
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

DOMAIN = 215 + os.getpid() % 18  # 215..232 (valid on Linux), away from the tests' 1..100
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402  (after the domain is set)
from ackermann_msgs.msg import AckermannDriveStamped  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import LaserScan  # noqa: E402

from mpc_wall.nodes.ros_common import EXECUTOR_ENV, EXECUTORS, make_executor  # noqa: E402
from mpc_wall.sim.dynamics import CarState  # noqa: E402
from mpc_wall.sim.env import SimConfig, Simulator  # noqa: E402
from mpc_wall.sim.lidar import lidar_preset  # noqa: E402
from mpc_wall.sim.scenarios import make_scenario  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: QoS of the benchmark's /drive subscription
DRIVE_QOS = {
    "reliable": QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST),
    "best_effort": QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST),
}


def run_case(controller: str, lidar_name: str, n_scans: int, warmup: int = 20, executor: str = "events",
             bench_executor: str = "single", drive_qos: str = "reliable") -> np.ndarray:
    """Latencies [ms] of n_scans closed-loop scans through a wall_follower process spinning `executor`."""
    scenario = make_scenario("inside_corner", velocity=1.0)
    lidar = lidar_preset(lidar_name)
    sim = Simulator(scenario.scene, CarState(*scenario.start), SimConfig(lidar=lidar), lidar)
    args = [sys.executable, "-m", "mpc_wall.nodes.wall_follower", "--ros-args",
            "-p", f"controller:={controller}", "-p", "velocity:=1.0", "-p", "side:=-1",
            "-p", f"desired_distance:={scenario.desired_distance}", "-p", "scan_timeout:=5.0",
            "--log-level", "warn"]
    err = tempfile.TemporaryFile()  # the node's stderr (a pipe nobody reads could block it, and reading one could block us)
    env = dict(os.environ, **{EXECUTOR_ENV: executor})
    proc = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=err)
    node = rclpy.create_node(f"bench_ros_{controller}_{lidar_name}_{executor}")
    pub = node.create_publisher(LaserScan, "/scan", qos_profile_sensor_data)
    got: dict[int, tuple[float, AckermannDriveStamped]] = {}
    node.create_subscription(AckermannDriveStamped, "/drive",
                             lambda m: got.setdefault(m.header.stamp.nanosec + 10**9 * m.header.stamp.sec,
                                                      (time.perf_counter(), m)), DRIVE_QOS[drive_qos])
    spinner = make_executor(bench_executor)
    spinner.add_node(node)
    cfg = sim.lidar_config
    latencies: list[float] = []
    try:
        obs = sim.reset()
        k = 0
        # wait for discovery: repeat the first scan until it is answered
        t_end = time.monotonic() + 30.0
        while time.monotonic() < t_end:
            k += 1
            msg = _scan(obs, cfg, k)
            pub.publish(msg)
            spinner.spin_once(timeout_sec=0.1)
            if got:
                break
        else:
            err.seek(0)
            raise RuntimeError("wall_follower never answered: " + err.read().decode(errors="replace"))
        period = cfg.period
        for i in range(n_scans + warmup):
            t_next = time.perf_counter() + period
            k += 1
            msg = _scan(obs, cfg, k)
            key = msg.header.stamp.nanosec + 10**9 * msg.header.stamp.sec
            t0 = time.perf_counter()
            pub.publish(msg)
            deadline = t0 + 1.0
            while key not in got and time.perf_counter() < deadline:
                spinner.spin_once(timeout_sec=0.005)
            if key not in got:
                raise RuntimeError(f"scan {k} not answered within 1 s ({controller}, {lidar_name}, node executor "
                                   f"{executor})")
            t1, drive = got.pop(key)
            if i >= warmup:
                latencies.append(1e3 * (t1 - t0))
            obs = sim.step(drive.drive.steering_angle, drive.drive.speed)
            if obs.collision:
                obs = sim.reset()
            while time.perf_counter() < t_next:
                spinner.spin_once(timeout_sec=max(0.0, t_next - time.perf_counter()))
            got.clear()
    finally:
        spinner.remove_node(node)
        spinner.shutdown()
        node.destroy_node()
        proc.send_signal(2)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        err.close()
    return np.array(latencies)


def _scan(obs, cfg, k: int) -> LaserScan:
    msg = LaserScan()
    msg.header.stamp.sec = 1000 + k // 1000
    msg.header.stamp.nanosec = (k % 1000) * 1_000_000
    msg.header.frame_id = "laser"
    msg.angle_min, msg.angle_max, msg.angle_increment = cfg.angle_min, cfg.angle_max, cfg.angle_increment
    msg.scan_time = cfg.period
    msg.range_min, msg.range_max = cfg.range_min, cfg.range_max
    msg.ranges = array.array("f", np.asarray(obs.ranges, dtype=np.float32).tobytes())
    return msg


def _choices(text: str, allowed: tuple[str, ...], what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in items if t not in allowed]
    if not items or bad:
        raise argparse.ArgumentTypeError(f"{what}: a comma list of {', '.join(allowed)}, got {text!r}")
    return items


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=400, help="scans per case (after 20 warm-up scans)")
    parser.add_argument("--quick", action="store_true", help="100 scans per case")
    parser.add_argument("--executor", default=",".join(EXECUTORS),
                        type=lambda t: _choices(t, EXECUTORS, "--executor"),
                        help="the node's executors, comma list (default: %(default)s)")
    parser.add_argument("--bench-executor", default="single", type=lambda t: _choices(t, EXECUTORS, "--bench-executor"),
                        help="the benchmark's own executor(s) (default: %(default)s)")
    parser.add_argument("--drive-qos", default="reliable", type=lambda t: _choices(t, tuple(DRIVE_QOS), "--drive-qos"),
                        help="QoS of the benchmark's /drive subscription, comma list (default: %(default)s)")
    parser.add_argument("--controllers", default="mpc,pd", type=lambda t: _choices(t, ("mpc", "pd", "pp"),
                                                                                  "--controllers"))
    parser.add_argument("--lidars", default="mit_sim,hokuyo_ust10lx",
                        type=lambda t: _choices(t, ("mit_sim", "hokuyo_ust10lx"), "--lidars"))
    args = parser.parse_args(argv)
    for name in ("executor", "bench_executor", "drive_qos", "controllers", "lidars"):
        if isinstance(getattr(args, name), str):  # a default string is not passed through `type`
            setattr(args, name, getattr(args, name).split(","))
    n = 100 if args.quick else args.scans
    rclpy.init()
    rows = []
    try:
        for controller in args.controllers:
            for lidar in args.lidars:
                for bench_ex in args.bench_executor:
                    for qos in args.drive_qos:
                        for ex in args.executor:
                            lat = run_case(controller, lidar, n, executor=ex, bench_executor=bench_ex, drive_qos=qos)
                            rows.append((controller, lidar, ex, bench_ex, qos, lat))
                            print(f"{controller} {lidar} node={ex} bench={bench_ex} drive={qos}: median "
                                  f"{np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms", flush=True)
    finally:
        rclpy.try_shutdown()
    print(f"\nscan published -> drive received over loopback DDS ({n} scans per case, 40 Hz, ROS_DOMAIN_ID={DOMAIN})")
    print(f"{'controller':<11}{'lidar':<17}{'beams':>6}  {'node exec':<10}{'bench exec':<11}{'drive QoS':<12}"
          f"{'median [ms]':>12}{'p99 [ms]':>10}{'max [ms]':>10}")
    for controller, lidar, ex, bench_ex, qos, lat in rows:
        beams = lidar_preset(lidar).n_beams
        print(f"{controller:<11}{lidar:<17}{beams:>6}  {ex:<10}{bench_ex:<11}{qos:<12}{np.median(lat):>12.2f}"
              f"{np.percentile(lat, 99):>10.2f}{lat.max():>10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
