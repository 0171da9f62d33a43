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
    safe = SafetyMonitor.check(obs.ranges, angles, v, t, cmd.steering_angle,       (safety)
                               command_speed=cmd.speed, scan_time=T_scan)
    drive = (safe.drive_steering(cmd.steering_angle), 0 if safe.stop else cmd.speed)   (safety overrides;
                                                                                  a stop may brake on another arc)

Deterministic: all randomness (sensor noise, dropouts) comes from
numpy.random.default_rng(seed). The only non-deterministic numbers are the
measured controller wall-clock latencies.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from mpc_wall import FollowerConfig, WallFollower
from mpc_wall.models import VehicleParams
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.safety import SafetyMonitor
from mpc_wall.sim.collision import Footprint
from mpc_wall.sim.dynamics import Car, CarState, DynamicsConfig
from mpc_wall.sim.faults import FaultConfig, FaultInjector
from mpc_wall.sim.lidar import LIDAR_PRESETS, Lidar, LidarConfig
from mpc_wall.sim.scenarios import Scenario
from mpc_wall.sim.world import Scene, point_segment_distance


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


def _enters(p0: tuple[float, float], p1: tuple[float, float], area: tuple[float, float, float]) -> bool:
    """Does the motion p0 -> p1 [m] come within the end area (x, y, radius) [m]? (A step that only grazes the
    circle counts: a fast car must not skip a small area between two scans.)"""
    d = point_segment_distance(np.array([[area[0], area[1]]]), np.array([[p0[0], p0[1], p1[0], p1[1]]]))
    return bool(d[0, 0] <= area[2])


def _crossed_many(x: np.ndarray, y: np.ndarray, gate: np.ndarray) -> np.ndarray:
    """`_crossed` for every motion (x[k], y[k]) -> (x[k+1], y[k+1]) at once (the same arithmetic), shape (n-1,)."""
    ax, ay, bx, by = (float(v) for v in gate)
    dx, dy = x[1:] - x[:-1], y[1:] - y[:-1]
    ex, ey = bx - ax, by - ay
    den = dx * ey - dy * ex
    qx, qy = ax - x[:-1], ay - y[:-1]
    ok = np.abs(den) >= 1e-15
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (qx * ey - qy * ex) / den
        u = (qx * dy - qy * dx) / den
    return ok & (s >= 0.0) & (s <= 1.0) & (u >= 0.0) & (u <= 1.0)


def true_wall_distances(scenario: Scenario, lx: np.ndarray, ly: np.ndarray, true_ranges: np.ndarray,
                        angles: np.ndarray) -> np.ndarray:
    """`true_wall_distance` for a whole run at once: LiDAR positions (n,), noise-free scans (n, k) of the beams at
    `angles` (k,) (for occupancy maps these must include every beam on the followed side). Same values."""
    lx = np.asarray(lx, dtype=float)
    if scenario.followed_wall is not None:
        pts = np.column_stack([lx, np.asarray(ly, dtype=float)])
        if pts.shape[0] == 0:
            return np.zeros(0)
        return point_segment_distance(pts, scenario.followed_wall.segments).min(axis=1)
    r = np.asarray(true_ranges, dtype=float).reshape(lx.shape[0], -1)
    side = (angles * scenario.side > 0.0)[None, :] & np.isfinite(r)
    out = np.where(side, r, math.inf).min(axis=1, initial=math.inf)
    out[~side.any(axis=1)] = math.nan
    return out


def grader_distances(true_ranges: np.ndarray, angles: np.ndarray, side: int) -> np.ndarray:
    """`grader_distance` of every scan (rows of true_ranges (n, k), beams at angles (k,)) at once.

    Equal to the per-scan function up to the order of the summation (a few ulp)."""
    r = np.asarray(true_ranges, dtype=float)
    ok = np.isfinite(r)
    rz = np.where(ok, r, 0.0)
    x = rz * np.cos(angles)
    y = rz * np.sin(angles)
    sel = ok & (x > 0.0) & (x < 1.5) & (y * side > 0.0)
    cnt = np.count_nonzero(sel, axis=1)
    tot = np.where(sel, np.abs(y), 0.0).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(cnt > 0, tot / np.maximum(cnt, 1), math.nan)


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
    contact_speed: float = math.nan  # speed [m/s] over the step of the first contact (the faster end; nan: none)
    travelled: float = 0.0
    end_reason: str = ""
    angle_min: float = 0.0
    angle_increment: float = 0.0
    faults: dict = field(default_factory=dict)

    def finish(self) -> RunLog:
        for name in ("t", "x", "y", "theta", "speed", "steering", "cmd_steering", "cmd_speed", "drive_speed",
                     "safety_stop", "est_error", "true_distance", "grader_distance", "clearance", "latency",
                     "solve_time"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        self.safety_stop = self.safety_stop.astype(bool)
        return self


#: the MPC's wall-clock cap per solve in the simulator [s] (OSQP's; PIQP, the default solver, has none: its
#: iteration cap bounds a solve). The simulator is not real time: with the car's 10 ms cap a loaded machine would
#: change OSQP's results from run to run. max_iter still bounds every solve, and the controller latency is
#: measured and reported.
SIM_SOLVER_TIME_LIMIT = 1.0

#: [m] run_episode(max_standstill=...): the car counts as standing while it stays this close to one point
STANDSTILL_RADIUS = 0.05


def follower_config(scenario: Scenario, controller: str, vehicle: VehicleParams, **overrides) -> FollowerConfig:
    """The follower a scenario runs: its side, speed and distance; reproducible solver bounds."""
    if "mpc" not in overrides:
        overrides["mpc"] = MPCConfig(time_limit=SIM_SOLVER_TIME_LIMIT)
    return FollowerConfig(side=scenario.side, velocity=scenario.velocity, desired_distance=scenario.desired_distance,
                          controller=controller, vehicle=vehicle, **overrides)


@dataclass(frozen=True)
class RunSettings:
    """How a run is simulated beyond its scenario (`mpc-wall sim` / `compare`: --vehicle, --plant, --realtime).

    The defaults are the suite's: the MIT racecar, the kinematic plant, the MPC's cap per solve lifted to
    SIM_SOLVER_TIME_LIMIT (deterministic results).

    Attributes:
        vehicle: vehicle preset name (models.params.PRESETS: "mit_racecar", "f1tenth"); the simulated car and the
            follower's model alike.
        plant: "kinematic" or "single_track" (sim.dynamics.PLANTS).
        realtime: the MPC keeps its real wall-clock cap per solve (MPCConfig().time_limit [s], OSQP's) instead of
            SIM_SOLVER_TIME_LIMIT: what the car does, but OSQP's results then depend on the machine's load (PIQP,
            the default solver, has no wall-clock cap).
    """

    vehicle: str = "mit_racecar"
    plant: str = "kinematic"
    realtime: bool = False

    def __post_init__(self) -> None:
        from mpc_wall.models.params import PRESETS
        from mpc_wall.sim.dynamics import PLANTS

        if self.vehicle not in PRESETS:
            raise ValueError(f"RunSettings.vehicle must be one of {sorted(PRESETS)}, got {self.vehicle!r}")
        if self.plant not in PLANTS:
            raise ValueError(f"RunSettings.plant must be one of {PLANTS}, got {self.plant!r}")
        if not isinstance(self.realtime, bool):
            raise ValueError(f"RunSettings.realtime must be a bool, got {self.realtime!r}")

    def vehicle_params(self) -> VehicleParams:
        from mpc_wall.models.params import preset

        return preset(self.vehicle)

    def sim_config(self, seed: int = 0, keep_scans: bool = False) -> SimConfig:
        """The simulator settings (the scenario's LiDAR) with this vehicle and plant."""
        return SimConfig(dynamics=DynamicsConfig(plant=self.plant), vehicle=self.vehicle_params(), seed=seed,
                         keep_scans=keep_scans)

    def follower_config(self, scenario: Scenario, controller: str) -> FollowerConfig:
        """The follower of `scenario` with this vehicle and the solver cap of `realtime`."""
        mpc = MPCConfig() if self.realtime else MPCConfig(time_limit=SIM_SOLVER_TIME_LIMIT)
        return follower_config(scenario, controller, self.vehicle_params(), mpc=mpc)


def start_clearance(scenario: Scenario, vehicle: VehicleParams) -> float:
    """Body -> nearest obstacle at the scenario's start pose and t = 0 [m] (<= 0: the car starts in a wall)."""
    return Footprint(vehicle).clearance(np.asarray(scenario.start, dtype=float), scenario.scene, 0.0)


def run_episode(scenario: Scenario, controller: str = "pd", config: SimConfig | None = None,
                follower: WallFollower | None = None, max_time: float | None = None,
                faults: FaultConfig | None = None, measured_speed: bool = True,
                max_standstill: float | None = None) -> RunLog:
    """Run one scenario closed loop with the given controller ("pd" or "mpc").

    measured_speed: the follower gets the plant's speed (as the ROS node does from odometry); False runs it
    without (`speed=None`: what a user of the bare library API gets). The safety check always gets it.

    max_standstill [s] (None = never): end the run early (end_reason "standstill") once the rear axle has stayed
    within STANDSTILL_RADIUS of one point for that long: a car held or stalled that long will not finish, and
    simulating it to the time limit only costs time (sim.generalise; choose it longer than any person stands).

    faults (sim.faults.FaultConfig; None = none, the nominal loop): corrupted or lost scans go to the follower
    and to the safety check alike (the safety check stays last in the command path), forced solver failures,
    extra scan latency / jitter, a slower steering servo; log.faults counts what was injected.

    The run ends on a collision (cfg.stop_on_collision), at the finish gate, on entering the end area
    (scenario.finish_area: the rear axle moves from outside the circle to inside it, after min_travel) or at
    the time limit.

    The ground-truth metrics (true wall distance, grader distance, gate times) are computed
    after the loop from the logged poses and noise-free scans, vectorised over the run."""
    cfg = config if config is not None else SimConfig(seed=scenario.seed)
    veh = cfg.vehicle
    if follower is None:
        follower = WallFollower(follower_config(scenario, controller, veh))
    monitor = SafetyMonitor(veh, follower.config.safety)
    start = CarState(*scenario.start, speed=min(scenario.start_speed, veh.max_speed),
                     steering=max(-veh.max_steering_angle, min(veh.max_steering_angle, scenario.start_steering)))
    monitor.set_wheels(start.steering)  # the car is handed over with its wheels there (the commands that put them
    # there went through the motors' command stream the safety node watches)
    sim = Simulator(scenario.scene, start, cfg, scenario.lidar)
    lid = sim.lidar_config
    angles = sim.lidar.angles
    angle_min, angle_inc, range_min, range_max = lid.angle_min, lid.angle_increment, lid.range_min, lid.range_max
    log = RunLog(scenario.name, controller, sim.dt, angle_min=angle_min, angle_increment=angle_inc)
    n_gates = scenario.gates.shape[0]
    finish = np.asarray(scenario.finish, dtype=float) if scenario.finish is not None else None
    area = scenario.finish_area  # (x, y, radius) [m]: finished when the rear axle enters the circle
    t_end = scenario.max_time if max_time is None else max_time
    inj = FaultInjector(faults, lid, veh, follower, sim) if faults is not None else None
    obs = sim.reset()
    n_steps = int(math.ceil(t_end / sim.dt))
    # beams the ground truth needs: the followed side (true_wall_distance on maps, the grader)
    side_cols = np.flatnonzero((angles * scenario.side > 0.0) | (np.sin(angles) * scenario.side > 0.0))
    side_angles = angles[side_cols]
    side_ranges = np.empty((n_steps, side_cols.shape[0]))
    lxs: list[float] = []
    lys: list[float] = []
    path_x = [obs.state.x]     # positions after each step (gates)
    path_y = [obs.state.y]
    path_t = [obs.t]
    px, py = obs.state.x, obs.state.y
    in_area = area is not None and math.hypot(px - area[0], py - area[1]) <= area[2]
    still_x, still_y, still_t = px, py, obs.t  # where and since when the car has stood (max_standstill)
    end = "timeout"
    perf = time.perf_counter
    for k in range(n_steps):
        st = obs.state
        t = st.t
        ranges = obs.ranges if inj is None else inj.deliver(obs.ranges, t)
        if ranges is None:  # scan lost: nothing reaches the follower or the safety check
            cmd, verdict, hold = inj.no_scan(t)
            latency = 0.0
        else:
            hold = False
            w0 = perf()
            cmd = follower.step(ranges, angle_min, angle_inc, t, range_min=range_min, range_max=range_max,
                                speed=st.speed if measured_speed else None)
            latency = perf() - w0
            verdict = monitor.check(ranges, angles, st.speed, t, steering=cmd.steering_angle,
                                    command_speed=cmd.speed, scan_time=lid.period, steering_sent=False)
        drive_speed = 0.0 if verdict.stop else cmd.speed
        drive_steering = verdict.drive_steering(cmd.steering_angle)  # a stop may brake on another arc
        applied = getattr(follower, "applied", None)  # (test doubles of the follower may not have it)
        if applied is not None and ranges is not None:
            applied(drive_speed, drive_steering)  # the drive got the safety-checked command: the estimates must know
        lx, ly = sim.lidar.origin((st.x, st.y, st.theta))
        lxs.append(lx)
        lys.append(ly)
        side_ranges[k] = obs.true_ranges[side_cols]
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
        log.clearance.append(obs.clearance)
        log.latency.append(latency)
        log.solve_time.append(cmd.solve_time)
        if cfg.keep_scans:
            log.scans.append(obs.ranges if ranges is None else ranges)
        if obs.collision:
            if not log.collided:
                # the faster end of the step that made the contact (a car braking into something ends it slow)
                log.contact_speed = float(max(abs(st.speed), abs(log.speed[-2]) if len(log.speed) > 1 else 0.0))
            log.collided = True
            if cfg.stop_on_collision:
                end = "collision"
                break
        if inj is not None:
            inj.commanded(t, drive_steering, drive_speed, hold)
        obs = sim.step(None, None) if hold else sim.step(drive_steering, drive_speed)
        x, y = obs.state.x, obs.state.y
        log.travelled += float(np.hypot(x - px, y - py))
        path_x.append(x)
        path_y.append(y)
        path_t.append(obs.t)
        if finish is not None and log.travelled >= scenario.min_travel and _crossed((px, py), (x, y), finish):
            log.finished_at = obs.t
            end = "finished"
            break
        if area is not None:
            was_in, in_area = in_area, math.hypot(x - area[0], y - area[1]) <= area[2]
            if not was_in and log.travelled >= scenario.min_travel and _enters((px, py), (x, y), area):
                log.finished_at = obs.t
                end = "finished"
                break
        if max_standstill is not None:
            if math.hypot(x - still_x, y - still_y) > STANDSTILL_RADIUS:
                still_x, still_y, still_t = x, y, obs.t
            elif obs.t - still_t >= max_standstill:
                end = "standstill"
                break
        px, py = x, y
    n = len(log.t)
    log.true_distance = true_wall_distances(scenario, np.array(lxs), np.array(lys), side_ranges[:n], side_angles)
    log.grader_distance = grader_distances(side_ranges[:n], side_angles, scenario.side)
    log.gate_times = [math.nan] * n_gates
    if n_gates and len(path_x) > 1:
        ax, ay = np.array(path_x), np.array(path_y)
        for g in range(n_gates):
            hits = np.flatnonzero(_crossed_many(ax, ay, scenario.gates[g]))
            if hits.size:
                log.gate_times[g] = path_t[hits[0] + 1]
    log.end_reason = end
    if inj is not None:
        log.faults = inj.summary()
    return log.finish()
