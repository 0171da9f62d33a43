"""Safety check: scan + beam angles + speed + footprint -> stop or not.

Geometry (rear-axle frame, x forward, y left; body from x = -rear_overhang to
x = front_overhang, |y| <= width / 2):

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
* Side zones: beside the body, front_overhang >= x >= -rear_overhang.
  Clearance c_s = min (|y| - width/2) [m]. Stop when c_s < side_distance
  (a fixed, smaller margin: someone walking towards the car).
* A point inside the footprint is a contact: stop.
* REP 117 range semantics: +inf = no return (free), -inf = closer than range_min
  (an obstacle at the sensor: stop when the beam points into the front cone),
  NaN = error (ignored, but when more than blind_fraction of the front-cone beams
  are unusable the car is blind ahead and stops).

`check_scan` is a pure function; `SafetyMonitor` adds release hysteresis.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from models import VehicleParams
from models.lidar import to_rear_axle
from models.validation import require_number
from safety.stopping import StoppingDistance

CLEAR = "clear"
SIDE_NOISE = 0.02  # [m] range-noise allowance when a side stop's release compares with the clearance before it
SIDE_MEMORY = 1.0  # [s] the clear scans this long before a stop give the side clearance the car had
SIDE_PATIENCE = 2.0  # [s] a steady side clearance this long releases a side stop (nothing is closing in)
_SIDE_SEEN_MAX = 256  # entries of the side memory (40 Hz x SIDE_MEMORY is 40; a frozen stamp cannot grow it)


def _stamp(stamp: object) -> float | None:
    """A scan stamp as a finite float [s], or None (NaN, inf, None, not a number)."""
    try:
        t = float(stamp)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return t if math.isfinite(t) else None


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
    """

    stopping: StoppingDistance = field(default_factory=StoppingDistance)
    side_distance: float = 0.05
    lateral_margin: float = 0.05
    blind_fraction: float = 0.5
    release_margin: float = 0.10
    release_time: float = 0.20
    range_max: float = 30.0

    def __post_init__(self) -> None:
        if not isinstance(self.stopping, StoppingDistance):
            raise ValueError("SafetyConfig.stopping must be a StoppingDistance")
        for name in ("side_distance", "lateral_margin", "blind_fraction", "release_margin",
                     "release_time", "range_max"):
            require_number("SafetyConfig", name, getattr(self, name), minimum=0.0)
        if not 0.0 < self.blind_fraction <= 1.0:
            raise ValueError("SafetyConfig.blind_fraction must be in (0, 1]")
        if self.range_max <= 0.0:
            raise ValueError("SafetyConfig.range_max must be > 0")


@dataclass(frozen=True)
class SafetyVerdict:
    """Result of one safety check.

    Attributes:
        stop: True when the car must stop now.
        reason: "clear", "front", "side", "contact", "too_close", "blind" or "invalid_scan".
        front_clearance: free distance ahead of the bumper [m] (inf if nothing seen).
        side_clearance: lateral clearance of the body [m] (inf if nothing seen).
        stopping_distance: d(v) used for the front zone [m].
    """

    stop: bool
    reason: str
    front_clearance: float
    side_clearance: float
    stopping_distance: float


# below this path curvature [1/m] the zone is the straight rectangle
_STRAIGHT_CURVATURE = 1e-3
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


def front_clearance(x: np.ndarray, y: np.ndarray, curvature: float, bumper: float, zone_w: float) -> float:
    """Smallest clearance [m] of rear-axle-frame points in the zone swept by the bumper on a path of
    curvature [1/m] (positive = left turn); inf when none is in the zone."""
    if abs(curvature) < _STRAIGHT_CURVATURE:
        front = (x > bumper) & (np.abs(y) <= zone_w)
        return float(np.min(x[front]) - bumper) if front.any() else math.inf
    radius = 1.0 / abs(curvature)
    yl = y if curvature > 0.0 else -y  # mirror a right turn into a left turn
    dy = yl - radius
    rho = np.hypot(x, dy)
    r_in = max(radius - zone_w, 0.0)
    r_out = math.hypot(bumper, radius + zone_w)
    in_band = (rho >= r_in) & (rho <= r_out)
    if not in_band.any():
        return math.inf
    # angle about C travelled from the bumper centre to the point (counter-clockwise)
    bumper_angle = math.atan2(-radius, bumper)
    ahead = np.mod(np.arctan2(dy[in_band], x[in_band]) - bumper_angle, 2.0 * math.pi)
    forward = ahead < math.pi
    if not forward.any():
        return math.inf
    return float(np.min(ahead[forward]) * math.hypot(bumper, radius))


def check_scan(
    ranges: np.ndarray,
    angles: np.ndarray,
    speed: float,
    vehicle: VehicleParams,
    config: SafetyConfig,
    steering: float = 0.0,
    steering_now: float | None = None,
) -> SafetyVerdict:
    """Pure safety check of one scan at speed [m/s]; never raises on scan content.

    steering is the commanded angle [rad]; steering_now, if given, the wheels' actual angle [rad]:
    the front zone then covers every arc between the two.
    """
    v = abs(float(speed)) if math.isfinite(float(speed)) else vehicle.max_speed
    delta = _steering(steering, vehicle)
    deltas = (delta,)
    if steering_now is not None:
        now = _steering(steering_now, vehicle)
        if abs(now - delta) > _STEERING_SAMPLE:
            n = 1 + int(math.ceil(abs(now - delta) / _STEERING_SAMPLE))
            deltas = tuple(float(d) for d in np.linspace(now, delta, n))
    d_stop = config.stopping.distance(v)
    try:
        r = np.asarray(ranges, dtype=float).ravel()
        a = np.asarray(angles, dtype=float).ravel()
    except (TypeError, ValueError):
        return SafetyVerdict(True, "invalid_scan", 0.0, 0.0, d_stop)
    if r.shape != a.shape or r.size == 0 or not np.all(np.isfinite(a)):
        return SafetyVerdict(True, "invalid_scan", 0.0, 0.0, d_stop)

    half_w = 0.5 * vehicle.width
    bumper = vehicle.front_overhang
    zone_w = half_w + config.lateral_margin
    # beams whose rays cross the front zone within d_stop of the bumper
    lidar_to_far = max(bumper + d_stop - vehicle.lidar_x, 1e-3)
    cone = np.abs(a) <= math.atan2(zone_w, lidar_to_far)
    with np.errstate(invalid="ignore"):
        if cone.any():
            if np.any(cone & (r == -np.inf)):
                return SafetyVerdict(True, "too_close", 0.0, math.inf, d_stop)
            # unusable: NaN, 0 or negative (+inf > 0 is a valid "no return"; -inf was handled above)
            n_unusable = np.count_nonzero(cone & ~(r > 0.0))
            if n_unusable > config.blind_fraction * np.count_nonzero(cone):
                return SafetyVerdict(True, "blind", 0.0, math.inf, d_stop)
        ok = (r > 0.0) & (r <= config.range_max)  # drops NaN, +-inf, <= 0 (range_max is finite)
    r = r[ok]
    a = a[ok]
    x, y = to_rear_axle(r * np.cos(a), r * np.sin(a), vehicle.lidar_x, vehicle.lidar_y)
    ay = np.abs(y)

    along_body = (x >= -vehicle.rear_overhang) & (x <= bumper)
    inside = along_body & (ay <= half_w)
    if inside.any():
        return SafetyVerdict(True, "contact", 0.0, 0.0, d_stop)
    xf, yf = x[~along_body], y[~along_body]
    front_clear = min(front_clearance(xf, yf, math.tan(d) / vehicle.wheelbase, bumper, zone_w) for d in deltas)
    side = along_body & (ay > half_w)
    side_clear = float(np.min(ay[side]) - half_w) if side.any() else math.inf

    if front_clear < d_stop:
        return SafetyVerdict(True, "front", front_clear, side_clear, d_stop)
    if side_clear < config.side_distance:
        return SafetyVerdict(True, "side", front_clear, side_clear, d_stop)
    return SafetyVerdict(False, CLEAR, front_clear, side_clear, d_stop)


class SafetyMonitor:
    """`check_scan` with release hysteresis (one verb: `check`).

    Once stopped, the stop holds until the scan is clear and, for each zone that
    triggered the stop while it was held, clear with a margin, continuously for
    release_time [s]:

    * front (any reason but "side"): clearance >= the stopping distance at the speed
      the car had when it stopped + release_margin;
    * side ("side", "contact"): clearance >= side_distance + release_margin, or, if the
      car was driving closer than that before the stop (a wall followed at d = 0.25 m
      puts the body 0.10 m from it), >= the largest side clearance of the clear scans in
      the SIDE_MEMORY before the stop less SIDE_NOISE (never below side_distance): a wall
      beside the car keeps its clearance, something closing in from the side does not set
      the bar (it was farther away a moment before); or, whatever came before, once the
      side clearance has stayed within SIDE_NOISE of itself and >= side_distance +
      SIDE_NOISE for SIDE_PATIENCE while held (nothing is closing in: the car itself may
      have come closer, along a wall that converges or after a doorway).

    This keeps a car from creeping into an obstacle in stop-go cycles. A zone that did
    not trigger needs no margin. A stopped car cannot gain side clearance by itself: with
    a fixed side margin, one spurious return beside it (a noise spike) would hold a car
    that follows a wall closely for good.
    """

    def __init__(self, vehicle: VehicleParams, config: SafetyConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config if config is not None else SafetyConfig()
        self._stopped = False
        self._stop_speed = 0.0
        self._clear_since: float | None = None
        self._front_stop = False  # the front zone triggered the held stop (its release needs the margin)
        self._side_stop = False  # ... the side zone
        # (stamp [s], side clearance [m]) of the clear scans before a stop
        self._side_seen: deque[tuple[float, float]] = deque(maxlen=_SIDE_SEEN_MAX)
        self._steady: tuple[float, float, float] | None = None  # held: (since [s], min, max side clearance [m])
        self._wheels = 0.0  # estimate of the wheels' actual steering angle [rad]
        self._command = 0.0  # last commanded steering [rad]
        self._last_stamp: float | None = None

    @property
    def stopped(self) -> bool:
        return self._stopped

    def configure(self, config: SafetyConfig) -> None:
        """Use `config` from the next check on, keeping the latched state: a held stop stays held until the
        new configuration's release conditions are met (a runtime parameter change must not release it)."""
        if not isinstance(config, SafetyConfig):
            raise ValueError(f"SafetyMonitor.configure needs a SafetyConfig, got {type(config).__name__}")
        self.config = config
        self._clear_since = None  # the new release conditions must hold for release_time from now on
        self._steady = None

    def reset(self) -> None:
        """Release the stop (the steering estimate is kept: the wheels do not move on a reset)."""
        self._stopped = False
        self._stop_speed = 0.0
        self._clear_since = None
        self._front_stop = self._side_stop = False
        self._side_seen.clear()
        self._steady = None

    def _remember_side(self, t: float | None, side_clearance: float) -> None:
        """Keep the side clearance [m] of a clear scan at stamp t [s] for SIDE_MEMORY (no stamp: not kept; a
        repeated stamp keeps the larger clearance; a stamp going backwards drops the entries after it)."""
        if t is None:
            return
        seen = self._side_seen
        while seen and seen[-1][0] > t:
            seen.pop()
        if seen and seen[-1][0] == t:
            side_clearance = max(side_clearance, seen.pop()[1])
        seen.append((t, side_clearance))
        while seen[0][0] < t - SIDE_MEMORY:
            seen.popleft()

    def _patient(self, t: float | None, side_clearance: float) -> bool:
        """Held: has the side clearance [m] been steady (within SIDE_NOISE) and >= side_distance + SIDE_NOISE
        for SIDE_PATIENCE up to this scan at t [s]?"""
        if t is None or side_clearance < self.config.side_distance + SIDE_NOISE:
            self._steady = None
            return False
        st = self._steady
        if st is None or t < st[0] or max(st[2], side_clearance) - min(st[1], side_clearance) > SIDE_NOISE:
            self._steady = (t, side_clearance, side_clearance)
            return False
        self._steady = (st[0], min(st[1], side_clearance), max(st[2], side_clearance))
        return t - st[0] >= SIDE_PATIENCE

    def _track_wheels(self, stamp: float, steering: float) -> float:
        """Move the wheel-angle estimate towards the previous command at the servo's rate limit
        over the time since the last check; returns the estimate at this scan [rad]."""
        if math.isfinite(stamp):
            if self._last_stamp is not None and stamp > self._last_stamp:
                dt = min(stamp - self._last_stamp, 1.0)
                step = self.vehicle.max_steering_rate * dt
                self._wheels += max(-step, min(step, self._command - self._wheels))
            self._last_stamp = stamp
        self._command = _steering(steering, self.vehicle)
        return self._wheels

    def check(self, ranges: np.ndarray, angles: np.ndarray, speed: float, stamp: float,
              steering: float = 0.0) -> SafetyVerdict:
        """Check one scan at speed [m/s], time stamp [s] and commanded steering [rad]; returns the latched
        verdict. The front zone covers the arcs between the wheels' estimated angle and the command."""
        t = _stamp(stamp)
        wheels = self._track_wheels(t if t is not None else math.nan, steering)
        verdict = check_scan(ranges, angles, speed, self.vehicle, self.config, steering, steering_now=wheels)
        if verdict.stop:
            if not self._stopped:
                self._stop_speed = abs(float(speed)) if math.isfinite(float(speed)) else self.vehicle.max_speed
            self._stopped = True
            self._front_stop |= verdict.reason != "side"
            self._side_stop |= verdict.reason in ("side", "contact")
            self._clear_since = None
            self._steady = None
            return verdict
        if not self._stopped:
            self._remember_side(t, verdict.side_clearance)
            return verdict
        cfg = self.config
        need_front = cfg.stopping.distance(self._stop_speed) + cfg.release_margin if self._front_stop else 0.0
        side_before = max((c for _, c in self._side_seen), default=math.inf)
        need_side = (max(cfg.side_distance, min(cfg.side_distance + cfg.release_margin, side_before - SIDE_NOISE))
                     if self._side_stop else 0.0)
        side = verdict.side_clearance
        side_ok = side >= need_side
        if self._side_stop:
            side_ok = self._patient(t, side) or side_ok
        if verdict.front_clearance >= need_front and side_ok and t is not None:
            if self._clear_since is None or t < self._clear_since:
                self._clear_since = t
            if t - self._clear_since >= self.config.release_time:
                self.reset()
                # the first clear scan after the stop; never below the bar just met (stop-go cycles must not
                # lower it a step each time)
                self._remember_side(t, max(side, need_side + SIDE_NOISE) if side >= need_side else side)
                return verdict
        else:
            self._clear_since = None
        return SafetyVerdict(True, "hold", verdict.front_clearance, verdict.side_clearance,
                             verdict.stopping_distance)
