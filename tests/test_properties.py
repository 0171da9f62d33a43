"""Property-based tests: every input the world can produce gives a bounded, finite, safe command."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mpc_wall import FollowerConfig, WallFollower
from mpc_wall.models import VehicleParams
from mpc_wall.models.lidar import MIN_RANGE
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.safety import SafetyConfig, check_scan

CAR = VehicleParams()
NASTY = [math.nan, math.inf, -math.inf, -1.0, 0.0, 5e-324, 1e-310, 1e30, -1e30, 0.02, 0.5, 1.0, 3.0, 29.9, 31.0]
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                    derandomize=True)


@st.composite
def scans(draw):
    n = draw(st.one_of(st.integers(0, 12), st.sampled_from([100, 1080, 1081]), st.integers(0, 4000)))
    kind = draw(st.sampled_from(["nasty", "wall", "mixed"]))
    if kind == "nasty":
        values = draw(st.lists(st.sampled_from(NASTY), min_size=1, max_size=8))
        idx = draw(st.lists(st.integers(0, len(values) - 1), min_size=n, max_size=n)) if n <= 50 else None
        r = np.array([values[i] for i in idx]) if idx is not None else np.resize(np.array(values), n)
    else:
        # a plausible wall with corrupted beams
        d = draw(st.floats(0.05, 5.0))
        a = np.linspace(-2.35, 2.35, max(n, 1))[:n]
        with np.errstate(divide="ignore"):
            r = np.where(np.sin(a) < -1e-3, d / np.abs(np.sin(a) + 1e-12), np.inf)
        if kind == "mixed" and n:
            bad = draw(st.lists(st.integers(0, n - 1), max_size=min(n, 30)))
            r[bad] = draw(st.sampled_from(NASTY))
    dtype = draw(st.sampled_from([np.float64, np.float32]))
    with np.errstate(over="ignore"):
        r = r.astype(dtype)
    angle_min = draw(st.one_of(st.sampled_from([-2.35, -math.pi, 0.0, math.nan, math.inf, -100.0]),
                               st.floats(-7.0, 7.0)))
    inc = draw(st.one_of(st.sampled_from([0.0, -0.0044, 0.0044, 0.0475, math.nan, -math.inf, 1e-12, 3.0]),
                         st.floats(-0.1, 0.1)))
    angle_max = draw(st.one_of(st.none(), st.floats(-7.0, 7.0), st.just(math.nan)))
    stamp = draw(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(0.0)))
    return r, angle_min, inc, angle_max, stamp


def assert_safe(cmd, cfg):
    assert math.isfinite(cmd.steering_angle)
    assert abs(cmd.steering_angle) <= cfg.vehicle.max_steering_angle
    assert math.isfinite(cmd.speed)
    if cmd.source == "reverse":  # the supervisor's back-up, at a walking pace
        from mpc_wall.controllers import REVERSE_SPEED
        assert -min(REVERSE_SPEED, cfg.velocity) <= cmd.speed <= 0.0
    else:
        assert 0.0 <= cmd.speed <= cfg.velocity
    assert math.isfinite(cmd.stamp)
    if cmd.source in ("invalid_scan", "no_returns", "stop"):
        assert cmd.speed == 0.0


@pytest.fixture(scope="module", params=["pd", "mpc"])
def follower(request):
    # the MPC's wall-clock cap lifted (max_iter still bounds): a loaded machine must not change the answers
    return WallFollower(FollowerConfig(side=-1, velocity=2.0, desired_distance=0.8, controller=request.param,
                                       mpc=MPCConfig(time_limit=1.0)))


@SETTINGS
@given(scan=scans())
def test_step_never_raises_and_is_bounded(follower, scan):
    r, a0, inc, amax, stamp = scan
    with np.errstate(all="ignore"):
        usable = np.isfinite(r) & (r > MIN_RANGE) & (r <= 30.0)  # models.lidar.parse_scan's validity rule
    cmd = follower.step(r, a0, inc, stamp, angle_max=amax)
    assert_safe(cmd, follower.config)
    if r.size == 0 or not math.isfinite(a0) or not math.isfinite(inc):
        assert cmd.source == "invalid_scan"
    if not usable.any():
        assert cmd.source in ("invalid_scan", "no_returns")
        assert cmd.speed == 0.0


@SETTINGS
@given(stamps=st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1.0])),
                       min_size=2, max_size=20))
def test_stamps_repeated_backwards_or_nan(follower, stamps):
    a = np.linspace(-2.35, 2.35, 100)
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(a) < -1e-3, 0.8 / np.abs(np.sin(a)), np.inf)
    for t in stamps:
        cmd = follower.step(r, -2.35, 4.7 / 99, t)
        assert_safe(cmd, follower.config)
        assert cmd.speed > 0.0  # a good scan keeps the car moving whatever the clock does


@SETTINGS
@given(scan=scans(), speed=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0.0, 4.0)))
def test_safety_check_never_raises(scan, speed):
    r, a0, inc, _, _ = scan
    with np.errstate(all="ignore"):  # the drawn geometry may be inf / nan: the angles too (the point of the test)
        angles = (a0 + inc * np.arange(r.size)) if r.size else np.zeros(0)
        verdict = check_scan(r, angles, speed, CAR, SafetyConfig())
    assert isinstance(verdict.stop, bool)
    assert verdict.stopping_distance >= SafetyConfig().stopping.distance(0.0)
    if r.size == 0 or not np.all(np.isfinite(angles)):
        assert verdict.stop and verdict.reason == "invalid_scan"
