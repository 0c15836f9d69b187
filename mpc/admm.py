"""Operator-splitting solver of the horizon problem (the default method).

Why not plain accelerated projected gradient on the velocities: the tracking
Hessian is dt^2 S^T W S (S the p x p lower-triangular ones matrix), whose
condition number is ~4 lambda_max(S^T S) ~ 180 at p = 10, and the capsule
half-spaces act on cumulative sums, so an augmented Lagrangian around FISTA
(``method="fista"``, kept for comparison) needed ~600 iterations to reach the
reference accuracy (measured, see docs/bench/mpc.md). Splitting the problem
into its two simple parts removes both difficulties:

    min_V  effort(V) + iota_C(V) + g(S V),   g(Z) = tracking(Z) + iota_H(Z)

with C the per-step velocity set (ball or box, exact projection) and g
separable per predicted state (closed-form prox: a weighted average with the
waypoint, then projection on the state's half-space). ADMM (the iteration OSQP
uses, with over-relaxation 1.6) alternates one linear solve in V with these
two projections. The linear system b I + rho S^T S (per coordinate) becomes
tridiagonal in state form (W = S V, D = S^-1 the difference operator):
(rho I + b D^T D) W = D^T rhs; since D^T S^T = I and S V = W, an iteration
needs no cumulative sum. The factors depend on the weights and rho only, so
when they are shared (one problem, or a batch with common params and the
squared objective) [T^-1; D T^-1] is formed once (by Thomas sweeps on the
identity; while tracing, when the parameters are known) and applied as one
small batched matmul per iteration, giving W and V together; per-problem
factors use an unrolled Thomas sweep instead.

The non-quadratic objectives ("smooth", "norm") enter through iteratively
reweighted least squares inside the prox: state i gets weight 1 / r_i with
r_i = sqrt(|e_i|_W^2 + delta^2) at the current iterate (Weiszfeld), which
keeps the linear system fixed. Relinearising the capsule constraint only
changes the half-spaces, i.e. the projection, so it costs one distance
evaluation per predicted state.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpc.geometry import safe_norm
from mpc.problem import at_trace_time, project_velocity_axis, scaled_problem
from mpc.types import MPCConfig, MPCParams

__all__ = [
    "admm_solve",
    "admm_core",
    "admm_convex_batched",
    "batched_scaled",
    "thomas_factors",
]

RELAX = 1.6  # over-relaxation (as OSQP)
# float32 products in full precision: XLA:GPU's default lets cuBLAS use TF32 (10-bit
# mantissa), which on an H100 put the XLA plans 0.076 u_max away from the (dot-free) Pallas
# plans; 2.1e-5 with HIGHEST (measured 2026-12-15, docs/bench/mpc.md).
_EXACT = jax.lax.Precision.HIGHEST


def _cumsum(a: jax.Array, axis: int = 0) -> jax.Array:
    """Cumulative sum along ``axis``, unrolled (static p): fuses with its neighbours on CPU."""
    take = lambda i: jax.lax.index_in_dim(a, i, axis, keepdims=False)
    out = [take(0)]
    for i in range(1, a.shape[axis]):
        out.append(out[-1] + take(i))
    return jnp.stack(out, axis=axis)


def thomas_factors(rho_c, b, p: int):
    """Thomas factors of T = rho_c I + b D^T D (p x p per coordinate, D the difference
    operator): off-diagonal ``off`` and per step ``cps``, ``invs`` (lists of p)."""
    off = -b
    cps, invs = [], []
    for i in range(p):
        diag = rho_c + (2.0 if i < p - 1 else 1.0) * b
        denom = diag - (off * cps[-1] if cps else 0.0)
        invs.append(1.0 / denom)
        cps.append(off / denom)
    return off, cps, invs


def _thomas(d, off, cps, invs, axis: int = 0):
    """Thomas sweep of T x = d along ``axis`` with precomputed factors."""
    p = d.shape[axis]
    take = lambda i: jax.lax.index_in_dim(d, i, axis, keepdims=False)
    dp = [take(0) * invs[0]]
    for i in range(1, p):
        dp.append((take(i) - off * dp[-1]) * invs[i])
    x = [dp[-1]]
    for i in range(p - 2, -1, -1):
        x.append(dp[i] - cps[i] * x[-1])
    return jnp.stack(x[::-1], axis=axis)


def _dense_solve_operator(rho_c, b, p: int) -> jax.Array:
    """[T^-1; D T^-1] per coordinate, (4, 2p, p), for shared factors (rho_c, b: (4,)):
    one batched matmul gives both W = T^-1 r and V = D W."""
    off, cps, invs = thomas_factors(rho_c[:, None], b[:, None], p)
    eye = jnp.broadcast_to(jnp.eye(p, dtype=b.dtype), (4, p, p))
    t_inv = _thomas(eye, off, cps, invs, axis=1)  # [c, i, j] = (T_c^-1)_ij
    d_t_inv = jnp.concatenate([t_inv[:, :1], t_inv[:, 1:] - t_inv[:, :-1]], axis=1)
    return jnp.concatenate([t_inv, d_t_inv], axis=1).astype(b.dtype)


def admm_core(config: MPCConfig, sp, alpha, v0, y1, y2, halfspaces):
    """ADMM iterations in batch-minor layout: arrays are (p, 4, *batch).

    Args:
      config: static settings.
      sp: ``mpc.problem.ScaledProblem`` whose array fields have trailing batch
        axes (g, tw, eff: (4, *batch); wc_p, step_len: (*batch)).
      alpha: (*batch) confidence; v0, y1, y2: (p, 4, *batch) warm start and
        unscaled multipliers of the velocity and state blocks.
      halfspaces: ``f(V (p, 4, *batch)) -> (n_hat (p, 3, *batch), c (p, *batch))``.

    Returns:
      (V (p, 4, *batch) in C, y1, y2).

    Inside, the layout is coordinate-major, (4, p, *batch), and the four iterates
    travel through the loop as one (4, 4, p, *batch) array: the shared V-system is
    then one batched matmul with no transposes, and XLA:CPU emits 8 thunks per
    iteration instead of ~15 (batched call 1.6x faster, docs/bench/mpc.md).
    """
    p = config.horizon
    cm = lambda a: jnp.swapaxes(a, 0, 1)  # (p, 4, ...) <-> (4, p, ...)
    g = sp.g[:, None]  # (4, 1, *batch)
    # The V-system is formed while tracing when the parameters are known (no set-up per call).
    with at_trace_time(sp.tw, sp.eff):
        tw, eff = sp.tw[:, None], sp.eff[:, None]

    def weights(z):
        # IRLS weights of the tracking terms (1, p, *batch); 1 for the squared objective.
        if config.objective == "squared":
            return jnp.ones_like(z[:1])
        e = g - z
        r2 = sp.wc_p * jnp.sum(tw * e * e, axis=0, keepdims=True)
        if config.objective == "smooth":
            return 1.0 / jnp.sqrt(r2 + config.smooth_delta**2)
        floor = 1e-3 * sp.step_len  # a thousandth of a step
        return 1.0 / jnp.sqrt(jnp.maximum(r2, floor * floor))

    v0 = cm(v0)
    if config.objective == "squared":
        rho = config.rho  # unit weights: no per-problem step
    else:
        rho = config.rho * jnp.mean(weights(_cumsum(v0, 1)), axis=(0, 1))  # (*batch)
    with at_trace_time(rho, tw, eff):
        rho_c = rho * tw  # per coordinate, so the state prox stays isotropic
        rho_v = config.rho_velocity * rho_c  # velocity block
        # The V-system (b I + rho_c S^T S) V = rhs, b = eff + rho_v, is solved in
        # state form: with D = S^-1 (differences), W = S V solves the tridiagonal
        # T W = D^T rhs, T = rho_c I + b D^T D, and V = D W.
        b = eff + rho_v
        shared = all(n == 1 for n in b.shape[1:])
        if shared:
            # The factors are shared by the whole batch (or there is one problem):
            # [T^-1; D T^-1] as a dense (4, 2p, p) operator, applied by one batched
            # matmul per iteration instead of 2p dependent sweep steps.
            flat = lambda a: jnp.broadcast_to(a, b.shape).reshape(4)
            op = _dense_solve_operator(flat(rho_c), flat(b), p)
        else:
            off, cps, invs = thomas_factors(rho_c, b, p)
    if shared:

        def solve_wv(d):
            wv = jnp.einsum("cij,cj...->ci...", op, d, precision=_EXACT)
            return wv[:, :p], wv[:, p:]
    else:

        def solve_wv(d):
            w = _thomas(d, off, cps, invs, axis=1)
            return w, jnp.concatenate([w[:, :1], w[:, 1:] - w[:, :-1]], axis=1)

    def diff_t(r):  # D^T r along the steps
        return jnp.concatenate([r[:, :-1] - r[:, 1:], r[:, -1:]], axis=1)

    def prox_states(w, om, hs):
        n_hat, c = hs  # (3, p, *batch), (p, *batch)
        z = (om * g + rho * w) / (om + rho)
        # The half-space row product as explicit adds (fuses; a reduce would not).
        push = jnp.maximum(c - (n_hat[0] * z[0] + n_hat[1] * z[1] + n_hat[2] * z[2]), 0.0)
        return jnp.concatenate([z[:3] + push[None] * n_hat, z[3:]], axis=0)

    def proj(v):
        return project_velocity_axis(v, alpha, alpha, config.velocity_norm, axis=0)

    def cm_halfspaces(v):
        n_hat, c = halfspaces(cm(v))
        return cm(n_hat), c

    def body(_, carry):
        s, hs = carry
        z1, z2, u1, u2 = s[0], s[1], s[2], s[3]
        # D^T S^T = I, so D^T rhs needs no cumulative sum; S V = W.
        w, v = solve_wv(diff_t(rho_v * (z1 - u1)) + rho_c * (z2 - u2))
        if config.relinearize:
            hs = cm_halfspaces(v)
        r1 = RELAX * v + (1 - RELAX) * z1
        r2 = RELAX * w + (1 - RELAX) * z2
        z1n = proj(r1 + u1)
        z2n = prox_states(r2 + u2, weights(z2), hs)
        return jnp.stack([z1n, z2n, u1 + r1 - z1n, u2 + r2 - z2n]), hs

    v0 = proj(v0)
    s0 = jnp.stack([v0, _cumsum(v0, 1), cm(y1) / rho_v, cm(y2) / rho_c])
    unroll = min(config.unroll, config.iterations)
    s, _ = jax.lax.fori_loop(0, config.iterations, body, (s0, cm_halfspaces(v0)), unroll=unroll)
    return cm(s[0]), cm(s[2] * rho_v), cm(s[3] * rho_c)


def admm_solve(
    config: MPCConfig,
    params: MPCParams,
    x0: jax.Array,
    x_w: jax.Array,
    alpha: jax.Array,
    halfspaces,
    u_init: jax.Array,
    dual_init: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """ADMM on one horizon problem; see ``mpc.qp.solve_halfspaces`` for the arguments.

    ``dual_init``/returned dual: (p, 8), the multipliers of V in C
    (columns 0-3) and of the state block (columns 4-7), unscaled.
    """
    sp = scaled_problem(config, params, x0, x_w, halfspaces)
    v, y1, y2 = admm_core(
        config, sp, alpha, u_init / sp.vmax, dual_init[:, :4], dual_init[:, 4:], sp.halfspaces
    )
    return v * sp.vmax, jnp.concatenate([y1, y2], axis=-1)


def batched_scaled(config, params, x0, x_w, normals, offsets):
    """Scaled batch of convex problems: per-problem ``ScaledProblem`` sp (batch-major),
    the shared-factor problem spt (tw, eff: (4, 1)), unit normals n_hat (B, p, 3) and
    scaled offsets c (B, p) of the half-spaces n_hat . (S V) >= c."""
    sp = jax.vmap(
        lambda a, w: scaled_problem(config, params, a, w, None)._replace(halfspaces=None)
    )(x0, x_w)
    nn = safe_norm(normals)  # unused half-spaces have zero normals: no NaN gradient there
    ok = nn > 0
    inv = jnp.where(ok, 1.0 / jnp.where(ok, nn, 1.0), 0.0)
    n_hat = normals * inv[..., None]
    c = (
        (offsets - jnp.einsum("bpc,bc->bp", normals, x0[:, :3], precision=_EXACT))
        * inv
        / sp.sc[:, :1]
    )
    c = jnp.where(ok, c, 0.0)
    # tw and eff depend on the shared params only: unbatched, so the V-system
    # is factored once for the whole batch.
    sp0 = scaled_problem(config, params, x0[0], x_w[0], None)
    with at_trace_time(sp0.tw, sp0.eff):
        tw, eff = sp0.tw[:, None], sp0.eff[:, None]
    spt = sp0._replace(tw=tw, eff=eff, halfspaces=None, vmax=None, sc=None, wc=None)
    return sp, spt, n_hat, c


def admm_convex_batched(config, params, x0, x_w, alpha, normals, offsets, chunk=None):
    """Many convex problems in one call, laid out batch-minor for CPU vector units.

    Equivalent to ``jax.vmap(mpc.solve_convex)`` from a zero warm start (same
    iterates), but the batch is the last axis inside, so every operation runs
    over contiguous batch vectors. Shapes: x0, x_w (B, 4); alpha (B,);
    normals (B, p, 3); offsets (B, p). Returns u_plan (B, p, 4).

    ``chunk``: solve the batch in sequential groups of this many problems
    (``lax.map``), so that one group's iterates stay in the CPU's L2 cache
    (a (p, 4, 4096) float32 iterate is 655 kB, a dozen of them per
    iteration spill to L3 and the kernel becomes bandwidth-bound). None:
    the whole batch at once (the GPU layout).
    """
    p, b = config.horizon, x0.shape[0]
    sp, spt, n_hat, c = batched_scaled(config, params, x0, x_w, normals, offsets)

    def group(g, a, nh, cc):
        # g (n, 4), a (n,), nh (n, p, 3), cc (n, p) -> V (n, p, 4), batch-minor inside.
        n = a.shape[0]
        hs = (jnp.moveaxis(nh, 0, -1), jnp.moveaxis(cc, 0, -1))
        zeros = jnp.zeros((p, 4, n), x0.dtype)
        v, _, _ = admm_core(config, spt._replace(g=g.T), a, zeros, zeros, zeros, lambda _: hs)
        return jnp.moveaxis(v, -1, 0)

    args = (sp.g, alpha, n_hat, c)
    if chunk is None or chunk >= b:
        v = group(*args)
    else:
        n_groups = -(-b // chunk)
        pad = n_groups * chunk - b
        # Padding repeats problem 0 (a valid problem), dropped afterwards.
        grouped = [
            jnp.concatenate([a, jnp.repeat(a[:1], pad, axis=0)]).reshape(
                (n_groups, chunk) + a.shape[1:]
            )
            for a in args
        ]
        v = jax.lax.map(lambda t: group(*t), tuple(grouped))
        v = v.reshape((n_groups * chunk,) + v.shape[2:])[:b]
    return v * sp.vmax[:, None, :]
