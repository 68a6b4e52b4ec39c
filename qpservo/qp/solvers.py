"""QP backends: ``min 1/2 x^T H x + c^T x  s.t.  G x <= h,  A x = b,  lb <= x <= ub``.

``daqp`` and ``quadprog`` are called directly (dense, no conversion layer); ``osqp`` keeps a
persistent, warm-started workspace (set up once per problem shape, values updated per
tick); ``qpsolvers:<name>`` goes through :func:`qpsolvers.solve_problem` for any solver
it finds. Every backend returns ``(x or None, status)``.
"""

from __future__ import annotations

import numpy as np

from qpservo.qp.problem import NO_LOWER


class DaqpSolver:
    name = "daqp"

    def __init__(self, *, primal_tol: float = 1e-9) -> None:
        import daqp

        self._daqp = daqp
        self.primal_tol = primal_tol
        self._layout: tuple[tuple[int, int, int], np.ndarray] | None = None

    def _sense(self, n: int, m: int, k: int) -> np.ndarray:
        """daqp's constraint kinds (bounds, inequalities, equalities = 5), kept while the
        problem's shape stays the same."""
        if self._layout is None or self._layout[0] != (n, m, k):
            sense = np.zeros(n + m + k, dtype=np.int32)
            sense[n + m :] = 5
            self._layout = ((n, m, k), sense)
        return self._layout[1]

    def solve(self, H, c, G, h, A, b, lb, ub):
        m, k = G.shape[0], A.shape[0]
        M = np.concatenate([G, A]) if k else G
        upper = np.concatenate([ub, h, b])
        lower = np.concatenate([lb, np.full(m, NO_LOWER), b])
        return self.solve_stacked(H, c, M, upper, lower, n_eq=k)

    def solve_stacked(self, H, c, M, upper, lower, *, n_eq: int):
        """daqp's own layout: ``lower <= [x; M x] <= upper`` with ``M = [G; A]``
        (m + k, n), the last ``n_eq`` rows equalities (what ``build`` stacks)."""
        n = H.shape[0]
        sense = self._sense(n, M.shape[0] - n_eq, n_eq)
        # daqp works in place on the sense array: give it a copy
        x, _, flag, _ = self._daqp.solve(
            H, c, M, upper, lower, sense.copy(), primal_tol=self.primal_tol
        )
        if flag == 1 or flag == 2:
            return x if type(x) is np.ndarray else np.asarray(x, dtype=float), "optimal"
        return None, f"daqp exitflag {flag}"


class QuadprogSolver:
    name = "quadprog"

    def __init__(self) -> None:
        import quadprog

        self._qp = quadprog

    def solve(self, H, c, G, h, A, b, lb, ub):
        n = H.shape[0]
        eye = np.eye(n)
        C = np.vstack([A, -G, eye, -eye]).T
        rhs = np.concatenate([b, -h, lb, -ub])
        try:
            x = self._qp.solve_qp(H, -c, C, rhs, A.shape[0])[0]
        except ValueError as exc:
            return None, f"quadprog: {exc}"
        return np.asarray(x, dtype=float), "optimal"


class OsqpSolver:
    """OSQP with a persistent workspace: ``setup`` once per shape, then ``update``."""

    name = "osqp"

    def __init__(self, *, eps: float = 1e-9, max_iter: int = 20000) -> None:
        import osqp
        from scipy import sparse

        self._osqp = osqp
        self._sparse = sparse
        self.eps = eps
        self.max_iter = max_iter
        self._shape: tuple[int, int] | None = None
        self._prob = None

    def _dense_csc(self, M: np.ndarray):
        rows, cols = M.shape
        indptr = np.arange(0, rows * cols + 1, rows)
        indices = np.tile(np.arange(rows), cols)
        return self._sparse.csc_matrix((M.ravel(order="F"), indices, indptr), shape=M.shape)

    def solve(self, H, c, G, h, A, b, lb, ub):
        n = H.shape[0]
        C = np.vstack([np.eye(n), G, A])
        lo = np.concatenate([lb, np.full(G.shape[0], -np.inf), b])
        up = np.concatenate([ub, h, b])
        if self._shape != C.shape:
            self._pi = np.concatenate([np.arange(j + 1) for j in range(n)])
            self._pj = np.concatenate([np.full(j + 1, j) for j in range(n)])
            indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
            P = self._sparse.csc_matrix((H[self._pi, self._pj], self._pi, indptr), shape=(n, n))
            self._prob = self._osqp.OSQP()
            self._prob.setup(
                P,
                c,
                self._dense_csc(C),
                lo,
                up,
                eps_abs=self.eps,
                eps_rel=self.eps,
                polishing=True,
                verbose=False,
                max_iter=self.max_iter,
                warm_starting=True,
            )
            self._shape = C.shape
        else:
            self._prob.update(q=c, l=lo, u=up, Px=H[self._pi, self._pj], Ax=C.ravel(order="F"))
        res = self._prob.solve()
        status = str(res.info.status)
        if res.x is None or "solved" not in status or "inaccurate" in status:
            return None, f"osqp: {status}"
        return np.asarray(res.x, dtype=float), "optimal"


class QpsolversSolver:
    """Any solver through :mod:`qpsolvers` (tolerances tightened where known)."""

    _OPTIONS = {
        "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 20000},
        "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
        "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10},
        "clarabel": {"tol_feas": 1e-10, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10},
        "daqp": {"primal_tol": 1e-9},
    }

    def __init__(self, name: str) -> None:
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise ValueError(
                f"QP solver {name!r} is not installed; "
                f"qpsolvers finds {qpsolvers.available_solvers}"
            )
        self._qps = qpsolvers
        self.name = f"qpsolvers:{name}"
        self._solver = name
        self._opts = self._OPTIONS.get(name, {})

    def solve(self, H, c, G, h, A, b, lb, ub):
        prob = self._qps.Problem(
            H, c, G, h, A if A.shape[0] else None, b if A.shape[0] else None, lb, ub
        )
        try:
            sol = self._qps.solve_problem(prob, solver=self._solver, **self._opts)
        except Exception as exc:  # solver-specific failures
            return None, f"{self._solver}: {type(exc).__name__}: {exc}"
        if not sol.found or sol.x is None:
            return None, f"{self._solver}: not found"
        return np.asarray(sol.x, dtype=float), "optimal"


def make_solver(name: str):
    """Backend by setting name: ``daqp``, ``quadprog``, ``osqp`` or ``qpsolvers:<name>``."""
    if name == "daqp":
        return DaqpSolver()
    if name == "quadprog":
        return QuadprogSolver()
    if name == "osqp":
        return OsqpSolver()
    if name.startswith("qpsolvers:"):
        return QpsolversSolver(name.split(":", 1)[1])
    raise ValueError(
        f"unknown QP solver {name!r}: use 'daqp', 'quadprog', 'osqp' or 'qpsolvers:<name>'"
    )
