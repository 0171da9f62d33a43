"""The drive's speed loop: the actuator model the simulated car runs and the follower's speed estimate assumes.

A speed command v_c [m/s] issued at time t acts on the drive from t + latency [s] (compute and actuation: the
MPC's `MPCConfig.delay`, the simulator's `DynamicsConfig.latency`) until the next command acts. While it acts the
speed v [m/s] moves towards it at the drive's limits, over h [s]:

    v+ = v + clip(v_c - v, lo h, hi h),    |v+| <= max_speed,

    (lo, hi) = (-max_decel, max_accel) [m/s^2] forwards, (-max_accel, max_decel) backwards (v < 0, or at rest
    towards a reverse command): speeding up at max_accel and braking at max_decel whichever way the car rolls.

`DriveQueue` holds the commands issued but not yet acting, so that an estimate integrated from scan to scan
applies each command when the drive does, not when it was issued (one latency early otherwise: at the drive's
3-4 m/s^2 and a 0.02 s latency, 0.06-0.08 m/s ahead of the car whenever it speeds up or brakes).
"""

from __future__ import annotations

import math
from collections import deque

from mpc_wall.models.params import VehicleParams
from mpc_wall.models.validation import require_number

#: [s] commands acting within this of a step's start count as acting from it (float round-off of stamps)
TIME_EPS = 1e-9


def speed_limits(v: float, v_c: float, veh: VehicleParams) -> tuple[float, float]:
    """(lower, upper) bound of dv/dt [m/s^2] at speed v [m/s] towards the command v_c [m/s] (module docstring)."""
    if v < 0.0 or (v == 0.0 and v_c < 0.0):
        return -veh.max_accel, veh.max_decel
    return -veh.max_decel, veh.max_accel


def speed_after(v: float, v_c: float, h: float, veh: VehicleParams) -> float:
    """The speed [m/s] after h [s] >= 0 of the command v_c [m/s] acting from speed v [m/s] (module docstring), the
    limits taken at v: exact unless the speed crosses zero within h (a car braking to reverse), where it keeps the
    braking rate past zero, at most |max_decel - max_accel| h from the exact switch (the simulator does the same
    within each of its 5 ms sub-steps)."""
    lo, hi = speed_limits(v, v_c, veh)
    v_new = v + max(lo * h, min(hi * h, v_c - v))
    return max(-veh.max_speed, min(veh.max_speed, v_new))


class DriveQueue:
    """The commands issued to the drive and the one acting now: `issue` one, `advance` the speed by the time
    since the last advance. A pure model (no clock of its own): times are the spans given to `advance`. A command
    acts from its time until a later-issued one's; with one latency they act in the order issued, and after the
    latency is lowered (`copy_from` into a queue with a shorter one) a new command due before older ones still in
    flight supersedes them."""

    def __init__(self, latency: float) -> None:
        """latency: issue -> acting [s] (>= 0; 0: a command acts from the moment it is issued)."""
        require_number("DriveQueue", "latency", latency, minimum=0.0)
        self.latency = float(latency)
        self.acting = 0.0                                   # the command acting now [m/s] (a car starts at rest)
        self._pending: deque[list[float]] = deque()         # [time until it acts [s], speed [m/s]], oldest first

    def issue(self, speed: float) -> None:
        """A command [m/s] (any real number, numpy's too) given to the drive now; it acts `latency` from now.
        Raises ValueError if it is not a finite number (nothing is queued then)."""
        try:
            v = math.nan if isinstance(speed, bool) else float(speed)
        except (TypeError, ValueError, OverflowError):
            v = math.nan
        if not math.isfinite(v):
            raise ValueError(f"DriveQueue.issue: speed must be a finite number, got {speed!r}")
        if self.latency <= 0.0:
            self._pending.clear()
            self.acting = v
        else:
            self._pending.append([self.latency, v])

    def advance(self, v: float, dt: float, veh: VehicleParams) -> float:
        """The speed [m/s] dt [s] from now, from v [m/s] now (finite), each command acting over its share of the
        span (dt not a finite number: no time passes)."""
        left = max(0.0, float(dt)) if math.isfinite(dt) else 0.0
        pending = self._pending
        while True:
            due = [i for i, item in enumerate(pending) if item[0] <= TIME_EPS]
            if due:  # the latest command due acts; any issued before it will never act (a latency lowered)
                for _ in range(due[-1]):
                    pending.popleft()
                self.acting = pending.popleft()[1]
            if left <= 0.0:
                return v
            h = min(left, min(item[0] for item in pending)) if pending else left
            v = speed_after(v, self.acting, h, veh)
            for item in pending:
                item[0] -= h
            left -= h

    def reset(self, speed: float = 0.0) -> None:
        """Forget every pending command; `speed` [m/s] acts now."""
        self._pending.clear()
        self.acting = float(speed)

    def copy_from(self, other: DriveQueue) -> None:
        """Take over another queue's state (the pending commands and the acting one; the latency stays)."""
        self._pending = deque([list(item) for item in other._pending])
        self.acting = other.acting
