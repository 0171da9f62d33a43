"""The seed's steering laws: PD on the wall estimate, front turn, wall seeking.

PD (report section 2.3, with the physics corrected):
    e     = distance - desired                       [m]
    e_dot = d(distance)/dt = sign(b) v m / sqrt(1+m^2) [m/s]
    delta = side (kp e + kd e_dot), clipped to +-max_steering_angle  [rad]
A positive delta turns left; side +1 = wall on the left, so a wall that is too
far (e > 0) is steered towards on both sides.

Front turn (report section 2.4): a point within +-half_angle of the heading,
closer than the trigger distance D_ft, commands delta = -side max_steering_angle:
    D_ft    = max(c_v v + c_d d,  D_out + s_steer)                    [m]
    D_out   = hypot(b, R_min + w_z) - lidar_x,  R_min = L / tan(delta_max)
    t_steer = delta_max / max_steering_rate + steering_time_constant  [s]
    s_steer = the distance driven in t_steer from v while the law's speed (the configured
              velocity V) is reached at max_accel a: v t_a + a t_a^2 / 2 + V' (t_steer - t_a),
              V' = max(v, V), t_a = min(t_steer, (V' - v) / a)                 [m]
D_out: the LiDAR range ahead from which a full-lock turn away from a wall across the
heading keeps the safety monitor's swept band (half-width w_z = width/2 +
lateral_margin, bumper b = front_overhang; its outer radius about the turning
centre) off that wall; s_steer: the distance driven while the wheels reach full
lock (v t_steer undercounts it for a car that starts the turn slow, after a stop, and
speeds up meanwhile: under the fault campaign's steering lag the PD then ended nose-in
at the d = 0.25 m corners). The seed's c_v v + c_d d is shorter at low speed and small d (0.725 m at
0.5 m/s and d = 0.25 m against ~1 m): a turn started there runs the band into the
wall, and the car ends nose-in in the corner with no forward arc free.

Seeking: no wall on the followed side -> delta = side atan(L kappa_seek) at a
reduced speed, so the car curves back towards where the wall should be.

Speed (every branch): v_cmd = min(v_law, v_free(delta)),
    v_free(delta) = d^-1(c_f(delta) - release_margin - arc_margin)   [m/s]
c_f(delta): the safety monitor's own front-zone clearance of the scan's points on
the arcs between the wheels' angle (the last command, when given) and delta
(safety.monitor.zone_clearance), d^-1 the inverse stopping distance
(reference.stop_speed), arc_margin = CorridorConfig.arc_margin (the range noise
between this scan and the monitor's). The monitor stops a car when c_f < d(v) and
releases one at rest only for a command with d(v_cmd) + release_margin <= c_f: a
law that commands its configured velocity into a shorter clearance (the wall ahead
after a stop close to it, a full-lock arc along a corner) is held for ever; capped,
it drives on at the speed the clearance allows, as the MPC's speed bound and the
pure pursuit's do.

Free arc, after a wait (the supervisor's "wait for an obstacle" state, `wait_for_arc`, applied by
WallFollower to every law's answer: the PD, the front turn, the pure pursuit, the MPC and its fallbacks). A car
whose law follows a wall or a path and that has driven less than STUCK_DISTANCE in FREE_ARC_WAIT is stuck: it
stood with the wheels on an arc into a wall beside or ahead of it, though another arc was free (the PD), or its
plan stood where its path led into a slanted wall, or dithered between stop and go (0.12 m/s one scan, 0 the
next) without getting anywhere (the MPC). Judged on the commands or their arcs instead ("v_free = 0" on the
law's own arc), a wait restarted on every scan where the MPC's jittering steering found 0.03 m/s of free arc,
and the car never left. The wait first (someone crossing in front has passed by then; taking the free arc at once
drove the pure pursuit's fallback round people at speed, into some of them: 6 new collisions on the
generalisation suite); then the steering is the nearest of FREE_ARC_CANDIDATES angles over the steering range
whose own arc lets the car drive at FREE_ARC_SPEED (else the nearest with any free speed), at speed min(V,
FREE_ARC_SPEED, v_free on the arcs from the last command), reported "free_arc"; on the following scans the
candidate nearest to the free arc itself (it is kept while it stays free), for FREE_ARC_DISTANCE, or until the
law's own command moves at that pace on a free arc, or for at most FREE_ARC_WAIT (held on it by a stop: the
law again, and after another wait a new arc); then the law answers and is watched again. A law that commands a
walking pace on a free arc is never stuck (a car held at rest by a safety stop, a mux or teleop while its law
asks to drive is not). On the first free-arc scan the speed is usually 0 (the band between the last command
and the candidate is blocked); the wheels lag
the command, and until the safety monitor's estimate of them has reached the candidate its zone still spans the
blocked arcs: the monitor stops (holds) the car at rest, and releases it there, ~0.3 s later on the MIT car. The
distance is integrated from the speed the follower plans from (measured, or estimated from what the drive was
given: without odometry, a caller that does not report the applied speed (WallFollower.applied) makes a car
held by a stop downstream look as if it moved, and it is then not judged stuck). One state per follower, whichever law answers (kept per law, a path that came and went scan to scan
reset it); a scan gap (> ARC_WAIT_GAP), a stamp backwards, or a law that does not wait starts it again.
Seeking ("no_wall") and the MPC's "stop" never take a free arc: round a blocked seek arc it drove in circles in
the open (7 runs of the suite). Nor does the MPC's "mpc_wait": it waits for a person who stopped on its path (for
at most safety.movers.MOVER_MEMORY), and a free arc drove round them.

Back-up (the supervisor's "recover" state). A stuck car none of whose FREE_ARC_CANDIDATES forward arcs lets it
drive at the walking pace (nose-in at a wall, in a dead end, in the tip of an acute corner: it stood there for
ever, the largest group of failed runs on the generalisation suite) backs up, the three-point turn: at full lock
away from the law's steering (reversing, the yaw rate v tan(delta) / L has the opposite sign, so the nose turns
towards where the law wanted to go; straight back when the law steered straight on), or the nearest candidate
whose rear arc is free, at speed -min(REVERSE_SPEED, velocity, the rear zone's free speed), for
REVERSE_DISTANCE or REVERSE_TIME or until the rear closes, reported "reverse"; then the free arc nearest the
law's steering (none free: the law again). The rear zone is the safety monitor's (safety.rear: the scan, the
memory of what the LiDAR no longer sees, capped by how far back the car has seen), so the back-up never drives
where the monitor stops it; the follower keeps its own memory of its scans (RearMemory), moved by its motion
estimate. Nothing seen behind yet (just started, after a gap in the scans): no back-up, it stands as before.
Seeking never backs up either: backing up and seeking again in turn drove the PD in circles (20 runs of the suite
turned from standing to circling with it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_wall.config import FollowerConfig
from mpc_wall.models.lidar import Scan
from mpc_wall.perception import WallEstimate, sector_slice
from mpc_wall.reference import stop_speed
from mpc_wall.safety.monitor import zone_clearance, zone_steerings
from mpc_wall.safety.rear import RearMemory

#: steering angles tried, evenly over [-max_steering_angle, max_steering_angle], when the car is stuck [-]
FREE_ARC_CANDIDATES = 17
#: the car must have got nowhere (< STUCK_DISTANCE) this long before a free arc is taken: someone crossing or
#: stepping out in front of the car has passed by then, a wall has not; a free arc held this long ends [s]
FREE_ARC_WAIT = 2.0
#: the speed cap on a free arc: it passes close to what blocked the law's arc (a walking pace); a law's own arc
#: with a free speed below it is short [m/s]
FREE_ARC_SPEED = 0.5
#: a waiting law's car that has driven less than this in FREE_ARC_WAIT is stuck (it stood, or dithered between
#: stop and go without getting anywhere) [m]
STUCK_DISTANCE = 0.1
#: the free arc is driven this far (one body length), or until the law's own command moves at a walking pace on a
#: free arc, before the law answers again [m]
FREE_ARC_DISTANCE = 0.5
#: a scan more than this after the previous one the wait was told of starts the wait again (a 5 Hz LiDAR's period
#: is 0.2 s; lost or invalid scans are no evidence that the obstacle stayed) [s]
ARC_WAIT_GAP = 0.5
#: backing up (no forward arc free at a walking pace): at most this speed [m/s] (the blind wedge behind a 270 deg
#: LiDAR is known only from memory: a walking pace) ...
REVERSE_SPEED = 0.4
#: ... for this far [m] (a body length and a bit: at full lock the heading turns by ~0.65 rad on the MIT car) ...
REVERSE_DISTANCE = 0.6
#: ... or at most this long (held by a stop meanwhile: the law again) [s]
REVERSE_TIME = 3.0


def clip_steering(delta: float, limit: float) -> float:
    """Clip a steering angle [rad] to +-limit; a non-finite angle becomes 0."""
    if not math.isfinite(delta):
        return 0.0
    return max(-limit, min(limit, delta))


def pd_steering(wall: WallEstimate, speed: float, cfg: FollowerConfig) -> tuple[float, float]:
    """PD steering [rad] and distance error [m] from a valid wall estimate at speed [m/s]."""
    error = wall.distance - cfg.desired_distance
    error_rate = wall.distance_rate(speed)
    delta = cfg.side * (cfg.pd.kp * error + cfg.pd.kd * error_rate)
    return clip_steering(delta, cfg.vehicle.max_steering_angle), error


def bounded(steering: float, speed: float, cfg: FollowerConfig, reverse: bool = False) -> tuple[float, float]:
    """(steering, speed) made finite and within |steering| <= vehicle limit [rad], 0 <= speed <= velocity [m/s]
    (reverse: -min(REVERSE_SPEED, velocity) <= speed <= 0, the supervisor's back-up)."""
    delta = clip_steering(steering, cfg.vehicle.max_steering_angle)
    v = speed if math.isfinite(speed) else 0.0
    if reverse:
        return delta, max(-min(REVERSE_SPEED, cfg.velocity), min(0.0, v))
    return delta, max(0.0, min(cfg.velocity, v))


def turn_out_distance(cfg: FollowerConfig) -> float:
    """D_out [m]: the LiDAR range ahead from which a full-lock turn keeps the safety monitor's swept band off a
    wall across the heading (module docstring)."""
    veh = cfg.vehicle
    zone_w = 0.5 * veh.width + cfg.safety.lateral_margin
    return math.hypot(veh.front_overhang, veh.min_turning_radius + zone_w) - veh.lidar_x


def front_turn_distance(speed: float, cfg: FollowerConfig) -> float:
    """D_ft [m] at the measured speed [m/s]: the seed's c_v v + c_d d, at least D_out + s_steer (module docstring)."""
    veh = cfg.vehicle
    v = abs(speed) if math.isfinite(speed) else 0.0
    t_steer = veh.max_steering_angle / veh.max_steering_rate + veh.steering_time_constant
    return max(cfg.front_turn.trigger_distance(v, cfg.desired_distance),
               turn_out_distance(cfg) + steer_travel(v, t_steer, cfg))


def steer_travel(speed: float, t_steer: float, cfg: FollowerConfig) -> float:
    """s_steer [m]: the distance driven in t_steer [s] from speed [m/s] while the law's speed command (the
    configured velocity) is reached at the vehicle's max_accel: a car that starts the turn slow (after a stop)
    is at speed before its wheels are at full lock (v t_steer would under-count it)."""
    v_top = max(speed, cfg.velocity)
    a = cfg.vehicle.max_accel
    t_acc = min(t_steer, (v_top - speed) / a) if a > 0.0 else 0.0
    return speed * t_acc + 0.5 * a * t_acc * t_acc + v_top * (t_steer - t_acc)


def front_turn_triggered(scan: Scan, speed: float, cfg: FollowerConfig) -> bool:
    """True when a point in the forward cone is closer than the trigger distance D_ft."""
    ft = cfg.front_turn
    if not ft.enabled:
        return False
    cone = scan.ranges[sector_slice(scan, -ft.half_angle, ft.half_angle)]
    if cone.shape[0] == 0:
        return False
    return bool(cone.min() < front_turn_distance(speed, cfg))


def front_turn_steering(cfg: FollowerConfig) -> float:
    """Full steering away from the followed wall [rad]."""
    return -cfg.side * cfg.vehicle.max_steering_angle


def seek_command(cfg: FollowerConfig) -> tuple[float, float]:
    """(steering [rad], speed [m/s]) that curves towards the followed side."""
    delta = cfg.side * math.atan(cfg.vehicle.wheelbase * cfg.seek.curvature)
    return clip_steering(delta, cfg.vehicle.max_steering_angle), cfg.velocity * cfg.seek.speed_factor


def free_speed(scan: Scan, steering: float, cfg: FollowerConfig, steering_now: float | None = None) -> float:
    """v_free [m/s]: the fastest command on the arcs between steering_now and steering [rad] that the safety
    monitor's front zone neither stops nor holds (module docstring); inf when nothing is in the zone."""
    veh = cfg.vehicle
    x, y = scan.rear_axle_points(veh.lidar_x, veh.lidar_y)
    return _zone_speed(x, y, steering, cfg, steering_now)


def _zone_speed(x: np.ndarray, y: np.ndarray, steering: float, cfg: FollowerConfig,
                steering_now: float | None = None) -> float:
    """`free_speed` of rear-axle-frame points (x, y) [m] already taken from the scan."""
    sc = cfg.safety
    c = zone_clearance(x, y, cfg.vehicle, sc, steering, steering_now)
    if not math.isfinite(c):
        return math.inf
    return float(stop_speed(sc.stopping, c - sc.release_margin - cfg.corridor.arc_margin))


def seed_law(scan: Scan, wall: WallEstimate, speed: float, cfg: FollowerConfig,
             steering_now: float | None = None) -> tuple[float, float, str]:
    """The seed's wall follower as one law -> (steering [rad], speed [m/s], "pd" | "front_turn" | "no_wall").

    No trustworthy wall on the followed side: seek it (the front turn would steer away from it at the
    far wall of a corridor that bends). A wall and a point close ahead: front turn. Else the PD.
    The speed is capped by the safety monitor's front zone on the command's arcs, from steering_now [rad] (the
    last command, when given; the monitor's estimate of the wheels lags it at the servo's rate) (module
    docstring); a blocked arc answers speed 0 (WallFollower's `wait_for_arc` then waits, then takes a free arc).
    The PD controller uses it, the pure pursuit without a path, and the MPC falls back to it.
    """
    if not wall.valid:
        delta, v = seek_command(cfg)
        source = "no_wall"
    elif front_turn_triggered(scan, speed, cfg):
        delta, v, source = front_turn_steering(cfg), cfg.velocity, "front_turn"
    else:
        delta, _ = pd_steering(wall, speed, cfg)
        v, source = cfg.velocity, "pd"
    return delta, min(v, free_speed(scan, delta, cfg, steering_now)), source


#: the command sources whose standing on a blocked arc the supervisor times and then steers out of (module
#: docstring): not seeking ("no_wall"), the MPC's "stop" (its solver keeps failing: when in doubt, stand) nor its
#: "mpc_wait" (a person who stopped on its path: waited for)
WAITING_SOURCES = ("pd", "front_turn", "mpc", "mpc_shifted", "pd_fallback", "pp", "pp_no_path")


def wait_for_arc(scan: Scan, steering: float, speed: float, source: str, cfg: FollowerConfig,
                 steering_now: float, wait: ArcWait, stamp: float, speed_now: float,
                 rear: RearMemory | None = None) -> tuple[float, float] | None:
    """The supervisor's "wait for an obstacle" state (module docstring) for one law's answer (steering [rad],
    speed [m/s], source), the wheels commanded at steering_now [rad], the car at speed_now [m/s] (measured or
    estimated), timed by `wait` at the scan's stamp [s]: (steering, speed) of the free arc, or None (the law's
    answer: it is not a waiting law, it moves on a free arc, the car has moved on, it is still waiting, there is
    no time to judge by (a stamp that is not finite), or no arc is free at all). rear: the memory of what the
    LiDAR no longer sees (safety.rear, advanced to this scan): with it, a car stuck with no forward arc free at a
    walking pace backs up (a negative speed; module docstring); None: it never does."""
    walk = min(FREE_ARC_SPEED, cfg.velocity)
    waiting = source in WAITING_SOURCES and walk > 0.0
    moved = wait.update(stamp, waiting, speed_now)
    if not (waiting and math.isfinite(wait.since)):
        return None  # not a waiting law, or no time / speed to judge by: nothing is counted
    if wait.backing:
        if moved < REVERSE_DISTANCE and stamp - wait.since < REVERSE_TIME and rear is not None:
            v_back = rear_speed(scan, rear, wait.back_steering, cfg, steering_now)
            if v_back > 0.0:
                return wait.back_steering, -min(REVERSE_SPEED, cfg.velocity, v_back)
        # backed up far enough (or held, or the rear closed): the free arc on the side it turned to, if any
        wait.restart(stamp)
        wait.freeing = True
        delta, v_free = free_arc(scan, wait.target, cfg, steering_now)
        if not _zone_speed(*scan.rear_axle_points(cfg.vehicle.lidar_x, cfg.vehicle.lidar_y), delta, cfg) > 0.0:
            wait.restart(stamp)
            return None  # nothing free ahead either: the law again (and after another wait, another try)
        return delta, min(walk, v_free)
    if wait.freeing:
        if moved >= FREE_ARC_DISTANCE or not stamp - wait.since < FREE_ARC_WAIT or _moves(scan, steering, speed, cfg,
                                                                                           steering_now, walk):
            wait.restart(stamp)  # done (or held on it as long as the wait: the law again, a new arc next time)
            return None
        delta, v_free = free_arc(scan, steering_now, cfg, steering_now)  # the arc it is on, while still free
    elif moved >= STUCK_DISTANCE:
        wait.restart(stamp)  # it is getting somewhere
        return None
    elif not stamp - wait.since >= FREE_ARC_WAIT:
        return None
    elif _moves(scan, steering, speed, cfg, steering_now, walk):
        wait.restart(stamp)  # the law moves on a free arc (a car held at rest by a stop or a mux is not stuck)
        return None
    else:
        wait.restart(stamp)
        back = back_up(scan, rear, cfg, steering, steering_now, walk) if rear is not None else None
        if back is not None:  # no forward arc free at a walking pace, the rear is: back up first
            wait.backing = True
            wait.back_steering, v_back, wait.target = back
            return wait.back_steering, -v_back
        wait.freeing = True  # stuck: from here the free arc, for up to FREE_ARC_DISTANCE or FREE_ARC_WAIT
        delta, v_free = free_arc(scan, steering, cfg, steering_now)  # the nearest to the law's steering
    if not v_free > 0.0 and _zone_speed(*scan.rear_axle_points(cfg.vehicle.lidar_x, cfg.vehicle.lidar_y),
                                        delta, cfg) <= 0.0:
        return None  # no arc free at all: stand (and look again next scan)
    return delta, min(walk, v_free)


def _moves(scan: Scan, steering: float, speed: float, cfg: FollowerConfig, steering_now: float, walk: float) -> bool:
    """The law's command moves at a walking pace `walk` [m/s] on an arc that lets it (not stuck, whatever holds
    the car)."""
    return speed >= walk and free_speed(scan, steering, cfg, steering_now) >= walk


@dataclass
class ArcWait:
    """The supervisor's "wait for an obstacle" state (`wait_for_arc`), one per WallFollower whichever law
    answers: since when [s] (a scan stamp) it watches, the distance [m] the car has driven since (|speed_now| dt
    between the scans), whether it drives the free arc (`freeing`), and the stamp of the last scan [s]. Scans it
    was not told of (lost or invalid ones, a jump in the stamps) are no evidence of a wait: a stamp more than
    ARC_WAIT_GAP after the last one, before it, or not finite starts it again (watching, from 0)."""

    since: float = math.nan
    moved: float = 0.0
    freeing: bool = False
    last: float = math.nan
    backing: bool = False
    back_steering: float = 0.0
    target: float = 0.0

    def update(self, stamp: float, watching: bool, speed_now: float) -> float:
        """Tell it of a scan: the distance [m] driven since the watch (or the free arc) began, with this scan.
        Not watching (another law), a non-finite stamp or speed: it stops watching (0). The first watched scan,
        and one after a gap (> ARC_WAIT_GAP) or backwards in time, starts the watch here (0); a repeated stamp
        adds nothing."""
        last, self.last = self.last, stamp
        if not watching or not math.isfinite(stamp) or not math.isfinite(speed_now):
            self.since, self.moved, self.freeing, self.backing = math.nan, 0.0, False, False
            return 0.0
        dt = stamp - last if math.isfinite(last) else math.nan
        if not (math.isfinite(self.since) and 0.0 <= dt <= ARC_WAIT_GAP):
            self.restart(stamp)
            return 0.0
        self.moved += abs(speed_now) * dt
        return self.moved

    def restart(self, stamp: float) -> None:
        """Watch afresh from this scan (nothing driven yet, no free arc, not backing up)."""
        self.since, self.moved, self.freeing, self.backing = stamp, 0.0, False, False

    def clear(self) -> None:
        self.since, self.moved, self.freeing, self.backing, self.last = math.nan, 0.0, False, False, math.nan


def free_arc(scan: Scan, steering: float, cfg: FollowerConfig, steering_now: float | None = None
             ) -> tuple[float, float]:
    """(steering [rad], speed [m/s]) when the law stands on a short arc: the candidate nearest to its steering, of
    FREE_ARC_CANDIDATES spread over the steering range, whose own arc lets the car drive at FREE_ARC_SPEED (v_free
    with the wheels already there; none such: the nearest with v_free > 0), and its speed on the arcs from
    steering_now [rad] (the last command) to it (0 while the band between them is blocked; the monitor holds the
    car at rest until its estimate of the wheels is there); none free at all: the law's steering and 0 (stand)."""
    veh = cfg.vehicle
    x, y = scan.rear_axle_points(veh.lidar_x, veh.lidar_y)  # once, for every candidate
    cands = np.linspace(-veh.max_steering_angle, veh.max_steering_angle, FREE_ARC_CANDIDATES)
    order = cands[np.argsort(np.abs(cands - steering), kind="stable")]
    own = [_zone_speed(x, y, float(c), cfg) for c in order]
    for need in (min(FREE_ARC_SPEED, cfg.velocity), math.ulp(0.0)):
        for c, v in zip(order, own, strict=True):
            if v >= need:
                return float(c), _zone_speed(x, y, float(c), cfg, steering_now)
    return steering, 0.0


def rear_speed(scan: Scan, rear: RearMemory, steering: float, cfg: FollowerConfig,
               steering_now: float | None = None) -> float:
    """The fastest speed [m/s] (a magnitude) at which the car may back up on the arcs between steering_now and
    steering [rad] without the safety monitor's rear zone stopping or holding it (safety.rear: this scan's points
    with the memory, capped by how far back the car has seen); 0 when blocked or unknown."""
    veh, sc = cfg.vehicle, cfg.safety
    x, y = scan.rear_axle_points(veh.lidar_x, veh.lidar_y)
    c = rear.clearance(x, y, 0.5 * veh.width + sc.lateral_margin, zone_steerings(steering, steering_now, veh))
    if not math.isfinite(c):
        return math.inf
    return float(stop_speed(sc.stopping, c - sc.release_margin - cfg.corridor.arc_margin))


def back_up(scan: Scan, rear: RearMemory, cfg: FollowerConfig, steering: float, steering_now: float, walk: float
            ) -> tuple[float, float, float] | None:
    """(steering [rad], speed [m/s] > 0, target steering [rad]) of the back-up of a law that stands on `steering`
    [rad] when no forward candidate's own arc lets the car drive at the walking pace `walk` [m/s]; None when one
    does, or when the rear does not let it back up at all. The target is the law's steering (where its path or
    its turn goes; a law steering straight on: the turning candidate with the longest free front zone, so that
    the next try meets the wall at another angle); backing up at full lock the other way turns the nose towards it
    (yaw rate v tan(delta) / L, v < 0: the three-point turn); the nearest reverse candidate whose rear arc is free
    is taken."""
    veh = cfg.vehicle
    x, y = scan.rear_axle_points(veh.lidar_x, veh.lidar_y)
    cands = np.linspace(-veh.max_steering_angle, veh.max_steering_angle, FREE_ARC_CANDIDATES)
    if any(_zone_speed(x, y, float(c), cfg) >= walk for c in cands):
        return None  # a forward arc is free at a walking pace: the free arc, not a back-up
    target = clip_steering(steering, veh.max_steering_angle)
    step = cands[1] - cands[0]
    if abs(target) < 0.5 * step:  # straight on: backing straight and driving straight in again gets nowhere
        turning = cands[np.abs(cands) >= 0.5 * step]
        target = float(turning[int(np.argmax([zone_clearance(x, y, veh, cfg.safety, float(c)) for c in turning]))])
    want = -math.copysign(veh.max_steering_angle, target)
    for c in cands[np.argsort(np.abs(cands - want), kind="stable")]:
        v = rear_speed(scan, rear, float(c), cfg, steering_now)
        if v > 0.0:
            return float(c), min(REVERSE_SPEED, cfg.velocity, v), target
    return None
