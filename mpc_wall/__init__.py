"""mpc_wall: LiDAR wall following with MPC (and the seed's PD) for Ackermann cars."""

from mpc_wall.config import FollowerConfig, FrontTurnConfig, PDGains, SeekConfig
from mpc_wall.follower import SOURCES, DriveCommand, Percept, WallFollower
from mpc_wall.perception import FrontWall, PerceptionConfig, WallEstimate

__all__ = [
    "SOURCES",
    "DriveCommand",
    "FollowerConfig",
    "FrontTurnConfig",
    "FrontWall",
    "PDGains",
    "Percept",
    "PerceptionConfig",
    "SeekConfig",
    "WallEstimate",
    "WallFollower",
]
__version__ = "0.1.0"
