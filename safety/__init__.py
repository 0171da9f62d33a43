"""Stopping distance and the safety check (depends on models only)."""

from mpc_wall.safety.monitor import SafetyConfig, SafetyMonitor, SafetyVerdict, check_scan
from mpc_wall.safety.stopping import StoppingDistance

__all__ = ["SafetyConfig", "SafetyMonitor", "SafetyVerdict", "StoppingDistance", "check_scan"]
