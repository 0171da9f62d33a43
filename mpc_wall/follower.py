"""The library API: `WallFollower.step(scan fields) -> DriveCommand`.

Per scan:
  1. parse and validate the scan (models.lidar); unusable -> speed 0
     ("invalid_scan" for malformed fields, "no_returns" when no beam is valid);
  2. perceive: the followed side wall and the wall ahead (mpc_wall.perception),
     with the previous scan's wall, moved by the car's motion since, as the prior
     of the side fit (wall tracking past recesses);
  3. choose the law: the configured controller ("pd", "mpc" or "pp") on a valid wall,
     the seed's front turn for the PD when a point is close ahead, wall seeking
     ("no_wall") when the followed side has no trustworthy wall. "pp" is pure pursuit
     (mpc_wall.pursuit) on the reference path at the desired distance from the wall
     (mpc_wall.reference), source "pp"; without a valid path it runs the seed's law
     (seek "no_wall", "front_turn", or its PD on the fitted wall, reported "pp_no_path");
  4. supervise: a car whose law (any but seeking) has got nowhere for FREE_ARC_WAIT takes the nearest free arc
     at a walking pace, source "free_arc"; with no forward arc free at a walking pace it first backs up, source
     "reverse", as far as its memory of what the LiDAR no longer sees allows
     (mpc_wall.controllers.wait_for_arc: one state, whichever law answers; safety.rear).
`step` never raises on scan content, and the command is always finite and within
the steering limit and 0 <= speed <= configured velocity, but for "reverse": -min(REVERSE_SPEED, velocity) <=
speed < 0.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import replace

import numpy as np

from mpc_wall.command import SOURCES, DriveCommand, Percept  # noqa: F401 - re-exported (public API)
from mpc_wall.config import FollowerConfig
from mpc_wall.controllers import ArcWait, bounded, clip_steering, seed_law, wait_for_arc
from mpc_wall.models.bicycle import arc_step
from mpc_wall.models.drive import DriveQueue
from mpc_wall.models.lidar import ScanError, beam_angles, parse_scan, sensor_limits
from mpc_wall.perception import WallEstimate, detect_front_wall, fit_side_wall
from mpc_wall.pursuit import pursue
from mpc_wall.reference import reference_path
from mpc_wall.safety.movers import MovingObjects
from mpc_wall.safety.rear import RearMemory

#: [s] the scan period assumed by the speed estimate when the stamps do not give one (a 40 Hz LiDAR)
NOMINAL_SCAN_PERIOD = 0.025
#: [s] the longest gap the speed estimate integrates over at once (after a longer one it has caught up anyway)
SPEED_DT_MAX = 0.5


#: the controllers with a QP law object (built once per configuration)
_QP_LAWS = ("mpc",)


def _build_law(config: FollowerConfig, backend: object | None):
    """The QP law of a configuration: the corridor MPC (mpc_wall.corridor_mpc) for "mpc"."""
    from mpc_wall.corridor_mpc import CorridorMPC

    return CorridorMPC(config, backend=backend)  # type: ignore[arg-type]


class WallFollower:
    """Follow a wall from LiDAR scans (one verb: `step`)."""

    def __init__(self, config: FollowerConfig, *, mpc_backend: object | None = None) -> None:
        """Build the follower (and, for controller="mpc", its QP, once).

        mpc_backend: a QP backend (mpc_wall.qp.QPBackend) instead of MPCConfig.solver's, e.g. one that injects
            failures.
        """
        if not isinstance(config, FollowerConfig):
            raise ValueError("WallFollower needs a FollowerConfig")
        self.config = config
        self._mpc = None
        self._backend = mpc_backend
        if config.controller in _QP_LAWS:
            self._mpc = _build_law(config, mpc_backend)  # the MPC is built once, here
        elif mpc_backend is not None:
            raise ValueError(f"WallFollower: mpc_backend given but controller is not one of {_QP_LAWS}")
        self._last_steering = 0.0
        self._arc_wait = ArcWait()  # the supervisor's wait for an obstacle (every law's answer)
        self._rear = RearMemory(config.vehicle)  # what the LiDAR no longer sees behind the car (the back-up)
        self._movers = MovingObjects()  # the velocities of moving objects (the corridor MPC predicts them)
        self._prev_wall: WallEstimate | None = None
        self._prev_stamp = math.nan
        self._v_est = 0.0          # speed estimate [m/s], signed (backwards < 0); a car starts at rest
        self._speed_measured = False  # whether the last step's speed was measured (odometry) or estimated
        self._v_cmd = 0.0          # the last commanded (or applied) speed [m/s], signed
        self._drive = DriveQueue(config.mpc.delay)  # the commands issued, acting MPCConfig.delay later
        self._speed_stamp = math.nan

    @property
    def speed_estimate(self) -> float:
        """The car's speed [m/s] at the last step, signed (backing up < 0): the measured one when given, else the
        estimate (see `step`). The laws plan from its magnitude."""
        return self._v_est

    def applied(self, speed: float, steering: float | None = None) -> None:
        """Tell the follower the speed [m/s] the drive was actually given after its command (a safety stop, a mux
        or teleop may have overridden it). Without odometry the speed estimate follows this, not the follower's own
        command, as given at the last scan's stamp (it acts MPCConfig.delay after it). A reverse (negative) speed
        counts as such (the supervisor's back-up, or teleop backing the car
        up: the memory behind the car moves with it; the laws plan from the estimate's magnitude); a value that is
        not a finite number is ignored. steering [rad] (optional): the angle the drive was given (a safety stop
        may brake on another arc than the command's: SafetyVerdict.brake_steering); the dead reckoning, the memory
        behind the car and the "wheels now" of the PD, the pure pursuit and the seed-law fallbacks follow it
        (clipped to the limit; not a finite number: ignored); the corridor MPC plans from its own steering memory."""
        try:
            v = float(speed)
        except (TypeError, ValueError):
            v = math.nan
        if math.isfinite(v) and not isinstance(speed, bool):
            vmax = self.config.vehicle.max_speed
            self._v_cmd = min(max(v, -vmax), vmax)
        if steering is None or isinstance(steering, bool):
            return
        try:
            delta = float(steering)
        except (TypeError, ValueError):
            return
        if math.isfinite(delta):
            self._last_steering = clip_steering(delta, self.config.vehicle.max_steering_angle)

    def inherit_speed(self, other: WallFollower) -> None:
        """Take over another follower's speed estimate (a follower rebuilt for new parameters while the car moves
        must not believe it is at rest)."""
        self._v_est, self._v_cmd, self._speed_stamp = other._v_est, other._v_cmd, other._speed_stamp
        self._drive.copy_from(other._drive)

    def reconfigure(self, config: FollowerConfig) -> None:
        """Take new settings without dropping what the follower tracks: the speed estimate, the previous wall
        (the prior of the next fit), the last steering and, when the configuration is the same, the law itself
        with its warm start. Any change of a QP law's configuration builds it anew, once, here, with the same
        solver backend (`mpc_backend`); it takes over what it can of the old one (`inherit`: the steering and
        command state, and the plan when the horizon is the same). Raises ValueError for anything that is not a
        FollowerConfig (nothing changes then)."""
        if not isinstance(config, FollowerConfig):
            raise ValueError("WallFollower.reconfigure needs a FollowerConfig")
        old = self.config
        law = self._mpc
        if config.controller in _QP_LAWS and (law is None or config != old):
            # a QP law reads nearly every setting (vehicle, safety, reference, pursuit, weights ...): any change
            # builds it anew, with the same solver backend
            law = _build_law(config, self._backend)
            inherit = getattr(law, "inherit", None)
            if inherit is not None and self._mpc is not None:
                inherit(self._mpc)
        if config.controller not in _QP_LAWS:
            law = None
        if config.vehicle != old.vehicle:
            self._rear = RearMemory(config.vehicle)  # its geometry (LiDAR position, overhangs) changed: start afresh
            self._movers.reset()  # its stored scans are in the old LiDAR position's frame
        if config.mpc.delay != old.mpc.delay:
            # the commands queued keep their times to act (a later one due first, after a lowered delay, supersedes
            # them: models.drive.DriveQueue); the last step's command is queued at the next scan, with the new delay
            drive = DriveQueue(config.mpc.delay)
            drive.copy_from(self._drive)
            self._drive = drive
        self.config = config
        self._mpc = law

    def reset(self) -> None:
        """Forget the controller's memory (warm starts, fallback counters, the speed estimate)."""
        self._last_steering = 0.0
        self._arc_wait.clear()
        self._rear.clear()
        self._movers.reset()
        self._prev_wall = None
        self._prev_stamp = math.nan
        self._v_est = 0.0
        self._v_cmd = 0.0
        self._drive.reset()
        self._speed_stamp = math.nan
        if self._mpc is not None:
            self._mpc.reset()

    def step(
        self,
        ranges: object,
        angle_min: float,
        angle_increment: float,
        stamp: float = 0.0,
        *,
        angle_max: float | None = None,
        range_min: float = 0.0,
        range_max: float | None = None,
        speed: float | None = None,
    ) -> DriveCommand:
        """Answer one scan with a drive command.

        Args:
            ranges: beam ranges [m] (any length; NaN/inf/<=0 are dropouts).
            angle_min: angle of the first beam [rad].
            angle_increment: angle between beams [rad] (may be negative).
            stamp: scan time [s].
            angle_max: optional, checked for consistency with the count.
            range_min, range_max: sensor limits [m] (range_max defaults to perception.range_max).
            speed: measured speed [m/s] (odometry; signed, backwards < 0). Without it the follower estimates the
                speed from the commands
                (its own, or what `applied` reported went to the drive) through the drive's model
                (mpc_wall.models.drive), never from the configured velocity: each step's command acts
                MPCConfig.delay after its scan's stamp, and the speed moves towards the command acting at the
                drive's limits, v <- v + clip(v_cmd - v, -max_decel h, max_accel h) (backing up, the limits
                mirrored: models.drive.speed_limits) over each span h of the time dt since the last scan
                (NOMINAL_SCAN_PERIOD when the stamps do not tell: missing, equal or backwards; at most
                SPEED_DT_MAX), starting at rest.
        """
        cfg = self.config
        t = _stamp(stamp)
        dt_speed = self._speed_dt(t)
        v_signed = self._update_speed(t, speed)
        v = abs(v_signed)  # the laws plan from the speed's magnitude (as before backing up existed)
        rmin, rmax = sensor_limits(range_min, range_max)  # (no limit given, 0 or NaN: none but perception's)
        try:
            scan = parse_scan(ranges, angle_min, angle_increment, angle_max=angle_max,
                              range_min=rmin, range_max=min(rmax, cfg.perception.range_max))
        except ScanError:
            self._rear.clear()  # no evidence of the motion in between
            self._movers.reset()
            return self._stopped("invalid_scan", t)
        self._advance_rear(scan, t, v_signed, dt_speed, float(angle_min), float(angle_increment))
        if scan.n_valid == 0:
            self._movers.reset()  # the next scan's motion would span this one: no evidence of it
            return self._stopped("no_returns", t)
        wall = fit_side_wall(scan, cfg.side, cfg.desired_distance, cfg.perception, prior=self._wall_prior(t, v_signed))
        self._prev_wall = wall if wall.valid else None
        self._prev_stamp = t
        front = detect_front_wall(scan, cfg.perception)
        motion = None
        if self._predicts():
            motion = self._track_movers(scan, t, v_signed, dt_speed, float(angle_min), float(angle_increment),
                                        _beams(ranges, float(angle_min), float(angle_increment), rmin, rmax))
        else:
            self._movers.reset()  # a law that does not predict: a later one starts afresh
        percept = Percept(scan=scan, wall=wall, front=front, stamp=t, speed=v, motion=motion)
        if self._mpc is not None:
            cmd = self._mpc.command(percept)
        elif cfg.controller == "pp":
            cmd = self._pp_command(percept)
        else:
            cmd = self._pd_command(percept)
        return self._bounded(self._supervise(cmd, percept))

    def _supervise(self, cmd: DriveCommand, p: Percept) -> DriveCommand:
        """The wait for an obstacle (controllers.wait_for_arc): the law's answer, or, once the car has got nowhere
        for FREE_ARC_WAIT, the free arc ("free_arc"; a QP law is told, so that its next plan starts from it)."""
        out = wait_for_arc(p.scan, cmd.steering_angle, cmd.speed, cmd.source, self.config,
                           clip_steering(self._last_steering, self.config.vehicle.max_steering_angle),
                           self._arc_wait, p.stamp, abs(self._v_est), self._rear)
        if out is None:
            return cmd
        delta, v = out
        if self._mpc is not None:
            self._mpc.overridden(delta, max(0.0, v))
        return replace(cmd, steering_angle=delta, speed=v, source="reverse" if v < 0.0 else "free_arc",
                       predicted_path=None)

    def _wall_prior(self, t: float, speed: float) -> WallEstimate | None:
        """The previous scan's wall moved into this scan's laser frame (None if none or too old).

        The car moved on the arc of the last command at `speed` [m/s] for dt = t - previous stamp [s]
        (dt = 0 without stamps); the LiDAR sits at (lidar_x, lidar_y) in the rear-axle frame.
        """
        prev = self._prev_wall
        if prev is None or not self.config.perception.track_wall:
            return None
        dt = t - self._prev_stamp if math.isfinite(t) and math.isfinite(self._prev_stamp) else 0.0
        if not 0.0 <= dt <= self.config.perception.track_max_age:
            return None
        veh = self.config.vehicle
        rx, ry, dth = arc_step(np.zeros(3), speed, self._last_steering, dt, veh.wheelbase)
        c, s = math.cos(dth), math.sin(dth)
        dx = rx + c * veh.lidar_x - s * veh.lidar_y - veh.lidar_x
        dy = ry + s * veh.lidar_x + c * veh.lidar_y - veh.lidar_y
        moved = prev.moved(dx, dy, dth)
        return moved if moved.valid else None

    # -- laws -------------------------------------------------------------
    def _pd_command(self, p: Percept) -> DriveCommand:
        delta, v, source = seed_law(p.scan, p.wall, p.speed, self.config, steering_now=self._last_steering)
        error = p.wall.distance - self.config.desired_distance if p.wall.valid else math.nan
        return DriveCommand(delta, v, source, p.stamp, error, p.wall, p.front)

    def _pp_command(self, p: Percept) -> DriveCommand:
        """Pure pursuit on the reference path; without a valid path the seed's law (seek / front turn / PD)."""
        cfg = self.config
        error = p.wall.distance - cfg.desired_distance if p.wall.valid else math.nan
        path = reference_path(p.scan, cfg.side, cfg.desired_distance, cfg.vehicle, cfg.reference,
                              stopping=cfg.safety.stopping, velocity=cfg.velocity)
        if not path.valid:
            delta, v, source = seed_law(p.scan, p.wall, p.speed, cfg, steering_now=self._last_steering)
            return DriveCommand(delta, v, "pp_no_path" if source == "pd" else source, p.stamp, error, p.wall,
                                p.front)
        pc = pursue(path, p.speed, cfg, p.scan)
        veh = cfg.vehicle
        return DriveCommand(pc.steering_angle, pc.speed, "pp", p.stamp, error, p.wall, p.front,
                            predicted_path=path.xy + np.array([veh.lidar_x, veh.lidar_y]))

    def _speed_dt(self, t: float) -> float:
        """The time [s] since the previous scan the speed estimate integrates over (module docstring of `step`)."""
        dt = t - self._speed_stamp if math.isfinite(t) and math.isfinite(self._speed_stamp) else math.nan
        return min(dt, SPEED_DT_MAX) if dt > 0.0 else NOMINAL_SCAN_PERIOD  # no, equal or backward stamps

    def _update_speed(self, t: float, speed: object) -> float:
        """The car's signed speed [m/s] at this scan: the measured one, else the estimate from the commands."""
        veh = self.config.vehicle
        try:
            measured = float(speed) if speed is not None and not isinstance(speed, bool) else math.nan
        except (TypeError, ValueError):
            measured = math.nan
        self._speed_measured = math.isfinite(measured)
        self._drive.issue(self._v_cmd)  # the last step's command as the drive got it, issued at the last stamp
        v_model = self._drive.advance(self._v_est, self._speed_dt(t), veh)
        if math.isfinite(measured):
            self._v_est = min(max(measured, -veh.max_speed), veh.max_speed)
        else:
            self._v_est = v_model
        self._speed_stamp = t
        return self._v_est

    def _advance_rear(self, scan, t: float, speed: float, dt: float, angle_min: float, inc: float) -> None:
        """Move the memory behind the car by its motion since the last scan (speed [m/s], signed: the odometry's
        (REP 105: forwards > 0), else the estimate from what the drive was given, for dt [s] on the arc of the last
        steering) and give it this scan's returns (safety.rear)."""
        veh = self.config.vehicle
        a_end = angle_min + (scan.n_beams - 1) * inc
        kappa = math.tan(self._last_steering) / veh.wheelbase
        self._rear.advance(t, speed * dt, kappa, min(angle_min, a_end), max(angle_min, a_end))
        self._rear.remember(*scan.rear_axle_points(veh.lidar_x, veh.lidar_y))

    def _predicts(self) -> bool:
        """Whether the law uses the objects' motion (the corridor MPC with CorridorConfig.predict_time > 0)."""
        return self._mpc is not None and self.config.corridor.predict_time > 0.0

    def _track_movers(self, scan, t: float, speed: float, dt: float, angle_min: float, inc: float,
                      beams: tuple[np.ndarray, np.ndarray] | None = None):
        """The velocities of this scan's returns (safety.movers), the car's motion since the last scan taken out
        as the memory behind the car takes it (speed [m/s] signed, for dt [s], on the arc of the last steering);
        the field of view from the first to the last beam; `beams` (_beams): the whole scan, whose beams without
        a return see through a predicted object that is not there (open space)."""
        veh = self.config.vehicle
        kappa = math.tan(self._last_steering) / veh.wheelbase
        x, y = scan.rear_axle_points(veh.lidar_x, veh.lidar_y)
        a_end = angle_min + (scan.n_beams - 1) * inc
        return self._movers.update(t, speed * dt, kappa, x, y, scan.ranges, scan.angles, (angle_min, a_end),
                                   measured=self._speed_measured, increment=inc, beams=beams)

    def _stopped(self, source: str, stamp: float) -> DriveCommand:
        self._v_cmd = 0.0
        return DriveCommand(clip_steering(self._last_steering, self.config.vehicle.max_steering_angle),
                            0.0, source, stamp if math.isfinite(stamp) else 0.0)

    def _bounded(self, cmd: DriveCommand) -> DriveCommand:
        """Last line of defence: finite, within the steering limit and 0 <= speed <= velocity (the back-up,
        "reverse": -min(REVERSE_SPEED, velocity) <= speed <= 0)."""
        delta, speed = bounded(cmd.steering_angle, cmd.speed, self.config, reverse=cmd.source == "reverse")
        self._last_steering = delta
        self._v_cmd = speed
        if delta == cmd.steering_angle and speed == cmd.speed and math.isfinite(cmd.stamp):
            return cmd
        return replace(cmd, steering_angle=delta, speed=speed, stamp=cmd.stamp if math.isfinite(cmd.stamp) else 0.0)


def _stamp(stamp: object) -> float:
    """A scan stamp [s] as a float: any real number (numpy's too: np.float32, np.int64; a float32 resolves an
    epoch-sized time only to minutes), NaN if it is none (not a number, a bool, a numpy time delta or date, not
    finite, beyond a float's range): the follower then takes the nominal scan period."""
    if isinstance(stamp, (bool, np.timedelta64, np.datetime64)) or not isinstance(stamp, numbers.Real):
        return math.nan
    try:
        t = float(stamp)
    except (TypeError, ValueError, OverflowError):
        return math.nan
    return t if math.isfinite(t) else math.nan


def _beams(ranges, angle_min: float, inc: float, range_min: float, range_max: float
           ) -> tuple[np.ndarray, np.ndarray] | None:
    """The whole scan for the tracker's look-through (safety.movers step 5): every beam's angle [rad] and range
    [m], +inf where the beam saw nothing within the sensor's range_max (sensor_limits': inf when the scan sets
    none) (free: a beam without a return sees through), NaN where it tells nothing (NaN, below range_min, <= 0).
    None if the ranges are not numbers (parse_scan has accepted the scan by then, so only a caller bypassing it
    meets that)."""
    try:
        r = np.asarray(ranges, dtype=float).ravel()
        lo, hi = float(range_min), float(range_max)
    except (TypeError, ValueError, OverflowError):
        return None
    with np.errstate(invalid="ignore"):
        out = np.where(r > hi, math.inf, r)
        out = np.where(np.isnan(r) | (r <= 0.0) | (r < lo), math.nan, out)
    return beam_angles(angle_min, inc, r.shape[0]), out  # (the cached table parse_scan uses)
