"""MPC configuration (static), parameters (differentiable) and solver state.

``MPCConfig`` holds everything that fixes the shapes and the program: it is
hashable and has no array leaves, so it can be closed over or passed to a
jitted function (a changed config recompiles). ``MPCParams`` holds the
quantities one may differentiate through (weights and speed limits);
``MPCState`` is what a closed loop carries from one control tick to the next.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import ml_collections
from flax import struct

__all__ = ["MPCConfig", "MPCParams", "MPCState", "default_config", "config_from_dict"]

OBJECTIVES = ("smooth", "norm", "squared")
VELOCITY_NORMS = ("l2", "inf")


@struct.dataclass
class MPCConfig:
    """Static MPC settings (no array leaves; hashable).

    Attributes:
      horizon: p, number of velocity steps planned.
      iterations: static number of accelerated projected-gradient iterations.
      dt: sampling time [s] of X(k+1) = X(k) + dt u(k).
      u_max: default Cartesian speed limit [m/s] (scaled by alpha).
      rot_max: default rotation-rate limit [rad/s] (scaled by alpha).
      d_s: safety distance [m] between capsule surfaces.
      radius_own, radius_obstacle: capsule radii [m].
      w_pos, w_rot, w_effort: default objective weights (see ``objective``).
      objective: "smooth" (sum_i sqrt(|e_i|_W^2 + delta^2) - delta), "norm"
        (the paper's sum_i |e_i|_W) or "squared" (sum_i |e_i|_W^2 / 2, the
        convex QP used for the reference check).
      smooth_delta: delta [m] of the smooth objective.
      velocity_norm: "l2" (|u_xyz|_2 <= alpha u_max, the paper's) or "inf"
        (per axis; a QP, so OSQP can solve the same problem).
      relinearize: re-linearise the capsule constraint about the current plan
        at every iteration (True) or once per solve about the warm start.
      method: "admm" (operator splitting, ``mpc.admm``; the default) or
        "fista" (accelerated projected gradient on an augmented Lagrangian).
      rho: ADMM step / augmented-Lagrangian penalty, relative to the tracking
        curvature (ADMM default 1; FISTA needs ~30).
      rho_velocity: ADMM step of the velocity block relative to ``rho``.
      dual_every: FISTA iterations between multiplier updates (restarts).
      waypoints: replace the goal by the paper's waypoint when the path is blocked.
      n_circle, n_path: waypoint circle and path sample counts.
      waypoint_margin: circle radius = margin * (radii + d_s).
      v_obstacle: v_bar [m/s], the stated bound on the speed of every point of the
        obstacles (the surgeon's instrument). The collision filter keeps the distance
        to every obstacle pose reachable within the step >= d_s along the whole
        step (``mpc.solver``); 0: static obstacles.
      v_evade: speed bound [m/s] of an evasive command, independent of alpha: when
        no shortened plan step keeps d_s against the reachable obstacles the filter
        moves the tip away from them at up to this speed (0: no evasion).
      n_sweep: sub-samples per step of the swept-path check (the bound between
        samples is exact, see ``mpc.solver``).
      plan_margin: extra distance [m] the horizon plan keeps beyond
        d_s + v_obstacle * dt (the filter's own allowance), so that the plan's first
        step passes the filter unshortened.
      unroll: solver iterations per step of the compiled loop (``fori_loop``
        ``unroll``). The same iteration (plans equal to float rounding) at a
        larger compile. Each loop step costs a fixed overhead (on a GPU a host
        round trip of the loop predicate), but XLA fuses across unrolled
        iterations and recomputes shared terms: on the 2-core CPU, with the
        packed iterate of ``mpc.admm.admm_core``, 1 is fastest (10 is 1.6x
        slower for one solve and 1.2x for the batched call; ``jspartan bench
        mpc --unroll``). GPU: ``gpu_unroll_ms`` (``--gpu-unroll``, default 1,10).
    """

    horizon: int = struct.field(pytree_node=False, default=10)
    iterations: int = struct.field(pytree_node=False, default=80)
    dt: float = struct.field(pytree_node=False, default=0.05)
    u_max: float = struct.field(pytree_node=False, default=0.03)
    rot_max: float = struct.field(pytree_node=False, default=0.5)
    d_s: float = struct.field(pytree_node=False, default=0.005)
    radius_own: float = struct.field(pytree_node=False, default=0.004)
    radius_obstacle: float = struct.field(pytree_node=False, default=0.004)
    w_pos: float = struct.field(pytree_node=False, default=1.0)
    w_rot: float = struct.field(pytree_node=False, default=0.01)
    w_effort: float = struct.field(pytree_node=False, default=0.0)
    objective: str = struct.field(pytree_node=False, default="smooth")
    smooth_delta: float = struct.field(pytree_node=False, default=0.002)
    velocity_norm: str = struct.field(pytree_node=False, default="l2")
    relinearize: bool = struct.field(pytree_node=False, default=True)
    method: str = struct.field(pytree_node=False, default="admm")
    rho: float = struct.field(pytree_node=False, default=10.0)
    rho_velocity: float = struct.field(pytree_node=False, default=3.0)
    dual_every: int = struct.field(pytree_node=False, default=10)
    waypoints: bool = struct.field(pytree_node=False, default=True)
    n_circle: int = struct.field(pytree_node=False, default=16)
    n_path: int = struct.field(pytree_node=False, default=8)
    waypoint_margin: float = struct.field(pytree_node=False, default=1.25)
    v_obstacle: float = struct.field(pytree_node=False, default=0.0)
    v_evade: float = struct.field(pytree_node=False, default=0.0)
    n_sweep: int = struct.field(pytree_node=False, default=4)
    plan_margin: float = struct.field(pytree_node=False, default=0.0)
    unroll: int = struct.field(pytree_node=False, default=1)

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.method not in ("admm", "fista"):
            raise ValueError("method must be 'admm' or 'fista'")
        if self.velocity_norm not in VELOCITY_NORMS:
            raise ValueError(f"velocity_norm must be one of {VELOCITY_NORMS}")
        if self.horizon < 1 or self.iterations < 1 or self.dual_every < 1 or self.unroll < 1:
            raise ValueError("horizon, iterations, dual_every and unroll must be >= 1")
        if not self.dt > 0:
            raise ValueError("dt must be > 0")
        if self.n_sweep < 1:
            raise ValueError("n_sweep must be >= 1")
        if not (self.v_obstacle >= 0 and self.v_evade >= 0 and self.plan_margin >= 0):
            raise ValueError("v_obstacle, v_evade and plan_margin must be >= 0")

    def params(self, dtype=jnp.float32) -> MPCParams:
        """The default differentiable parameters of this config."""
        f = lambda v: jnp.asarray(v, dtype)
        return MPCParams(
            w_pos=f(self.w_pos),
            w_rot=f(self.w_rot),
            w_effort=f(self.w_effort),
            u_max=f(self.u_max),
            rot_max=f(self.rot_max),
        )


@struct.dataclass
class MPCParams:
    """Differentiable MPC parameters; every field is a scalar array.

    Attributes:
      w_pos: weight of the tip position error [1/m^k].
      w_rot: weight of the rotation error.
      w_effort: weight of sum |u|^2 / 2 (0 disables the effort term).
      u_max: Cartesian speed limit [m/s]; the bound is alpha * u_max.
      rot_max: rotation-rate limit [rad/s]; the bound is alpha * rot_max.
    """

    w_pos: jax.Array
    w_rot: jax.Array
    w_effort: jax.Array
    u_max: jax.Array
    rot_max: jax.Array


@struct.dataclass
class MPCState:
    """Solver state carried between control ticks.

    Attributes:
      u_plan: (p, 4) last optimal velocity plan [vx, vy, vz, omega]; the next
        solve warm-starts from it shifted by one step.
      dual: (p, 8) last multipliers (ADMM: velocity block, state block;
        FISTA: column 0 holds those of the capsule constraints).
    """

    u_plan: jax.Array
    dual: jax.Array


def default_config() -> ml_collections.ConfigDict:
    """The MPC defaults as a ConfigDict (keys = ``MPCConfig`` fields)."""
    c = MPCConfig()
    return ml_collections.ConfigDict(
        {k: getattr(c, k) for k in MPCConfig.__dataclass_fields__ if not k.startswith("_")}
    )


def config_from_dict(d) -> MPCConfig:
    """``MPCConfig`` from a ConfigDict or dict (unknown keys raise ValueError)."""
    d = dict(d)
    unknown = set(d) - set(MPCConfig.__dataclass_fields__)
    if unknown:
        raise ValueError(f"unknown MPC config keys {sorted(unknown)}")
    return MPCConfig(**d)
