"""Scripted human-like operators of the SARAS handover, per-frame actions A01-A08.

Two arms, two people (section II-B of the SARAS paper): the **main surgeon**
(MS, left arm) picks the ring, shows it to the endoscope for colour
identification and brings it to the exchange area; the **assistant** (AS,
right arm) moves to the ring, grasps it, waits for the MS to release it,
delivers it to the square of its colour, releases it and returns home.

Each arm is a small state machine (``MS_MODES``, ``AS_MODES``); one tick is
``surgeon_step(user, ms, env, spec, key) -> (ms, action (5,))`` and
``assistant_step(user, as_, env, spec, ms_mode, key) -> (as_, action (5,))``,
both pure and jittable (vmap at the edge). The closed loop drives the AS arm
with its own controller through the same ``(5,)`` action row (``vx, vy, vz,
vroll, grip``) and keeps the MS scripted: the MS reacts only to the
environment (it releases once the right arm holds the ring), never to the AS
script. :func:`goals` gives a supervisor the task's points.

Human-like motion reuses :func:`sims.operator_motion.move_velocity` (slow-down near goals,
bowed paths) plus AR(1) tremor, reaction delays and hesitations from
:class:`sims.users.UserParams`. A reaction delay is spent *before* a
transition (the arm keeps its mode, and its label, while it reacts), drawn
afresh at every mode entry and counted down only while the transition's
condition holds, so an arm waiting on the other one reacts after the event.
Grasps can miss (``grasp_fail``); the arm backs off and tries again.

Labels (``action_of``): the paper's eight actions as one stream, the latest
one begun, as an annotator marks motion onsets:

==== ========================================== ==================================
id   action                                     from
==== ========================================== ==================================
0    A01 MS moves to the ring                   start .. MS starts descending
1    A02 MS picks the ring                      descend, close, retries, lift,
                                                show to the camera and hold there
2    A03 MS moves the ring to the exchange area MS leaves the camera pose .. AS
                                                starts moving
3    A04 AS moves toward the ring               AS approach and final approach
4    A05 AS grasps the ring and MS leaves it    AS closes (retries) .. AS starts carrying
5    A06 AS moves with the ring to its square   carry
6    A07 AS drops the ring in the target        lower and open
7    A08 AS moves back to the starting position lift off, go home, rest
==== ========================================== ==================================

Phases (``PHASE_OF_ACTION``): 0 surgeon (A01-A02), 1 cooperation (A03-A05),
2 execution (A06-A08).

Adversarial surgeon (``TaskSpec.adversarial``): on the way to the exchange
area the MS first cuts across the assistant's side (``CUT_POINT``, on the
AS's home-to-exchange path), and at the exchange it dawdles: it drifts the
ring around the exchange point and releases only ``dawdle_s`` later.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sims import saras_layout as S
from sims.env import EnvState
from sims.operator_motion import HOVER_DZ
from sims.operator_motion import grasp_point as _grasp_point
from sims.saras_operator_arm import ArmState, _reached, _roll_rate, _tick, init_arm
from sims.saras_operator_modes import (
    _AS_GRIP,
    _AS_MOVING,
    _AS_REACT,
    _MS_GRIP,
    _MS_MOVING,
    _MS_REACT,
    ACTIONS,
    AS_BACKOFF,
    AS_CARRY,
    AS_CLOSE,
    AS_DONE,
    AS_GO,
    AS_HOLD,
    AS_HOME,
    AS_IN,
    AS_LOWER,
    AS_MODES,
    AS_OPEN,
    AS_REIN,
    AS_RETREAT,
    AS_WAIT,
    CARRY_Z,
    CUT_POINT,
    DROP_Z,
    LIFT_Z,
    MS_AT_EXCH,
    MS_CLOSE,
    MS_CUT,
    MS_DESCEND,
    MS_DONE,
    MS_HOME,
    MS_LIFT,
    MS_MISS,
    MS_MODES,
    MS_OPEN,
    MS_PRESENT,
    MS_REACH,
    MS_RETRY,
    MS_SHOW,
    MS_START,
    MS_TO_EXCH,
    MS_WITHDRAW,
    N_ACTIONS,
    PHASE_OF_ACTION,
    PHASES,
    STANDOFF,
    Goals,
    TaskSpec,
    action_of,
    goals,
    make_spec,
    phase_of,
)
from sims.saras_operator_modes import _MS_ACTION as _MS_ACTION  # re-exported (jspartan.loop)
from sims.users import UserParams

__all__ = (
    [
        "ACTIONS",
        "AS_MODES",
        "CARRY_Z",
        "CUT_POINT",
        "DROP_Z",
        "LIFT_Z",
        "MS_MODES",
        "N_ACTIONS",
        "PHASES",
        "PHASE_OF_ACTION",
        "STANDOFF",
        "ArmState",
        "Goals",
        "TaskSpec",
        "action_of",
        "assistant_step",
        "goals",
        "init_arm",
        "init_assistant",
        "init_surgeon",
        "make_spec",
        "operator_step",
        "phase_of",
        "surgeon_step",
    ]
    + [f"MS_{m.upper()}" for m in MS_MODES]
    + [f"AS_{m.upper()}" for m in AS_MODES]
)


# ----------------------------------------------------------------- main surgeon
def init_surgeon() -> ArmState:
    return init_arm(S.MS_HOME)


def surgeon_step(
    user: UserParams, ms: ArmState, env: EnvState, spec: TaskSpec, key, ctrl_dt: float = 0.1
):
    """One tick of the main surgeon (left arm). Returns (ms, action row (5,))."""
    k_tick, k_miss = jax.random.split(key)
    a = S.MS_ARM
    tip = env.tip[a, :3]
    rpos = env.ring_pos[spec.ring]
    off = rpos - tip
    has = env.held[a] == spec.ring
    gp = _grasp_point(a, rpos, ms.miss)
    hover = gp + jnp.array([0.0, 0.0, HOVER_DZ])
    exch_tip = jnp.asarray(S.EXCHANGE_POINT) - off
    t = env.tick.astype(jnp.float32) * ctrl_dt
    drift = 0.008 * jnp.array([jnp.sin(1.3 * t), jnp.sin(0.9 * t + 1.0), 0.0])
    at_exch_goal = exch_tip + jnp.where(spec.adversarial, 1.0, 0.0) * drift
    back = 0.5 * (jnp.asarray(S.MS_HOME) - tip) * jnp.array([1.0, 1.0, 0.0])
    goal = jnp.stack(
        [
            tip,  # START
            hover,  # REACH
            gp,  # DESCEND
            tip,  # CLOSE
            ms.anchor,  # MISS
            hover,  # RETRY
            jnp.append(tip[:2], LIFT_Z - off[2]),  # LIFT
            jnp.asarray(S.SHOW_POINT),  # SHOW
            tip,  # PRESENT
            jnp.asarray(CUT_POINT),  # CUT
            exch_tip,  # TO_EXCH
            at_exch_goal,  # AT_EXCH
            tip,  # OPEN
            ms.anchor,  # WITHDRAW
            jnp.asarray(S.MS_HOME),  # HOME
            tip,  # DONE
        ]
    )[ms.mode]
    fine = jnp.isin(ms.mode, jnp.array([MS_DESCEND]))
    dist = jnp.linalg.norm(goal - tip)
    reached = _reached(dist, fine)
    grip = env.grip[a]
    closed, opened = grip < 0.08, grip > 0.92
    m = ms.mode
    # (condition, next mode) of the current mode; CLOSE has two exits.
    to_exch = jnp.where(spec.adversarial, MS_CUT, MS_TO_EXCH)
    nxt = jnp.select(
        [
            m == MS_START,
            m == MS_REACH,
            m == MS_DESCEND,
            (m == MS_CLOSE) & has,
            m == MS_CLOSE,
            m == MS_MISS,
            m == MS_RETRY,
            m == MS_LIFT,
            m == MS_SHOW,
            m == MS_PRESENT,
            m == MS_CUT,
            m == MS_TO_EXCH,
            m == MS_AT_EXCH,
            m == MS_OPEN,
            m == MS_WITHDRAW,
            m == MS_HOME,
        ],
        [
            MS_REACH,
            MS_DESCEND,
            MS_CLOSE,
            MS_LIFT,
            MS_MISS,
            MS_RETRY,
            MS_DESCEND,
            MS_SHOW,
            MS_PRESENT,
            to_exch,
            MS_TO_EXCH,
            MS_AT_EXCH,
            MS_OPEN,
            MS_WITHDRAW,
            MS_HOME,
            MS_DONE,
        ],
        m,
    )
    as_holds = env.held[S.AS_ARM] == spec.ring
    go = jnp.select(
        [
            m == MS_START,
            m == MS_CLOSE,
            m == MS_PRESENT,
            m == MS_AT_EXCH,
            m == MS_OPEN,
            m == MS_DONE,
        ],
        [True, closed, True, as_holds, opened, False],
        reached,
    )
    # Entering PRESENT: hold for show_s; entering AT_EXCH as an adversary: dawdle_s more.
    extra = jnp.where(nxt == MS_PRESENT, spec.show_s / ctrl_dt, 0.0)
    extra = extra + jnp.where((nxt == MS_AT_EXCH) & spec.adversarial, spec.dawdle_s / ctrl_dt, 0.0)
    ms_new, v, grip_cmd, fired = _tick(
        ms,
        nxt,
        go,
        goal,
        fine,
        _MS_MOVING,
        _MS_GRIP,
        _MS_REACT,
        user,
        user.speed,
        tip,
        extra.astype(jnp.int32),
        k_tick,
        ctrl_dt,
    )
    # Withdraw targets and grasp-miss draws are fixed when their mode begins.
    new = ms_new.mode
    anchor = jnp.where(fired & (new == MS_MISS), tip + jnp.array([0.0, 0.0, 0.015]), ms.anchor)
    anchor = jnp.where(
        fired & (new == MS_WITHDRAW), tip + back + jnp.array([0.0, 0.0, 0.01]), anchor
    )
    misses = jnp.where(fired & (new == MS_MISS), ms.misses + 1, ms.misses)
    draw = (jax.random.uniform(k_miss) < user.grasp_fail) & (misses < 2)
    attempt = fired & jnp.isin(new, jnp.array([MS_REACH, MS_RETRY]))
    ms_new = ms_new.replace(anchor=anchor, misses=misses, miss=jnp.where(attempt, draw, ms.miss))
    approaching = jnp.isin(m, jnp.array([MS_REACH, MS_DESCEND, MS_RETRY]))
    vroll = _roll_rate(a, env.tip[a, 3], rpos, approaching)
    return ms_new, jnp.concatenate([v, vroll[None], grip_cmd[None]])


# ----------------------------------------------------------------- assistant
def init_assistant() -> ArmState:
    return init_arm(S.AS_HOME)


def assistant_step(
    user: UserParams,
    as_: ArmState,
    env: EnvState,
    spec: TaskSpec,
    ms_mode,
    key,
    ctrl_dt: float = 0.1,
):
    """One tick of the scripted assistant (right arm): returns (as_, action row (5,)).

    ``ms_mode`` is the surgeon's mode: the scripted assistant starts once the
    MS waits at the exchange area (a human assistant watching the scene).
    """
    k_tick, k_miss = jax.random.split(key)
    a = S.AS_ARM
    tip = env.tip[a, :3]
    g = goals(spec, env)
    rpos = g.ring
    off = rpos - tip
    has = env.held[a] == spec.ring
    gp = _grasp_point(a, rpos, as_.miss)
    out = (gp[:2] - rpos[:2]) / jnp.maximum(jnp.linalg.norm(gp[:2] - rpos[:2]), 1e-6)
    standoff = gp + STANDOFF * jnp.append(out, 0.0)
    goal = jnp.stack(
        [
            jnp.asarray(S.AS_HOME),  # WAIT
            standoff,  # GO
            gp,  # IN
            tip,  # CLOSE
            standoff,  # BACKOFF
            tip,  # HOLD
            jnp.append(g.square, CARRY_Z) - off,  # CARRY
            g.target - off,  # LOWER
            tip,  # OPEN
            as_.anchor,  # RETREAT
            jnp.asarray(S.AS_HOME),  # HOME
            tip,  # DONE
            gp,  # REIN (a second try after a miss: part of A05)
        ]
    )[as_.mode]
    fine = jnp.isin(as_.mode, jnp.array([AS_IN, AS_LOWER, AS_REIN]))
    reached = _reached(jnp.linalg.norm(goal - tip), fine)
    grip = env.grip[a]
    closed, opened = grip < 0.08, grip > 0.92
    m = as_.mode
    nxt = jnp.select(
        [
            m == AS_WAIT,
            m == AS_GO,
            m == AS_IN,
            (m == AS_CLOSE) & has,
            m == AS_CLOSE,
            m == AS_BACKOFF,
            m == AS_HOLD,
            m == AS_CARRY,
            m == AS_LOWER,
            m == AS_OPEN,
            m == AS_RETREAT,
            m == AS_HOME,
            m == AS_REIN,
        ],
        [
            AS_GO,
            AS_IN,
            AS_CLOSE,
            AS_HOLD,
            AS_BACKOFF,
            AS_REIN,
            AS_CARRY,
            AS_LOWER,
            AS_OPEN,
            AS_RETREAT,
            AS_HOME,
            AS_DONE,
            AS_CLOSE,
        ],
        m,
    )
    ms_free = env.held[S.MS_ARM] != spec.ring
    go = jnp.select(
        [m == AS_WAIT, m == AS_CLOSE, m == AS_HOLD, m == AS_OPEN, m == AS_DONE],
        [ms_mode == MS_AT_EXCH, closed, ms_free & has, opened, False],
        reached,
    )
    as_new, v, grip_cmd, fired = _tick(
        as_,
        nxt,
        go,
        goal,
        fine,
        _AS_MOVING,
        _AS_GRIP,
        _AS_REACT,
        user,
        user.speed,
        tip,
        jnp.zeros((), jnp.int32),
        k_tick,
        ctrl_dt,
    )
    new = as_new.mode
    anchor = jnp.where(fired & (new == AS_RETREAT), tip + jnp.array([0.0, 0.0, 0.02]), as_.anchor)
    misses = jnp.where(fired & (new == AS_BACKOFF), as_.misses + 1, as_.misses)
    draw = (jax.random.uniform(k_miss) < user.grasp_fail) & (misses < 2)
    attempt = fired & jnp.isin(new, jnp.array([AS_GO, AS_REIN]))
    as_new = as_new.replace(anchor=anchor, misses=misses, miss=jnp.where(attempt, draw, as_.miss))
    vroll = _roll_rate(a, env.tip[a, 3], rpos, jnp.isin(m, jnp.array([AS_GO, AS_IN, AS_REIN])))
    return as_new, jnp.concatenate([v, vroll[None], grip_cmd[None]])


# ----------------------------------------------------------------- both arms
def operator_step(
    ms_user: UserParams,
    as_user: UserParams,
    ms: ArmState,
    as_: ArmState,
    env: EnvState,
    spec: TaskSpec,
    key,
    ctrl_dt: float = 0.1,
):
    """Both scripted arms (data collection): returns (ms, as_, action (2, 5), action id)."""
    k1, k2 = jax.random.split(key)
    ms, a_ms = surgeon_step(ms_user, ms, env, spec, k1, ctrl_dt)
    as_, a_as = assistant_step(as_user, as_, env, spec, ms.mode, k2, ctrl_dt)
    return ms, as_, jnp.stack([a_ms, a_as]), action_of(ms.mode, as_.mode)
