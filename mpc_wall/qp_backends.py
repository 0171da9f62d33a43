"""QP backends beside OSQPBackend (mpc_wall.qp): the same protocol (QPBackend: setup once, then solve with new
values of q, A (CSC order of the setup pattern), lo, hi), the solver imported inside setup (this module imports
without it), its status always checked: a failed or capped solve is QPResult(ok=False, ...), never an exception.

PIQPBackend: PIQP (proximal interior point, https://github.com/PREDICT-EPFL/piqp), sparse interface. Measured on
recorded corridor-MPC instances (`python -m benchmarks.bench_qp`: the benchmark scenarios and 16 runs of the
generalisation suite, 22829 QPs): 11 iterations median, 17 at p99, 50 at most, where OSQP's ADMM (MPCConfig's
settings) needs > 50 on 47 % of them and hits its 4000 cap on 145.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from mpc_wall.mpc_config import SOLVERS, MPCConfig
from mpc_wall.qp import OSQPBackend, QPBackend, QPResult

__all__ = ["PIQPBackend", "SplitRows", "make_backend"]


def make_backend(solver: str) -> QPBackend:
    """The backend of `MPCConfig.solver` ("piqp" or "osqp"), not set up yet."""
    if solver == "piqp":
        return PIQPBackend()
    if solver == "osqp":
        return OSQPBackend()
    raise ValueError(f"unknown QP solver {solver!r} (MPCConfig.solver: one of {SOLVERS})")


def _submatrix(A: sp.csc_matrix, rows: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
    """A[rows] (CSC, sorted, values 1) and the index into A.data of each of its entries."""
    tag = sp.csc_matrix((np.arange(1, A.nnz + 1, dtype=float), A.indices, A.indptr), shape=A.shape)
    sub = sp.csc_matrix(tag[rows])
    sub.sort_indices()
    idx = sub.data.astype(np.intp) - 1
    return sp.csc_matrix((np.ones(idx.size), sub.indices, sub.indptr), shape=sub.shape), idx


class SplitRows:
    """The rows of lo <= A z <= hi split by their setup values: equality rows (lo == hi at setup: the initial
    state, the dynamics, the lateral outputs), box rows (one structural entry: variable bounds) and the other
    inequality rows (the half-planes); with the maps from Ax (CSC order of A's pattern) to each part.

    A row's kind is fixed at setup (the pattern is): an equality row stays one (its lo is used as its value)."""

    def __init__(self, A: sp.csc_matrix, lo: np.ndarray, hi: np.ndarray) -> None:
        A = sp.csc_matrix(A)
        A.sort_indices()
        self.m, self.n = A.shape
        counts = np.bincount(A.indices, minlength=self.m)
        is_eq = np.asarray(lo) == np.asarray(hi)
        self.eq = np.flatnonzero(is_eq)
        self.box = np.flatnonzero((counts == 1) & ~is_eq)
        self.ineq = np.flatnonzero((counts != 1) & ~is_eq)
        self.A_eq, self.i_eq = _submatrix(A, self.eq)
        self.G, self.i_in = _submatrix(A, self.ineq)
        rows = A.indices
        cols = np.repeat(np.arange(self.n), np.diff(A.indptr))
        isbox = np.zeros(self.m, dtype=bool)
        isbox[self.box] = True
        k = np.flatnonzero(isbox[rows])
        self.box_rows, self.box_cols, self.i_box = rows[k], cols[k], k

    def bounds(self, Ax: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds (x_l, x_u) of the box rows, intersected per column (-inf / inf where none)."""
        a = Ax[self.i_box]
        with np.errstate(divide="ignore", invalid="ignore"):
            bl, bu = lo[self.box_rows] / a, hi[self.box_rows] / a
        pos = a > 0.0
        xl = np.full(self.n, -np.inf)
        xu = np.full(self.n, np.inf)
        np.maximum.at(xl, self.box_cols, np.where(pos, bl, bu))
        np.minimum.at(xu, self.box_cols, np.where(pos, bu, bl))
        return xl, xu


class PIQPBackend:
    """PIQP, sparse: min 0.5 z'Pz + q'z s.t. A_eq z = b, h_l <= G z <= h_u, x_l <= z <= x_u, the protocol's rows
    split by SplitRows; set up once, updated per solve with the same pattern (PIQP's KKT solver "sparse_ldlt").

    Settings from MPCConfig: eps_abs, eps_rel (PIQP's residual tolerances) and max_iter capped at MAX_ITER
    (an interior-point method needs tens of iterations, not ADMM's thousands: a solve that hits the cap is a
    failed solve and the law falls back). PIQP has no wall-clock cap: cfg.time_limit is not enforced.
    Warm starts are not used (interior point: x_warm and y_warm are ignored). The result's y is in OSQP's
    convention (one multiplier per row of A, > 0 at an active upper bound, < 0 at a lower one).

    An unused half-plane (both bounds infinite) is passed as the row 0 >= -1 (PIQP would zero the row itself
    and print a warning on every update).
    """

    #: iteration cap of a solve. Measured on 22829 recorded instances (`python -m benchmarks.bench_qp`): median 11,
    #: p99 17, max 48-50 (one instance, where OSQP hit its 4000); ~40 us an iteration, so the cap bounds a solve
    #: to a few ms
    MAX_ITER = 100

    def __init__(self, kkt_solver: str = "sparse_ldlt", **settings: object) -> None:
        self.kkt_solver = kkt_solver
        self.settings = settings
        self._solver = None
        self._piqp = None
        self.rows: SplitRows | None = None

    def setup(self, P, q, A, lo, hi, cfg: MPCConfig) -> None:
        try:
            import piqp
        except ImportError as exc:  # a configuration error, told at construction (the MPC is built once)
            raise ImportError("MPCConfig.solver 'piqp' needs the piqp package (pip install 'piqp>=0.6'); "
                              "or set MPCConfig.solver = 'osqp'") from exc

        self._piqp = piqp
        A = sp.csc_matrix(A)
        A.sort_indices()
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.rows = SplitRows(A, lo, hi)
        self._A_eq, self._G = self.rows.A_eq.copy(), self.rows.G.copy()
        self._G_rows = self._G.indices.copy()
        s = piqp.SparseSolver()
        st = s.settings
        st.verbose = False
        st.compute_timings = False
        st.eps_abs = float(cfg.eps_abs)
        st.eps_rel = float(cfg.eps_rel)
        st.max_iter = int(min(cfg.max_iter, self.MAX_ITER))
        st.kkt_solver = getattr(piqp.KKTSolver, self.kkt_solver)
        for key, value in self.settings.items():
            setattr(st, key, value)
        s.setup(sp.triu(sp.csc_matrix(P), format="csc"), np.asarray(q, dtype=float), *self._data(A.data, lo, hi))
        self._solver = s

    def _data(self, Ax: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        """(A_eq, b, G, h_l, h_u, x_l, x_u) of the protocol's values."""
        r = self.rows
        Ax = np.asarray(Ax, dtype=float)
        self._A_eq.data = Ax[r.i_eq]
        g = Ax[r.i_in]
        hl, hu = lo[r.ineq], hi[r.ineq]
        unused = ~np.isfinite(hl) & ~np.isfinite(hu)
        if unused.any():
            g = np.where(unused[self._G_rows], 0.0, g)
            hl = np.where(unused, -1.0, hl)
        self._G.data = g
        xl, xu = r.bounds(Ax, lo, hi)
        return self._A_eq, lo[r.eq], self._G, hl, hu, xl, xu

    def solve(self, q, Ax, lo, hi, x_warm, y_warm) -> QPResult:
        s, r = self._solver, self.rows
        if s is None or r is None:
            return QPResult(False, "not set up")
        t0 = time.perf_counter()
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        q, Ax = np.asarray(q, dtype=float), np.asarray(Ax, dtype=float)
        # PIQP drops a constraint whose bound is NaN and reports it solved (OSQP fails): NaN data is a failed solve
        # here, before the solver (+-inf bounds are "no bound", as in OSQP)
        if np.isnan(lo).any() or np.isnan(hi).any() or not (np.isfinite(q).all() and np.isfinite(Ax).all()):
            return QPResult(False, "non-finite data (NaN bound, or non-finite q / A)",
                            solve_time=time.perf_counter() - t0)
        try:
            A_eq, b, G, hl, hu, xl, xu = self._data(Ax, lo, hi)
            s.update(c=q, A=A_eq, b=b, G=G, h_l=hl, h_u=hu, x_l=xl, x_u=xu)
            status = s.solve()
        except (ValueError, RuntimeError, TypeError) as exc:  # bad data (shapes): a failed solve
            return QPResult(False, f"piqp error: {exc}", solve_time=time.perf_counter() - t0)
        res = s.result
        info = res.info
        elapsed = time.perf_counter() - t0
        x = np.array(res.x, dtype=float)
        ok = status == self._piqp.Status.PIQP_SOLVED and bool(np.all(np.isfinite(x)))
        if not ok:
            return QPResult(False, str(status), iterations=int(info.iter), solve_time=elapsed)
        y = np.zeros(r.m)
        y[r.eq] = np.asarray(res.y)
        y[r.ineq] = np.asarray(res.z_u) - np.asarray(res.z_l)
        y[r.box_rows] = (np.asarray(res.z_bu) - np.asarray(res.z_bl))[r.box_cols] / np.asarray(Ax)[r.i_box]
        return QPResult(True, str(status), x, y, int(info.iter), elapsed, float(info.primal_obj))
