"""mpc_wall: LiDAR wall following with MPC (and the seed's PD) for Ackermann cars.

The repo's top-level folders install as sub-packages of this one: `mpc_wall.models` (models/),
`mpc_wall.safety` (safety/), `mpc_wall.sim` (sim/), `mpc_wall.nodes` (nodes/). The public names
below are loaded on first use (PEP 562), so `import mpc_wall.models` or `import mpc_wall.safety`
does not pull in the controllers (CasADi, OSQP).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "FollowerConfig": "mpc_wall.config",
    "FrontTurnConfig": "mpc_wall.config",
    "PDGains": "mpc_wall.config",
    "SeekConfig": "mpc_wall.config",
    "SOURCES": "mpc_wall.command",
    "DriveCommand": "mpc_wall.command",
    "Percept": "mpc_wall.command",
    "WallFollower": "mpc_wall.follower",
    "FrontWall": "mpc_wall.perception",
    "PerceptionConfig": "mpc_wall.perception",
    "WallEstimate": "mpc_wall.perception",
}

__all__ = sorted(_EXPORTS)
__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mpc_wall' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
