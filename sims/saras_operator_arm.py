"""One scripted arm of the SARAS task: its state and the shared per-tick motion update.

``arm_tick`` moves an arm toward its mode's goal (:func:`sims.operator_motion.move_velocity`,
constant speed), spends a reaction delay before each transition, adds hesitations and AR(1)
tremor; the surgeon and the assistant (:mod:`sims.saras_operators`) differ only in their
modes, goals and transition conditions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sims.operator_motion import TOL_COARSE, TOL_FINE, grasp_point, move_velocity
from sims.users import UserParams


@struct.dataclass
class ArmState:
    """One scripted arm. mode: int32. delay: int32 reaction ticks left before the
    next transition. pause: int32 ticks left of a hesitation. bow, tremor,
    anchor: (3,). miss: bool, the current grasp attempt will miss. misses: int32."""

    mode: jax.Array
    delay: jax.Array
    pause: jax.Array
    bow: jax.Array
    tremor: jax.Array
    anchor: jax.Array
    miss: jax.Array
    misses: jax.Array


def init_arm(home) -> ArmState:
    z = jnp.zeros((), jnp.int32)
    return ArmState(
        z, z, z, jnp.zeros(3), jnp.zeros(3), jnp.asarray(home, jnp.float32), jnp.zeros((), bool), z
    )


def _react_ticks(key, user: UserParams, ctrl_dt):
    return (jax.random.exponential(key) * user.reaction / ctrl_dt).astype(jnp.int32)


def roll_rate(arm, tip_roll, rpos, approaching):
    """Turn the jaws across the rim while approaching a ring (as the SPARTAN operator)."""
    gp = grasp_point(arm, rpos, False)
    u = gp[:2] - rpos[:2]
    err = jnp.angle(jnp.exp(1j * (jnp.arctan2(u[1], u[0]) + 0.5 * jnp.pi - tip_roll)))
    return jnp.where(approaching, 1.5 * err, 0.0)


def arm_tick(
    arm: ArmState,
    nxt,
    go,
    goal,
    fine,
    moving_modes,
    grip_of,
    react_of,
    user,
    speed,
    env_tip,
    extra_delay,
    key,
    ctrl_dt,
):
    """Shared per-tick update: motion toward ``goal``, delays, hesitations, tremor.

    ``go`` is the transition condition of the current mode, ``nxt`` its target.
    Returns (arm, velocity (3,), grip command, reached flag, changed flag).
    """
    k_react, k_hes, k_hlen, k_trem, k_bow = jax.random.split(key, 5)
    v, dist = move_velocity(env_tip, goal, speed, arm.bow, user.curvature)
    paused = arm.pause > 0
    fire = go & (arm.delay <= 0) & ~paused
    delay = jnp.where(go & ~paused, arm.delay - 1, arm.delay)
    mode = jnp.where(fire, nxt, arm.mode)
    react = (_react_ticks(k_react, user, ctrl_dt) * jnp.asarray(react_of)[nxt]).astype(jnp.int32)
    delay = jnp.where(fire, react + extra_delay, delay)
    moving = jnp.asarray(moving_modes)[arm.mode]
    hes = (jax.random.uniform(k_hes) < user.hesitation_rate * ctrl_dt) & moving & ~paused
    hes_len = (jax.random.exponential(k_hlen) * user.hesitation_s / ctrl_dt).astype(jnp.int32)
    pause = jnp.where(paused, arm.pause - 1, jnp.where(hes, hes_len, 0))
    pause = jnp.clip(pause, 0, int(8.0 / ctrl_dt))
    bow = jnp.where(fire, jax.random.normal(k_bow, (3,)) * jnp.array([1.0, 1.0, 0.3]), arm.bow)
    tremor = 0.85 * arm.tremor + np.sqrt(1 - 0.85**2) * user.tremor * jax.random.normal(
        k_trem, (3,)
    )
    v = jnp.where(paused, jnp.zeros(3), v) + tremor
    arm = arm.replace(
        mode=mode.astype(jnp.int32),
        delay=jnp.clip(delay, 0, None).astype(jnp.int32),
        pause=pause.astype(jnp.int32),
        bow=bow,
        tremor=tremor,
    )
    return arm, v, jnp.asarray(grip_of)[arm.mode], fire


def reached_goal(dist, fine):
    return dist < jnp.where(fine, TOL_FINE, TOL_COARSE)
