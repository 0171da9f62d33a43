"""The environment loop: world + LiDAR + car + collision, and the closed loop.

`Simulator.step(steering, speed) -> Observation` is the plant: the command is
issued at time t, the car advances one LiDAR period dt = 1 / lidar.rate [s]
(sim.dynamics: latency, steering lag and slew, acceleration limits, exact arcs),
then the LiDAR scans the world at the new pose (sim.lidar) and the footprint is
checked against the world (sim.collision).

`run_episode(scenario, controller)` closes the loop with the same blocks the ROS
nodes use, in the mux's priority order:

    obs  = sim.step(drive)
    cmd  = WallFollower.step(obs.ranges, angle_min, angle_increment, t, speed=v)   (autonomy)
    safe = SafetyMonitor.check(obs.ranges, angles, v, t, cmd.steering_angle)       (safety)
    drive = (cmd.steering_angle, 0 if safe.stop else cmd.speed)                    (safety overrides)

Deterministic: all randomness (sensor noise, dropouts) comes from
numpy.random.default_rng(seed). The only non-deterministic numbers are the
measured controller wall-clock latencies.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from models import VehicleParams
from mpc_wall import FollowerConfig, WallFollower
from safety import SafetyMonitor
from sim.collision import Footprint
from sim.dynamics import Car, CarState, DynamicsConfig
from sim.lidar import LIDAR_PRESETS, Lidar, LidarConfig
from sim.scenarios import Scenario
from sim.world import Scene, point_segment_distance


@dataclass(frozen=True)
class SimConfig:
    """Simulator settings.

    Attributes:
        lidar: sensor; None = the scenario's.
        dynamics: actuator model.
        vehicle: car geometry and limits (the follower uses the same).
        seed: random seed (noise, dropouts).
        stop_on_collision: end the episode at the first contact.
        keep_scans: store every scan in the log (for recording).
    """

    lidar: LidarConfig | None = None
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    seed: int = 0
    stop_on_collision: bool = True
    keep_scans: bool = False

    def __post_init__(self) -> None:
        if self.lidar is not None and not isinstance(self.lidar, LidarConfig):
            raise ValueError("SimConfig.lidar must be a LidarConfig or None")
        if not isinstance(self.dynamics, DynamicsConfig):
            raise ValueError("SimConfig.dynamics must be a DynamicsConfig")
        if not isinstance(self.vehicle, VehicleParams):
            raise ValueError("SimConfig.vehicle must be a VehicleParams")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"SimConfig.seed must be an int, got {self.seed!r}")


@dataclass(frozen=True)
class Observation:
    """What the simulator returns each step.

    Attributes:
        t: time of the scan [s].
        ranges: measured ranges [m] (noise, inf = no return, NaN/inf dropouts).
        true_ranges: noise-free ranges [m].
        angle_min, angle_increment: beam geometry [rad].
        state: ground-truth car state.
        clearance: body -> nearest obstacle [m] (0 = contact).
        collision: the body touches an obstacle.
    """

    t: float
    ranges: np.ndarray
    true_ranges: np.ndarray
    angle_min: float
    angle_increment: float
    state: CarState
    clearance: float
    collision: bool


class Simulator:
    """World + LiDAR + car (one verb: `step`)."""

    def __init__(self, scene: Scene, start: CarState, config: SimConfig | None = None,
                 lidar: LidarConfig | None = None) -> None:
        self.scene = scene
        self.config = config if config is not None else SimConfig()
        veh = self.config.vehicle
        self.lidar_config = self.config.lidar or lidar or LIDAR_PRESETS["mit_sim"]
        self.lidar = Lidar(self.lidar_config, veh.lidar_x, veh.lidar_y)
        self.car = Car(veh, self.config.dynamics, start)
        self.footprint = Footprint(veh)
        self.dt = self.lidar_config.period
        self._start = start
        self.rng = np.random.default_rng(self.config.seed)

    def reset(self) -> Observation:
        self.car.reset(self._start)
        self.rng = np.random.default_rng(self.config.seed)
        return self._observe()

    def _observe(self) -> Observation:
        st = self.car.state
        pose = st.pose
        true = self.lidar.true_ranges(pose, self.scene, st.t)
        meas = self.lidar.measure(true, self.rng)
        clear = self.footprint.clearance(pose, self.scene, st.t)
        return Observation(st.t, meas, true, self.lidar_config.angle_min, self.lidar_config.angle_increment, st,
                           clear, clear <= 0.0)

    def step(self, steering: float | None, speed: float | None) -> Observation:
        """Issue (steering [rad], speed [m/s]) now, advance one LiDAR period, scan."""
        self.car.step(steering, speed, self.dt)
        return self._observe()


# -- ground truth -------------------------------------------------------------------
def true_wall_distance(scenario: Scenario, lidar_xy: tuple[float, float], true_ranges: np.ndarray,
                       angles: np.ndarray) -> float:
    """Ground-truth LiDAR -> followed wall distance [m] from the world geometry.

    With scenario.followed_wall: the distance to its nearest segment. Otherwise
    (occupancy maps) the nearest obstacle in the followed half-plane, the minimum
    of the noise-free ranges of the beams on that side (exact ray casts; with
    100 beams over 4.71 rad it under-reads the perpendicular distance by < 0.03 %)."""
    ox, oy = lidar_xy
    if scenario.followed_wall is not None:
        return float(point_segment_distance(np.array([[ox, oy]]), scenario.followed_wall.segments).min())
    side = (angles * scenario.side > 0.0) & np.isfinite(true_ranges)
    return float(np.min(true_ranges[side])) if side.any() else math.nan


def grader_distance(true_ranges: np.ndarray, angles: np.ndarray, side: int) -> float:
    """MIT RSS grader: mean |y| of followed-side points with 0 < x < 1.5 m (laser frame) [m]."""
    ok = np.isfinite(true_ranges)
    r, a = true_ranges[ok], angles[ok]
    x = r * np.cos(a)
    y = r * np.sin(a)
    sel = (x > 0.0) & (x < 1.5) & (y * side > 0.0)
    return float(np.mean(np.abs(y[sel]))) if sel.any() else math.nan


def _crossed(p0: np.ndarray, p1: np.ndarray, gate: np.ndarray) -> bool:
    """Does the motion p0 -> p1 cross the gate segment?"""
    ax, ay, bx, by = gate
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    ex, ey = bx - ax, by - ay
    den = dx * ey - dy * ex
    if abs(den) < 1e-15:
        return False
    qx, qy = ax - p0[0], ay - p0[1]
    s = (qx * ey - qy * ex) / den
    u = (qx * dy - qy * dx) / den
    return 0.0 <= s <= 1.0 and 0.0 <= u <= 1.0


# -- closed loop --------------------------------------------------------------------
@dataclass
class RunLog:
    """Everything a closed-loop run produced, one row per scan (arrays after `finish`)."""

    scenario: str
    controller: str
    dt: float
    t: list = field(default_factory=list)
    x: list = field(default_factory=list)
    y: list = field(default_factory=list)
    theta: list = field(default_factory=list)
    speed: list = field(default_factory=list)
    steering: list = field(default_factory=list)
    cmd_steering: list = field(default_factory=list)
    cmd_speed: list = field(default_factory=list)
    drive_speed: list = field(default_factory=list)
    source: list = field(default_factory=list)
    safety_stop: list = field(default_factory=list)
    safety_reason: list = field(default_factory=list)
    est_error: list = field(default_factory=list)
    true_distance: list = field(default_factory=list)
    grader_distance: list = field(default_factory=list)
    clearance: list = field(default_factory=list)
    latency: list = field(default_factory=list)
    solve_time: list = field(default_factory=list)
    scans: list = field(default_factory=list)
    gate_times: list = field(default_factory=list)
    finished_at: float = math.nan
    collided: bool = False
    travelled: float = 0.0
    end_reason: str = ""
    angle_min: float = 0.0
    angle_increment: float = 0.0

    def finish(self) -> RunLog:
        for name in ("t", "x", "y", "theta", "speed", "steering", "cmd_steering", "cmd_speed", "drive_speed",
                     "safety_stop", "est_error", "true_distance", "grader_distance", "clearance", "latency",
                     "solve_time"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        self.safety_stop = self.safety_stop.astype(bool)
        return self


def follower_config(scenario: Scenario, controller: str, vehicle: VehicleParams, **overrides) -> FollowerConfig:
    return FollowerConfig(side=scenario.side, velocity=scenario.velocity, desired_distance=scenario.desired_distance,
                          controller=controller, vehicle=vehicle, **overrides)


def run_episode(scenario: Scenario, controller: str = "pd", config: SimConfig | None = None,
                follower: WallFollower | None = None, max_time: float | None = None) -> RunLog:
    """Run one scenario closed loop with the given controller ("pd" or "mpc")."""
    cfg = config if config is not None else SimConfig(seed=scenario.seed)
    veh = cfg.vehicle
    if follower is None:
        follower = WallFollower(follower_config(scenario, controller, veh))
    monitor = SafetyMonitor(veh, follower.config.safety)
    sim = Simulator(scenario.scene, CarState(*scenario.start, speed=0.0), cfg, scenario.lidar)
    lid = sim.lidar_config
    angles = sim.lidar.angles
    log = RunLog(scenario.name, controller, sim.dt, angle_min=lid.angle_min, angle_increment=lid.angle_increment)
    gates_done = [False] * scenario.gates.shape[0]
    log.gate_times = [math.nan] * scenario.gates.shape[0]
    finish = np.asarray(scenario.finish, dtype=float) if scenario.finish is not None else None
    t_end = scenario.max_time if max_time is None else max_time
    obs = sim.reset()
    prev_xy = np.array([obs.state.x, obs.state.y])
    n_steps = int(math.ceil(t_end / sim.dt))
    end = "timeout"
    for _ in range(n_steps):
        st = obs.state
        t = st.t
        w0 = time.perf_counter()
        cmd = follower.step(obs.ranges, lid.angle_min, lid.angle_increment, t, range_min=lid.range_min,
                            range_max=lid.range_max, speed=st.speed)
        latency = time.perf_counter() - w0
        verdict = monitor.check(obs.ranges, angles, st.speed, t, steering=cmd.steering_angle)
        drive_speed = 0.0 if verdict.stop else cmd.speed
        lx, ly = sim.lidar.origin(st.pose)
        log.t.append(t)
        log.x.append(st.x)
        log.y.append(st.y)
        log.theta.append(st.theta)
        log.speed.append(st.speed)
        log.steering.append(st.steering)
        log.cmd_steering.append(cmd.steering_angle)
        log.cmd_speed.append(cmd.speed)
        log.drive_speed.append(drive_speed)
        log.source.append(cmd.source)
        log.safety_stop.append(verdict.stop)
        log.safety_reason.append(verdict.reason)
        log.est_error.append(cmd.distance_error)
        log.true_distance.append(true_wall_distance(scenario, (lx, ly), obs.true_ranges, angles))
        log.grader_distance.append(grader_distance(obs.true_ranges, angles, scenario.side))
        log.clearance.append(obs.clearance)
        log.latency.append(latency)
        log.solve_time.append(cmd.solve_time)
        if cfg.keep_scans:
            log.scans.append(obs.ranges)
        if obs.collision:
            log.collided = True
            if cfg.stop_on_collision:
                end = "collision"
                break
        obs = sim.step(cmd.steering_angle, drive_speed)
        xy = np.array([obs.state.x, obs.state.y])
        log.travelled += float(np.hypot(*(xy - prev_xy)))
        for k, done in enumerate(gates_done):
            if not done and _crossed(prev_xy, xy, scenario.gates[k]):
                gates_done[k] = True
                log.gate_times[k] = obs.t
        if finish is not None and log.travelled >= scenario.min_travel and _crossed(prev_xy, xy, finish):
            log.finished_at = obs.t
            end = "finished"
            prev_xy = xy
            break
        prev_xy = xy
    log.end_reason = end
    return log.finish()
