"""QP solver benchmark on recorded corridor-MPC instances: `python -m benchmarks.bench_qp [options]`.

1. Record: closed loops of the corridor MPC (controller "mpc") run through RecordingBackend (OSQPBackend with
   today's MPCConfig settings, warm-started as in the loop), which stores P and A's pattern at every setup and
   each solve's (q, Ax, lo, hi, x_warm, y_warm). Loops: benchmarks.scenarios.SCENARIOS (straight,
   inside_corner, outside_corner; 1 m/s, 1081 beams) and --sim runs (spread over the worlds) of the generalisation suite's
   plan(8, 0, controllers=("mpc",)) (mpc_wall.sim, time limit SIM_SOLVER_TIME_LIMIT as in the suite). Saved to
   --instances (an .npz; reused on the next run unless --record).
2. Replay: every recorded instance, in recorded order (one setup per closed loop, the solver's state carried
   from solve to solve as in the loop), with each solver variant; the wall clock of the backend's solve call
   only (after setup; the update of the values included), --repeat replays, per-instance median.
3. Accuracy: against a tight reference solve of each instance (PIQP, eps_abs 1e-9 / eps_rel 1e-10): max
   |difference| of the two commanded values (stage 1's steering angle and speed, z[state(1, delta)],
   z[state(1, v)]) and of the objective 0.5 z'Pz + q'z (evaluated from each solver's z, not its own report).
   Failures: a solve that is not ok (capped, infeasible, non-finite).
4. --closed-loop: the three benchmark scenarios again, closed loop, with each backend in the loop (closed-loop
   cost, minimum clearance, sources) - "equal closed-loop results".

Timings are wall clock on a shared machine: medians over --repeat replays per instance, then median / p99
over the instances.
"""

from __future__ import annotations

import os

# one BLAS thread: the dense variants' small products otherwise contend with the machine's other jobs
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from mpc_wall.command import SOLVED  # noqa: E402
from mpc_wall.mpc_config import MPCConfig  # noqa: E402
from mpc_wall.qp import IDL, IV, NX, OSQPBackend, QPResult  # noqa: E402
from mpc_wall.qp_backends import PIQPBackend, _submatrix  # noqa: E402

DEFAULT_PATH = "/tmp/mpc_wall_qp_instances.npz"
#: z indices of the commanded values: stage 1's steering angle and speed (z = [S (N+1 x 5), ...])
I_STEER, I_SPEED = NX + IDL, NX + IV


# --------------------------------------------------------------------------- recording
@dataclass
class Group:
    """One closed loop: its setup (P, A's pattern and setup values, q, lo, hi) and its solves, in order."""

    name: str
    P: sp.csc_matrix
    A: sp.csc_matrix
    q0: np.ndarray
    lo0: np.ndarray
    hi0: np.ndarray
    q: list = field(default_factory=list)
    Ax: list = field(default_factory=list)
    lo: list = field(default_factory=list)
    hi: list = field(default_factory=list)
    xw: list = field(default_factory=list)
    yw: list = field(default_factory=list)
    yw_given: list = field(default_factory=list)
    it: list = field(default_factory=list)  # the loop's OSQP iterations

    def __len__(self) -> int:
        return len(self.q)


class RecordingBackend:
    """OSQPBackend that records every setup (a new Group) and solve."""

    def __init__(self, groups: list[Group], name: str) -> None:
        self.inner = OSQPBackend()
        self.groups = groups
        self.name = name
        self.group: Group | None = None

    def setup(self, P, q, A, lo, hi, cfg: MPCConfig) -> None:
        A = sp.csc_matrix(A)
        A.sort_indices()
        self.group = Group(self.name, sp.csc_matrix(P).copy(), A.copy(), q.copy(), lo.copy(), hi.copy())
        self.groups.append(self.group)
        self.inner.setup(P, q, A, lo, hi, cfg)

    def solve(self, q, Ax, lo, hi, x_warm, y_warm) -> QPResult:
        g = self.group
        g.q.append(q.copy())
        g.Ax.append(Ax.copy())
        g.lo.append(lo.copy())
        g.hi.append(hi.copy())
        g.xw.append(x_warm.copy() if x_warm is not None else np.zeros(q.shape[0]))
        g.yw_given.append(y_warm is not None)
        g.yw.append(y_warm.copy() if y_warm is not None else np.zeros(lo.shape[0]))
        res = self.inner.solve(q, Ax, lo, hi, x_warm, y_warm)
        g.it.append(res.iterations)
        return res


def record(n_sim: int, beams: int) -> list[Group]:
    """Run the closed loops through RecordingBackend -> the groups with at least one solve."""
    from benchmarks.scenarios import SCENARIOS, closed_loop
    from mpc_wall.config import FollowerConfig
    from mpc_wall.follower import WallFollower

    groups: list[Group] = []
    for name, make in SCENARIOS.items():
        cfg = FollowerConfig(controller="mpc", velocity=1.0, mpc=MPCConfig(time_limit=1.0))
        t0 = time.perf_counter()
        closed_loop(cfg, make(), n_beams=beams, follower=WallFollower(cfg, mpc_backend=RecordingBackend(groups, name)))
        print(f"recorded {name}: {len(groups[-1])} solves ({time.perf_counter() - t0:.1f} s)", flush=True)
    if n_sim > 0:
        from mpc_wall.sim.env import run_episode
        from mpc_wall.sim.generalise import MAX_STANDSTILL, build_run, plan

        specs = plan(8, 0, controllers=("mpc",))  # 8 worlds (every family) x 2 plants x 2 draws
        # n_sim of them spread over the worlds: each world's runs in the order kinematic/0, single_track/1,
        # kinematic/1, single_track/0, then the next world
        order = [w * 4 + j for j in (0, 3, 1, 2) for w in range(len(specs) // 4)]
        for spec in sorted((specs[i] for i in order[:n_sim]), key=specs.index):
            _, scenario, sim_config, fcfg = build_run(spec)
            t0 = time.perf_counter()
            f = WallFollower(fcfg, mpc_backend=RecordingBackend(groups, spec.key))
            log = run_episode(scenario, "mpc", sim_config, follower=f, measured_speed=spec.measured_speed,
                              max_standstill=MAX_STANDSTILL)
            print(f"recorded {spec.key} (v {spec.velocity}, d {spec.desired_distance}, {spec.vehicle}): "
                  f"{len(groups[-1])} solves, {log.end_reason} ({time.perf_counter() - t0:.1f} s)", flush=True)
    return [g for g in groups if len(g)]


def save(groups: list[Group], path: str) -> None:
    out: dict[str, np.ndarray] = {"n_groups": np.array(len(groups))}
    for i, g in enumerate(groups):
        p = f"g{i}_"
        out[p + "name"] = np.array(g.name)
        for key, m in (("P", g.P), ("A", g.A)):
            out[p + key + "_data"], out[p + key + "_indices"] = m.data, m.indices
            out[p + key + "_indptr"], out[p + key + "_shape"] = m.indptr, np.array(m.shape)
        for key in ("q0", "lo0", "hi0"):
            out[p + key] = getattr(g, key)
        for key in ("q", "Ax", "lo", "hi", "xw", "yw", "yw_given", "it"):
            out[p + key] = np.asarray(getattr(g, key))
    np.savez_compressed(path, **out)


def load(path: str) -> list[Group]:
    d = np.load(path)
    groups = []
    for i in range(int(d["n_groups"])):
        p = f"g{i}_"

        def mat(key: str, p: str = p) -> sp.csc_matrix:
            return sp.csc_matrix((d[p + key + "_data"], d[p + key + "_indices"], d[p + key + "_indptr"]),
                                 shape=tuple(d[p + key + "_shape"]))

        g = Group(str(d[p + "name"]), mat("P"), mat("A"), d[p + "q0"], d[p + "lo0"], d[p + "hi0"])
        for key in ("q", "Ax", "lo", "hi", "xw", "yw", "yw_given", "it"):
            setattr(g, key, list(d[p + key]))
        groups.append(g)
    return groups


# --------------------------------------------------------------------------- backends (benchmark variants)
class OSQPVariant(OSQPBackend):
    """OSQPBackend with OSQP settings changed (keyword arguments of OSQP.setup)."""

    def __init__(self, **settings) -> None:
        super().__init__()
        self.settings = settings

    def setup(self, P, q, A, lo, hi, cfg: MPCConfig) -> None:
        import osqp

        s = dict(verbose=False, warm_starting=True, polishing=False, max_iter=cfg.max_iter,
                 time_limit=cfg.time_limit, eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel, rho=cfg.rho,
                 adaptive_rho=cfg.adaptive_rho, check_termination=cfg.check_termination)
        s.update(self.settings)
        self._solver = osqp.OSQP()
        self._solver.setup(P, q, A, lo, hi, **s)


class OSQPLazySetup:
    """OSQP set up at the first solve, with that solve's values (its Ruiz scaling from the real A, q, bounds
    instead of the placeholder values CorridorQP passes at setup); settings as OSQPVariant."""

    def __init__(self, **settings) -> None:
        self.settings = settings
        self._inner: OSQPVariant | None = None
        self._setup = None

    def setup(self, P, q, A, lo, hi, cfg: MPCConfig) -> None:
        self._setup = (P, sp.csc_matrix(A).copy(), cfg)
        self._inner = None

    def solve(self, q, Ax, lo, hi, x_warm, y_warm) -> QPResult:
        if self._inner is None:
            P, A, cfg = self._setup
            A.data = np.asarray(Ax, dtype=float).copy()
            self._inner = OSQPVariant(**self.settings)
            self._inner.setup(P, q, A, lo, hi, cfg)
        return self._inner.solve(q, Ax, lo, hi, x_warm, y_warm)


class ProxSuiteBackend:
    """ProxSuite ProxQP, sparse: A z = b for the equality rows, l <= C z <= u for the others (the sparse API
    has no variable bounds); warm-started from (x_warm, y_warm) like OSQP."""

    #: iteration cap (uncapped, ProxQP takes up to ~11000 iterations and > 1 s on some suite instances)
    MAX_ITER = 200

    def __init__(self, eps_abs: float | None = None, eps_rel: float = 0.0, **settings) -> None:
        self.eps_abs, self.eps_rel = eps_abs, eps_rel
        self.settings = settings
        self._qp = None

    def setup(self, P, q, A, lo, hi, cfg: MPCConfig) -> None:
        import proxsuite

        self._px = proxsuite.proxqp
        A = sp.csc_matrix(A)
        A.sort_indices()
        n, m = A.shape[1], A.shape[0]
        self.eq = np.flatnonzero(lo == hi)
        self.ineq = np.flatnonzero(lo != hi)
        self._A, self.i_eq = _submatrix(A, self.eq)
        self._C, self.i_in = _submatrix(A, self.ineq)
        self._A.data, self._C.data = A.data[self.i_eq], A.data[self.i_in]
        Pf = sp.csc_matrix(P)
        H = sp.csc_matrix(Pf + sp.triu(Pf, k=1).T)
        self.m = m
        self._qp = qp = self._px.sparse.QP(n, self.eq.size, self.ineq.size)
        st = qp.settings
        st.eps_abs = self.eps_abs if self.eps_abs is not None else cfg.eps_abs
        st.eps_rel = self.eps_rel
        st.max_iter = min(cfg.max_iter, self.MAX_ITER)
        st.verbose = False
        st.compute_timings = False
        st.initial_guess = self._px.InitialGuess.WARM_START
        for k, v in self.settings.items():
            setattr(st, k, v)
        qp.init(H, q, self._A, lo[self.eq], self._C, self._clip(lo[self.ineq]), self._clip(hi[self.ineq]))

    @staticmethod
    def _clip(b: np.ndarray) -> np.ndarray:
        return np.clip(b, -1e20, 1e20)

    def solve(self, q, Ax, lo, hi, x_warm, y_warm) -> QPResult:
        qp = self._qp
        if qp is None:
            return QPResult(False, "not set up")
        self._A.data = Ax[self.i_eq]
        self._C.data = Ax[self.i_in]
        qp.update(g=q, A=self._A, b=lo[self.eq], C=self._C, l=self._clip(lo[self.ineq]),
                  u=self._clip(hi[self.ineq]))
        if y_warm is None:
            y_warm = np.zeros(self.m)
        qp.solve(x_warm if x_warm is not None else np.zeros(q.shape[0]), y_warm[self.eq], y_warm[self.ineq])
        res = qp.results
        status = res.info.status
        ok = status == self._px.QPSolverOutput.PROXQP_SOLVED and bool(np.all(np.isfinite(res.x)))
        if not ok:
            return QPResult(False, str(status), iterations=int(res.info.iter))
        y = np.zeros(self.m)
        y[self.eq], y[self.ineq] = res.y, res.z
        return QPResult(True, str(status), np.array(res.x), y, int(res.info.iter), 0.0, float(res.info.objValue))


class DAQPCondensedBackend:
    """DAQP (dual active set, dense) on the condensed problem: the equality rows eliminate their pivot
    variables z_d = g + T z_f (each equality row in order pivots on its lowest-index column not yet
    pivoted: the states and lateral outputs of CorridorQP's layout, stage by stage), leaving the inputs and
    slacks z_f (3N variables) with a positive definite Hessian; box rows on z_f are DAQP's simple bounds,
    the other rows dense general constraints. Warm start: none (DAQP's own from the previous active set is
    not exposed through daqp.solve)."""

    INF = 1e30

    def __init__(self, **settings) -> None:
        self.settings = settings

    def setup(self, P, q, A, lo, hi, cfg: MPCConfig) -> None:
        import daqp

        self._daqp = daqp
        A = sp.csc_matrix(A)
        A.sort_indices()
        self.n, self.m = A.shape[1], A.shape[0]
        Ar = A.tocsr()
        eq = np.flatnonzero(lo == hi)
        taken = np.zeros(self.n, dtype=bool)
        piv = []
        for r_ in eq:
            cols = np.sort(Ar.indices[Ar.indptr[r_]:Ar.indptr[r_ + 1]])
            free = cols[~taken[cols]]
            if free.size == 0:
                raise ValueError("DAQPCondensedBackend: equality rows are dependent")
            taken[free[0]] = True
            piv.append(free[0])
        self.eq, self.dep = eq, np.array(piv)
        self.free = np.flatnonzero(~taken)
        counts = np.bincount(A.indices, minlength=self.m)
        other = np.flatnonzero(lo != hi)
        single = counts[other] == 1
        # box rows on a free column -> simple bounds; box rows with both bounds infinite at setup are dropped
        Ac = A.tocsr()
        col_of = np.full(self.m, -1)
        for r_ in other[single]:
            col_of[r_] = Ac.indices[Ac.indptr[r_]]
        is_free = np.zeros(self.n, dtype=bool)
        is_free[self.free] = True
        fpos = np.full(self.n, -1)
        fpos[self.free] = np.arange(self.free.size)
        bnd = [r_ for r_ in other[single] if is_free[col_of[r_]]]
        bnd_col = np.array([fpos[col_of[r_]] for r_ in bnd], dtype=int)
        # one simple bound per free column (the first box row); DAQP needs them on the first variables in order
        order = np.argsort(bnd_col, kind="stable")
        self.bnd_rows, self.bnd_cols = np.array(bnd, dtype=int)[order], bnd_col[order]
        tag = sp.csc_matrix((np.arange(A.nnz, dtype=float), A.indices, A.indptr), shape=A.shape).tocsr()
        tag.sort_indices()
        self.bnd_idx = tag.data[tag.indptr[self.bnd_rows]].astype(np.intp)  # the box rows' entries in Ax
        if np.unique(self.bnd_cols).size != self.bnd_cols.size:
            raise ValueError("DAQPCondensedBackend: two box rows on one variable")
        rest = [r_ for r_ in other if r_ not in set(self.bnd_rows.tolist())
                and not (counts[r_] == 1 and not np.isfinite(lo[r_]) and not np.isfinite(hi[r_]))]
        self.gen_rows = np.array(rest, dtype=int)
        # variable order for DAQP: bounded free variables first (simple bounds), then the others
        unb = np.setdiff1d(np.arange(self.free.size), self.bnd_cols)
        self.perm = np.concatenate((self.bnd_cols, unb))  # DAQP variable i = free variable perm[i]
        self.nb = self.bnd_cols.size
        self.P = sp.csc_matrix(P + sp.triu(P, k=1).T).toarray()
        self.A = A
        self._fill = sp.csc_matrix((np.arange(1, A.nnz + 1, dtype=float), A.indices, A.indptr), shape=A.shape)
        self.dep_eq = sp.csc_matrix(self._fill[self.eq][:, self.dep])
        self.sense = np.zeros(self.nb + self.gen_rows.size, dtype=np.int32)

    def solve(self, q, Ax, lo, hi, x_warm, y_warm) -> QPResult:
        A = sp.csc_matrix((Ax, self.A.indices, self.A.indptr), shape=self.A.shape).toarray()
        Ad = A[np.ix_(self.eq, self.dep)]
        Af = A[np.ix_(self.eq, self.free)]
        b = lo[self.eq]
        try:
            lu = scipy.linalg.lu_factor(Ad, check_finite=False)
        except (ValueError, np.linalg.LinAlgError) as exc:
            return QPResult(False, f"condensing failed: {exc}")
        g = scipy.linalg.lu_solve(lu, b, check_finite=False)
        T = -scipy.linalg.lu_solve(lu, Af, check_finite=False)
        # z = E0 + Z w  (w = free variables in DAQP order)
        nf = self.free.size
        Z = np.zeros((self.n, nf))
        Z[self.dep] = T[:, self.perm]
        Z[self.free[self.perm], np.arange(nf)] = 1.0
        z0 = np.zeros(self.n)
        z0[self.dep] = g
        PZ = self.P @ Z
        H = Z.T @ PZ
        H = 0.5 * (H + H.T)
        f = Z.T @ (self.P @ z0 + q)
        Cg = A[self.gen_rows] @ Z
        off = A[self.gen_rows] @ z0
        a = Ax[self.bnd_idx]
        bu_b, bl_b = np.where(a > 0, hi[self.bnd_rows], lo[self.bnd_rows]) / a, \
            np.where(a > 0, lo[self.bnd_rows], hi[self.bnd_rows]) / a
        bu = np.concatenate((bu_b, hi[self.gen_rows] - off))
        bl = np.concatenate((bl_b, lo[self.gen_rows] - off))
        bu = np.clip(bu, -self.INF, self.INF)
        bl = np.clip(bl, -self.INF, self.INF)
        w, fval, flag, info = self._daqp.solve(H, f, np.ascontiguousarray(Cg), bu, bl, self.sense.copy(),
                                               **self.settings)
        ok = flag in (1, 2) and bool(np.all(np.isfinite(w)))
        if not ok:
            return QPResult(False, f"daqp exitflag {flag}", iterations=int(info.get("iterations", 0)))
        z = z0 + Z @ np.asarray(w)
        return QPResult(True, f"daqp exitflag {flag}", z, None, int(info.get("iterations", 0)), 0.0,
                        float(0.5 * z @ (self.P @ z) + q @ z))


# --------------------------------------------------------------------------- replay
@dataclass
class Replay:
    name: str
    time: np.ndarray   # [s] wall clock per instance (median over repeats)
    cpu: np.ndarray    # [s] the thread's CPU time per instance (median over repeats; not inflated by preemption)
    it: np.ndarray
    ok: np.ndarray
    x: np.ndarray      # (n, 2) commanded values (steering, speed) of stage 1; nan on failure
    obj: np.ndarray


def _cfg() -> MPCConfig:
    """Today's solver settings, with the suite's time cap (deterministic replays)."""
    return MPCConfig(time_limit=1.0)


def replay(groups: list[Group], make, name: str, repeat: int) -> Replay:
    cfg = _cfg()
    n = sum(len(g) for g in groups)
    times = np.zeros((repeat, n))
    cpus = np.zeros((repeat, n))
    its = np.zeros(n, dtype=int)
    ok = np.zeros(n, dtype=bool)
    xs = np.full((n, 2), np.nan)
    obj = np.full(n, np.nan)
    perf, cpu = time.perf_counter, time.thread_time
    for r in range(repeat):
        i = 0
        for g in groups:
            be = make()
            be.setup(g.P, g.q0, g.A, g.lo0, g.hi0, cfg)
            Pf = sp.csc_matrix(g.P + sp.triu(g.P, k=1).T) if r == 0 else None
            for k in range(len(g)):
                yw = g.yw[k] if g.yw_given[k] else None
                c0, t0 = cpu(), perf()
                res = be.solve(g.q[k], g.Ax[k], g.lo[k], g.hi[k], g.xw[k], yw)
                times[r, i], cpus[r, i] = perf() - t0, cpu() - c0
                if r == 0:
                    its[i] = res.iterations
                    ok[i] = res.ok and res.x is not None
                    if ok[i]:
                        z = res.x
                        xs[i] = z[I_STEER], z[I_SPEED]
                        obj[i] = 0.5 * z @ (Pf @ z) + g.q[k] @ z
                i += 1
    return Replay(name, np.median(times, axis=0), np.median(cpus, axis=0), its, ok, xs, obj)


def variants(extra: bool = False) -> dict[str, object]:
    """name -> backend factory."""
    out: dict[str, object] = {
        "osqp": OSQPBackend,
        "osqp no dualgap": lambda: OSQPVariant(check_dualgap=False),
        "osqp eps 1e-3": lambda: OSQPVariant(eps_abs=1e-3, eps_rel=1e-3),
        "osqp check_term 5": lambda: OSQPVariant(check_termination=5),
        "osqp rho 1": lambda: OSQPVariant(rho=1.0),
        "osqp rho_int 25": lambda: OSQPVariant(adaptive_rho_interval=25),
        "osqp scaled_term": lambda: OSQPVariant(scaled_termination=True),
    }
    # tried on the three benchmark scenarios (999 instances) and dropped: rho 0.01, scaling 0 / 25, alpha 1.0,
    # sigma 1e-4, adaptive_rho_interval 5 / 10 (+ tolerance 2), fixed rho 0.3 / 1, and OSQPLazySetup (identical
    # iterations to today's: OSQP 1.x rescales when A is updated). See --extra.
    if extra:
        out.update({
            "osqp rho 0.01": lambda: OSQPVariant(rho=0.01),
            "osqp scaling 0": lambda: OSQPVariant(scaling=0),
            "osqp scaling 25": lambda: OSQPVariant(scaling=25),
            "osqp alpha 1.0": lambda: OSQPVariant(alpha=1.0),
            "osqp rho_int 10": lambda: OSQPVariant(adaptive_rho_interval=10),
            "osqp fixed rho 0.3": lambda: OSQPVariant(rho=0.3, adaptive_rho=False),
            "osqp lazy setup": OSQPLazySetup,
        })
    try:
        import piqp  # noqa: F401

        out["piqp (qp_backends)"] = PIQPBackend  # MPCConfig's eps 1e-4, cap 50, KKT sparse_ldlt
        out["piqp eps 1e-6"] = lambda: PIQPBackend(eps_abs=1e-6, eps_rel=1e-6)
        out["piqp multistage"] = lambda: PIQPBackend("sparse_multistage")
    except ImportError:
        print("piqp: not installed")
    try:
        import daqp  # noqa: F401

        out["daqp condensed"] = DAQPCondensedBackend
    except ImportError:
        print("daqp: not installed")
    try:
        import proxsuite  # noqa: F401

        out["proxsuite eps 1e-4"] = lambda: ProxSuiteBackend()
        out["proxsuite eps 1e-6"] = lambda: ProxSuiteBackend(eps_abs=1e-6)
    except ImportError:
        print("proxsuite: not installed")
    return out


def reference(groups: list[Group]) -> Replay:
    """Tight solves: PIQP eps_abs 1e-9 / eps_rel 1e-10 (OSQP eps 1e-7 + polishing where PIQP fails)."""
    ref = replay(groups, lambda: PIQPBackend("sparse_ldlt", eps_abs=1e-9, eps_rel=1e-10, max_iter=500),
                 "reference", 1)
    # cross-check: OSQP eps 1e-8 with polishing on the first loop
    chk = replay(groups[:1], lambda: OSQPVariant(eps_abs=1e-8, eps_rel=1e-8, polishing=True, max_iter=200000),
                 "check", 1)
    k = chk.ok & ref.ok[:chk.ok.size]
    print(f"reference (PIQP eps 1e-9) vs OSQP eps 1e-8 + polishing on {groups[0].name}: max |d steer| "
          f"{np.abs(chk.x[k, 0] - ref.x[:chk.ok.size][k, 0]).max():.1e}, |d speed| "
          f"{np.abs(chk.x[k, 1] - ref.x[:chk.ok.size][k, 1]).max():.1e}, |d obj| "
          f"{np.abs(chk.obj[k] - ref.obj[:chk.ok.size][k]).max():.1e}")
    if not ref.ok.all():
        alt = replay(groups, lambda: OSQPVariant(eps_abs=1e-7, eps_rel=1e-7, polishing=True, max_iter=100000,
                                                 adaptive_rho=True), "ref-osqp", 1)
        bad = ~ref.ok & alt.ok
        ref.x[bad], ref.obj[bad], ref.ok[bad] = alt.x[bad], alt.obj[bad], True
    return ref


def table_head() -> None:
    head = (f"{'solver':20s} {'t med us':>9s} {'t p99 us':>9s} {'cpu med':>8s} {'cpu p99':>8s} {'it med':>6s} {'it p99':>6s} "
            f"{'it max':>6s} {'>50':>6s} {'fail':>5s} {'|d steer|':>9s} {'|d speed|':>9s} {'|d obj|':>9s} "
            f"{'rel obj':>8s}")
    print(head)
    print("-" * len(head))


def table_row(r: Replay, ref: Replay) -> None:
    sel = r.ok & ref.ok
    ds = np.abs(r.x[sel] - ref.x[sel]) if sel.any() else np.zeros((1, 2))
    do = np.abs(r.obj[sel] - ref.obj[sel]) if sel.any() else np.zeros(1)
    rel = do / np.maximum(1.0, np.abs(ref.obj[sel])) if sel.any() else np.zeros(1)
    t, c = r.time * 1e6, r.cpu * 1e6
    print(f"{r.name:20s} {np.median(t):9.0f} {np.percentile(t, 99):9.0f} {np.median(c):8.0f} {np.percentile(c, 99):8.0f} "
          f"{np.median(r.it):6.0f} {np.percentile(r.it, 99):6.0f} {r.it.max():6d} "
          f"{np.count_nonzero(r.it > 50):6d} {np.count_nonzero(~r.ok):5d} "
          f"{ds[:, 0].max():9.2e} {ds[:, 1].max():9.2e} {do.max():9.2e} {rel.max():8.1e}")


def closed_loops(n_sim: int) -> None:
    """The benchmark scenarios and n_sim suite runs closed loop with OSQP (today) and PIQP in the loop."""
    import collections

    from benchmarks.scenarios import SCENARIOS, closed_loop
    from mpc_wall.config import FollowerConfig
    from mpc_wall.follower import WallFollower

    backends = {"osqp": OSQPBackend, "piqp": PIQPBackend}
    print("\nclosed loop, each backend in the loop: cost / mean |e| [m], min clearance [m], steps not answered by "
          "a fresh MPC solve, iterations p99 / max, QP time p99 [ms] (wall clock)")
    head = f"{'run':38s} {'backend':7s} {'cost':>8s} {'mean|e|':>8s} {'min clr':>8s} {'non-mpc':>7s} " \
           f"{'it p99':>6s} {'it max':>6s} {'qp p99':>7s}  end"
    print(head)
    print("-" * len(head))

    def stats(cmds):
        it = np.array([c.iterations for c in cmds if c.source in SOLVED] or [0])
        st = np.array([c.solve_time for c in cmds if c.source in SOLVED] or [0.0]) * 1e3
        non = sum(n for s_, n in collections.Counter(c.source for c in cmds).items() if s_ not in SOLVED)
        return non, np.percentile(it, 99), it.max(), np.percentile(st, 99)

    for name, make in SCENARIOS.items():
        for bname, be in backends.items():
            cfg = FollowerConfig(controller="mpc", velocity=1.0, mpc=MPCConfig(time_limit=1.0))
            run = closed_loop(cfg, make(), follower=WallFollower(cfg, mpc_backend=be()))
            non, itp, itm, stp = stats(run.commands)
            print(f"{name:38s} {bname:7s} {run.cost(cfg, 0.025):8.4f} {np.mean(np.abs(run.error)):8.4f} "
                  f"{min(run.clearance):8.3f} {non:7d} {itp:6.0f} {itm:6d} {stp:7.2f}  -", flush=True)
    if n_sim <= 0:
        return
    from mpc_wall.sim.env import run_episode
    from mpc_wall.sim.generalise import MAX_STANDSTILL, build_run, plan

    specs = plan(8, 0, controllers=("mpc",))
    order = [w * 4 + j for j in (0, 3, 1, 2) for w in range(len(specs) // 4)]
    for spec in sorted((specs[i] for i in order[:n_sim]), key=specs.index):
        for bname, be in backends.items():
            _, scenario, sim_config, fcfg = build_run(spec)
            f = WallFollower(fcfg, mpc_backend=be())
            cmds = []
            step = f.step

            def logged(*a, _step=step, _cmds=cmds, **k):
                cmd = _step(*a, **k)
                _cmds.append(cmd)
                return cmd

            f.step = logged  # type: ignore[method-assign]
            log = run_episode(scenario, "mpc", sim_config, follower=f, measured_speed=spec.measured_speed,
                              max_standstill=MAX_STANDSTILL)
            err = np.abs(log.true_distance - scenario.desired_distance)
            non, itp, itm, stp = stats(cmds)
            print(f"{spec.key:38s} {bname:7s} {'':8s} {np.nanmean(err):8.4f} {log.clearance.min():8.3f} {non:7d} "
                  f"{itp:6.0f} {itm:6d} {stp:7.2f}  {log.end_reason} {log.t[-1]:.1f} s", flush=True)


def main() -> int:
    import faulthandler

    faulthandler.enable()  # a solver's crash still says where
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--instances", default=DEFAULT_PATH, help=f"the recorded instances (.npz; default {DEFAULT_PATH})")
    ap.add_argument("--record", action="store_true", help="record anew even if --instances exists")
    ap.add_argument("--sim", type=int, default=16, help="generalisation-suite runs recorded (of plan(8, 0)'s 32)")
    ap.add_argument("--beams", type=int, default=1081, help="beams of the benchmark scenarios")
    ap.add_argument("--repeat", type=int, default=3, help="replays per variant (per-instance median time)")
    ap.add_argument("--only", action="append", default=[], help="run only variants whose name contains this")
    ap.add_argument("--extra", action="store_true", help="also the OSQP settings tried and dropped")
    ap.add_argument("--closed-loop", type=int, default=None, metavar="N_SIM",
                    help="also run the scenarios and N_SIM suite runs closed loop with OSQP and with PIQP")
    args = ap.parse_args()
    if args.record or not os.path.exists(args.instances):
        groups = record(args.sim, args.beams)
        save(groups, args.instances)
        print(f"saved {sum(len(g) for g in groups)} instances of {len(groups)} loops to {args.instances}")
    groups = load(args.instances)
    n = sum(len(g) for g in groups)
    loop_it = np.concatenate([np.asarray(g.it) for g in groups])
    print(f"{n} instances, {len(groups)} loops; QP sizes (vars x rows): "
          f"{sorted({(g.A.shape[1], g.A.shape[0]) for g in groups})}; the loop's OSQP iterations median "
          f"{np.median(loop_it):.0f}, p99 {np.percentile(loop_it, 99):.0f}, max {loop_it.max()}")
    t0 = time.perf_counter()
    ref = reference(groups)
    print(f"reference: {np.count_nonzero(~ref.ok)} unsolved ({time.perf_counter() - t0:.1f} s)")
    print(f"\nper solve: wall clock (t) and thread CPU time (cpu) of the backend's solve call [us] (median of "
          f"{args.repeat} replays per instance, then median / p99 over the instances); iterations (>50: how many "
          f"solves); failures; max |difference| to the reference of stage 1's steering [rad], speed [m/s] and "
          f"of the objective (abs; rel = / max(1, |obj|))")
    table_head()
    for name, make in variants(args.extra).items():
        if args.only and not any(s in name for s in args.only):
            continue
        t0 = time.perf_counter()
        try:
            row = replay(groups, make, name, args.repeat)
        except Exception as exc:  # noqa: BLE001 - a broken variant is reported, the rest still run
            print(f"{name}: {type(exc).__name__}: {exc}")
            continue
        table_row(row, ref)
        print(f"{'':20s} ({time.perf_counter() - t0:.0f} s)", flush=True)
    if args.closed_loop is not None:
        closed_loops(args.closed_loop)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
