"""ROS latency benchmark: `python -m benchmarks.bench_ros [--scans N] [--quick]`.

Scan published -> drive received, over loopback Fast DDS, through a real `wall_follower`
process (python -m mpc_wall.nodes.wall_follower; own ROS_DOMAIN_ID, localhost-only discovery).
The benchmark closes the loop itself: each scan comes from sim.env.Simulator on the
inside_corner scenario (straight wall, then a 90 deg corner, 1 m/s), is published, the
answering AckermannDriveStamped (header.stamp = the scan's stamp) is awaited, and the
simulator is stepped with it, at the LiDAR's 40 Hz. Latency = receive time in the
benchmark's subscription callback - time just before publish [ms] (so it includes both
DDS hops, the node's executor and WallFollower.step). Prints median / p99 / max per
controller (mpc, pd) and LiDAR (100-beam MIT simulator scan, 1081-beam Hokuyo UST-10LX).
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
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import LaserScan  # noqa: E402

from mpc_wall.sim.dynamics import CarState  # noqa: E402
from mpc_wall.sim.env import SimConfig, Simulator  # noqa: E402
from mpc_wall.sim.lidar import lidar_preset  # noqa: E402
from mpc_wall.sim.scenarios import make_scenario  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_case(controller: str, lidar_name: str, n_scans: int, warmup: int = 20) -> np.ndarray:
    """Latencies [ms] of n_scans closed-loop scans through a wall_follower process."""
    scenario = make_scenario("inside_corner", velocity=1.0)
    lidar = lidar_preset(lidar_name)
    sim = Simulator(scenario.scene, CarState(*scenario.start), SimConfig(lidar=lidar), lidar)
    args = [sys.executable, "-m", "mpc_wall.nodes.wall_follower", "--ros-args",
            "-p", f"controller:={controller}", "-p", "velocity:=1.0", "-p", "side:=-1",
            "-p", f"desired_distance:={scenario.desired_distance}", "-p", "scan_timeout:=5.0",
            "--log-level", "warn"]
    err = tempfile.TemporaryFile()  # the node's stderr (a pipe nobody reads could block it, and reading one could block us)
    proc = subprocess.Popen(args, cwd=ROOT, env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=err)
    node = rclpy.create_node(f"bench_ros_{controller}_{lidar_name}")
    pub = node.create_publisher(LaserScan, "/scan", qos_profile_sensor_data)
    got: dict[int, tuple[float, AckermannDriveStamped]] = {}
    node.create_subscription(AckermannDriveStamped, "/drive",
                             lambda m: got.setdefault(m.header.stamp.nanosec + 10**9 * m.header.stamp.sec,
                                                      (time.perf_counter(), m)), 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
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
            executor.spin_once(timeout_sec=0.1)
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
                executor.spin_once(timeout_sec=0.005)
            if key not in got:
                raise RuntimeError(f"scan {k} not answered within 1 s")
            t1, drive = got.pop(key)
            if i >= warmup:
                latencies.append(1e3 * (t1 - t0))
            obs = sim.step(drive.drive.steering_angle, drive.drive.speed)
            if obs.collision:
                obs = sim.reset()
            while time.perf_counter() < t_next:
                executor.spin_once(timeout_sec=max(0.0, t_next - time.perf_counter()))
            got.clear()
    finally:
        executor.remove_node(node)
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=400, help="scans per case (after 20 warm-up scans)")
    parser.add_argument("--quick", action="store_true", help="100 scans per case")
    args = parser.parse_args(argv)
    n = 100 if args.quick else args.scans
    rclpy.init()
    rows = []
    try:
        for controller in ("mpc", "pd"):
            for lidar in ("mit_sim", "hokuyo_ust10lx"):
                lat = run_case(controller, lidar, n)
                rows.append((controller, lidar, lat))
    finally:
        rclpy.try_shutdown()
    print(f"\nscan published -> drive received over loopback DDS ({n} scans per case, 40 Hz, ROS_DOMAIN_ID={DOMAIN})")
    print(f"{'controller':<11}{'lidar':<17}{'beams':>6}{'median [ms]':>13}{'p99 [ms]':>10}{'max [ms]':>10}")
    for controller, lidar, lat in rows:
        beams = lidar_preset(lidar).n_beams
        print(f"{controller:<11}{lidar:<17}{beams:>6}{np.median(lat):>13.2f}{np.percentile(lat, 99):>10.2f}"
              f"{lat.max():>10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
