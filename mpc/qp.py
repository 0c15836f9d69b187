"""The horizon problem and its accelerated projected-gradient solver.

Decision variable: the velocity plan U = (u(k), ..., u(k+p-1)), shape (p, 4).
States X(k+i) = X(k) + dt * sum_{j<i} u(k+j) for i = 1..p (the paper sums
from i = 0, but X(k) is fixed, so that term is a constant; summing to p makes
the last velocity matter). Constraints: per step |u_xyz| <= alpha u_max and
|omega| <= alpha rot_max (a simple set C, projected on exactly), and
half-spaces n_i . tip(k+i) >= b_i on the tip positions (the capsule distance
linearised about a plan), handled by an augmented Lagrangian.

Structure used for speed (no dense p x p matrices):
* the solver works in scaled units, V = U / v_max and positions in steps of
  dt * v_max, so every problem has the same conditioning;
* states are a cumulative sum of V, and the gradient's adjoint is a reversed
  cumulative sum;
* the step size is the exact Lipschitz constant: lambda_max(S^T S) of the
  p x p lower-triangular ones matrix S is 1 / (4 sin^2(pi / (4p + 2))), one
  diagonal step per coordinate group (xyz share one, so ball projection stays
  exact in the preconditioned metric).

FISTA with momentum restarts (O'Donoghue and Candes 2015, gradient scheme);
the multipliers are updated every ``dual_every`` iterations; the iteration
count is static (``lax.fori_loop``, which reverse-differentiates as a scan).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mpc.admm import admm_solve
from mpc.geometry import safe_norm
from mpc.problem import (
    Halfspaces,
    project_velocity,
    scaled_problem,
    state_weights,
    tips,
)
from mpc.types import MPCConfig, MPCParams

__all__ = [
    "objective",
    "solve_halfspaces",
    "solve_convex",
    "halfspace_violation",
]


def _lambda_max(p: int) -> float:
    return float(1.0 / (4.0 * np.sin(np.pi / (4 * p + 2)) ** 2))


def objective(
    config: MPCConfig, params: MPCParams, x0: jax.Array, x_w: jax.Array, u_plan: jax.Array
) -> jax.Array:
    """Objective value of a plan in physical units (a scalar).

    Args:
      x0: (4,) current state; x_w: (4,) waypoint state; u_plan: (p, 4).

    With e_i = x_w - X(k+i) and |e|_W^2 = w_pos |e_xyz|^2 + w_rot e_theta^2:
    "squared" sum_i |e_i|_W^2 / 2, "norm" sum_i |e_i|_W, "smooth"
    sum_i sqrt(|e_i|_W^2 + delta^2) - delta; all plus w_effort sum |u|^2 / 2.
    """
    e = x_w - tips(x0, u_plan, config.dt)
    q = jnp.sum(state_weights(params) * e * e, axis=-1)
    if config.objective == "squared":
        f = 0.5 * jnp.sum(q)
    elif config.objective == "norm":
        f = jnp.sum(jnp.sqrt(jnp.maximum(q, 0.0)))
    else:
        d = config.smooth_delta
        f = jnp.sum(jnp.sqrt(q + d * d) - d)
    return f + 0.5 * params.w_effort * jnp.sum(u_plan * u_plan)


def halfspace_violation(
    x0: jax.Array, u_plan: jax.Array, dt: float, normals: jax.Array, offsets: jax.Array
) -> jax.Array:
    """Largest violation [m] of n_i . tip(k+i) >= b_i (normals (p, 3), offsets (p,))."""
    t = tips(x0, u_plan, dt)[:, :3]
    nn = jnp.maximum(safe_norm(normals), jnp.finfo(t.dtype).tiny)
    return jnp.max(jnp.maximum(offsets - jnp.sum(normals * t, axis=-1), 0.0) / nn)


def solve_halfspaces(
    config: MPCConfig,
    params: MPCParams,
    x0: jax.Array,
    x_w: jax.Array,
    alpha: jax.Array,
    halfspaces: Halfspaces,
    u_init: jax.Array,
    dual_init: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Minimises ``objective`` over plans in C subject to half-spaces on the tips.

    Args:
      config: static settings (horizon p, iterations, dt, objective, method).
      params: weights and speed limits.
      x0: (4,) current state; x_w: (4,) waypoint state; alpha: scalar in [0, 1].
      halfspaces: ``f(tips (p, 3)) -> (normals (p, 3), offsets (p,))``, the
        constraints n_i . tip(k+i) >= b_i in metres. Called once about
        ``u_init`` or, with ``config.relinearize``, about every iterate.
      u_init: (p, 4) warm start; dual_init: (p, 8) multiplier warm start.

    Returns:
      (u_plan (p, 4), exactly in C; dual (p, 8)).
    """
    if config.method == "admm":
        return admm_solve(config, params, x0, x_w, alpha, halfspaces, u_init, dual_init)
    u, lam = _fista(config, params, x0, x_w, alpha, halfspaces, u_init, dual_init[:, 0])
    return u, jnp.zeros_like(dual_init).at[:, 0].set(lam)


def _fista(config, params, x0, x_w, alpha, halfspaces, u_init, lam_init):
    """FISTA with restarts on an augmented Lagrangian of the half-spaces."""
    p, dtype = config.horizon, x0.dtype
    sp = scaled_problem(config, params, x0, x_w, halfspaces)
    vmax, wc, g_scaled = sp.vmax, sp.wc, sp.g
    lmax = _lambda_max(p)
    if config.objective == "squared":
        curv = wc
    else:
        # Hessian of sqrt(q + delta^2) <= W / delta; "norm" takes one step as delta.
        delta = config.smooth_delta if config.objective == "smooth" else sp.step_len
        delta = jnp.maximum(delta, jnp.finfo(dtype).tiny)
        curv = wc / delta
    rho = config.rho * curv[0]
    eff = params.w_effort * vmax * vmax
    lip = lmax * curv + eff
    lip = lip.at[:3].add(lmax * rho)
    step = 1.0 / jnp.maximum(lip, jnp.finfo(dtype).tiny)
    bound = alpha
    scaled_halfspaces = sp.halfspaces

    def grad(v, lam, hs):
        n_hat, c = hs
        cs = jnp.cumsum(v, axis=0)
        e = g_scaled - cs
        if config.objective == "squared":
            de = wc * e
        else:
            q = jnp.sum(wc * e * e, axis=-1, keepdims=True)
            if config.objective == "smooth":
                r = jnp.sqrt(q + config.smooth_delta**2)
            else:
                r = jnp.where(q > 0, jnp.sqrt(jnp.where(q > 0, q, 1.0)), 1.0)
            de = wc * e / r
        # ALM on g = n_hat . cs - c >= 0: dpsi/dg = -max(0, lam - rho g).
        gval = jnp.sum(n_hat * cs[:, :3], axis=-1) - c
        mult = jnp.maximum(lam - rho * gval, 0.0)
        dcs = -de
        dcs = dcs.at[:, :3].add(-mult[:, None] * n_hat)
        # Adjoint of the cumulative sum: reversed cumulative sum.
        return jnp.cumsum(dcs[::-1], axis=0)[::-1] + eff * v, gval

    def proj(v):
        return project_velocity(v, bound, bound, config.velocity_norm)

    v0 = proj(u_init / vmax)
    hs0 = scaled_halfspaces(v0)

    def body(k, carry):
        v, v_prev, t, lam, hs = carry
        t_next = 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * t * t))
        y = v + ((t - 1.0) / t_next) * (v - v_prev)
        if config.relinearize:
            hs = scaled_halfspaces(y)
        g, _ = grad(y, lam, hs)
        v_new = proj(y - step * g)
        # Gradient restart: momentum points uphill.
        restart = jnp.sum((y - v_new) * (v_new - v)) > 0
        t_next = jnp.where(restart, 1.0, t_next)
        # Multiplier update at the end of each block, then a fresh start.
        dual = (k + 1) % config.dual_every == 0
        gval = jnp.sum(hs[0] * jnp.cumsum(v_new, axis=0)[:, :3], axis=-1) - hs[1]
        lam = jnp.where(dual, jnp.maximum(lam - rho * gval, 0.0), lam)
        t_next = jnp.where(dual, 1.0, t_next)
        v_prev = jnp.where(restart | dual, v_new, v)
        return v_new, v_prev, t_next, lam, hs

    carry = (v0, v0, jnp.ones((), dtype), jnp.maximum(lam_init, 0.0), hs0)
    v, _, _, lam, _ = jax.lax.fori_loop(0, config.iterations, body, carry)
    return proj(v) * vmax, lam


def solve_convex(
    config: MPCConfig,
    params: MPCParams,
    x0: jax.Array,
    x_w: jax.Array,
    alpha: jax.Array,
    normals: jax.Array,
    offsets: jax.Array,
    u_init: jax.Array | None = None,
    dual_init: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """The horizon problem with fixed half-spaces (the convex case with "squared").

    Args:
      x0, x_w: (4,); alpha: scalar; normals: (p, 3); offsets: (p,) so that
        the constraints read normals[i] . tip(k+i+1) >= offsets[i] [m].
      u_init: (p, 4) warm start (zeros if None); dual_init: (p, 8) (zeros if None).

    Returns:
      (u_plan (p, 4), dual (p, 8)).
    """
    p = config.horizon
    u_init = jnp.zeros((p, 4), x0.dtype) if u_init is None else u_init
    dual_init = jnp.zeros((p, 8), x0.dtype) if dual_init is None else dual_init
    hs = lambda _: (normals, offsets)
    return solve_halfspaces(config, params, x0, x_w, alpha, hs, u_init, dual_init)
