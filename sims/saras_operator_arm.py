"""One scripted arm of the SARAS task: its state and the shared per-tick motion update.

``arm_tick`` moves an arm along a **minimum-jerk** path to its mode's goal (a bell-shaped
speed profile, peak speed ``user.speed * PEAK_FACTOR`` times a per-movement pace factor, never
above :data:`TIP_SPEED_MAX`), spends a reaction delay before each transition, adds hesitations
and AR(1) tremor; the surgeon and the assistant (:mod:`sims.saras_operators`) differ only in
their modes, goals and transition conditions.

The path of a movement is planned when its mode begins: from the tip where the movement
starts to the goal (re-read each tick, so a goal that moves with the ring is followed), with a
duration ``1.875 * distance / peak`` (the minimum-jerk profile's peak speed is 1.875 times its
mean) and a lateral bow of ``user.curvature`` times the distance; each tick the arm moves to
the path's next point (position tracking, no lag). Idle modes (goal = where the arm stands, or
a drifting rest point) move no more than the goal does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sims.operator_motion import TOL_COARSE, TOL_FINE, grasp_point
from sims.users import UserParams

# The fastest a scripted SARAS arm's tip moves (m/s, xyz norm, tremor included): every
# commanded velocity is clipped to it. The closed loop's surgeon is this script
# (:func:`sims.saras_operators.surgeon_step`), so this is also its speed bound.
TIP_SPEED_MAX = 0.05
# An operator's peak speed in a movement, as a multiple of ``UserParams.speed``; each movement
# scales it by a pace factor log-uniform in PACE_RANGE (times the recording's variability).
PEAK_FACTOR = 1.5
PACE_RANGE = (0.75, 1.33)
MIN_MOVE_S = 0.4  # the shortest planned movement


@struct.dataclass
class ArmState:
    """One scripted arm. mode: int32. delay: int32 reaction ticks left before the
    next transition. pause: int32 ticks left of a hesitation. bow, tremor,
    anchor: (3,). miss: bool, the current grasp attempt will miss. misses: int32.
    start: (3,) tip where the current movement began. clock: () seconds of the movement
    done. dur: () its planned duration (s; < 0: plan it at the next tick). jit: (3,) the
    current mode's waypoint offset (m). pace: () the movement's peak-speed factor."""

    mode: jax.Array
    delay: jax.Array
    pause: jax.Array
    bow: jax.Array
    tremor: jax.Array
    anchor: jax.Array
    miss: jax.Array
    misses: jax.Array
    start: jax.Array
    clock: jax.Array
    dur: jax.Array
    jit: jax.Array
    pace: jax.Array


def init_arm(home) -> ArmState:
    z = jnp.zeros((), jnp.int32)
    home = jnp.asarray(home, jnp.float32)
    f = jnp.zeros((), jnp.float32)
    return ArmState(
        z, z, z, jnp.zeros(3), jnp.zeros(3), home, jnp.zeros((), bool), z,
        home, f, -jnp.ones(()), jnp.zeros(3), jnp.ones(()),
    )  # fmt: skip


def _react_ticks(key, user: UserParams, ctrl_dt):
    return (jax.random.exponential(key) * user.reaction / ctrl_dt).astype(jnp.int32)


def roll_rate(arm, tip_roll, rpos, approaching):
    """Turn the jaws across the rim while approaching a ring (as the SPARTAN operator)."""
    gp = grasp_point(arm, rpos, False)
    u = gp[:2] - rpos[:2]
    err = jnp.angle(jnp.exp(1j * (jnp.arctan2(u[1], u[0]) + 0.5 * jnp.pi - tip_roll)))
    return jnp.where(approaching, 1.5 * err, 0.0)


def min_jerk(tau):
    """Minimum-jerk position fraction at normalised time ``tau`` in [0, 1]."""
    tau = jnp.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def path_velocity(arm: ArmState, tip, goal, peak, curvature, ctrl_dt):
    """Velocity (3,) that puts the tip on the movement's minimum-jerk path one tick on, and
    the movement's duration (planned now if ``arm.dur < 0``)."""
    d = goal - arm.start
    dist = jnp.linalg.norm(d)
    dur = jnp.where(arm.dur < 0, jnp.maximum(1.875 * dist / peak, MIN_MOVE_S), arm.dur)
    s = min_jerk((arm.clock + ctrl_dt) / dur)
    u = d / jnp.maximum(dist, 1e-9)
    lateral = arm.bow - jnp.dot(arm.bow, u) * u
    ref = arm.start + s * d + curvature * dist * 4.0 * s * (1.0 - s) * lateral
    return (ref - tip) / ctrl_dt, dur


def _clip_norm(v, cap):
    n = jnp.linalg.norm(v)
    return v * jnp.minimum(1.0, cap / jnp.maximum(n, 1e-9))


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
    jit_of=None,
    jitter=0.0,
):
    """Shared per-tick update: motion toward ``goal``, delays, hesitations, tremor.

    ``go`` is the transition condition of the current mode, ``nxt`` its target. The tick's
    velocity and jaw command are those of the mode the arm is in at the start of the tick (a
    transition shows from the next tick on). ``jit_of`` (per mode, m) is the std of the
    waypoint offset drawn when a mode begins, times ``jitter`` (the recording's variability).
    Returns (arm, velocity (3,), grip command, fired flag).
    """
    k_react, k_hes, k_hlen, k_trem, k_bow, k_jit, k_pace = jax.random.split(key, 7)
    paused = arm.pause > 0
    peak = jnp.minimum(speed * PEAK_FACTOR * arm.pace, TIP_SPEED_MAX)
    v, dur = path_velocity(arm, env_tip, goal, peak, user.curvature, ctrl_dt)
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
    v = _clip_norm(jnp.where(paused, jnp.zeros(3), v) + tremor, TIP_SPEED_MAX)
    if jit_of is None:
        jit = arm.jit
    else:
        sd = jnp.asarray(jit_of)[nxt] * jitter
        jit = jnp.where(fire, sd * jax.random.normal(k_jit, (3,)) * jnp.array([1, 1, 0.5]), arm.jit)
    lo, hi = np.log(PACE_RANGE[0]), np.log(PACE_RANGE[1])
    pace = jnp.exp(jitter * jax.random.uniform(k_pace, (), minval=lo, maxval=hi))
    grip_cmd = jnp.asarray(grip_of)[arm.mode]
    arm = arm.replace(
        mode=mode.astype(jnp.int32),
        delay=jnp.clip(delay, 0, None).astype(jnp.int32),
        pause=pause.astype(jnp.int32),
        bow=bow,
        tremor=tremor,
        # A new movement starts where the tip will be after this tick.
        start=jnp.where(fire, env_tip + ctrl_dt * v, arm.start),
        clock=jnp.where(fire, 0.0, jnp.where(paused, arm.clock, arm.clock + ctrl_dt)),
        dur=jnp.where(fire, -1.0, dur),
        jit=jit,
        pace=jnp.where(fire, pace, arm.pace),
    )
    return arm, v, grip_cmd, fire


def reached_goal(dist, fine):
    return dist < jnp.where(fine, TOL_FINE, TOL_COARSE)
