"""The QP core (mpc_wall.qp), the MPC's settings (MPCConfig) and the follower's solver-backend seam."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_wall.config import FollowerConfig
from mpc_wall.follower import WallFollower
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.safety.stopping import StoppingDistance
from tests.backends import FailingBackend

#: a generous wall-clock cap (max_iter still bounds each solve): a cold solve on a loaded CI machine must not hit the
#: car's 10 ms limit
GENEROUS = MPCConfig(time_limit=1.0)


# -- MPCConfig -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("field,value", [
    ("horizon_steps", 1), ("horizon_steps", 2.5), ("horizon_time", 0.0), ("horizon_time", math.nan),
    ("dt_ratio", 0.5), ("time_steps", (0.1,)), ("time_steps", (0.1, -0.1)), ("w_lateral", -1.0),
    ("w_steering_rate", 0.0), ("w_accel", 0.0), ("terminal", "lqr"), ("slack_l1", math.inf),
    ("max_decel", -1.0), ("delay", 1.0), ("max_iter", 0), ("time_limit", 0.0), ("max_shifted_steps", -1),
    ("integrator_substeps", 0), ("eps_abs", 0.0),
])
def test_bad_mpc_config_names_field(field, value):
    with pytest.raises(ValueError, match=f"MPCConfig.{field}"):
        MPCConfig(**{field: value})


def test_follower_config_mpc_default_and_type():
    assert isinstance(FollowerConfig().mpc, MPCConfig)
    with pytest.raises(ValueError, match="FollowerConfig.mpc"):
        FollowerConfig(mpc={"horizon_steps": 10})


def test_default_horizon_covers_corner_at_top_speed():
    m = MPCConfig()
    stop = StoppingDistance()
    arc = 0.5 * math.pi * FollowerConfig().vehicle.min_turning_radius
    assert float(np.sum(m.steps)) * 4.0 >= stop.distance(4.0) + arc
    assert float(np.sum(m.steps)) * 1.0 >= stop.distance(1.0) + arc - 1e-9
    assert m.steps[0] < m.steps[-1]


# -- the QP core ---------------------------------------------------------------------------------------------
def test_buffered_call_equals_the_casadi_function_call():
    import casadi as ca

    from mpc_wall.qp import BufferedCall, build_linearisation

    lin = build_linearisation(0.325, 1, np.linspace(0.04, 0.16, 20))
    fast = BufferedCall(lin.rollout_and_jacobians)
    rng = np.random.default_rng(3)
    for _ in range(3):
        arg = np.concatenate(([0.0, 0.0, 0.1, 0.05, 1.5], rng.uniform(-1.0, 1.0, 40)))
        out = fast(arg)
        ref = np.asarray(lin.rollout_and_jacobians(arg)).ravel()
        assert np.array_equal(out, ref)
        fast(arg + 0.1)  # a later call must not change an earlier result (plans keep views of it)
        assert np.array_equal(out, ref)
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    with pytest.raises(ValueError, match="one input and one output"):
        BufferedCall(ca.Function("f", [x, y], [x * y]))


# -- the backend seam ----------------------------------------------------------------------------------------
def test_public_backend_seam_injects_failures():
    backend = FailingBackend()
    follower = WallFollower(FollowerConfig(controller="mpc", mpc=GENEROUS), mpc_backend=backend)
    angles = np.linspace(-2.35, 2.35, 271)
    with np.errstate(divide="ignore"):
        r = np.where(np.sin(angles) < -1e-3, 1.0 / np.abs(np.sin(angles)), np.inf)
    assert follower.step(r, -2.35, 4.7 / 270, 0.0).source == "mpc"
    backend.fail = True
    assert follower.step(r, -2.35, 4.7 / 270, 0.025).source == "mpc_shifted"
    with pytest.raises(ValueError, match="mpc_backend"):
        WallFollower(FollowerConfig(controller="pd"), mpc_backend=backend)
