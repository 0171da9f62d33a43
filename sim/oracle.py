"""The route oracle: a reference path follower that proves a generated route (sim.generator) drivable.

Pure pursuit on GenWorld.path (rear-axle frame, x forward, y left; L = wheelbase [m]):

* the nearest path vertex is searched in a window around the previous one (a loop's end passes close to
  its start), the goal point lies the lookahead l_d = clip(LOOKAHEAD_MIN + LOOKAHEAD_GAIN v, LOOKAHEAD_MIN,
  LOOKAHEAD_MAX) [m] further along the path (beyond its end: on the extension of the last tangent);
* with the goal at (g_x, g_y) in the car frame, the arc through the car tangent to its heading has
  curvature kappa = 2 g_y / (g_x^2 + g_y^2) [1/m]; the steering is delta = atan(L kappa), clipped;
* speed: v = min(speed, sqrt(LATERAL_ACCEL / kappa_max)), kappa_max the largest path curvature over the
  braking distance plus the lookahead ahead, never below MIN_SPEED [m/s].

The loop is the simulator's (sim.env.Simulator: latency, servo lag and slew, acceleration limits) with the
same `SafetyMonitor` last in the command path as in `sim.env.run_episode` (drive speed 0 while it holds a
stop), so the oracle waits for a person standing in the lane. A run starts on the path at rest
(make_run(random_start=False)) and is finished when the car crosses the finish gate after min_travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.models import VehicleParams, mit_racecar
from mpc_wall.safety import SafetyMonitor
from mpc_wall.sim.dynamics import CarState
from mpc_wall.sim.env import SimConfig, Simulator, _crossed
from mpc_wall.sim.generator import GenWorld, _curvature, _frame, _lane, make_run
from mpc_wall.sim.lidar import LidarConfig

LOOKAHEAD_MIN = 0.6  # [m]
LOOKAHEAD_MAX = 1.0  # [m]
LOOKAHEAD_GAIN = 0.3  # [s] lookahead growth with speed
LATERAL_ACCEL = 1.0  # [m/s^2] curvature speed limit
MIN_SPEED = 0.3  # [m/s] the curvature limit never asks for less
SEARCH_BACK = 1.0  # [m] nearest-point window behind the previous nearest point
SEARCH_AHEAD = 3.0  # [m] ... ahead of it


@dataclass(frozen=True)
class OracleResult:
    """Outcome of one oracle run.

    Attributes:
        finished: crossed the finish gate after min_travel.
        collided: the body touched an obstacle.
        time: simulated time at the end [s] (the finish time when finished).
        min_clearance: smallest body clearance over the run [m].
        end_reason: "finished", "collision" or "timeout".
        stopped_time: time the safety monitor held the car [s].
        travelled: distance driven [m].
    """

    finished: bool
    collided: bool
    time: float
    min_clearance: float
    end_reason: str = ""
    stopped_time: float = 0.0
    travelled: float = 0.0


class PurePursuit:
    """Pure pursuit on a path (module doc); one verb: `command`."""

    def __init__(self, path: np.ndarray, vehicle: VehicleParams, speed: float) -> None:
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"PurePursuit: speed must be > 0, got {speed!r}")
        self.path = np.asarray(path, dtype=float)
        self.vehicle = vehicle
        self.speed = float(speed)
        self.s, self.tangent = _frame(self.path)
        self.kappa = _curvature(self.path, half_window=0.4)
        self.step = float(self.s[-1] / max(len(self.s) - 1, 1))
        self._i: int | None = None

    def _nearest(self, x: float, y: float) -> int:
        if self._i is None:  # first call: the nearest vertex of the path's first fifth
            lo, hi = 0, max(2, len(self.s) // 5)
        else:
            lo = max(0, self._i - int(SEARCH_BACK / self.step))
            hi = min(len(self.s), self._i + int(SEARCH_AHEAD / self.step) + 1)
        d = np.hypot(self.path[lo:hi, 0] - x, self.path[lo:hi, 1] - y)
        self._i = lo + int(np.argmin(d))
        return self._i

    def _point(self, station: float) -> np.ndarray:
        if station <= self.s[-1]:
            return np.array([np.interp(station, self.s, self.path[:, 0]), np.interp(station, self.s, self.path[:, 1])])
        return self.path[-1] + (station - self.s[-1]) * self.tangent[-1]

    def command(self, x: float, y: float, theta: float, v: float) -> tuple[float, float]:
        """(steering [rad], speed [m/s]) for the rear-axle pose (x, y, theta) at speed v [m/s]."""
        veh = self.vehicle
        i = self._nearest(x, y)
        lookahead = min(LOOKAHEAD_MAX, max(LOOKAHEAD_MIN, LOOKAHEAD_MIN + LOOKAHEAD_GAIN * abs(v)))
        goal = self._point(self.s[i] + lookahead)
        c, s = math.cos(theta), math.sin(theta)
        gx = c * (goal[0] - x) + s * (goal[1] - y)
        gy = -s * (goal[0] - x) + c * (goal[1] - y)
        kappa = 2.0 * gy / max(gx * gx + gy * gy, 1e-6)
        delta = max(-veh.max_steering_angle, min(veh.max_steering_angle, math.atan(veh.wheelbase * kappa)))
        preview = self.speed * self.speed / (2.0 * veh.max_decel) + lookahead
        j = min(len(self.s), i + int(preview / self.step) + 1)
        k_max = float(self.kappa[i:j].max()) if j > i else 0.0
        v_cmd = self.speed if k_max <= 1e-9 else min(self.speed, max(MIN_SPEED, math.sqrt(LATERAL_ACCEL / k_max)))
        return delta, v_cmd


def run_oracle(world: GenWorld, speed: float = 1.0, vehicle: VehicleParams | None = None, use_map: bool = False,
               lidar: LidarConfig | None = None) -> OracleResult:
    """Drive world's route with pure pursuit at `speed` [m/s] (slowed by curvature), the SafetyMonitor last in
    the command path, starting on the path at rest; on the rasterised map with use_map."""
    veh = vehicle if vehicle is not None else mit_racecar()
    _, _, _, f, _ = _lane(world, 0.0)
    scen = make_run(world, desired_distance=max(f, 0.05), velocity=speed, vehicle=veh, start_seed=0,
                    use_map=use_map, lidar=lidar, random_start=False)
    sim = Simulator(scen.scene, CarState(*scen.start, speed=scen.start_speed, steering=scen.start_steering),
                    SimConfig(vehicle=veh, seed=0), scen.lidar)
    monitor = SafetyMonitor(veh)
    pursuit = PurePursuit(world.path, veh, speed)
    angles = sim.lidar.angles
    obs = sim.reset()
    min_clear = obs.clearance
    travelled = stopped = 0.0
    end = "timeout"
    n_steps = int(math.ceil(scen.max_time / sim.dt))
    for _ in range(n_steps):
        st = obs.state
        if obs.collision:
            end = "collision"
            break
        delta, v_cmd = pursuit.command(st.x, st.y, st.theta, st.speed)
        verdict = monitor.check(obs.ranges, angles, st.speed, st.t, steering=delta)
        if verdict.stop:
            v_cmd = 0.0
            stopped += sim.dt
        obs = sim.step(delta, v_cmd)
        nxt = obs.state
        travelled += math.hypot(nxt.x - st.x, nxt.y - st.y)
        min_clear = min(min_clear, obs.clearance)
        if travelled >= scen.min_travel and _crossed((st.x, st.y), (nxt.x, nxt.y), scen.finish):
            end = "finished"
            break
    collided = end == "collision" or bool(obs.collision)
    return OracleResult(finished=end == "finished" and not collided, collided=collided, time=float(obs.t),
                        min_clearance=float(min_clear), end_reason="collision" if collided else end,
                        stopped_time=float(stopped), travelled=float(travelled))
