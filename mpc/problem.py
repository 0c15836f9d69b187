"""The horizon problem's set-up, shared by its solvers (:mod:`mpc.qp`, :mod:`mpc.admm`).

Predicted states (:func:`tips`), the per-step velocity set and its exact
projection (:func:`project_velocity`), and the problem in scaled units
(:func:`scaled_problem`: V = U / v_max and positions in steps of dt * v_max, so
that every instance has the same conditioning). Scales that depend on known
parameters only are evaluated while tracing (:func:`at_trace_time`), so they
become constants of the compiled solve.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mpc.geometry import safe_norm
from mpc.types import MPCParams

__all__ = [
    "Halfspaces",
    "ScaledProblem",
    "at_trace_time",
    "concrete",
    "project_velocity",
    "project_velocity_axis",
    "scaled_problem",
    "state_weights",
    "tips",
    "velocity_scale",
]

Halfspaces = Callable[[jax.Array], tuple[jax.Array, jax.Array]]


def concrete(*trees) -> bool:
    """True when no leaf of ``trees`` is a tracer (their values are known while tracing)."""
    try:
        for leaf in jax.tree_util.tree_leaves(trees):
            np.asarray(leaf)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return False
    return True


def at_trace_time(*trees):
    """``jax.ensure_compile_time_eval()`` when ``trees`` are concrete, else no-op: values
    that depend on known parameters only become constants of the compiled solve."""
    return jax.ensure_compile_time_eval() if concrete(*trees) else contextlib.nullcontext()


def velocity_scale(params: MPCParams) -> jax.Array:
    """(4,) per-component velocity bound: u_max for x, y, z, rot_max for the roll."""
    return jnp.stack([params.u_max, params.u_max, params.u_max, params.rot_max])


def state_weights(params: MPCParams) -> jax.Array:
    """(4,) tracking weights of a state error: w_pos for x, y, z, w_rot for the roll."""
    return jnp.stack([params.w_pos, params.w_pos, params.w_pos, params.w_rot])


def tips(x0: jax.Array, u_plan: jax.Array, dt: float) -> jax.Array:
    """Predicted states X(k+1..k+p): (p, 4) from x0 (4,) and u_plan (p, 4)."""
    return x0 + dt * jnp.cumsum(u_plan, axis=0)


def project_velocity(u: jax.Array, bound: jax.Array, rot_bound: jax.Array, norm: str) -> jax.Array:
    """Projects velocities (..., 4) onto |u_xyz| <= bound, |omega| <= rot_bound.

    ``norm`` "l2" bounds the Euclidean norm of u_xyz (radial projection),
    "inf" each axis (clipping). Both bounds are scalars >= 0.
    """
    return project_velocity_axis(u, bound, rot_bound, norm, axis=-1)


def project_velocity_axis(u, bound, rot_bound, norm: str, axis: int):
    """``project_velocity`` with the 4 components along ``axis``; the bounds
    broadcast against the trailing (batch) axes."""
    axis = axis % u.ndim
    take = lambda a, b: jax.lax.slice_in_dim(u, a, b, axis=axis)
    xyz, w = take(0, 3), take(3, 4)
    if norm == "l2":
        n = safe_norm(xyz, axis=axis)
        n = jnp.expand_dims(n, axis)
        xyz = xyz * jnp.where(n > bound, bound / jnp.where(n > 0, n, 1.0), 1.0)
        # A vector so small that its norm underflows to 0 is not shrunk above; a zero
        # bound must still give exactly zero.
        xyz = jnp.where(bound > 0, xyz, 0.0)
    else:
        xyz = jnp.clip(xyz, -bound, bound)
    return jnp.concatenate([xyz, jnp.clip(w, -rot_bound, rot_bound)], axis=axis)


class ScaledProblem(NamedTuple):
    """The horizon problem in scaled units (V = U / v_max, positions in steps).

    Attributes:
      vmax: (4,) velocity scale; sc: (4,) one step's travel dt * vmax.
      g: (4,) waypoint offset in steps; wc: (4,) tracking curvature w * sc^2.
      wc_p: position curvature wc[0]; tw: (4,) wc / wc_p.
      eff: (4,) effort curvature relative to wc_p; step_len: weighted length
        of one step [m], sqrt(wc_p).
      halfspaces: ``f(V (p, 4)) -> (n_hat (p, 3), c (p,))``, the constraints
        n_hat_i . (S V)_i >= c_i with unit (or zero) normals.
    """

    vmax: jax.Array
    sc: jax.Array
    g: jax.Array
    wc: jax.Array
    wc_p: jax.Array
    tw: jax.Array
    eff: jax.Array
    step_len: jax.Array
    halfspaces: Callable


def scaled_problem(config, params, x0, x_w, halfspaces) -> ScaledProblem:
    """Scales the problem so that every instance has the same conditioning."""
    dtype = x0.dtype
    # The scales depend on params only: evaluated while tracing when params are known,
    # so that the solver's factors become compile-time constants (no set-up per call).
    with at_trace_time(params):
        vmax = velocity_scale(params)
        sc = config.dt * vmax
        wc = state_weights(params) * sc * sc
        wc_p = jnp.maximum(wc[0], jnp.finfo(dtype).tiny)
        tw = jnp.maximum(wc / wc_p, 1e-6)
        eff = params.w_effort * vmax * vmax / wc_p
        step_len = jnp.sqrt(wc_p)

    def scaled_halfspaces(v):
        # v: (p, 4); the ADMM core passes the same layout for one problem.
        n, b = halfspaces(x0[:3] + sc[:3] * jnp.cumsum(v, axis=0)[:, :3])
        nn = safe_norm(n)
        ok = nn > 0
        inv = jnp.where(ok, 1.0 / jnp.where(ok, nn, 1.0), 0.0)
        # n . (x0 + sc S v) >= b  <=>  n_hat . (S v) >= (b - n . x0) / (|n| sc)
        c = (b - jnp.sum(n * x0[:3], axis=-1)) * inv / sc[0]
        return n * inv[:, None], jnp.where(ok, c, 0.0)

    return ScaledProblem(
        vmax=vmax,
        sc=sc,
        g=(x_w - x0) / sc,
        wc=wc,
        wc_p=wc_p,
        tw=tw,
        eff=eff,
        step_len=step_len,
        halfspaces=scaled_halfspaces,
    )
