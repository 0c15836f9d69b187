"""Confidence-bounded MPC with capsule collision avoidance (SARAS paper, section V).

Public API::

    config = mpc.MPCConfig(horizon=10, iterations=80)        # static
    state = mpc.init(config, x0)                              # x0: (4,)
    state, u, info = mpc.solve(config, state, x, goal, alpha,
                               obstacle_capsule, own_trocar, params=None)

``solve`` is written for one problem; ``jax.vmap`` it over episodes and call
it inside ``lax.scan`` over control ticks. ``params`` (``MPCParams``: weights,
u_max, rot_max), ``alpha`` and ``goal`` are differentiable.
"""

from mpc.geometry import (
    capsule_distance,
    closest_params,
    instrument_capsule,
    safe_norm,
    segment_distance,
)
from mpc.problem import project_velocity, tips
from mpc.qp import halfspace_violation, objective, solve_convex, solve_halfspaces
from mpc.solver import (
    FLAG_CONSTRAINT,
    FLAG_EVADING,
    FLAG_INVALID_INPUT,
    FLAG_NONFINITE,
    FLAG_SAFETY_SCALED,
    FLAG_UNCERTIFIED,
    FLAG_UNSAFE_START,
    FLAG_WAYPOINT,
    MPCInfo,
    init,
    own_distance,
    solve,
    start_slack,
    swept_score,
)
from mpc.types import MPCConfig, MPCParams, MPCState, config_from_dict, default_config
from mpc.waypoints import circle_samples, path_clearance, waypoint

__all__ = [
    "MPCConfig",
    "MPCParams",
    "MPCState",
    "MPCInfo",
    "default_config",
    "config_from_dict",
    "init",
    "solve",
    "solve_convex",
    "solve_halfspaces",
    "objective",
    "project_velocity",
    "halfspace_violation",
    "tips",
    "own_distance",
    "segment_distance",
    "closest_params",
    "capsule_distance",
    "instrument_capsule",
    "safe_norm",
    "waypoint",
    "path_clearance",
    "circle_samples",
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
