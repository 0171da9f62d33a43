"""QP backends for tests: the default solver until told to fail."""

from __future__ import annotations

from mpc_wall.mpc_config import MPCConfig
from mpc_wall.qp import QPResult
from mpc_wall.qp_backends import make_backend


class FailingBackend:
    """Solves with the default solver (MPCConfig.solver) until `fail` is set, then reports failures (or raises,
    with raise_error)."""

    def __init__(self, raise_error: bool = False) -> None:
        self.inner = make_backend(MPCConfig().solver)
        self.fail = False
        self.raise_error = raise_error

    def setup(self, *args):
        self.inner.setup(*args)

    def solve(self, *args):
        if self.fail:
            if self.raise_error:
                raise RuntimeError("solver crashed")
            return QPResult(False, "max iter reached (injected)")
        return self.inner.solve(*args)
