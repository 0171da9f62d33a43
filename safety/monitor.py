r"""Safety check: scan + beam angles + speed + footprint -> stop or not.

Geometry (rear-axle frame, x forward, y left; body from x = -rear_overhang to
x = front_overhang, |y| <= width / 2: safety.footprint.Footprint, the MPC's body too):

* Front zone: the band swept by the front bumper (half-width w_z = width/2 + lateral_margin)
  along the path the car is on. Driving straight it is the rectangle x > front_overhang,
  |y| <= w_z, with clearance x - front_overhang. Turning at steering delta the rear axle
  moves on a circle of radius R = L / tan(delta) about C = (0, R); the zone is the annulus
  |R| - w_z <= |p - C| <= sqrt(b^2 + (|R| + w_z)^2) (b = front_overhang) ahead of the
  bumper, and the clearance is the arc length R_b * angle(bumper -> p) about C with
  R_b = sqrt(b^2 + R^2). A straight rectangle misses what a car at full lock drives into.
  Clearance c_f = min over the zone [m]. Stop when c_f < d(v), the velocity-dependent
  stopping distance (safety.stopping). The wheels need ~0.1-0.2 s to reach a new
  steering command (rate limit + servo lag), so with both the actual angle and the
  commanded one the zone is the union of the bands for angles between the two.
* Side zones, one per side: beside the body, front_overhang >= x >= -rear_overhang.
  Clearances c_l, c_r = min (|y| - width/2) over the points on that side [m]. Stop when
  either < side_distance (a fixed, smaller margin: someone walking towards the car).
* Rear zone, backing up (`travel_zones`: a reverse command, or the car rolling backwards): the band the rear
  bumper sweeps along the arc it backs up on, the front zone mirrored (safety.rear), over this scan's points and
  the memory of what the LiDAR no longer sees, capped by how far back the car has seen; stop ("rear") when its
  clearance c_r < d(|v|). Backing up, the front zone is not checked; commanded back while still rolling forwards,
  both are. Without a memory (check_scan without `rear`) nothing behind a 270 deg LiDAR is known: backing up stops.
* A point inside the footprint is a contact: stop.
* REP 117 range semantics: +inf = no return (free), -inf = closer than range_min
  (an obstacle at the sensor: stop when the beam points into the front cone),
  NaN = error (ignored, but when more than blind_fraction of the front-cone beams
  are unusable the car is blind ahead and stops).

Objects have a size (SafetyConfig.min_object_width = w, default 0.02 m: a chair leg, a pole)
-------------------------------------------------------------------------------------------
Only obstacle points enter the zones above. A return at range r is an obstacle point when it is
*supported* or *persistent*:

* Support. An object whose silhouette seen from the LiDAR is at least w wide, its nearest return at
  range r, subtends at least the angle of a round pole of diameter w whose front is at r (centre at
  r + w / 2; a flat plate of width w at r subtends more, 2 atan(w / (2 r))):

      alpha(r) = 2 asin(w / (2 r + w))   [rad].

  The beams are a grid of spacing Delta [rad] (the median |angle step| of the scan); any interval of
  length alpha contains at least

      n(r) = max(1, floor(alpha(r) / Delta))

  grid angles, and a generic placement contains floor or floor + 1: n(r) is the tight lower bound.
  So every real object of width >= w at range r returns on >= n(r) consecutive beams (exact rays; a
  real beam's divergence only adds edge returns). Consecutive returns belong to one object when their
  ranges differ by at most LINK_TOL + r Delta_k tan(LINK_INCIDENCE) (Delta_k: the angle between the two
  beams): LINK_TOL = 0.05 m is 3.5 sigma of the difference of two ranges with the Hokuyo's 1 cm noise (with
  2 cm, as the generalisation suite draws at worst, an object's chain breaks more often and its pieces count
  by persistence, a scan later), the second term the range step along a surface seen at up to
  LINK_INCIDENCE = 85 deg from its normal (a surface seen more obliquely breaks into single returns, which
  count while they continue the surface's obstacle points of the previous scan, see persistence). A spike more than LINK_TOL in front of the surface behind it
  is not linked to it. Up to BRIDGE_BEAMS = 2 consecutive unusable beams (NaN, inf, <= 0, beyond range_max:
  dropouts) between two such returns are bridged, and counted: the support of a return is the number of
  beams from the first to the last beam of its chain. A return is supported when its support >= n(r).
  Hokuyo UST-10LX (Delta = 0.25 deg = 4.36 mrad), w = 2 cm: n = 8 at 0.5 m, 4 at 1 m, 2 at 2 m and 1
  beyond 2.28 m (~ w / (2 Delta)); the MIT simulator's 100 beams over 4.71 rad (Delta = 47.6 mrad): 1 beyond
  0.20 m. So a single-beam spike ahead within 2.28 m of a Hokuyo does not stop the car, a 2 cm pole
  anywhere does (it covers n(r) beams), and where one beam is all a 2 cm object must cover (beyond 2.28 m,
  or on the MIT simulator's LiDAR) one beam counts. An object narrower than r Delta can fall between two
  beams: no rule on returns can see it; w is a property of the world the car drives in, not of the sensor.
* Persistence. A return that is not supported still counts when the previous scan (not older than the
  gap limit below) had an obstacle point (supported or persistent itself) within rho = PERSIST_RADIUS + PERSIST_ODOMETRY |ds| of it after the car's
  motion ds = v dt along the arc of its wheels' angle is taken out (dead reckoning; PERSIST_RADIUS = 0.05 m
  is the range noise, as LINK_TOL, and 25 % of the distance driven covers the dead reckoning's error: a
  5 Hz LiDAR at 4 m/s, ds = 0.8 m, gets rho = 0.25 m). rho is small against the side zone on purpose: a
  spike within rho of a surface counts, and costs at most rho of clearance. Persistence continues an obstacle
  whose chain of returns broke on this scan (a dropout, noise); two unsupported returns in a row do not make
  one: short spikes crowd near the sensor (uniform in range along each beam), and two of them in consecutive
  scans within rho of each other near the car happen every few seconds at the campaign's 0.5 %. A noise spike is a return in free space in front of the surface on its beam: the
  previous scan had nothing there. With no previous scan (the first one, after a gap, or `check_scan`
  called without `previous`) every return counts (in doubt, stop): `check_scan(..., previous=None)`
  is the check without any size rule.

Moving objects (SafetyMonitor, SafetyConfig.predict_movers; the tracker is safety.movers)
---------------------------------------------------------------------------------------
The zones above judge each return where it is now: a person who walks into the car's flank at 1 m/s is outside
the side zone (0.05 m) until 50 ms before the contact, which no brake can use. So the monitor tracks the scan's
returns (safety.movers: clusters with a velocity, and for COAST_TIME those no longer seen moving -- out of the
field of view behind the car, occluded -- predicted on, until the scan sees through them) and stops when a moving
object could meet the car before the car could be at rest (speed and separation monitoring):

    the car:     on at its measured speed v for reaction_time + T (T the scan period: a stop decided on the next
                 scan comes that much later), then braking at brake_decel to rest, on the braking path of the
                 command's steering (braking_paths), poses p_k at times t_k (BRAKE_POSE_STEPS x BRAKE_DT apart)
    the object:  each moving point q (rear-axle frame now) at q + u t_k, u its velocity
    stop:        some q + u t_k within lateral_margin of the body at p_k, for a pose before the last (the car still
                 moving): verdict "mover" (mover_contact gives t_k)

A contact only after the car would be at rest (the object walks into the standing car) is no reason to stop yet:
the next scans judge it again, and stop while braking still ends at rest first. (Letting the car go on when going
on would miss the object was measured and dropped: one scan of "just misses" made the stop come too late.) Static returns
(u = 0) are the front zone's (their braking-path test is nearly the zone's: d(v) adds d0, the test the lead v T). Causes: "mover", and the side ("left" / "right") of a moving point beside the body (x_min <= x <=
x_max): someone who walked up and stands there holds the car by the side's rule. Release of "mover": no moving
point meets the car driven on at v_rel (as the front's: the speed at the stop while the car still moves, the
command's once at rest). Backing up, nothing is predicted (the rear zone and the memory judge the returns where
they are). Release of "mover" also needs the tracker to have watched for BASELINE since it last started again
(after a scan gap it knows no velocity yet). The tracker gets the whole scan's beams (a beam without a return sees
through a predicted object) and `check(..., speed_measured=False)` when the speed is a bound from the commands,
not odometry (its registration then trusts the distance driven less). Costs the tracker (~1 ms per scan,
benchmarks/bench_movers.py) on every scan.

Braking steering (SafetyMonitor: SafetyVerdict.brake_steering)
--------------------------------------------------------------
A stop sets the speed to 0; the wheels go on turning towards the steering the drive is given, so the path the car
brakes on depends on it. For a target angle delta_t the braking path is integrated (braking_paths; kinematic
bicycle, no tyre slip, BRAKE_DT = 10 ms steps along exact arcs, each turning on the wheels' angle at its middle)
from the rear axle now, at the measured speed v (clipped to max_speed) and the wheels' estimated angle delta_w:

    the speed:     v for reaction_time, then falling at brake_decel to rest (the physics model's two figures,
                   also under the "seed" model)
    the wheels:    from delta_w towards the angle the servo was last given (`steering_sent`: the command itself
                   where the monitor judges the motors' stream, as the safety node does; the previous one where
                   it judges a command before it goes out, as the simulator's loop) for BRAKE_LATENCY = 20 ms
                   (the stop's way to the servo), then towards delta_t; the servo a first-order lag
                   (steering_time_constant, 50 ms on the MIT car) under the slew limit max_steering_rate, as the
                   simulator's actuator
    contact at s:  the first pose (every BRAKE_POSE_STEPS steps) whose body, grown by lateral_margin ahead and
                   on both sides, holds an obstacle point (a point within that margin already now counts at the
                   body itself: it is the side zones'); room(delta_t) = the distance travelled to that pose
                   (inf: the path comes to rest short of every point). The points within reach (the path's
                   length + the body's diagonal) are thinned to one (a real one) per BRAKE_GRID = 2 cm cell.

Targets: the command delta_c, delta_w, and BRAKE_CANDIDATES = 9 angles spread over [-max, max]. If room(delta_c)
is inf, or no target has more room than delta_c, the stop brakes with the command's steering (brake_steering
None). Else it holds, of the targets with infinite room, the one nearest delta_c; none: the one with the most room
(the slowest contact), nearest delta_c among equals. So a law that flips its steering as a wall comes close at
speed (a front turn begun late) does not swing the wheels into it while the car brakes, and one that steers away
from what it brakes for goes on doing so. Recomputed every scan, the wheel estimate following the angle held; at
rest, on a contact or a scan that could not be analysed, and while the wheel estimate is still a guess (it has
followed seen commands for less than the servo's lock-to-lock time 2 delta_max / rate, 0.21 s on the MIT car: a
node started while the car rolls; `set_wheels` tells it the angle at a handover), the command's steering. Near
full lock at 3-4 m/s a held angle asks more lateral grip than a small car has: it slides and runs straighter than
the path (not modelled). The wheel estimate the paths start from (_track_wheels) is the commands at the slew limit,
without the servo's latency and lag: right after a large step it runs ahead of the real wheels by up to ~0.1 rad
(not modelled either). The drive applies it (sim.env, the safety node); the autonomy is told
(WallFollower.applied).

The release (SafetyMonitor), an explicit state machine
------------------------------------------------------
States: CLEAR (driving), STOPPED_FRONT (held; the front zone is among the causes, or a moving object not beside the
body), STOPPED_SIDE (held by side zones only, or with a mover beside the body), RELEASING (every cause's release
condition met, the release timer running). Causes are "front", "left", "right", "mover" (Moving objects, above): a front, rear or contact stop adds "front" (the zone the car drives into), a side clearance below side_distance on a
side (or a contact on it) adds that side, also behind a front stop. Every scan:

    any state  --stop verdict-->             STOPPED_FRONT / STOPPED_SIDE (causes added, timer cleared; with
                                             "mover" and no "front" among the causes: STOPPED_SIDE when a side
                                             is among them, e.g. the mover's beside the body)
    STOPPED_*  --all causes released-->      RELEASING (timer started at this scan)
    RELEASING  --a cause not released-->     STOPPED_* (timer cleared)
    RELEASING  --released for release_time and RELEASE_SCANS scans-->  CLEAR
    any state  --gap in the scans-->         the timer and the patience restart (no scans are no evidence); the
                                             memories of before a stop are kept (a wall the car drove beside
                                             keeps its clearance; the bar is never below side_distance)

Release conditions:

* front: clearance along the commanded arc >= d(v_rel) + release_margin (for a reverse command: the rear zone's,
  v_rel its |speed|). While the car still moves
  (|v| > REST_SPEED) v_rel = the speed at the stop (the car may still be carried towards the obstacle at
  up to that speed). Once it is at rest, v_rel = the speed it will now be driven at: the command's speed
  (`command_speed`, its magnitude clipped to max_speed) when the caller gives it, else the speed at the stop.
  Why this cannot creep into an obstacle: released at rest, the car accelerates from 0 and every scan
  checks c_f >= d(v) at its actual speed v, which by the stopping model's construction leaves it standing
  >= d0 minus the model's error from the obstacle after a stop; to be released again at rest it needs
  c_f >= d(v_cmd) + release_margin >= d0 + release_margin, which it no longer has after having stopped
  short of the obstacle from any speed. A command too fast for the clearance is never released; stop-go
  cycles end, at the latest, at d(0) + release_margin from the obstacle.
* side s: clearance c_s >= bar_s = max(side_distance, min(side_distance + release_margin,
  median of c_s over the clear scans in the SIDE_MEMORY before the stop - SIDE_NOISE)): one memory per
  side, so a person on the left is judged against what was on the left. A wall the car drove along keeps
  its clearance (it was that close before); something closing in from that side does not set the bar (it
  was farther away a moment before). Or: the object on that side is a wall the car drove close to itself
  (its returns within WALL_BAND of c_s cover x from the LiDAR (the side behind it is out of a 270 deg
  field of view) to WALL_AHEAD beyond the bumper with no gap over WALL_GAP: 0.78 m on the MIT car, longer
  than a person, 0.3-0.5 m in the simulator), and the car has been held SIDE_PATIENCE
  with c_s not closing in (the median of the last half not below the first half's by more than SIDE_TREND)
  and the last half's median >= side_distance + SIDE_NOISE (the rule of before, for walls only). Someone
  standing beside the car closer than bar_s keeps it stopped for as long as they stand there.
  Medians, not single scans: a side clearance is a minimum over many noisy beams.

Timers named after the scan period T [s]: `scan_time` from the LaserScan when the caller gives it (> 0),
else the median of the last stamp differences. The release needs release_time [s] and >= RELEASE_SCANS
clear scans; a gap > GAP_PERIODS T between scans restarts the release timer and the patience, not the side
memories of before a stop (with them cleared, a car held 0.10 m from a wall it drove along needed 0.15 m after a
scan loss and was held for ever; kept, a gap while driving judges a stop just after it against the clearance of
up to SIDE_MEMORY + the gap before, never below side_distance); the side
memory spans max(SIDE_MEMORY, MEMORY_PERIODS T), the patience max(SIDE_PATIENCE, PATIENCE_PERIODS T).
A 40 Hz LiDAR (T = 25 ms): release after 0.2 s (9 scans), gap 0.1 s; a 5 Hz one (T = 0.2 s): release
after 0.2 s (2 scans), gap 0.8 s, memory 1 s (5 scans), patience 2 s (10 scans).

`check_scan` is a pure function; `SafetyMonitor` adds persistence and the release.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from mpc_wall.models import VehicleParams
from mpc_wall.models.lidar import to_rear_axle
from mpc_wall.models.validation import require_number
from mpc_wall.safety.footprint import Footprint, front_clearance, swept_clearances  # noqa: F401 - re-exported
from mpc_wall.safety.movers import BASELINE, Motion, MovingObjects
from mpc_wall.safety.rear import RearMemory, arc_motion
from mpc_wall.safety.stopping import StoppingDistance

CLEAR = "clear"
# release states (SafetyMonitor.state)
STATE_CLEAR = "clear"
STATE_STOPPED_FRONT = "stopped-front"
STATE_STOPPED_SIDE = "stopped-side"
STATE_RELEASING = "releasing"
STATES = (STATE_CLEAR, STATE_STOPPED_FRONT, STATE_STOPPED_SIDE, STATE_RELEASING)

# objects have a size (module docstring)
LINK_TOL = 0.05  # [m] range difference of two neighbouring returns of one object, noise part
LINK_INCIDENCE = math.radians(85.0)  # [rad] ... plus the range step of a surface seen up to this far off its normal
BRIDGE_BEAMS = 2  # unusable beams (dropouts) bridged inside an object's chain of returns
PERSIST_RADIUS = 0.05  # [m] a return persists when the previous scan had one this close (motion taken out) ...
PERSIST_ODOMETRY = 0.25  # [-] ... plus this share of the distance driven since
_PERSIST_CHUNK = 256  # candidate returns per distance block (memory bound)

# release
REST_SPEED = 0.1  # [m/s] at or below this |speed| the car is at rest (the front release uses the command's speed)
RELEASE_SCANS = 2  # clear scans needed for a release, at least (besides release_time)
GAP_PERIODS = 4.0  # a gap between scans longer than this many scan periods restarts the timer (and see check)
DEFAULT_SCAN_PERIOD = 0.025  # [s] until stamps or scan_time tell (40 Hz)
_PERIOD_HISTORY = 9  # stamp differences kept for the period estimate
SIDE_NOISE = 0.02  # [m] range-noise allowance of a side clearance compared with one from before (a median)
SIDE_MEMORY = 1.0  # [s] the clear scans this long before a stop give the side clearance the car had ...
MEMORY_PERIODS = 5.0  # ... and at least this many scan periods
SIDE_PATIENCE = 2.0  # [s] held this long with a wall's side clearance not closing in releases a side stop ...
PATIENCE_PERIODS = 10.0  # ... and at least this many scan periods
SIDE_TREND = 0.005  # [m] ... "not closing in": the last half's median not below the first half's by more
SIDE_GAP = GAP_PERIODS * DEFAULT_SCAN_PERIOD  # [s] the gap limit at 40 Hz (kept for callers of before)
WALL_BAND = 0.10  # [m] returns within this of a side's clearance belong to the object nearest on that side
WALL_AHEAD = 0.60  # [m] a wall covers the body's side and this far beyond the bumper ...
WALL_GAP = 0.15  # [m] ... with no gap longer than this between its returns (along x)
_TIME_EPS = 1e-9  # [s] stamps are sums of float periods: 0.2 s after 0.6 s may be 0.19999999999999996
_SIDE_MAX = 512  # entries per side memory (40 Hz x SIDE_PATIENCE is 80; a frozen stamp cannot grow it)
SIDES = ("left", "right")


def _stamp(stamp: object) -> float | None:
    """A scan stamp as a finite float [s], or None (NaN, inf, None, bool, str, bytes, not a number)."""
    if isinstance(stamp, (bool, str, bytes)):
        return None
    try:
        t = float(stamp)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return None
    return t if math.isfinite(t) else None


def _optional_speed(value: object) -> float | None:
    """A finite speed [m/s] as a float, or None (None, NaN, inf, bool, anything non-numeric)."""
    if value is None or isinstance(value, (bool, str, bytes)):
        return None
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return None
    return v if math.isfinite(v) else None


class _SideMemory:
    """Side clearances [m] of consecutive scans with their stamps [s], newest last, within `span` [s]."""

    def __init__(self, span: float) -> None:
        self.span = span
        self._t: deque[float] = deque(maxlen=_SIDE_MAX)
        self._c: deque[float] = deque(maxlen=_SIDE_MAX)

    def clear(self) -> None:
        self._t.clear()
        self._c.clear()

    def add(self, t: float | None, clearance: float, gap: float = SIDE_GAP, span: float | None = None) -> None:
        """Add a scan (no stamp: not kept; a repeated stamp keeps the smaller clearance; a stamp going backwards
        or after a gap > `gap` [s] restarts the memory); keeps the last `span` [s] (default: self.span)."""
        if t is None:
            return
        ts, cs = self._t, self._c
        if ts and (t < ts[-1] or t - ts[-1] > gap):
            self.clear()
        if ts and t == ts[-1]:
            cs[-1] = min(cs[-1], clearance)
            return
        ts.append(t)
        cs.append(clearance)
        keep = self.span if span is None else span
        while ts[0] < t - keep:
            ts.popleft()
            cs.popleft()

    def duration(self) -> float:
        return self._t[-1] - self._t[0] if self._t else 0.0

    def median(self) -> float:
        return float(np.median(np.fromiter(self._c, float))) if self._c else math.inf

    def halves(self) -> tuple[float, float]:
        """Medians of the older and the newer half [m]."""
        c = np.fromiter(self._c, float)
        k = c.size // 2
        return float(np.median(c[:k])), float(np.median(c[k:]))


@dataclass(frozen=True)
class SafetyConfig:
    """Safety-zone parameters.

    Attributes:
        stopping: stopping-distance model for the front zone.
        side_distance: minimum lateral clearance of the body [m].
        lateral_margin: front zone half-width beyond the body half-width [m].
        blind_fraction: fraction of unusable front-cone beams that counts as blind (0..1].
        release_margin: extra clearance needed to release a stop [m].
        release_time: the clearance must hold this long before release [s].
        range_max: beams beyond this are ignored [m].
        min_object_width: the narrowest object the car must stop for [m]; a return counts only when it has the beams such an object covers at its range, or persists (0: every return counts).
        predict_movers: moving objects are tracked (safety.movers) and the car stops before one could meet it while it still moves ("mover"; module docstring, "Moving objects"); False: every return is judged where it is now.
    """

    stopping: StoppingDistance = field(default_factory=StoppingDistance)
    side_distance: float = 0.05
    lateral_margin: float = 0.05
    blind_fraction: float = 0.5
    release_margin: float = 0.10
    release_time: float = 0.20
    range_max: float = 30.0
    min_object_width: float = 0.02
    predict_movers: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.predict_movers, bool):
            raise ValueError(f"SafetyConfig.predict_movers must be True or False, got {self.predict_movers!r}")
        if not isinstance(self.stopping, StoppingDistance):
            raise ValueError("SafetyConfig.stopping must be a StoppingDistance")
        for name in ("side_distance", "lateral_margin", "blind_fraction", "release_margin",
                     "release_time", "range_max", "min_object_width"):
            require_number("SafetyConfig", name, getattr(self, name), minimum=0.0)
        if not 0.0 < self.blind_fraction <= 1.0:
            raise ValueError("SafetyConfig.blind_fraction must be in (0, 1]")
        if self.range_max <= 0.0:
            raise ValueError("SafetyConfig.range_max must be > 0")
        if self.min_object_width > 1.0:
            raise ValueError("SafetyConfig.min_object_width must be <= 1.0 m (an object size, not a zone)")


@dataclass(frozen=True)
class SafetyVerdict:
    """Result of one safety check.

    Attributes:
        stop: True when the car must stop now.
        reason: "clear", "front", "rear", "side", "mover", "contact", "too_close", "blind", "invalid_scan" or
            "hold" ("mover": a moving object could meet the car before it could stop; module docstring).
        front_clearance: free distance ahead of the bumper [m] (inf if nothing seen, or the car does not drive
            forwards: `travel_zones`).
        side_clearance: lateral clearance of the body [m], the smaller side (inf if nothing seen).
        stopping_distance: d(v) used for the front zone [m].
        left_clearance: lateral clearance of the body's left side [m] (inf if nothing seen there).
        right_clearance: ... of its right side [m].
        rear_clearance: free distance behind the rear bumper along the arc the car backs up on [m] (inf when it
            does not back up; safety.rear: the memory of what the LiDAR no longer sees, capped by how far back it
            has seen).
        brake_steering: the steering angle [rad] to hold while this stop brakes, when it is not the command's
            (None: brake with the command's steering). Set by SafetyMonitor only, on a stop while the car still
            rolls forwards whose braking path with the command's steering meets an obstacle point (module
            docstring, "Braking steering").
    """

    stop: bool
    reason: str
    front_clearance: float
    side_clearance: float
    stopping_distance: float
    left_clearance: float = math.inf
    right_clearance: float = math.inf
    rear_clearance: float = math.inf
    brake_steering: float | None = None

    def drive_steering(self, command: float) -> float:
        """The steering angle [rad] the drive gets with this verdict: brake_steering on a stop that sets it, else
        the command's `command` [rad]."""
        return self.brake_steering if self.stop and self.brake_steering is not None else command

    @property
    def travel_clearance(self) -> float:
        """The free distance [m] in the direction(s) the car drives: min(front, rear) clearance."""
        return min(self.front_clearance, self.rear_clearance)


# spacing of the steering angles [rad] sampled between the actual and the commanded angle
_STEERING_SAMPLE = 0.1


def _steering(value: object, vehicle: VehicleParams) -> float:
    """A steering angle [rad] clipped to the vehicle limit; anything non-numeric or non-finite counts as 0."""
    try:
        delta = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return 0.0
    if not math.isfinite(delta):
        return 0.0
    return max(-vehicle.max_steering_angle, min(vehicle.max_steering_angle, delta))


def zone_steerings(steering: object, steering_now: object, vehicle: VehicleParams) -> tuple[float, ...]:
    """The steering angles [rad] whose arcs the front zone covers: the command, and with the wheels' actual
    angle steering_now (None: only the command) every _STEERING_SAMPLE between the two (clipped to the limit)."""
    delta = _steering(steering, vehicle)
    if steering_now is None:
        return (delta,)
    now = _steering(steering_now, vehicle)
    if abs(now - delta) <= _STEERING_SAMPLE:
        return (delta,)
    n = 1 + int(math.ceil(abs(now - delta) / _STEERING_SAMPLE))
    return tuple(float(d) for d in np.linspace(now, delta, n))


def zone_clearance(x: np.ndarray, y: np.ndarray, vehicle: VehicleParams, config: SafetyConfig,
                   steering: float = 0.0, steering_now: float | None = None) -> float:
    """The front zone's clearance [m] of rear-axle-frame points (x, y) [m] (inf: none in the zone): the check's
    own geometry (the points beside the body are the side zones', the arcs between steering_now and steering
    [rad]). A law that keeps d(v) + release_margin <= this for its command is neither stopped by the check
    nor held at rest by the release (module docstring)."""
    xs, ys = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    ok = np.isfinite(xs) & np.isfinite(ys)
    xs, ys = xs[ok], ys[ok]
    ahead = ~Footprint.of(vehicle).alongside(xs)
    xs, ys = xs[ahead], ys[ahead]
    zone_w = 0.5 * vehicle.width + config.lateral_margin
    return _zone_min(xs, ys, zone_steerings(steering, steering_now, vehicle), vehicle, zone_w)


def _zone_min(x: np.ndarray, y: np.ndarray, deltas: tuple[float, ...], vehicle: VehicleParams,
              zone_w: float) -> float:
    """The least front clearance [m] of points ahead of the body (x, y) [m] over the arcs of `deltas` [rad]."""
    return min(front_clearance(x, y, math.tan(d) / vehicle.wheelbase, vehicle.front_overhang, zone_w) for d in deltas)


# braking steering (module docstring, "Braking steering")
BRAKE_DT = 0.01  # [s] integration step of a braking path
BRAKE_POSE_STEPS = 2  # every this many steps a pose of the path is checked (<= 8 cm at 4 m/s)
BRAKE_CANDIDATES = 9  # steering targets spread over [-max, max], besides the command and the wheels' angle
BRAKE_GRID = 0.02  # [m] obstacle points are thinned to one per cell of this size for the braking paths
BRAKE_LATENCY = 0.02  # [s] from the stop's verdict to the servo (the stopping model's actuation latency; the
# simulator's DynamicsConfig.latency has the same 20 ms)


def _servo(now: float, heading_for: float, targets: np.ndarray, n: int, vehicle: VehicleParams) -> np.ndarray:
    """The wheels' angle [rad] at the middle of n BRAKE_DT steps, (C, n): the command heading_for until the stop
    reaches the servo (BRAKE_LATENCY), then each target; the servo a first-order lag (steering_time_constant)
    under the slew limit max_steering_rate, as the simulator's actuator (sim.dynamics), on BRAKE_DT / 2 sub-steps."""
    h = 0.5 * BRAKE_DT
    keep = math.exp(-h / vehicle.steering_time_constant) if vehicle.steering_time_constant > 0.0 else 0.0
    slew = vehicle.max_steering_rate * h
    delta = np.full(targets.shape, now)
    out = np.empty((targets.size, n))
    for k in range(2 * n):
        aim = heading_for if (k + 0.5) * h < BRAKE_LATENCY else targets
        delta = delta + np.clip((aim - delta) * (1.0 - keep), -slew, slew)
        if k % 2 == 0:
            out[:, k // 2] = delta
    return out


def _brake_steps(v0: float, stopping: StoppingDistance) -> tuple[int, np.ndarray]:
    """The BRAKE_DT steps of a braking path from v0 [m/s] to rest, and the steps whose end is a checked pose
    (every BRAKE_POSE_STEPS, and the last)."""
    n = max(1, int(math.ceil((stopping.reaction_time + v0 / stopping.brake_decel) / BRAKE_DT - 1e-9)))
    keep = np.arange(BRAKE_POSE_STEPS - 1, n, BRAKE_POSE_STEPS)
    if keep.size == 0 or keep[-1] != n - 1:
        keep = np.append(keep, n - 1)
    return n, keep


def braking_times(speed: float, vehicle: VehicleParams, stopping: StoppingDistance) -> np.ndarray:
    """The times [s] of braking_paths' poses (K,): 0, then the end of every BRAKE_POSE_STEPS-th step, the last at
    rest (speed as braking_paths takes it)."""
    v0 = _optional_speed(speed)
    v0 = min(max(v0, 0.0), vehicle.max_speed) if v0 is not None else vehicle.max_speed
    _, keep = _brake_steps(v0, stopping)
    return np.concatenate([[0.0], BRAKE_DT * (keep + 1.0)])


def braking_paths(speed: float, steering_now: float, targets: np.ndarray, vehicle: VehicleParams,
                  stopping: StoppingDistance, heading_for: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rear axle's poses while the car brakes from `speed` [m/s] (clipped to [0, max_speed]; not a finite
    number: max_speed): the speed held for reaction_time, then brake_decel to rest (the stopping model's own
    figures). The wheels move from steering_now towards `heading_for` [rad] (the command the servo was given before
    the stop; None: steering_now) for BRAKE_LATENCY (the stop's way to the servo), then towards each target [rad],
    through the servo's first-order lag under its slew limit (_servo); each BRAKE_DT step turns on the wheels'
    angle at its middle, along the exact arc (its chord ds sinc(dpsi / 2) long, at half its turn dpsi). -> (s (K,) [m]
    travelled, x, y, theta (C, K)) in the rear-axle frame of now, C = len(targets), K poses every
    BRAKE_POSE_STEPS steps from the start (s = 0), the last at rest."""
    tg = np.asarray(targets, dtype=float).reshape(-1, 1)
    try:
        v0 = float(speed)
    except (TypeError, ValueError, OverflowError):
        v0 = math.nan
    v0 = min(max(v0, 0.0), vehicle.max_speed) if math.isfinite(v0) else vehicle.max_speed
    t_r, a = stopping.reaction_time, stopping.brake_decel
    n, keep = _brake_steps(v0, stopping)
    t1 = BRAKE_DT * np.arange(1, n + 1)  # the end of each step [s]

    def travelled(t: np.ndarray) -> np.ndarray:
        tb = np.clip(t - t_r, 0.0, v0 / a)
        return v0 * np.minimum(t, t_r) + v0 * tb - 0.5 * a * tb * tb

    s1 = travelled(t1)
    ds = np.diff(np.concatenate([[0.0], s1]))
    delta = _servo(float(steering_now), float(steering_now) if heading_for is None else float(heading_for),
                   tg[:, 0], n, vehicle)  # (C, n): the wheels' angle at the middle of each step
    dpsi = ds * np.tan(delta) / vehicle.wheelbase
    theta = np.cumsum(dpsi, axis=1)
    mid = theta - 0.5 * dpsi
    chord = ds * np.sinc(0.5 * dpsi / math.pi)  # np.sinc(x) = sin(pi x) / (pi x)
    x, y = np.cumsum(chord * np.cos(mid), axis=1), np.cumsum(chord * np.sin(mid), axis=1)
    zero = np.zeros((tg.shape[0], 1))
    return (np.concatenate([[0.0], s1[keep]]), np.hstack([zero, x[:, keep]]), np.hstack([zero, y[:, keep]]),
            np.hstack([zero, theta[:, keep]]))


def brake_steering(x: np.ndarray, y: np.ndarray, speed: object, steering: object, steering_now: object,
                   vehicle: VehicleParams, config: SafetyConfig, heading_for: object = None) -> float | None:
    """The steering angle [rad] to brake on (module docstring, "Braking steering"), for obstacle points (x, y) [m]
    in the rear-axle frame, the measured speed [m/s], the command `steering`, the wheels' angle `steering_now` and
    the angle the servo was last given, `heading_for` [rad] (the wheels head for it until the stop reaches them;
    None: the command). None (brake with the command's steering): the
    command's braking path comes to rest short of every point; or the car does not roll forwards (speed <=
    REST_SPEED or not a finite number); or the wheels' angle is not known (steering_now None); or of all targets
    the command's path travels farthest before contact. Else, of the targets whose path comes to rest short, the
    one nearest the command; none: the one that travels farthest before its first contact (the slowest contact),
    nearest the command among equals."""
    v = _optional_speed(speed)
    if v is None or v <= REST_SPEED or steering_now is None:
        return None
    v = min(v, vehicle.max_speed)
    command = _steering(steering, vehicle)
    now = _steering(steering_now, vehicle)
    sent = command if heading_for is None else _steering(heading_for, vehicle)
    xs, ys = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    ok = np.isfinite(xs) & np.isfinite(ys)
    xs, ys = xs[ok], ys[ok]
    body = Footprint.of(vehicle)
    margin = config.lateral_margin
    st = config.stopping
    travel = v * st.reaction_time + v * v / (2.0 * st.brake_decel)  # the braking paths' length [m]
    near = np.hypot(xs, ys) <= travel + math.hypot(body.x_max + margin, body.half_width + margin)
    xs, ys = xs[near], ys[near]
    if xs.size == 0:
        return None
    # thinned to one point (a real one) per BRAKE_GRID cell: a dense scan repeats itself within the margin
    _, keep = np.unique(np.floor(np.column_stack([xs, ys]) / BRAKE_GRID).astype(np.int64), axis=0, return_index=True)
    xs, ys = xs[keep], ys[keep]

    def rooms(targets: np.ndarray) -> np.ndarray:
        """[m] travelled up to the first pose in contact on each target's braking path (inf: none)."""
        s, px, py, pt = braking_paths(v, now, targets, vehicle, st, heading_for=sent)
        c, sn = np.cos(pt)[..., None], np.sin(pt)[..., None]
        dx, dy = xs[None, None, :] - px[..., None], ys[None, None, :] - py[..., None]
        u, w = c * dx + sn * dy, -sn * dx + c * dy  # (C, K, P) body frame at each pose
        grown = (u >= body.x_min) & (u <= body.x_max + margin) & (np.abs(w) <= body.half_width + margin)
        # a point already within the margin now (beside the body: the side zones' business) counts at the body
        already = grown[:, :1, :]
        hit = np.where(already, body.contains(u, w), grown).any(axis=2)  # (C, K)
        first = np.where(hit.any(axis=1), np.argmax(hit, axis=1), -1)
        return np.where(first >= 0, s[np.maximum(first, 0)], math.inf)

    room_command = rooms(np.array([command]))
    if math.isinf(room_command[0]):
        return None  # the command's own braking path stops short
    lim = vehicle.max_steering_angle
    targets = np.concatenate([[command, now], np.linspace(-lim, lim, BRAKE_CANDIDATES)])
    room = np.concatenate([room_command, rooms(targets[1:])])
    gap = np.abs(targets - command)
    free = np.isinf(room)
    if free.any():
        k = int(np.flatnonzero(free)[np.argmin(gap[free])])
    else:
        best = room >= np.max(room) - 1e-9
        k = int(np.flatnonzero(best)[np.argmin(gap[best])])
    held = float(targets[k])
    return None if abs(held - command) <= 1e-12 else held


def mover_contact(x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray, speed: object, steering: object,
                  steering_now: object, vehicle: VehicleParams, config: SafetyConfig, lead: float = 0.0,
                  heading_for: object = None) -> float:
    """The time [s] of the first predicted contact with a moving object while the car still moves (module
    docstring, "Moving objects"), inf when none: the car goes on at `speed` [m/s] for `lead` [s] more than the
    stopping model's reaction time, then brakes to rest (braking_paths: the wheels from `steering_now` towards
    `heading_for`, then the command `steering` [rad]); each point (x, y) [m] of a moving object (rear-axle frame)
    goes on at its velocity (vx, vy) [m/s]. A contact: a point within lateral_margin of the body at one of the
    path's poses before the last (the car at rest). At rest (speed <= REST_SPEED) nothing is predicted: inf."""
    v = _optional_speed(speed)
    v = vehicle.max_speed if v is None else min(v, vehicle.max_speed)
    if v <= REST_SPEED or steering_now is None:
        return math.inf
    pts = [np.asarray(q, dtype=float).ravel() for q in (x, y, vx, vy)]
    if len({q.shape for q in pts}) != 1 or pts[0].size == 0:
        return math.inf
    ok = np.logical_and.reduce([np.isfinite(q) for q in pts])
    px, py, ux, uy = (q[ok] for q in pts)
    if px.size == 0:
        return math.inf
    ld = _optional_speed(lead)  # (a finite float or None)
    lead = max(ld, 0.0) if ld is not None else 0.0
    st = replace(config.stopping, reaction_time=config.stopping.reaction_time + lead)
    now = _steering(steering_now, vehicle)
    sent = _steering(steering, vehicle) if heading_for is None else _steering(heading_for, vehicle)
    _, bx, by, bt = braking_paths(v, now, np.array([_steering(steering, vehicle)]), vehicle, st, heading_for=sent)
    times = braking_times(v, vehicle, st)
    bx, by, bt = bx[0, :-1], by[0, :-1], bt[0, :-1]  # the last pose is at rest
    tk = times[:-1, None]
    qx, qy = px[None, :] + ux[None, :] * tk, py[None, :] + uy[None, :] * tk  # (K, P) where the points will be
    c, sn = np.cos(bt)[:, None], np.sin(bt)[:, None]
    dx, dy = qx - bx[:, None], qy - by[:, None]
    u, w = c * dx + sn * dy, -sn * dx + c * dy
    body = Footprint.of(vehicle)
    m = config.lateral_margin
    hit = ((u >= body.x_min - m) & (u <= body.x_max + m) & (np.abs(w) <= body.half_width + m)).any(axis=1)
    return float(times[int(np.argmax(hit))]) if hit.any() else math.inf


def beam_spacing(angles: np.ndarray) -> float:
    """The angular spacing Delta of a scan's beams [rad]: the median |difference| of consecutive finite angles
    (inf for fewer than two beams or no positive difference: then one beam is all any object must cover)."""
    a = np.asarray(angles, dtype=float).ravel()
    if a.size < 2:
        return math.inf
    with np.errstate(invalid="ignore"):
        d = np.abs(np.diff(a))
    d = d[np.isfinite(d) & (d > 0.0)]
    return float(np.median(d)) if d.size else math.inf


def required_beams(ranges: np.ndarray, spacing: float, min_width: float) -> np.ndarray:
    """n(r) = max(1, floor(2 asin(w / (2 r + w)) / Delta)): the fewest consecutive beams of spacing Delta [rad]
    that an object at least min_width = w [m] wide, its nearest return at range r [m], returns on (a round pole:
    module docstring) -> int array."""
    r = np.asarray(ranges, dtype=float)
    if not min_width > 0.0 or not math.isfinite(spacing) or spacing <= 0.0:
        return np.ones(r.shape, dtype=int)
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = 2.0 * np.arcsin(np.minimum(1.0, min_width / (2.0 * np.maximum(r, 1e-9) + min_width)))
    n = np.floor(alpha / spacing * (1.0 - 1e-9))  # (1 - 1e-9): alpha an exact multiple of Delta is not rounded up
    return np.maximum(1, np.nan_to_num(n, nan=1.0)).astype(int)


def beam_support(ranges: np.ndarray, usable: np.ndarray, spacing: float) -> np.ndarray:
    """Support of every beam [beams]: for a usable return, the number of beams from the first to the last beam
    of its chain of returns (neighbours whose ranges differ by at most LINK_TOL + r Delta_k tan(LINK_INCIDENCE),
    up to BRIDGE_BEAMS unusable beams bridged); 0 for an unusable beam. Beams in scan order."""
    r = np.asarray(ranges, dtype=float).ravel()
    out = np.zeros(r.size, dtype=int)
    idx = np.flatnonzero(np.asarray(usable, dtype=bool).ravel())
    if idx.size == 0:
        return out
    if idx.size == 1:
        out[idx] = 1
        return out
    rv = r[idx]
    step = np.diff(idx)
    sp = spacing if math.isfinite(spacing) else 0.0
    tol = LINK_TOL + np.minimum(rv[:-1], rv[1:]) * step * sp * math.tan(LINK_INCIDENCE)
    link = (step <= BRIDGE_BEAMS + 1) & (np.abs(np.diff(rv)) <= tol)
    breaks = np.flatnonzero(~link)
    label = np.concatenate([[0], np.cumsum(~link)])
    first = idx[np.concatenate([[0], breaks + 1])]
    last = idx[np.concatenate([breaks, [idx.size - 1]])]
    out[idx] = (last - first + 1)[label]
    return out


def _near_any(x: np.ndarray, y: np.ndarray, px: np.ndarray, py: np.ndarray, radius: float) -> np.ndarray:
    """For each point (x, y): is a point (px, py) within radius [m]? (brute force in blocks)"""
    out = np.zeros(x.size, dtype=bool)
    if x.size == 0 or px.size == 0:
        return out
    # only the previous points near the candidates' bounding box matter
    box = ((px >= x.min() - radius) & (px <= x.max() + radius) & (py >= y.min() - radius) & (py <= y.max() + radius))
    px, py = px[box], py[box]
    if px.size == 0:
        return out
    r2 = radius * radius
    for i in range(0, x.size, _PERSIST_CHUNK):
        xs, ys = x[i:i + _PERSIST_CHUNK, None], y[i:i + _PERSIST_CHUNK, None]
        out[i:i + _PERSIST_CHUNK] = np.any((xs - px[None, :]) ** 2 + (ys - py[None, :]) ** 2 <= r2, axis=1)
    return out


def _previous_points(previous: object) -> tuple[np.ndarray, np.ndarray] | None:
    """`previous` as two equal-length finite float arrays (x, y) [m], or None when it is not usable."""
    if previous is None:
        return None
    try:
        px, py = (np.asarray(p, dtype=float).ravel() for p in previous)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        return None
    if px.shape != py.shape:
        return None
    ok = np.isfinite(px) & np.isfinite(py)
    return px[ok], py[ok]


@dataclass(frozen=True)
class _Points:
    """What check_scan saw, for the monitor: every usable return and which of them are obstacle points,
    rear-axle frame [m]."""

    x: np.ndarray
    y: np.ndarray
    obstacle: np.ndarray
    ranges: np.ndarray  # [m] and the beam angles [rad] of the returns (the tracker of moving objects clusters them)
    angles: np.ndarray


_NO_POINTS = _Points(np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool), np.zeros(0), np.zeros(0))


def travel_zones(speed: object, command_speed: object = None) -> tuple[bool, bool]:
    """(ahead, behind): which zones the car's motion sweeps. Ahead unless a reverse command backs it up (and it
    does not still roll forwards, speed > REST_SPEED); always without a command (the safety node's speed is the
    command going to the motors, which can switch from forwards to reverse while the car still rolls forwards:
    a car without an autonomy command that backs up nose-in is held by the front zone; in doubt, stop). Behind for
    a reverse command, while it rolls backwards (speed < -REST_SPEED), or, without a command, at any negative speed
    (a teleop creeping back). Both while it still rolls one way commanded the other.
    A speed that is not a finite number counts as fast forwards (in doubt; and behind too for a reverse command)."""
    v = _optional_speed(speed)
    cmd = _optional_speed(command_speed)
    if v is None:
        return True, cmd is not None and cmd < 0.0
    # without a command the front stays checked (the safety node's speed is the motors' command: switched from
    # forwards to reverse, the car still rolls forwards for a while), and a negative speed adds the rear
    reverse_cmd = cmd is not None and cmd < 0.0
    behind = reverse_cmd or v < -REST_SPEED or (cmd is None and v < 0.0)
    ahead = v > REST_SPEED or not reverse_cmd
    return ahead, behind


def check_scan(
    ranges: np.ndarray,
    angles: np.ndarray,
    speed: float,
    vehicle: VehicleParams,
    config: SafetyConfig,
    steering: float = 0.0,
    steering_now: float | None = None,
    previous: tuple[np.ndarray, np.ndarray] | None = None,
    persist_radius: float = PERSIST_RADIUS,
    command_speed: float | None = None,
    rear: RearMemory | None = None,
) -> SafetyVerdict:
    """Pure safety check of one scan at speed [m/s]; never raises on scan content.

    steering is the commanded angle [rad]; steering_now, if given, the wheels' actual angle [rad]:
    the front zone then covers every arc between the two. previous: the previous scan's returns (x, y) [m] in
    this scan's rear-axle frame (the car's motion taken out: the monitor passes its obstacle points); a return
    without the support an object of
    config.min_object_width needs counts only if one of them lies within persist_radius [m]. None (no history):
    every return counts (module docstring).
    speed and command_speed [m/s] are signed (negative: backwards): `travel_zones` says which zones are checked.
    Backing up, the rear zone is checked with `rear` (the memory of what the LiDAR no longer sees, already
    advanced to this scan); without it a LiDAR that does not see all round knows nothing behind the car: a car that
    backs up is stopped ("rear").
    """
    return _check(ranges, angles, speed, vehicle, config, steering, steering_now, previous, persist_radius,
                  command_speed, rear)[0]


def _check(ranges, angles, speed, vehicle, config, steering, steering_now, previous, persist_radius,
           command_speed=None, rear=None) -> tuple[SafetyVerdict, _Points]:
    """check_scan, and the points it used."""
    ahead, behind = travel_zones(speed, command_speed)
    try:
        v = abs(float(speed))
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    if not math.isfinite(v):
        v = vehicle.max_speed
    deltas = zone_steerings(steering, steering_now, vehicle)
    d_stop = config.stopping.distance(v)
    try:
        r = np.asarray(ranges, dtype=float).ravel()
        a = np.asarray(angles, dtype=float).ravel()
    except (TypeError, ValueError):
        return SafetyVerdict(True, "invalid_scan", 0.0, 0.0, d_stop, 0.0, 0.0, 0.0), _NO_POINTS
    if r.shape != a.shape or r.size == 0 or not np.all(np.isfinite(a)):
        return SafetyVerdict(True, "invalid_scan", 0.0, 0.0, d_stop, 0.0, 0.0, 0.0), _NO_POINTS
    fov = (float(np.min(a)), float(np.max(a)))

    half_w = 0.5 * vehicle.width
    bumper = vehicle.front_overhang
    zone_w = half_w + config.lateral_margin
    # beams whose rays cross the front zone within d_stop of the bumper (backing up: the rear zone, when the LiDAR
    # has beams that point there; a 270 deg one has none, the memory stands in for them)
    lidar_to_far = max(bumper + d_stop - vehicle.lidar_x, 1e-3)
    cone = (np.abs(a) <= math.atan2(zone_w, lidar_to_far)) & ahead
    if behind:
        rear_far = vehicle.lidar_x + vehicle.rear_overhang + d_stop
        cone |= np.abs(np.mod(a, 2.0 * math.pi) - math.pi) <= math.atan2(zone_w, rear_far)
    with np.errstate(invalid="ignore"):
        if cone.any():
            if np.any(cone & (r == -np.inf)):
                return SafetyVerdict(True, "too_close", 0.0, math.inf, d_stop, rear_clearance=0.0), _NO_POINTS
            # unusable: NaN, 0 or negative (+inf > 0 is a valid "no return"; -inf was handled above)
            n_unusable = np.count_nonzero(cone & ~(r > 0.0))
            if n_unusable > config.blind_fraction * np.count_nonzero(cone):
                return SafetyVerdict(True, "blind", 0.0, math.inf, d_stop, rear_clearance=0.0), _NO_POINTS
        ok = (r > 0.0) & (r <= config.range_max)  # drops NaN, +-inf, <= 0 (range_max is finite)
    # objects have a size: support on this scan, else persistence since the previous one
    spacing = beam_spacing(a)
    support = beam_support(r, ok, spacing)[ok]
    r = r[ok]
    a = a[ok]
    x, y = to_rear_axle(r * np.cos(a), r * np.sin(a), vehicle.lidar_x, vehicle.lidar_y)
    obstacle = support >= required_beams(r, spacing, config.min_object_width)
    prev = _previous_points(previous)
    if prev is None:
        obstacle[:] = True  # no history: in doubt, every return counts
    elif not obstacle.all():
        cand = ~obstacle
        try:
            rad = max(float(persist_radius), 0.0)
        except (TypeError, ValueError):
            rad = PERSIST_RADIUS
        obstacle[cand] = _near_any(x[cand], y[cand], prev[0], prev[1], rad if math.isfinite(rad) else 1e9)
    points = _Points(x, y, obstacle, r, a)
    xo, yo = x[obstacle], y[obstacle]

    body = Footprint.of(vehicle)
    along_body = body.alongside(xo)
    inside = body.contains(xo, yo)
    if inside.any():
        yi = yo[inside]
        left = 0.0 if np.any(yi >= 0.0) else math.inf
        right = 0.0 if np.any(yi < 0.0) else math.inf
        return SafetyVerdict(True, "contact", 0.0, 0.0, d_stop, left, right, 0.0), points
    xf, yf = xo[~along_body], yo[~along_body]
    front_clear = _zone_min(xf, yf, deltas, vehicle, zone_w) if ahead else math.inf
    rear_clear = math.inf
    if behind:
        if rear is None:
            rear = RearMemory(vehicle)  # nothing remembered: only what the scan sees, capped by D = 0 (unknown)
            rear.advance(0.0, 0.0, 0.0, *fov)
        rear_clear = rear.clearance(xo, yo, zone_w, deltas)  # all: those beside the body count for the swing
    on_left = along_body & (yo > half_w)
    on_right = along_body & (yo < -half_w)
    left_clear = float(np.min(yo[on_left]) - half_w) if on_left.any() else math.inf
    right_clear = float(np.min(-yo[on_right]) - half_w) if on_right.any() else math.inf
    side_clear = min(left_clear, right_clear)

    clear = (front_clear, side_clear, d_stop, left_clear, right_clear, rear_clear)
    if front_clear < d_stop:
        return SafetyVerdict(True, "front", *clear), points
    if rear_clear < d_stop:
        return SafetyVerdict(True, "rear", *clear), points
    if side_clear < config.side_distance:
        return SafetyVerdict(True, "side", *clear), points
    return SafetyVerdict(False, CLEAR, *clear), points


def _field_of_view(angles: object) -> tuple[float, float]:
    """(angle_min, angle_max) [rad] of a scan's beam angles; (nan, nan) when they are not usable."""
    try:
        a = np.asarray(angles, dtype=float).ravel()
    except (TypeError, ValueError):
        return math.nan, math.nan
    if a.size == 0 or not np.all(np.isfinite(a)):
        return math.nan, math.nan
    return float(np.min(a)), float(np.max(a))


class SafetyMonitor:
    """`check_scan` with persistence and the release state machine (one verb: `check`; see the module
    docstring for the rules, the states and the timers).

    `state` is one of STATES; `stopped` is state != "clear"; `causes` the zones that caused the held stop
    ("front", "left", "right", "mover"); `scan_period` the scan period T [s] the timers use.
    """

    def __init__(self, vehicle: VehicleParams, config: SafetyConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config if config is not None else SafetyConfig()
        if not isinstance(self.config, SafetyConfig):
            raise ValueError(f"SafetyMonitor needs a SafetyConfig, got {type(self.config).__name__}")
        self._state = STATE_CLEAR
        self._causes: set[str] = set()
        self._stop_speed = 0.0
        self._clear_since: float | None = None
        self._clear_scans = 0
        self._last_clear: float | None = None
        self._before = {s: _SideMemory(SIDE_MEMORY) for s in SIDES}  # clear scans before a stop, per side
        self._held = {s: _SideMemory(SIDE_PATIENCE + 0.05) for s in SIDES}  # clear scans held by a side stop
        self._wheels = 0.0  # estimate of the wheels' actual steering angle [rad]
        self._tracked = 0.0  # how long [s] the estimate has followed the command stream (see wheels_known)
        self._observed = False  # was the last command a seen one (check's steering not None)?
        self._command = 0.0  # last commanded steering [rad]
        self._last_stamp: float | None = None
        self._dts: deque[float] = deque(maxlen=_PERIOD_HISTORY)  # stamp differences [s]
        self._scan_time: float | None = None  # the last scan_time the caller gave [s]
        self._prev: tuple[np.ndarray, np.ndarray, float, float, float] | None = None  # x, y, t, speed, wheels
        self._rear = RearMemory(vehicle)  # what the LiDAR no longer sees behind the car (safety.rear)
        self._movers = MovingObjects()  # the velocities of moving objects (module docstring, "Moving objects")

    @property
    def stopped(self) -> bool:
        return self._state != STATE_CLEAR

    @property
    def state(self) -> str:
        return self._state

    @property
    def causes(self) -> frozenset[str]:
        return frozenset(self._causes)

    @property
    def scan_period(self) -> float:
        """T [s]: the scan_time last given, else the median of the recent stamp differences, else 25 ms."""
        if self._scan_time is not None:
            return self._scan_time
        if self._dts:
            return float(np.median(np.fromiter(self._dts, float)))
        return DEFAULT_SCAN_PERIOD

    def configure(self, config: SafetyConfig) -> None:
        """Use `config` from the next check on, keeping the latched state: a held stop stays held until the
        new configuration's release conditions are met for release_time (a runtime parameter change must not
        release it). The same configuration again changes nothing."""
        if not isinstance(config, SafetyConfig):
            raise ValueError(f"SafetyMonitor.configure needs a SafetyConfig, got {type(config).__name__}")
        if config == self.config:
            return
        self.config = config
        self._hold()
        for m in self._held.values():
            m.clear()

    def reset(self) -> None:
        """Release the stop (the steering estimate and the previous scan are kept: the world does not change on
        a reset)."""
        self._state = STATE_CLEAR
        self._causes.clear()
        self._stop_speed = 0.0
        self._clear_since = None
        self._clear_scans = 0
        self._last_clear = None
        for m in (*self._before.values(), *self._held.values()):
            m.clear()

    def _hold(self) -> None:
        """Back from releasing to the stopped state of the causes (the release timer cleared)."""
        if self._state != STATE_CLEAR:
            # a mover stop is a side stop when its mover is beside the body (its side is a cause then)
            travel = "front" in self._causes or ("mover" in self._causes and not self._causes & set(SIDES))
            self._state = STATE_STOPPED_FRONT if travel else STATE_STOPPED_SIDE
        self._clear_since = None
        self._clear_scans = 0
        self._last_clear = None

    @property
    def wheels(self) -> float:
        """The estimate of the wheels' steering angle [rad] (from the commands at the servo's rate limit)."""
        return self._wheels

    def set_wheels(self, steering: float) -> None:
        """The wheels are at `steering` [rad] now (clipped to the limit; not a finite number: ignored): the car is
        handed over at that angle (the simulator's start; on the car the node has seen the commands that put them
        there). The estimate is known from here (wheels_known) and follows the commands on."""
        delta = _optional_speed(steering)  # (a finite number, not a bool or a string; else None)
        if delta is None:
            return
        self._wheels = self._command = _steering(delta, self.vehicle)
        self._observed = True
        self._tracked = max(self._tracked, self._lock_to_lock)

    @property
    def _lock_to_lock(self) -> float:
        """The servo's time from lock to lock, 2 max_steering_angle / max_steering_rate [s]."""
        return 2.0 * self.vehicle.max_steering_angle / self.vehicle.max_steering_rate

    @property
    def wheels_known(self) -> bool:
        """Has the wheel-angle estimate followed the commands for as long as the servo takes from lock to lock
        (2 max_steering_angle / max_steering_rate [s])? Before, it is the start's guess (0), not the wheels'
        angle: the braking steering is not held on it."""
        return self._tracked >= self._lock_to_lock - _TIME_EPS

    def _track_wheels(self, stamp: float, steering: float) -> float:
        """Move the wheel-angle estimate towards the previous command at the servo's rate limit
        over the time since the last check; returns the estimate at this scan [rad]."""
        if math.isfinite(stamp):
            if self._last_stamp is not None and stamp > self._last_stamp:
                dt = min(stamp - self._last_stamp, 1.0)
                step = self.vehicle.max_steering_rate * dt
                self._wheels += max(-step, min(step, self._command - self._wheels))
                if self._observed:
                    self._tracked += dt
            self._last_stamp = stamp
        self._observed = steering is not None
        self._command = _steering(steering, self.vehicle)
        return self._wheels

    def _period_and_gap(self, t: float | None, scan_time: object) -> bool:
        """Update the scan period from scan_time / the stamps; True when the time since the last scan is a gap
        (> GAP_PERIODS T)."""
        st = _optional_speed(scan_time)  # (a finite float or None)
        self._scan_time = st if st is not None and 0.0 < st <= 10.0 else None
        if t is None or self._last_stamp is None or not t > self._last_stamp:
            return False
        dt = t - self._last_stamp
        if self._scan_time is not None:
            period = self._scan_time
        elif self._dts:
            period = float(np.median(np.fromiter(self._dts, float)))
        else:
            period = DEFAULT_SCAN_PERIOD  # the first difference: nothing to compare it with (in doubt, a gap)
        gap = dt > GAP_PERIODS * period
        if not gap or not self._dts:  # (a slow LiDAR without scan_time: its first difference teaches T)
            self._dts.append(dt)
        return gap

    def _moved_previous(self, t: float | None, speed: float, wheels: float, gap: bool
                        ) -> tuple[tuple[np.ndarray, np.ndarray] | None, float, float, float]:
        """The previous scan's returns in this scan's rear-axle frame, the persistence radius [m], and the motion
        since (signed ds [m], curvature [1/m]; nan when not known: a speed that is not finite); (None, 0, nan,
        nan) when there is no usable previous scan."""
        prev = self._prev
        if prev is None or gap or t is None or not t >= prev[2]:
            return None, 0.0, math.nan, math.nan
        px, py, t0, v0, w0 = prev
        known = math.isfinite(speed) and math.isfinite(v0)
        v = speed if math.isfinite(speed) else self.vehicle.max_speed
        ds = 0.5 * ((v0 if math.isfinite(v0) else self.vehicle.max_speed) + v) * (t - t0)  # signed: backwards < 0
        kappa = math.tan(0.5 * (w0 + wheels)) / self.vehicle.wheelbase
        dx, dy, dpsi = arc_motion(ds, kappa)
        c, s = math.cos(dpsi), math.sin(dpsi)
        qx, qy = px - dx, py - dy
        return ((c * qx + s * qy, -s * qx + c * qy), PERSIST_RADIUS + PERSIST_ODOMETRY * abs(ds),
                ds if known else math.nan, kappa)

    def _wall_like(self, side: str, clearance: float, points: _Points) -> bool:
        """Is the nearest object on `side` a wall along the car (module docstring: WALL_*)?"""
        if not math.isfinite(clearance):
            return False
        veh = self.vehicle
        half_w = 0.5 * veh.width
        sign = 1.0 if side == "left" else -1.0
        x, y = points.x[points.obstacle], points.y[points.obstacle]
        lateral = sign * y - half_w
        x0, x1 = min(veh.lidar_x, veh.front_overhang), veh.front_overhang + WALL_AHEAD
        sel = (lateral > 0.0) & (lateral <= clearance + WALL_BAND) & (x >= x0) & (x <= x1)
        if not sel.any():
            return False
        xs = np.sort(x[sel])
        return float(np.max(np.diff(np.concatenate([[x0], xs, [x1]])))) <= WALL_GAP

    def _side_released(self, side: str, clearance: float, points: _Points) -> tuple[bool, float]:
        """Held by a stop on `side`, this clear scan's clearance there [m] -> (clear enough, the bar [m])."""
        cfg = self.config
        bar = max(cfg.side_distance,
                  min(cfg.side_distance + cfg.release_margin, self._before[side].median() - SIDE_NOISE))
        if clearance >= bar:
            return True, bar
        held = self._held[side]
        if held.duration() >= max(SIDE_PATIENCE, PATIENCE_PERIODS * self.scan_period) - _TIME_EPS \
                and self._wall_like(side, clearance, points):
            older, newer = held.halves()
            if newer >= older - SIDE_TREND and newer >= cfg.side_distance + SIDE_NOISE:
                return True, bar
        return False, bar

    def check(self, ranges: np.ndarray, angles: np.ndarray, speed: float, stamp: float,
              steering: float | None = 0.0, command_speed: float | None = None,
              scan_time: float | None = None, steering_sent: bool = True, speed_measured: bool = True
              ) -> SafetyVerdict:
        """Check one scan at speed [m/s] (measured), time stamp [s] and commanded steering [rad]; returns the
        latched verdict. The front zone covers the arcs between the wheels' estimated angle and the command.
        steering None: no command seen yet (judged as 0; the wheel estimate does not count as known for it).
        steering_sent: the drive already has `steering` (the safety node judges the motors' command stream: until
        a stop reaches the servo the wheels head for it); False: the command is judged before it goes out (the
        simulator's loop: the wheels still head for the previous one). Only the braking steering uses it.

        command_speed [m/s] (optional): the speed the autonomy commands (not the safety-overridden one): once
        the car is at rest a front stop releases against d(command_speed) instead of d(speed at the stop).
        None: the speed at the stop (the rule before it existed). scan_time [s] (optional): the LaserScan's
        scan_time; None or <= 0: the period is estimated from the stamps. speed_measured: `speed` is measured
        (odometry), not a bound from the commands (the tracker of moving objects then trusts the distance driven
        less when it registers the car's motion on the scan). Never raises on scan content."""
        t = _stamp(stamp)
        gap = self._period_and_gap(t, scan_time)
        wheels_before = self._wheels
        previous_command = self._command
        wheels = self._track_wheels(t if t is not None else math.nan, steering)
        heading_for = self._command if steering_sent else previous_command
        try:
            v_now = float(speed)
        except (TypeError, ValueError, OverflowError):
            v_now = math.nan
        previous, radius, ds, kappa = self._moved_previous(t, v_now, 0.5 * (wheels_before + wheels), gap)
        cfg = self.config
        self._rear.advance(t if t is not None else math.nan, ds, kappa, *_field_of_view(angles))
        verdict, points = _check(ranges, angles, speed, self.vehicle, cfg, steering, wheels, previous, radius,
                                 command_speed, self._rear)
        # this scan's obstacle points are the next one's history (none after a scan that was not analysed: in doubt)
        self._prev = None if points is _NO_POINTS or t is None else (
            points.x[points.obstacle], points.y[points.obstacle], t, v_now, wheels)
        self._rear.remember(points.x[points.obstacle], points.y[points.obstacle])
        period = self.scan_period
        motion = self._track_movers(points, t, ds, kappa, angles, ranges, bool(speed_measured))
        if not verdict.stop and motion.any:
            if math.isfinite(self._mover_contact(points, motion, v_now, steering, wheels, heading_for, period)):
                verdict = replace(verdict, stop=True, reason="mover")
        gap_s = GAP_PERIODS * period
        if gap:
            self._hold()  # no scans in between: no evidence that it stayed clear (nor that a wall stayed put)
            for m in self._held.values():
                m.clear()
            # the memories of before a stop are kept, also across a gap while driving: along a wall the car drove
            # beside, the clearance it had a moment before is still the wall's (cleared, a car 0.10 m from a wall
            # was held for ever after a scan loss: the fixed bar side_distance + release_margin, 0.15 m, is out
            # of its reach); the bar never falls below side_distance, the stop's own threshold
        sides = {"left": verdict.left_clearance, "right": verdict.right_clearance}
        if verdict.stop:
            if self._state == STATE_CLEAR:
                self._stop_speed = abs(v_now) if math.isfinite(v_now) else self.vehicle.max_speed
            if verdict.reason == "mover":
                # and the side of a mover beside the body: its release is the side's (someone who walked up and
                # stands there keeps the car stopped)
                self._causes.add("mover")
                self._causes.update(self._mover_sides(points, motion))
            elif verdict.reason != "side":
                self._causes.add("front")
            # check_scan names the front first: a side intrusion behind a front stop counts too
            self._causes.update(s for s, c in sides.items() if c < cfg.side_distance)
            if not self._causes:
                self._causes.add("front")  # (cannot happen: a "side" verdict has a side below side_distance)
            self._state = STATE_STOPPED_FRONT  # (corrected by _hold)
            self._hold()
            for m in self._held.values():
                m.clear()  # an intrusion restarts the patience
            return self._braking(verdict, points, v_now, wheels, heading_for)
        if self._state == STATE_CLEAR:
            span = max(SIDE_MEMORY, MEMORY_PERIODS * period)
            for s, c in sides.items():
                self._before[s].add(t, c, gap_s, span)
            return verdict
        release = True
        v_rel = self._stop_speed
        cmd = _optional_speed(command_speed)
        if cmd is not None and math.isfinite(v_now) and abs(v_now) <= REST_SPEED:
            v_rel = min(abs(cmd), self.vehicle.max_speed)
        if "front" in self._causes:
            # the zone the command drives into: ahead, or behind for a reverse one (travel_zones)
            release = verdict.travel_clearance >= cfg.stopping.distance(v_rel) + cfg.release_margin
        if "mover" in self._causes:
            # driven on at the speed it will be driven at, no moving object may meet the car before it could stop;
            # and the tracker has watched for a velocity's baseline since it last started again (after a gap it
            # knows nothing yet)
            at_rest = math.isfinite(v_now) and abs(v_now) <= REST_SPEED
            drive = -v_rel if at_rest and cmd is not None and cmd < 0.0 else v_rel
            since = self._movers.since  # nan: nothing tracked since it started again (no returns, prediction off)
            watched = t is not None and (math.isnan(since) or t - since >= BASELINE - _TIME_EPS)
            release = release and watched and (not motion.any or math.isinf(
                self._mover_contact(points, motion, drive, steering, wheels, heading_for, period)))
        bars: dict[str, float] = {}
        patience_span = max(SIDE_PATIENCE, PATIENCE_PERIODS * period) + period
        for s in SIDES:
            if s in self._causes:
                self._held[s].add(t, sides[s], gap_s, patience_span)
                ok, bars[s] = self._side_released(s, sides[s], points)
                release = release and ok
        if release and t is not None:
            if self._state != STATE_RELEASING or self._clear_since is None or t < self._clear_since:
                self._state = STATE_RELEASING
                self._clear_since = t
                self._clear_scans = 0
                self._last_clear = None
            if self._last_clear is None or t > self._last_clear:
                self._clear_scans += 1
                self._last_clear = t
            if t - self._clear_since >= cfg.release_time - _TIME_EPS and self._clear_scans >= RELEASE_SCANS:
                self.reset()
                # the first clear scan after the stop, never below the bar it met (else stop-go cycles would lower
                # the bar by SIDE_NOISE each time)
                for s, c in sides.items():
                    bar = bars.get(s)
                    self._before[s].add(t, max(c, bar + SIDE_NOISE) if bar is not None and c >= bar else c,
                                        gap_s, max(SIDE_MEMORY, MEMORY_PERIODS * period))
                return verdict
        else:
            self._hold()
        return self._braking(SafetyVerdict(True, "hold", verdict.front_clearance, verdict.side_clearance,
                                           verdict.stopping_distance, verdict.left_clearance,
                                           verdict.right_clearance, verdict.rear_clearance),
                             points, v_now, wheels, heading_for)

    def _track_movers(self, points: _Points, t: float | None, ds: float, kappa: float, angles: object,
                      ranges: object, measured: bool) -> Motion:
        """This scan's returns given to the tracker (safety.movers), in ascending beam order, with the car's motion
        since the previous scan (ds [m] signed, on an arc of kappa [1/m]; not finite: it starts again; `measured`:
        from a measured speed) and the whole scan's beams (`angles`, `ranges`: a beam without a return sees through
        a predicted object) -> the returns' Motion in `points`' order. A scan that was not analysed (no points)
        starts it again."""
        n = points.x.shape[0]
        if points is _NO_POINTS or t is None or n == 0 or not self.config.predict_movers:
            self._movers.reset()
            return Motion.still(n)
        order = np.argsort(points.angles, kind="stable")
        a = points.angles[order]
        try:
            all_a = np.asarray(angles, dtype=float).ravel()
            all_r = np.asarray(ranges, dtype=float).ravel()
            beams = (all_a, np.where(all_r > self.config.range_max, np.inf, all_r)) if all_a.shape == all_r.shape \
                else None
            m = self._movers.update(t, ds, kappa, points.x[order], points.y[order], points.ranges[order], a,
                                    _field_of_view(angles), measured=measured, increment=beam_spacing(all_a),
                                    beams=beams)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):  # never on scan content: in doubt, static
            self._movers.reset()
            return Motion.still(n)
        if not m.any:
            return Motion.still(n)
        vx, vy, moving = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
        vx[order], vy[order], moving[order] = m.vx, m.vy, m.moving
        return replace(m, vx=vx, vy=vy, moving=moving)

    def _mover_sides(self, points: _Points, motion: Motion) -> set[str]:
        """The sides with a moving point beside the body (x_min <= x <= x_max)."""
        x, y, _, _ = motion.points(points.x, points.y)
        body = Footprint.of(self.vehicle)
        beside = body.alongside(x)
        return {s for s, on in (("left", beside & (y > body.half_width)), ("right", beside & (y < -body.half_width)))
                if on.any()}

    def _mover_contact(self, points: _Points, motion: Motion, speed: float, steering: object, wheels: float,
                       heading_for: float, period: float) -> float:
        """mover_contact of this scan's moving returns, the car driven on for one more scan period first (the
        next scan could only stop it then)."""
        x, y, vx, vy = motion.points(points.x, points.y)
        return mover_contact(x, y, vx, vy, speed, steering, wheels, self.vehicle, self.config, lead=period,
                             heading_for=heading_for)

    def _braking(self, verdict: SafetyVerdict, points: _Points, speed: float, wheels: float,
                 heading_for: float) -> SafetyVerdict:
        """`verdict` (a stop) with the steering to brake on (`brake_steering`) when it is not the command's; the
        wheel estimate then follows the angle held, not the command. Not for a contact, a scan that could not be
        analysed (no points: "blind", "too_close", "invalid_scan"), nor before the wheels' angle is known
        (wheels_known: a car started with its wheels turned)."""
        if (verdict.reason in ("contact", "blind", "too_close", "invalid_scan") or points is _NO_POINTS
                or not self.wheels_known):
            return verdict
        try:
            held = brake_steering(points.x[points.obstacle], points.y[points.obstacle], speed, self._command, wheels,
                                  self.vehicle, self.config, heading_for=heading_for)
        except (ValueError, FloatingPointError, MemoryError):  # never on scan content: in doubt, the stop as it is
            held = None
        if held is None:
            return verdict
        self._command = held
        return replace(verdict, brake_steering=held)
