"""The QP backends of mpc_wall.qp_backends against OSQP on corridor-MPC instances recorded here (a short closed
loop through a recording OSQPBackend), their failure handling (capped, infeasible, bad data: ok=False, never an
exception) and a closed loop with each backend in the loop."""

from __future__ import annotations

import builtins
import importlib
import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
import scipy.sparse as sp

from benchmarks.scenarios import SCENARIOS, closed_loop
from mpc_wall.config import FollowerConfig
from mpc_wall.follower import WallFollower
from mpc_wall.mpc_config import MPCConfig
from mpc_wall.qp import IDL, IV, NX, OSQPBackend
from mpc_wall.qp_backends import PIQPBackend, SplitRows

BACKENDS = [PIQPBackend]
GENEROUS = MPCConfig(time_limit=1.0)


@dataclass
class Recorded:
    """One setup and the solves after it."""

    setup: tuple = ()
    solves: list = field(default_factory=list)


class Recorder:
    """OSQPBackend that keeps the setup data and each solve's (q, Ax, lo, hi, x_warm, y_warm)."""

    def __init__(self) -> None:
        self.inner = OSQPBackend()
        self.rec = Recorded()

    def setup(self, P, q, A, lo, hi, cfg):
        self.rec.setup = (sp.csc_matrix(P).copy(), q.copy(), sp.csc_matrix(A).copy(), lo.copy(), hi.copy(), cfg)
        self.inner.setup(P, q, A, lo, hi, cfg)

    def solve(self, q, Ax, lo, hi, x_warm, y_warm):
        self.rec.solves.append((q.copy(), Ax.copy(), lo.copy(), hi.copy(),
                                None if x_warm is None else x_warm.copy(), None if y_warm is None else y_warm.copy()))
        return self.inner.solve(q, Ax, lo, hi, x_warm, y_warm)


@pytest.fixture(scope="module")
def recorded() -> Recorded:
    """The inside corner at 1 m/s (271 beams): the straight, the corner with active half-planes, the exit."""
    cfg = FollowerConfig(controller="mpc", velocity=1.0, mpc=GENEROUS)
    rec = Recorder()
    closed_loop(cfg, replace(SCENARIOS["inside_corner"](), duration=7.0), n_beams=271,
                follower=WallFollower(cfg, mpc_backend=rec))
    assert len(rec.rec.solves) >= 250
    return rec.rec


def _objective(P: sp.csc_matrix, q: np.ndarray, z: np.ndarray) -> float:
    Pf = P + sp.triu(P, k=1).T
    return float(0.5 * z @ (Pf @ z) + q @ z)


def _tight_osqp(setup: tuple, solve: tuple) -> np.ndarray:
    """OSQP to 1e-8 with polishing: the solution each backend is compared with."""
    import osqp

    P, _, A, _, _, _ = setup
    q, Ax, lo, hi, _, _ = solve
    A = sp.csc_matrix((Ax, A.indices, A.indptr), shape=A.shape)
    s = osqp.OSQP()
    s.setup(P, q, A, lo, hi, verbose=False, eps_abs=1e-8, eps_rel=1e-8, max_iter=200000, polishing=True)
    res = s.solve(raise_error=False)
    assert res.info.status_val in (osqp.SolverStatus.OSQP_SOLVED,)
    return np.asarray(res.x)


@pytest.mark.parametrize("backend_cls", BACKENDS)
def test_backend_matches_osqp_on_recorded_instances(recorded, backend_cls):
    P, q0, A, lo0, hi0, cfg = recorded.setup
    be = backend_cls()
    be.setup(P, q0, A, lo0, hi0, cfg)
    picked = list(range(0, len(recorded.solves), 7))
    Pf = P + sp.triu(P, k=1).T
    for k in picked:
        q, Ax, lo, hi, xw, yw = recorded.solves[k]
        res = be.solve(q, Ax, lo, hi, xw, yw)
        assert res.ok, (k, res.status)
        z_ref = _tight_osqp(recorded.setup, recorded.solves[k])
        z = res.x
        # the commanded values (stage 1's steering angle and speed) and the whole plan
        assert z[NX + IDL] == pytest.approx(z_ref[NX + IDL], abs=1e-4), k
        assert z[NX + IV] == pytest.approx(z_ref[NX + IV], abs=1e-4), k
        assert np.max(np.abs(z - z_ref)) < 1e-3 * max(1.0, np.max(np.abs(z_ref))), k
        obj_ref = _objective(P, q, z_ref)
        assert _objective(P, q, z) == pytest.approx(obj_ref, rel=1e-5, abs=1e-6), k
        # the reported objective is the QP's (CorridorQP compares plans by it)
        assert res.objective == pytest.approx(_objective(P, q, z), rel=1e-6, abs=1e-8), k
        # feasible, and the multipliers are in OSQP's convention: P z + q + A'y = 0
        Ak = sp.csc_matrix((Ax, A.indices, A.indptr), shape=A.shape)
        Az = Ak @ z
        assert np.all(Az >= lo - 1e-5) and np.all(Az <= hi + 1e-5), k
        assert np.max(np.abs(Pf @ z + q + Ak.T @ res.y)) < 1e-4 * max(1.0, np.max(np.abs(q))), k
        assert res.iterations <= backend_cls.MAX_ITER and res.solve_time > 0.0


@pytest.mark.parametrize("backend_cls", BACKENDS)
def test_capped_infeasible_and_bad_solves_are_failures_not_exceptions(recorded, backend_cls):
    P, q0, A, lo0, hi0, cfg = recorded.setup
    q, Ax, lo, hi, xw, yw = recorded.solves[150]
    capped = backend_cls(max_iter=1)
    capped.setup(P, q0, A, lo0, hi0, cfg)
    res = capped.solve(q, Ax, lo, hi, xw, yw)
    assert not res.ok and res.x is None and res.iterations == 1
    be = backend_cls()
    be.setup(P, q0, A, lo0, hi0, cfg)
    # infeasible: contradictory bounds on one variable (lo > hi)
    rows = SplitRows(A, lo0, hi0)
    lo_bad, hi_bad = lo.copy(), hi.copy()
    r = rows.box[0]
    lo_bad[r], hi_bad[r] = 1.0, -1.0
    assert not be.solve(q, Ax, lo_bad, hi_bad, xw, yw).ok
    q_nan = q.copy()
    q_nan[3] = math.nan
    assert not be.solve(q_nan, Ax, lo, hi, xw, yw).ok
    # a NaN bound of any kind of row (box, half-plane, equality) or a NaN in A: failed, never a solution that
    # silently drops the constraint (PIQP on its own reports such a problem solved)
    for kind in ("box", "ineq", "eq"):
        for bound in (lo, hi):
            bad = bound.copy()
            bad[getattr(rows, kind)[0]] = math.nan
            args = (bad, hi) if bound is lo else (lo, bad)
            assert not be.solve(q, Ax, *args, xw, yw).ok, (kind, "lo" if bound is lo else "hi")
    Ax_nan = np.array(Ax, dtype=float)
    Ax_nan[0] = math.nan
    assert not be.solve(q, Ax_nan, lo, hi, xw, yw).ok
    assert be.solve(q, Ax, lo, hi, xw, yw).ok  # and it recovers
    assert not backend_cls().solve(q, Ax, lo, hi, xw, yw).ok  # not set up


def test_split_rows_of_the_corridor_qp(recorded):
    P, q0, A, lo0, hi0, cfg = recorded.setup
    rows = SplitRows(A, lo0, hi0)
    n = cfg.n_steps
    m = (A.shape[0] - A.shape[1] - (NX * (n + 1) + n + 1)) // n  # half-planes per stage
    assert rows.eq.size == NX * (n + 1) + n + 1  # initial state, dynamics, lateral outputs
    assert rows.ineq.size == n * m and rows.box.size == A.shape[1]
    _, Ax, lo, hi, _, _ = recorded.solves[0]
    xl, xu = rows.bounds(Ax, lo, hi)
    assert np.array_equal(xl, lo[rows.box]) and np.array_equal(xu, hi[rows.box])


def _hide_piqp(monkeypatch) -> None:
    """Make `import piqp` fail until monkeypatch.undo() (a machine without the package)."""
    real_import = builtins.__import__

    def no_piqp(name, *args, **kwargs):
        if name == "piqp":
            raise ImportError("no piqp")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_piqp)


def test_module_imports_without_the_solver(monkeypatch):
    import mpc_wall.qp_backends as mod

    _hide_piqp(monkeypatch)
    fresh = importlib.reload(mod)
    with pytest.raises(ImportError, match=r"pip install 'piqp>=0.6'.*solver = 'osqp'"):  # says what to do
        fresh.PIQPBackend().setup(sp.eye(1, format="csc"), np.zeros(1), sp.eye(1, format="csc"), np.zeros(1),
                                  np.ones(1), GENEROUS)
    assert isinstance(fresh.make_backend("osqp"), OSQPBackend)  # the other solver needs no piqp
    monkeypatch.undo()
    importlib.reload(mod)


def test_reconfigure_to_a_missing_solver_keeps_the_old_law(monkeypatch):
    """A runtime switch to PIQP where piqp is not installed (the ROS node's `ros2 param set mpc.solver piqp`):
    ImportError with the install hint, and the follower keeps its configuration and its OSQP law, which still
    answers scans (the node catches the error and reverts the parameter)."""
    from mpc_wall.mpc_config import MPCConfig

    cfg = FollowerConfig(controller="mpc", velocity=1.0, mpc=MPCConfig(solver="osqp", time_limit=1.0))
    f = WallFollower(cfg)
    law = f._mpc
    _hide_piqp(monkeypatch)
    with pytest.raises(ImportError, match="pip install"):
        f.reconfigure(FollowerConfig(controller="mpc", velocity=1.0, mpc=MPCConfig(solver="piqp")))
    monkeypatch.undo()
    assert f.config is cfg and f._mpc is law and type(law.qp.backend) is OSQPBackend
    run = closed_loop(cfg, SCENARIOS["straight"](), n_beams=271, follower=f)
    assert all(c.source == "mpc" for c in run.commands)


def test_the_configured_solver_is_the_mpcs_backend():
    """MPCConfig.solver picks the QP backend the follower's MPC is built with (PIQP by default); an unknown
    solver is a ValueError of the configuration, never a silent default."""
    from mpc_wall import qp_backends  # the module as it is now (an earlier test reloads it)
    from mpc_wall.mpc_config import MPCConfig

    assert MPCConfig().solver == "piqp"
    for solver, cls in (("piqp", qp_backends.PIQPBackend), ("osqp", OSQPBackend)):
        cfg = FollowerConfig(controller="mpc", velocity=1.0, mpc=MPCConfig(solver=solver, time_limit=1.0))
        f = WallFollower(cfg)
        assert type(f._mpc.qp.backend) is cls, solver
        run = closed_loop(cfg, SCENARIOS["straight"](), n_beams=271, follower=f)
        assert all(c.source == "mpc" for c in run.commands), solver  # every scan solved by it
        assert max(c.iterations for c in run.commands) > 0
    for bad in ("qpoases", "PIQP", "", None, 1):
        with pytest.raises(ValueError, match="MPCConfig.solver"):
            MPCConfig(solver=bad)
    with pytest.raises(ValueError, match="unknown QP solver"):
        qp_backends.make_backend("qpoases")


@pytest.mark.parametrize("backend_cls", BACKENDS)
@pytest.mark.parametrize("scenario", ["straight", "inside_corner"])
def test_closed_loop_with_the_backend_in_the_loop(backend_cls, scenario):
    cfg = FollowerConfig(controller="mpc", velocity=1.0, mpc=GENEROUS)
    runs = {}
    for name, be in (("osqp", OSQPBackend()), ("other", backend_cls())):
        runs[name] = closed_loop(cfg, SCENARIOS[scenario](), n_beams=271, follower=WallFollower(cfg, mpc_backend=be))
    other, ref = runs["other"], runs["osqp"]
    assert all(c.source == "mpc" for c in other.commands)
    assert min(other.clearance) > 0.05
    assert other.cost(cfg, 0.025) == pytest.approx(ref.cost(cfg, 0.025), rel=0.1, abs=0.02)
    assert np.mean(np.abs(other.error)) == pytest.approx(np.mean(np.abs(ref.error)), abs=0.01)
