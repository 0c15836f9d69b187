"""Receding-horizon MPC: ``init`` and ``solve``, pure functions over PyTrees.

One ``solve`` is one control tick of the SARAS controller (paper, eq. 5):
waypoint (section V-B), the horizon problem with the capsule distance
linearised about the current plan (``mpc.qp``), then safety by construction:

* inputs are validated; NaN/inf anywhere, alpha outside [0, 1], a
  non-positive u_max or negative weights give a zero velocity, a reset state
  and ``FLAG_INVALID_INPUT``, never a NaN command;
* the returned first velocity is projected exactly onto
  |u_xyz| <= alpha u_max, |omega| <= alpha rot_max (with a 2^-20 relative
  margin so that float rounding cannot exceed the bound);
* a collision filter shortens it (factors 1, 1/2, ..., 1/128, 0) until the
  true capsule distance of the next state is >= min(d_s, current distance),
  so a feasible start (distance >= d_s) keeps distance >= d_s.

Written for one problem: ``jax.vmap`` over problems, ``lax.scan`` over ticks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jspartan.shapes import check_shape
from mpc.geometry import segment_distance
from mpc.qp import halfspace_violation, objective, project_velocity, solve_halfspaces
from mpc.types import MPCConfig, MPCParams, MPCState
from mpc.waypoints import waypoint

__all__ = [
    "MPCInfo",
    "init",
    "solve",
    "own_distance",
    "FLAG_INVALID_INPUT",
    "FLAG_NONFINITE",
    "FLAG_UNSAFE_START",
    "FLAG_SAFETY_SCALED",
    "FLAG_WAYPOINT",
    "FLAG_CONSTRAINT",
]

FLAG_INVALID_INPUT = 1  # NaN/inf or out-of-range input: zero velocity
FLAG_NONFINITE = 2  # the solver produced a non-finite plan: zero velocity
FLAG_UNSAFE_START = 4  # current capsule distance < d_s (problem infeasible)
FLAG_SAFETY_SCALED = 8  # the collision filter shortened the first velocity
FLAG_WAYPOINT = 16  # the goal was replaced by a waypoint
FLAG_CONSTRAINT = 32  # the linearised constraints are violated by > 1e-5 m at the end

_TAUS = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.015625, 0.0078125, 0.0)
_BOUND_MARGIN = 1.0 - 2.0**-20


@struct.dataclass
class MPCInfo:
    """Diagnostics of one solve (all scalars unless noted).

    Attributes:
      feasible: bool, inputs valid and current distance >= d_s.
      flag: int32 bit field of the ``FLAG_*`` constants.
      distance: current capsule surface distance [m] to the nearest obstacle.
      next_distance: the same for the state reached with the returned velocity.
      violation: largest violation [m] of the linearised constraints by the plan.
      objective: objective value of the plan.
      waypoint: (4,) the state the plan tracks (the goal when the path is free).
      u_plan: (p, 4) the plan whose first step was returned (before the filter).
    """

    feasible: jax.Array
    flag: jax.Array
    distance: jax.Array
    next_distance: jax.Array
    violation: jax.Array
    objective: jax.Array
    waypoint: jax.Array
    u_plan: jax.Array


def init(config: MPCConfig, x0: jax.Array) -> MPCState:
    """Initial solver state: a zero plan. x0: (4,) sets the dtype."""
    check_shape("mpc.init", "x0", x0, (4,))
    p = config.horizon
    return MPCState(u_plan=jnp.zeros((p, 4), x0.dtype), dual=jnp.zeros((p, 8), x0.dtype))


def own_distance(
    config: MPCConfig, trocar: jax.Array, tip: jax.Array, obstacles: jax.Array
) -> jax.Array:
    """Capsule surface distance of the own instrument [trocar, tip] to the nearest obstacle.

    Args:
      trocar, tip: (3,); obstacles: (n, 2, 3) axes [trocar, tip].
    """
    d = jax.vmap(lambda o: segment_distance(trocar, tip, o[0], o[1]))(obstacles)
    return jnp.min(d) - config.radius_own - config.radius_obstacle


def _all_finite(tree) -> jax.Array:
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in leaves]))


def _shift(a: jax.Array) -> jax.Array:
    return jnp.concatenate([a[1:], a[-1:]], axis=0)


def _check_solve_shapes(x, goal, alpha, obstacle_capsule, own_trocar) -> None:
    for name, a, shape in (("x", x, (4,)), ("goal", goal, (4,)), ("own_trocar", own_trocar, (3,))):
        check_shape("mpc.solve", name, a, shape)
    check_shape("mpc.solve", "alpha", alpha, ())
    check_shape("mpc.solve", "obstacle_capsule", obstacle_capsule, (2, 3), (None, 2, 3))


def solve(
    config: MPCConfig,
    state: MPCState,
    x: jax.Array,
    goal: jax.Array,
    alpha: jax.Array,
    obstacle_capsule: jax.Array,
    own_trocar: jax.Array,
    params: MPCParams | None = None,
) -> tuple[MPCState, jax.Array, MPCInfo]:
    """One MPC tick.

    Args:
      config: static settings.
      state: ``MPCState`` from ``init`` or the previous tick.
      x: (4,) current state [x, y, z, theta] (tip position [m], roll [rad]).
      goal: (4,) goal state.
      alpha: scalar perception confidence in [0, 1].
      obstacle_capsule: (2, 3) obstacle axis [trocar, tip], or (n, 2, 3).
      own_trocar: (3,) own remote centre of motion.
      params: ``MPCParams`` (weights, u_max, rot_max); None uses the config's.

    Returns:
      (new state, u (4,) velocity to apply now, ``MPCInfo``).
    """
    _check_solve_shapes(x, goal, alpha, obstacle_capsule, own_trocar)
    dtype = x.dtype
    defaults = config.params(dtype)
    params = defaults if params is None else params
    obstacles = jnp.asarray(obstacle_capsule, dtype).reshape(-1, 2, 3)
    alpha = jnp.asarray(alpha, dtype)
    valid = _all_finite((x, goal, alpha, obstacles, own_trocar, params, state))
    valid &= (alpha >= 0) & (alpha <= 1) & (params.u_max > 0) & (params.rot_max >= 0)
    valid &= (params.w_pos >= 0) & (params.w_rot >= 0) & (params.w_effort >= 0)
    # Replace bad inputs by a harmless problem so that nothing below sees NaN.
    pick = lambda a, b: jax.tree_util.tree_map(lambda u, v: jnp.where(valid, u, v), a, b)
    x, goal = pick(x, jnp.zeros(4, dtype)), pick(goal, jnp.zeros(4, dtype))
    alpha, params = pick(alpha, jnp.zeros((), dtype)), pick(params, defaults)
    far = jnp.ones_like(obstacles)
    obstacles, trocar = pick(obstacles, far), pick(own_trocar, jnp.zeros(3, dtype) + 0.5)
    state = pick(state, init(config, x))

    clearance = config.radius_own + config.radius_obstacle + config.d_s
    if config.waypoints:
        w, blocked = waypoint(
            trocar, x[:3], goal[:3], obstacles, clearance, config.n_circle, config.n_path,
            radius=config.waypoint_margin * clearance,
        )  # fmt: skip
        x_w = jnp.concatenate([w, goal[3:]])
    else:
        x_w, blocked = goal, jnp.zeros((), bool)

    dist = lambda tip: own_distance(config, trocar, tip, obstacles)
    dist_grad = jax.vmap(jax.value_and_grad(dist))

    def halfspaces(tips):
        # d(t) >= d_s linearised at t_bar: n . t >= d_s - d(t_bar) + n . t_bar.
        d, n = dist_grad(tips)
        return n, config.d_s - d + jnp.sum(n * tips, axis=-1)

    u_plan, dual = solve_halfspaces(
        config, params, x, x_w, alpha, halfspaces, _shift(state.u_plan), _shift(state.dual)
    )
    nrm, off = halfspaces(x[:3] + config.dt * jnp.cumsum(u_plan[:, :3], axis=0))
    violation = halfspace_violation(x, u_plan, config.dt, nrm, off)

    # Exact bound on the command, then the collision filter on the next state.
    u0 = project_velocity(
        u_plan[0],
        alpha * params.u_max * _BOUND_MARGIN,
        alpha * params.rot_max * _BOUND_MARGIN,
        config.velocity_norm,
    )
    d0 = dist(x[:3])
    taus = jnp.asarray(_TAUS, dtype)
    d_next = jax.vmap(lambda t: dist(x[:3] + config.dt * t * u0[:3]))(taus)
    ok = d_next >= jnp.minimum(config.d_s, d0)
    i = jnp.argmax(ok)  # first (largest) safe factor; tau = 0 is always safe
    u = u0 * taus[i]
    finite = jnp.all(jnp.isfinite(u)) & jnp.all(jnp.isfinite(u_plan)) & jnp.all(jnp.isfinite(dual))
    good = valid & finite
    u = jnp.where(good, u, 0.0)
    new_state = MPCState(
        u_plan=jnp.where(good, u_plan, 0.0), dual=jnp.where(good, dual, 0.0)
    )  # fmt: skip

    flag = (
        jnp.where(valid, 0, FLAG_INVALID_INPUT)
        | jnp.where(valid & ~finite, FLAG_NONFINITE, 0)
        | jnp.where(good & (d0 < config.d_s), FLAG_UNSAFE_START, 0)
        | jnp.where(good & (i > 0), FLAG_SAFETY_SCALED, 0)
        | jnp.where(good & blocked, FLAG_WAYPOINT, 0)
        | jnp.where(good & (violation > 1e-5), FLAG_CONSTRAINT, 0)
    ).astype(jnp.int32)
    info = MPCInfo(
        feasible=good & (d0 >= config.d_s),
        flag=flag,
        distance=d0,
        next_distance=jnp.where(good, d_next[i], d0),
        violation=jnp.where(good, violation, 0.0),
        objective=jnp.where(good, objective(config, params, x, x_w, u_plan), 0.0),
        waypoint=x_w,
        u_plan=new_state.u_plan,
    )
    return new_state, u, info
