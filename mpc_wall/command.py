"""What a control law answers (`DriveCommand`) and what it sees of one scan (`Percept`).

Its own module so that the laws (mpc_wall.corridor_mpc, mpc_wall.pursuit, ...) and the `WallFollower` that
dispatches to them can both import it without importing each other (no import circle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mpc_wall.models.lidar import Scan
from mpc_wall.perception import FrontWall, WallEstimate

if TYPE_CHECKING:  # the tracker's module imports scipy; the commands need only its type
    from mpc_wall.safety.movers import Motion

SOURCES = ("pd", "front_turn", "no_wall", "invalid_scan", "no_returns",
           "mpc", "mpc_wait", "mpc_shifted", "pd_fallback", "stop", "pp", "pp_no_path", "free_arc", "reverse")
#: the sources of a command from a fresh QP solution (the MPC tracking its path, or waiting at its end)
SOLVED = ("mpc", "mpc_wait")


@dataclass(frozen=True)
class DriveCommand:
    """One command for the car.

    Attributes:
        steering_angle: front wheel angle, positive left [rad].
        speed: forward speed [m/s] (negative only for source "reverse": the supervisor backs the car up).
        source: which law produced it (see SOURCES).
        stamp: time stamp of the scan it answers [s].
        distance_error: measured distance - desired [m] (nan without a wall).
        wall: the side-wall estimate used (None if the scan was unusable).
        front: the wall ahead (None if the scan was unusable).
        solve_time: MPC solve time [s] (0 for other laws).
        iterations: MPC solver iterations.
        slack: largest soft-constraint violation in the MPC plan [m].
        predicted_path: MPC plan (x, y) in the rear-axle frame [m], shape (N+1, 2), or None; for "pp" the
            reference path it pursues (mpc_wall.reference), in the same frame.
    """

    steering_angle: float
    speed: float
    source: str
    stamp: float = 0.0
    distance_error: float = math.nan
    wall: WallEstimate | None = None
    front: FrontWall | None = None
    solve_time: float = 0.0
    iterations: int = 0
    slack: float = 0.0
    predicted_path: np.ndarray | None = None


@dataclass(frozen=True)
class Percept:
    """What the controllers see of one scan (motion: the velocities of its returns, safety.movers; None = all
    static)."""

    scan: Scan
    wall: WallEstimate
    front: FrontWall
    stamp: float
    speed: float
    motion: Motion | None = None
