"""The batched convex ADMM solve as one Pallas kernel (the GPU fast path).

``mpc.admm.admm_convex_batched`` on a GPU runs each ADMM iteration as a chain
of ~27 small XLA kernels plus a host round trip of the loop predicate: 4096
problems x 200 iterations took 3.99 ms on an H100, ~20 us per iteration, all
launch overhead (docs/bench/mpc.md). Here the whole solve is one kernel: a
program owns ``block`` problems (one per GPU thread), keeps its iterates in
registers as (p x 4) vectors of length ``block`` and runs every iteration
without leaving the kernel. The iteration is the same as ``admm_core`` with
the squared objective and fixed half-spaces (the convex problem of
``solve_convex``); the tridiagonal V-system is solved by a Thomas sweep with
the shared factors (the XLA path applies the same factors as a dense inverse,
so the two agree to float rounding, checked in tests/test_mpc_pallas.py).

Forward only: no autodiff rule (differentiate ``admm_convex_batched``). The
shared factors are baked into the kernel as constants when ``params`` are
concrete, and otherwise passed as extra rows of the input (same values, a
load per use). Off GPU the kernel runs in Pallas' interpreter (tests only:
it is slow).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from mpc.admm import RELAX, batched_scaled, thomas_factors
from mpc.problem import concrete, scaled_problem

__all__ = ["admm_convex_batched_pallas", "shared_factors"]


def _pow2(n: int) -> int:
    return 1 << max(int(n) - 1, 0).bit_length()


def shared_factors(config, params, dtype=jnp.float32) -> jax.Array:
    """The scalars of the V-system, shared by the batch (they depend on ``params`` only):
    rho_c (4), rho_v (4), off (4), Thomas cps (p * 4) and invs (p * 4), rho; one flat vector."""
    zero = jnp.zeros(4, dtype)
    sp0 = scaled_problem(config, params, zero, zero, None)
    p = config.horizon
    rho = jnp.asarray(config.rho, dtype)
    rho_c = rho * sp0.tw
    rho_v = config.rho_velocity * rho_c
    off, cps, invs = thomas_factors(rho_c, sp0.eff + rho_v, p)
    return jnp.concatenate([rho_c, rho_v, off, *cps, *invs, rho[None]])


def _kernel(x_ref, o_ref, *, p, iterations, norm, factors, f_row, unroll):
    row = lambda r: x_ref[r, :]
    # Factor k: a baked constant, or a row of the input (loaded where used).
    fac = (lambda k: factors[k]) if factors is not None else (lambda k: row(f_row + k))
    RC, RV, OFF, CPS, INV, RHO = 0, 4, 8, 12, 12 + 4 * p, 12 + 8 * p
    g = [row(c) for c in range(4)]
    alpha = row(4)
    n_hat = lambda i, k: row(5 + 3 * i + k)
    c_hs = lambda i: row(5 + 3 * p + i)
    at = lambda i, c: 4 * i + c

    def proj(q):
        out = list(q)
        for i in range(p):
            x, y, z = q[at(i, 0)], q[at(i, 1)], q[at(i, 2)]
            sq = x * x + y * y + z * z
            pos = sq > np.finfo(np.float32).tiny
            n = jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)
            if norm == "l2":
                s = jnp.where(n > alpha, alpha / jnp.where(n > 0, n, 1.0), 1.0)
                s = jnp.where(alpha > 0, s, 0.0)
                out[at(i, 0)], out[at(i, 1)], out[at(i, 2)] = x * s, y * s, z * s
            else:
                for c in range(3):
                    out[at(i, c)] = jnp.clip(q[at(i, c)], -alpha, alpha)
            out[at(i, 3)] = jnp.clip(q[at(i, 3)], -alpha, alpha)
        return out

    def prox(q):
        rho = fac(RHO)
        z = [(g[k % 4] + rho * q[k]) / (1.0 + rho) for k in range(4 * p)]
        for i in range(p):
            nd = sum(n_hat(i, k) * z[at(i, k)] for k in range(3))
            push = jnp.maximum(c_hs(i) - nd, 0.0)
            for k in range(3):
                z[at(i, k)] = z[at(i, k)] + push * n_hat(i, k)
        return z

    def body(_, carry):
        z1, z2, u1, u2 = carry
        w = [None] * (4 * p)
        for c in range(4):
            a = [fac(RV + c) * (z1[at(i, c)] - u1[at(i, c)]) for i in range(p)]
            d = [
                (a[i] - a[i + 1] if i < p - 1 else a[i])
                + fac(RC + c) * (z2[at(i, c)] - u2[at(i, c)])
                for i in range(p)
            ]
            off = fac(OFF + c)
            dp = [d[0] * fac(INV + c)]
            for i in range(1, p):
                dp.append((d[i] - off * dp[-1]) * fac(INV + 4 * i + c))
            w[at(p - 1, c)] = dp[-1]
            for i in range(p - 2, -1, -1):
                w[at(i, c)] = dp[i] - fac(CPS + 4 * i + c) * w[at(i + 1, c)]
        v = [w[k] - w[k - 4] if k >= 4 else w[k] for k in range(4 * p)]
        q1 = [RELAX * v[k] + (1 - RELAX) * z1[k] + u1[k] for k in range(4 * p)]
        q2 = [RELAX * w[k] + (1 - RELAX) * z2[k] + u2[k] for k in range(4 * p)]
        z1n, z2n = proj(q1), prox(q2)
        u1n = [a - b for a, b in zip(q1, z1n)]
        u2n = [a - b for a, b in zip(q2, z2n)]
        return tuple(z1n), tuple(z2n), tuple(u1n), tuple(u2n)

    zero = tuple(jnp.zeros_like(alpha) for _ in range(4 * p))
    # From a zero start: proj(0) = 0 = S 0, and zero multipliers (as admm_convex_batched).
    z1, _, _, _ = jax.lax.fori_loop(0, iterations, body, (zero, zero, zero, zero), unroll=unroll)
    for k in range(4 * p):
        o_ref[k, :] = z1[k]


def admm_convex_batched_pallas(
    config,
    params,
    x0,
    x_w,
    alpha,
    normals,
    offsets,
    *,
    block: int = 128,
    num_warps: int = 4,
    unroll: int = 1,
    interpret: bool | None = None,
):
    """``admm_convex_batched`` (squared objective) as one Pallas kernel.

    Shapes as ``admm_convex_batched``: x0, x_w (B, 4); alpha (B,); normals
    (B, p, 3); offsets (B, p). Returns u_plan (B, p, 4). ``block``: problems
    per program (a power of two); ``num_warps``: Triton warps per program;
    ``unroll``: iterations per compiled loop step; ``interpret``: run in the
    Pallas interpreter (default: when the arrays are not on a GPU).
    """
    from jax.experimental import pallas as pl  # optional: Pallas, imported only on this path

    if config.objective != "squared":
        raise ValueError("the Pallas kernel solves the squared (convex) objective only")
    if block < 1 or block & (block - 1):
        raise ValueError(f"block must be a power of two, got {block}")
    p, b = config.horizon, x0.shape[0]
    sp, _, n_hat, c = batched_scaled(config, params, x0, x_w, normals, offsets)
    rows = [sp.g.T, alpha.astype(x0.dtype)[None], n_hat.reshape(b, 3 * p).T, c.T]
    f_row = 5 + 4 * p
    baked = None
    if concrete(params):
        # The factors depend on params only: evaluate them now, even under jit.
        with jax.ensure_compile_time_eval():
            baked = tuple(float(v) for v in np.asarray(shared_factors(config, params, x0.dtype)))
    else:
        f = shared_factors(config, params, x0.dtype)
        rows.append(jnp.broadcast_to(f[:, None], (f.shape[0], b)))
    x = jnp.concatenate(rows, 0).astype(jnp.float32)
    b_pad = -(-b // block) * block
    r_pad, o_pad = _pow2(x.shape[0]), _pow2(4 * p)
    # Padding: copies of problem 0 (valid) and zero rows; dropped afterwards.
    x = jnp.concatenate([x, jnp.repeat(x[:, :1], b_pad - b, axis=1)], 1)
    x = jnp.pad(x, ((0, r_pad - x.shape[0]), (0, 0)))
    if interpret is None:
        interpret = jax.devices()[0].platform != "gpu"
    kw = {}
    if not interpret:
        from jax.experimental.pallas import triton as plt  # optional: Triton, GPU only

        kw["compiler_params"] = plt.CompilerParams(num_warps=num_warps, num_stages=1)
    kernel = functools.partial(
        _kernel,
        p=p,
        iterations=config.iterations,
        norm=config.velocity_norm,
        factors=baked,
        f_row=f_row,
        unroll=max(1, min(unroll, config.iterations)),
    )
    out = pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((o_pad, b_pad), jnp.float32),
        grid=(b_pad // block,),
        in_specs=[pl.BlockSpec((r_pad, block), lambda j: (0, j))],
        out_specs=pl.BlockSpec((o_pad, block), lambda j: (0, j)),
        interpret=interpret,
        **kw,
    )(x)
    v = out[: 4 * p, :b].T.reshape(b, p, 4).astype(x0.dtype)
    return v * sp.vmax[:, None, :]
