"""Reference solvers for the convex horizon problem (OSQP, CVXPY/Clarabel).

The convex version is the ``"squared"`` objective with fixed half-spaces
n_i . tip(k+i) >= b_i (the capsule constraint linearised about a plan). It
is written here as an explicit QP in the same scaled variables the JAX solver
uses (v = u / v_max, positions in steps of dt * v_max), so both solvers face
the same conditioning; objective values are returned in physical units.
Used by the tests and by ``jspartan bench mpc``; numpy/scipy only, no JAX.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = [
    "QPData",
    "qp_data",
    "qp_objective",
    "solve_clarabel",
    "solve_cvxpy",
    "OSQPSolver",
    "random_problems",
]


class QPData:
    """One QP: min 0.5 v'Pv + q'v + const s.t. l <= A v <= u (v = (p, 4) row-major).

    Attributes:
      P: (4p, 4p) CSC, upper triangle; q: (4p,); const: float (scaled units).
      A: (4p + p, 4p) CSC; first 4p rows the identity (velocity box), then one
        half-space row per step; l, u: bounds.
      obj_scale: physical objective = obj_scale * scaled objective.
      vmax: (4,) velocity scale; alpha: the confidence.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)


def _weights(params):
    wp, wr = float(params.w_pos), float(params.w_rot)
    return np.array([wp, wp, wp, wr])


def qp_data(config, params, x0, x_w, alpha, normals, offsets) -> QPData:
    """QP of the convex problem (float64). Shapes: x0, x_w (4,), normals (p, 3), offsets (p,)."""
    p, dt = config.horizon, config.dt
    x0, x_w = np.asarray(x0, np.float64), np.asarray(x_w, np.float64)
    vmax = np.array([float(params.u_max)] * 3 + [float(params.rot_max)])
    sc = dt * vmax
    wc = _weights(params) * sc * sc
    obj_scale = float(wc[0]) if wc[0] > 0 else 1.0
    wc_n = wc / obj_scale
    eff = float(params.w_effort) * vmax * vmax / obj_scale
    g = (x_w - x0) / sc
    S = np.tril(np.ones((p, p)))
    # cumulative displacement of coordinate c at step i: (S v_c)_i
    T = sp.kron(sp.csc_matrix(S), sp.eye(4), format="csc")
    W = sp.kron(sp.eye(p), sp.diags(wc_n), format="csc")
    E = sp.diags(np.tile(eff, p))
    P = sp.triu(T.T @ W @ T + E, format="csc")
    gt = np.tile(g, p)
    q = -(T.T @ (W @ gt))
    const = 0.5 * float(gt @ (W @ gt))
    normals = np.asarray(normals, np.float64)
    nn = np.maximum(np.linalg.norm(normals, axis=1), 1e-300)
    n_hat = normals / nn[:, None]
    rows = np.zeros((p, 4 * p))
    for i in range(p):
        for j in range(i + 1):
            rows[i, 4 * j : 4 * j + 3] = n_hat[i]
    c = (np.asarray(offsets, np.float64) - normals @ x0[:3]) / nn / sc[0]
    A = sp.vstack([sp.eye(4 * p), sp.csc_matrix(rows)], format="csc")
    a = float(alpha)
    lo = np.concatenate([-a * np.ones(4 * p), c])
    hi = np.concatenate([a * np.ones(4 * p), np.full(p, np.inf)])
    return QPData(P=P, q=q, const=const, A=A, l=lo, u=hi, obj_scale=obj_scale, vmax=vmax,
                  alpha=a, n_hat=n_hat, c=c, p=p)  # fmt: skip


def qp_objective(data: QPData, u_plan) -> float:
    """Physical objective of a plan u_plan (p, 4)."""
    v = (np.asarray(u_plan, np.float64) / data.vmax).reshape(-1)
    Pf = data.P + sp.triu(data.P, 1).T
    return data.obj_scale * float(0.5 * v @ (Pf @ v) + data.q @ v + data.const)


def solve_cvxpy(data: QPData, velocity_norm: str = "l2") -> np.ndarray:
    """Solves the problem with CVXPY (Clarabel); "l2" bounds |v_xyz|_2 (an SOCP).

    Returns the plan u (p, 4) in physical units.
    """
    import cvxpy as cp  # optional: cvxpy (dev extra), the reference solver

    p = data.p
    v = cp.Variable((p, 4))
    Pf = (data.P + sp.triu(data.P, 1).T).toarray()
    L = np.linalg.cholesky(Pf + 1e-12 * np.eye(4 * p))
    vf = cp.reshape(v, (4 * p,), order="C")
    obj = 0.5 * cp.sum_squares(L.T @ vf) + data.q @ vf
    cs = cp.cumsum(v[:, :3], axis=0)
    cons = [cp.sum(cp.multiply(data.n_hat, cs), axis=1) >= data.c, cp.abs(v[:, 3]) <= data.alpha]
    if velocity_norm == "l2":
        cons.append(cp.norm(v[:, :3], 2, axis=1) <= data.alpha)
    else:
        cons.append(cp.abs(v[:, :3]) <= data.alpha)
    cp.Problem(cp.Minimize(obj), cons).solve(solver=cp.CLARABEL)
    return np.asarray(v.value) * data.vmax


def solve_clarabel(data: QPData) -> tuple[np.ndarray, str]:
    """Solves the box-bounded QP with Clarabel (interior point) directly, no CVXPY.

    ``l <= A v <= u`` becomes ``[A; -A] v + s = [u; -l]``, s >= 0, for the finite bounds.
    Returns (plan u (p, 4) in physical units, Clarabel's status).
    """
    import clarabel  # heavy: the interior-point reference, only for benchmarks

    hi, lo = np.isfinite(data.u), np.isfinite(data.l)
    A = sp.vstack([data.A[hi], -data.A[lo]], format="csc")
    b = np.concatenate([data.u[hi], -data.l[lo]])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    sol = clarabel.DefaultSolver(
        sp.csc_matrix(data.P), data.q, A, b, [clarabel.NonnegativeConeT(len(b))], settings
    ).solve()
    return np.asarray(sol.x).reshape(data.p, 4) * data.vmax, str(sol.status)


class OSQPSolver:
    """OSQP set up once for a sparsity pattern, then updated per problem (warm-started)."""

    def __init__(self, data: QPData, eps: float = 1e-5, polish: bool = False,
                 warm_start: bool = True, max_iter: int = 20000, **settings):  # fmt: skip
        import osqp  # heavy: the OSQP reference, only for benchmarks

        self.prob = osqp.OSQP()
        # Copies: OSQP's setup scales the arrays it is given in place (osqp 1.1.3 rescaled
        # A's values of the set-up problem, which then gave every later use of that problem,
        # its reference solution included, a different constraint matrix).
        P, A = data.P.copy(), data.A.copy()
        self.prob.setup(P, data.q.copy(), A, data.l.copy(), data.u.copy(), eps_abs=eps, eps_rel=eps,
                        warm_starting=warm_start, polishing=polish, verbose=False,
                        max_iter=max_iter, **settings)  # fmt: skip

    def solve(self, data: QPData) -> tuple[np.ndarray, str]:
        """Updates q, bounds and A's values, solves; returns (u (p, 4), status)."""
        self.prob.update(q=data.q, l=data.l, u=data.u, Ax=data.A.data)
        res = self.prob.solve()
        v = np.asarray(res.x).reshape(data.p, 4)
        return v * data.vmax, str(res.info.status)


def random_problems(seed: int, config, params, n: int):
    """``n`` random feasible convex instances in realistic units (numpy float32).

    Half-spaces come from a plane obstacle near the tip: n_i . (tip - x0) >=
    -slack_i with slack >= 0 (the zero plan is feasible), normals tilted a
    little per step; half of the goals lie behind the plane so it binds.

    Returns:
      dict with x0 (n, 4), x_w (n, 4), alpha (n,), normals (n, p, 3), offsets (n, p).
    """
    rng = np.random.default_rng(seed)
    p = config.horizon
    reach = float(params.u_max) * config.dt * p
    x0 = np.concatenate([rng.uniform(-0.05, 0.05, (n, 3)), rng.uniform(-1, 1, (n, 1))], axis=1)
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    normals = nrm[:, None, :] + 0.1 * rng.normal(size=(n, p, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    slack = rng.uniform(0.0, 0.3, (n, 1)) * reach + np.zeros((n, p))
    offsets = np.einsum("npc,nc->np", normals, x0[:, :3]) - slack
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    behind = rng.uniform(size=n) < 0.5
    d = np.where(behind[:, None], d - 1.5 * nrm * (d * nrm).sum(1, keepdims=True).clip(0) - nrm, d)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dist = rng.uniform(0.2, 2.0, (n, 1)) * reach
    x_w = np.concatenate([x0[:, :3] + dist * d, x0[:, 3:] + rng.uniform(-0.3, 0.3, (n, 1))], 1)
    alpha = rng.uniform(0.1, 1.0, n)
    f = lambda a: np.asarray(a, np.float32)
    return dict(x0=f(x0), x_w=f(x_w), alpha=f(alpha), normals=f(normals), offsets=f(offsets))
