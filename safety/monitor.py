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

from mpc_wall.models import VehicleParams
from mpc_wall.models.lidar import to_rear_axle
from mpc_wall.models.validation import require_number
from mpc_wall.safety.stopping import StoppingDistance

CLEAR = "clear"
SIDE_NOISE = 0.02  # [m] range-noise allowance of a side clearance compared with one from before (a median)
SIDE_MEMORY = 1.0  # [s] the clear scans this long before a stop give the side clearance the car had
SIDE_PATIENCE = 2.0  # [s] held this long with the side clearance not closing in releases a side stop
SIDE_TREND = 0.005  # [m] ... "not closing in": the last half's median not below the first half's by more
SIDE_GAP = 0.25  # [s] a gap between scans longer than this restarts the side memories and the release timer
_SIDE_MAX = 512  # entries per side memory (40 Hz x SIDE_PATIENCE is 80; a frozen stamp cannot grow it)


def _stamp(stamp: object) -> float | None:
    """A scan stamp as a finite float [s], or None (NaN, inf, None, bool, str, bytes, not a number)."""
    if isinstance(stamp, (bool, str, bytes)):
        return None
    try:
        t = float(stamp)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return None
    return t if math.isfinite(t) else None


class _SideMemory:
    """Side clearances [m] of consecutive scans with their stamps [s], newest last, within `span` [s]."""

    def __init__(self, span: float) -> None:
        self.span = span
        self._t: deque[float] = deque(maxlen=_SIDE_MAX)
        self._c: deque[float] = deque(maxlen=_SIDE_MAX)

    def clear(self) -> None:
        self._t.clear()
        self._c.clear()

    def add(self, t: float | None, clearance: float) -> None:
        """Add a scan (no stamp: not kept; a repeated stamp keeps the smaller clearance; a stamp going backwards
        or after a gap > SIDE_GAP restarts the memory)."""
        if t is None:
            return
        ts, cs = self._t, self._c
        if ts and (t < ts[-1] or t - ts[-1] > SIDE_GAP):
            self.clear()
        if ts and t == ts[-1]:
            cs[-1] = min(cs[-1], clearance)
            return
        ts.append(t)
        cs.append(clearance)
        while ts[0] < t - self.span:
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
    caused the stop while it was held, clear with a margin, continuously for
    release_time [s]:

    * front (any reason but "side"): clearance >= the stopping distance at the speed
      the car had when it stopped + release_margin;
    * side ("side", "contact", or a side clearance < side_distance behind a front stop):
      clearance >= side_distance + release_margin, or, if the car was driving closer
      than that before the stop (a wall followed at d = 0.25 m puts the body 0.10 m from
      it), >= the median side clearance of the clear scans in the SIDE_MEMORY before the
      stop less SIDE_NOISE (never below side_distance): a wall beside the car keeps its
      clearance; something closing in from the side does not set the bar (it was farther
      away a moment before); or, whatever came before, once the car has been held for
      SIDE_PATIENCE with the side clearance not closing in (the median of the last half
      not below the first half's by more than SIDE_TREND) and its last half's median
      >= side_distance + SIDE_NOISE: the car itself may have come closer (a converging
      wall, a doorway just passed), or someone stands beside it.

    Medians, not single scans: a side clearance is the minimum over many noisy beams
    (1 cm range noise spreads it by ~2 cm from scan to scan). This keeps a car from
    creeping into an obstacle in stop-go cycles. A zone that did not cause the stop
    needs no margin. A stopped car cannot gain side clearance by itself: with a fixed
    side margin, one spurious return beside it (a noise spike) would hold a car that
    follows a wall closely for good.
    """

    def __init__(self, vehicle: VehicleParams, config: SafetyConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config if config is not None else SafetyConfig()
        self._stopped = False
        self._stop_speed = 0.0
        self._clear_since: float | None = None
        self._front_stop = False  # the front zone caused the held stop (its release needs the margin)
        self._side_stop = False  # ... the side zone
        self._before = _SideMemory(SIDE_MEMORY)  # clear scans before a stop
        self._held = _SideMemory(SIDE_PATIENCE + 0.05)  # clear scans while held by a side stop
        self._wheels = 0.0  # estimate of the wheels' actual steering angle [rad]
        self._command = 0.0  # last commanded steering [rad]
        self._last_stamp: float | None = None

    @property
    def stopped(self) -> bool:
        return self._stopped

    def configure(self, config: SafetyConfig) -> None:
        """Use `config` from the next check on, keeping the latched state: a held stop stays held until the
        new configuration's release conditions are met for release_time (a runtime parameter change must not
        release it). The same configuration again changes nothing."""
        if not isinstance(config, SafetyConfig):
            raise ValueError(f"SafetyMonitor.configure needs a SafetyConfig, got {type(config).__name__}")
        if config == self.config:
            return
        self.config = config
        self._clear_since = None
        self._held.clear()

    def reset(self) -> None:
        """Release the stop (the steering estimate is kept: the wheels do not move on a reset)."""
        self._stopped = False
        self._stop_speed = 0.0
        self._clear_since = None
        self._front_stop = self._side_stop = False
        self._before.clear()
        self._held.clear()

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

    def _side_released(self, side: float) -> tuple[bool, float]:
        """Held by a side stop, this clear scan's side clearance [m] -> (side clear enough, the bar [m])."""
        cfg = self.config
        bar = max(cfg.side_distance, min(cfg.side_distance + cfg.release_margin, self._before.median() - SIDE_NOISE))
        if side >= bar:
            return True, bar
        held = self._held
        if held.duration() >= SIDE_PATIENCE:
            older, newer = held.halves()
            if newer >= older - SIDE_TREND and newer >= cfg.side_distance + SIDE_NOISE:
                return True, bar
        return False, bar

    def check(self, ranges: np.ndarray, angles: np.ndarray, speed: float, stamp: float,
              steering: float = 0.0) -> SafetyVerdict:
        """Check one scan at speed [m/s], time stamp [s] and commanded steering [rad]; returns the latched
        verdict. The front zone covers the arcs between the wheels' estimated angle and the command."""
        t = _stamp(stamp)
        if t is not None and self._last_stamp is not None and t - self._last_stamp > SIDE_GAP:
            self._clear_since = None  # no scans in between: no evidence that it stayed clear
        wheels = self._track_wheels(t if t is not None else math.nan, steering)
        cfg = self.config
        verdict = check_scan(ranges, angles, speed, self.vehicle, cfg, steering, steering_now=wheels)
        if verdict.stop:
            if not self._stopped:
                self._stop_speed = abs(float(speed)) if math.isfinite(float(speed)) else self.vehicle.max_speed
            self._stopped = True
            self._front_stop |= verdict.reason != "side"
            # check_scan names the front first: a side intrusion behind a front stop counts too
            self._side_stop |= verdict.reason in ("side", "contact") or (
                verdict.reason == "front" and verdict.side_clearance < cfg.side_distance)
            self._clear_since = None
            self._held.clear()  # an intrusion restarts the patience
            return verdict
        if not self._stopped:
            self._before.add(t, verdict.side_clearance)
            return verdict
        need_front = cfg.stopping.distance(self._stop_speed) + cfg.release_margin if self._front_stop else 0.0
        side_ok, bar = True, 0.0
        if self._side_stop:
            self._held.add(t, verdict.side_clearance)
            side_ok, bar = self._side_released(verdict.side_clearance)
        if verdict.front_clearance >= need_front and side_ok and t is not None:
            if self._clear_since is None or t < self._clear_since:
                self._clear_since = t
            if t - self._clear_since >= cfg.release_time:
                self.reset()
                # the first clear scan after the stop, never below the bar it met (else stop-go cycles would lower
                # the bar by SIDE_NOISE each time)
                side = verdict.side_clearance
                self._before.add(t, max(side, bar + SIDE_NOISE) if side >= bar else side)
                return verdict
        else:
            self._clear_since = None
        return SafetyVerdict(True, "hold", verdict.front_clearance, verdict.side_clearance,
                             verdict.stopping_distance)
