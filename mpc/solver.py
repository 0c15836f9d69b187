"""Receding-horizon MPC: ``init`` and ``solve``, pure functions over PyTrees.

One ``solve`` is one control tick of the SARAS controller (paper, eq. 5):
waypoint (section V-B), the horizon problem with the capsule distance
linearised about the current plan (``mpc.qp``), then safety by construction:

* inputs are validated; NaN/inf anywhere, alpha outside [0, 1], a
  non-positive u_max or negative weights give a zero velocity, a reset state
  and ``FLAG_INVALID_INPUT``, never a NaN command;
* the plan's first velocity is projected exactly onto
  |u_xyz| <= alpha u_max, |omega| <= alpha rot_max (with a 2^-20 relative
  margin so that float rounding cannot exceed the bound);
* a collision filter certifies the step against every obstacle pose reachable
  within it (below), shortening the velocity (factors 1, 1/2, ..., 1/128, 0)
  and, when even a standstill cannot be certified, evading at up to
  ``v_evade`` (independent of alpha).

**Surgeon model and the swept reachable-set check.** The obstacles' measured
axes O_k are known at the start of the step; every point of the obstacles
moves at most ``v_obstacle`` = v_bar (a stated bound), so at time s in
[0, dt] of the step the obstacle axis lies within v_bar s of O_k (Hausdorff).
The own capsule is [trocar, tip(s)] with tip(s) = x + s u (the step integrates
a constant velocity). Moving the tip by delta moves every point of the segment
by at most |delta| (the point at fraction f moves f |delta|), so the axis
distance D(tip) to O_k is 1-Lipschitz in the tip. Hence, for any surgeon
within v_bar, the true surface distance at time s is at least

    f(s) = d(x + s u; O_k) - v_bar s,                                  (1)

where d(.; O_k) is |u|-Lipschitz in s and v_bar s is exact. With samples
s_j = j h, h = dt / n (j = 0..n, n = ``n_sweep``), D_j = d(x + s_j u; O_k), for s in
[s_j, s_j+1]

    f(s) >= max(D_j - |u| (s - s_j), D_j+1 - |u| (s_j+1 - s)) - v_bar s_j+1
         >= (D_j + D_j+1 - |u| h) / 2 - v_bar s_j+1.                  (2)

``swept_score(u)`` is the smaller of the least right side of (2) and the terminal
term D_n - v_bar dt - a, with a = (v_bar + max(u_max, v_evade) / 2) h. A score >= d_s
proves that no surgeon within v_bar brings the surface distance below d_s at any
instant of the step (the arm's own swept path included, not only its end), and the
next step starts at a measured distance >= d_s + a: enough that an arm moving away
(D_1 >= D_0) satisfies (2) on its first interval, so the invariant carries over.
Evasion: with |grad D| = g (g <= 1, smaller when the closest point of the shaft
is near the trocar), moving away at v_evade gains g v_evade - v_bar per
second; when that is negative (or the workspace edge stops the tip) the arm is
*pinned* and no command can be certified; the filter then returns the
candidate with the best score and reports ``certified = False``.

``MPCInfo.bound`` states the speed bound of the returned command: alpha u_max
for a (shortened) plan step, v_evade for an evasive one.

Written for one problem: ``jax.vmap`` over problems, ``lax.scan`` over ticks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from common.shapes import check_shape
from mpc.geometry import safe_norm, segment_distance
from mpc.problem import project_velocity
from mpc.qp import halfspace_violation, objective, solve_halfspaces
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
    "FLAG_EVADING",
    "FLAG_UNCERTIFIED",
    "swept_score",
    "start_slack",
]

FLAG_INVALID_INPUT = 1  # NaN/inf or out-of-range input: zero velocity
FLAG_NONFINITE = 2  # the solver produced a non-finite plan: zero velocity
FLAG_UNSAFE_START = 4  # current capsule distance < d_s (problem infeasible)
FLAG_SAFETY_SCALED = 8  # the collision filter shortened the first velocity
FLAG_WAYPOINT = 16  # the goal was replaced by a waypoint
FLAG_CONSTRAINT = 32  # the linearised constraints are violated by > 1e-5 m at the end
FLAG_EVADING = 64  # the command is an evasive one (bound v_evade, not alpha u_max)
FLAG_UNCERTIFIED = 128  # no candidate keeps d_s against the reachable obstacles (pinned)

_TAUS = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.015625, 0.0078125, 0.0)
_BOUND_MARGIN = 1.0 - 2.0**-20
# Evasive candidates: (weight of the tracking step's tangential part, outward speed / v_evade).
_EVADE = ((1.0, 0.25), (1.0, 0.5), (1.0, 1.0), (0.0, 0.5), (0.0, 1.0))


@struct.dataclass
class MPCInfo:
    """Diagnostics of one solve (all scalars unless noted).

    Attributes:
      feasible: bool, inputs valid and the returned step certified (``score >= d_s``:
        no obstacle within v_obstacle comes within d_s during the step).
      flag: int32 bit field of the ``FLAG_*`` constants.
      distance: current capsule surface distance [m] to the nearest measured obstacle.
      next_distance: the same for the state reached with the returned velocity.
      score: the certified lower bound [m] of the distance over the step (``swept_score``).
      bound: the stated speed bound [m/s] of the returned command (alpha u_max, or
        v_evade when ``FLAG_EVADING``).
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
    score: jax.Array
    bound: jax.Array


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


def swept_score(
    config: MPCConfig, trocar: jax.Array, x: jax.Array, u: jax.Array, obstacles: jax.Array
) -> jax.Array:
    """Certified lower bound [m] of the surface distance over one step (module docstring, (1)).

    Args:
      trocar: (3,); x: (3,) tip at the start of the step; u: (3,) its velocity;
      obstacles: (n, 2, 3) the measured obstacle axes.

    Returns:
      Scalar: >= d_s proves that no obstacle moving at <= ``v_obstacle`` comes within
      d_s of the capsule [trocar, x + s u] for any s in [0, dt].
    """
    n = config.n_sweep
    h = config.dt / n
    s = jnp.linspace(0.0, config.dt, n + 1, dtype=x.dtype)
    d = jax.vmap(lambda t: own_distance(config, trocar, x + t * u, obstacles))(s)
    v = config.v_obstacle
    between = 0.5 * (d[:-1] + d[1:] - safe_norm(u) * h) - v * s[1:]
    return jnp.minimum(jnp.min(between), d[-1] - v * config.dt - start_slack(config))


def start_slack(config: MPCConfig) -> float:
    """a [m]: the distance beyond d_s at which a certified step leaves the arm (module
    docstring), so that the next step's first interval can be certified too."""
    h = config.dt / config.n_sweep
    return (config.v_obstacle + 0.5 * max(config.u_max, config.v_evade)) * h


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
    predicted: jax.Array | None = None,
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
      predicted: optional (m, 2, 3) predicted obstacle axes (e.g. where the surgeon
        will be if it keeps its velocity): the plan keeps its margin from them too;
        the filter's certificate needs only the measured ones.

    Returns:
      (new state, u (4,) velocity to apply now, ``MPCInfo``).
    """
    _check_solve_shapes(x, goal, alpha, obstacle_capsule, own_trocar)
    dtype = x.dtype
    defaults = config.params(dtype)
    params = defaults if params is None else params
    obstacles = jnp.asarray(obstacle_capsule, dtype).reshape(-1, 2, 3)
    n_meas = obstacles.shape[0]
    if predicted is not None:
        obstacles = jnp.concatenate([obstacles, jnp.asarray(predicted, dtype).reshape(-1, 2, 3)])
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
    measured = obstacles[:n_meas]
    # The plan keeps what a certified step must reach (d_s, the reachable set's growth over
    # one step and the start slack), so that its first step passes the filter unshortened.
    d_plan = config.d_s + config.v_obstacle * config.dt + start_slack(config) + config.plan_margin

    def halfspaces(tips):
        # d(t) >= d_plan linearised at t_bar: n . t >= d_plan - d(t_bar) + n . t_bar.
        d, n = dist_grad(tips)
        return n, d_plan - d + jnp.sum(n * tips, axis=-1)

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
    meas_dist = lambda tip: own_distance(config, trocar, tip, measured)
    d0, grad = jax.value_and_grad(meas_dist)(x[:3])
    score = lambda v: swept_score(config, trocar, x[:3], v[:3], measured)
    taus = jnp.asarray(_TAUS, dtype)
    cands = taus[:, None] * u0[None]
    n_track = len(_TAUS)
    if config.v_evade > 0:
        # Outward unit normal; the tracking step without its approaching component.
        g = grad / jnp.maximum(safe_norm(grad), jnp.finfo(dtype).tiny)
        u_t = u0[:3] - jnp.minimum(jnp.dot(u0[:3], g), 0.0) * g
        v_ev = jnp.asarray(config.v_evade * _BOUND_MARGIN, dtype)
        ev = [project_velocity(jnp.concatenate([w * u_t + b * v_ev * g, jnp.zeros(1, dtype)]),
                               v_ev, jnp.zeros((), dtype), config.velocity_norm)
              for w, b in _EVADE]  # fmt: skip
        cands = jnp.concatenate([cands, jnp.stack(ev)])
    scores = jax.vmap(score)(cands)
    ok = scores >= config.d_s
    certified = jnp.any(ok)
    # First certified candidate (the least shortened plan step, then the mildest
    # evasion); none: the best score (pinned).
    i = jnp.where(certified, jnp.argmax(ok), jnp.argmax(scores))
    u = cands[i]
    evading = i >= n_track
    d_next = meas_dist(x[:3] + config.dt * u[:3])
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
        | jnp.where(good & (i > 0) & ~evading, FLAG_SAFETY_SCALED, 0)
        | jnp.where(good & evading, FLAG_EVADING, 0)
        | jnp.where(good & ~certified, FLAG_UNCERTIFIED, 0)
        | jnp.where(good & blocked, FLAG_WAYPOINT, 0)
        | jnp.where(good & (violation > 1e-5), FLAG_CONSTRAINT, 0)
    ).astype(jnp.int32)
    info = MPCInfo(
        feasible=good & certified,
        flag=flag,
        distance=d0,
        next_distance=jnp.where(good, d_next, d0),
        violation=jnp.where(good, violation, 0.0),
        objective=jnp.where(good, objective(config, params, x, x_w, u_plan), 0.0),
        waypoint=x_w,
        u_plan=new_state.u_plan,
        score=jnp.where(good, scores[i], d0),
        bound=jnp.where(good & evading, config.v_evade, alpha * params.u_max),
    )
    return new_state, u, info
