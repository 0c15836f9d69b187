"""Episodes of the SPARTAN task: initial board, operator and physics in one ``lax.scan``.

``traj = rollout(env, user, key, n_ticks)`` runs one scene for a fixed number
of control ticks (jittable; vmap over scenes). The trajectory stores what
the dataset keeps: poses and kinematics (not images: frames are rendered
from these on the fly), the phase and each arm's triplet per tick.

Phase rule (the label of tick t): phase 0 from the start until configuration
1 first holds; then phase k from the first tick at which configuration k
holds (all rings settled, at rest and free; :mod:`sims.board_state`) until
the first tick at which configuration k+1 holds. Phases are therefore
visited in order 0..5 and each boundary is the tick its configuration is
completed. The episode ends ``hold_s`` after phase 5 begins (``end_tick``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sims import board_state as B
from sims import layout as L
from sims.env import PegRingEnv
from sims.operator_modes import init_operator
from sims.operators import operator_step
from sims.users import UserParams


@struct.dataclass
class Frame:
    """One control tick (leading time axis in a trajectory)."""

    ring_pos: jax.Array  # (4, 3)
    ring_quat: jax.Array  # (4, 4)
    tip: jax.Array  # (2, 4) x, y, z, roll
    tip_vel: jax.Array  # (2, 4)
    grip: jax.Array  # (2,)
    held: jax.Array  # (2,) int32
    phase: jax.Array  # () int32
    verb: jax.Array  # (2,) int32
    target: jax.Array  # (2,) int32
    mode: jax.Array  # (2,) int32 operator mode (diagnostics)


_INIT_SLOTS = np.concatenate([L.PEG_XY, L.FREE_SLOTS, L.CENTRE_SLOTS, L.OUTSIDE_SLOTS]).astype(
    np.float32
)  # (20, 2): 8 pegs then 12 single-ring slots


def _init_candidate(key):
    ks, ky = jax.random.split(key)
    slot = jax.random.randint(ks, (4,), 0, len(_INIT_SLOTS))
    xy = jnp.asarray(_INIT_SLOTS)[slot]
    # Stack rings that share a peg; single-ring slots may not be shared.
    same = (slot[:, None] == slot[None, :]) & (jnp.arange(4)[None, :] < jnp.arange(4)[:, None])
    rank = jnp.sum(same, axis=1)
    z = L.RING_TUBE + 2.05 * L.RING_TUBE * rank + 1e-4
    pos = jnp.concatenate([xy, z[:, None]], 1)
    clash = jnp.any(same & (slot[:, None] >= 8))
    # Phase 0 must match no other phase's configuration.
    any_cfg = B.any_configuration(pos)
    valid = ~clash & ~jnp.any(any_cfg)
    return pos, jax.random.uniform(ky, (4,), maxval=2 * jnp.pi), valid


def initial_rings(key):
    """A random phase-0 board: ring centres (4, 3) and yaws (4,)."""
    pos, yaw, valid = jax.vmap(_init_candidate)(jax.random.split(key, 16))
    i = jnp.argmax(valid)
    return pos[i], yaw[i]


def rollout_start(env: PegRingEnv, key):
    """The carry of an episode before its first tick, and the key of its ticks (any length:
    ``rollout_init``'s per-tick keys are ``jax.random.split`` of it)."""
    k_init, k_op, k_run = jax.random.split(key, 3)
    ring_pos, ring_yaw = initial_rings(k_init)
    state = env.reset(ring_pos, ring_yaw)
    return (state, init_operator(k_op), jnp.zeros((), jnp.int32)), k_run


def rollout_init(env: PegRingEnv, key, n_ticks: int):
    """The carry of an episode before its first tick, and its per-tick keys (n_ticks, 2)."""
    carry, k_run = rollout_start(env, key)
    return carry, jax.random.split(k_run, n_ticks)


def rollout_segment(env: PegRingEnv, user: UserParams, carry, keys):
    """Runs one tick per key from ``carry``; returns (carry, Frame stacked over the keys)."""

    def tick(carry, k):
        state, op, phase = carry
        op, action, frame = operate(env, user, state, op, phase, k)
        state = env.step(state, action)
        return (state, op, next_phase(state, phase)), frame

    return jax.lax.scan(tick, carry, keys)


def operate(env, user: UserParams, state, op, phase, key):
    """The first half of a tick: the operator's action and the frame stored for this tick
    (the state before the physics). ``state``: an :class:`sims.env.EnvState` or any state
    with the fields the operator reads (:class:`sims.mjc_physics.HostState`)."""
    op, action, (verb, target) = operator_step(user, op, state, phase, key, env.ctrl_dt)
    frame = Frame(
        ring_pos=state.ring_pos,
        ring_quat=state.ring_quat,
        tip=state.tip,
        tip_vel=state.tip_vel,
        grip=state.grip,
        held=state.held,
        phase=phase,
        verb=verb,
        target=target,
        mode=op.mode,
    )
    return op, action, frame


def next_phase(state, phase):
    """The second half of a tick: the phase label after the physics (the rule above)."""
    speed = B.ring_speeds(state.data.qvel)
    nxt = jnp.minimum(phase + 1, 5)
    done = B.configuration_holds(state.ring_pos, speed, state.held >= 0, nxt) & (phase < 5)
    return phase + done.astype(jnp.int32)


def episode_end(phase, n_ticks: int, hold_ticks: int):
    """End tick of an episode from its phase labels (..., T): ``hold_ticks`` after phase 5
    first holds, or ``n_ticks`` if it never does (numpy or jax arrays)."""
    xp = jnp if isinstance(phase, jax.Array) else np
    first5 = xp.argmax(phase == 5, axis=-1)
    reached = xp.any(phase == 5, axis=-1)
    end = xp.where(reached, first5 + hold_ticks, n_ticks)
    return xp.minimum(end, n_ticks).astype(xp.int32)


def rollout(env: PegRingEnv, user: UserParams, key, n_ticks: int, hold_s: float = 5.0):
    """Runs one episode; returns (Frame stacked over n_ticks, end_tick)."""
    carry, keys = rollout_init(env, key, n_ticks)
    _, traj = rollout_segment(env, user, carry, keys)
    return traj, episode_end(traj.phase, n_ticks, int(round(hold_s / env.ctrl_dt)))
