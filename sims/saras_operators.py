"""Scripted human-like operators of the SARAS handover, per-frame actions A01-A08.

Two arms, two people (section II-B of the SARAS paper): the **main surgeon**
(MS, left arm) picks the ring, shows it to the endoscope for colour
identification and brings it to the exchange area; the **assistant** (AS,
right arm) moves to the ring, grasps it, waits for the MS to release it,
delivers it to the square of its colour, releases it and returns home.

Each arm is a small state machine (``MS_MODES``, ``AS_MODES``) written as data: per mode
a goal (``MS_GOALS``, ``AS_GOALS``) and a table of named transitions, each with the mode
it leaves, its condition, the mode it enters and its effect (``MS_TRANSITIONS``,
``AS_TRANSITIONS``, :mod:`sims.operator_table`); one tick is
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

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sims import operator_table
from sims import saras_layout as S
from sims.env import EnvState
from sims.operator_motion import HOVER_DZ
from sims.operator_motion import grasp_point as _grasp_point
from sims.operator_table import Transition
from sims.saras_operator_arm import ArmState, arm_tick, init_arm, reached_goal, roll_rate
from sims.saras_operator_modes import (
    AS_BACKOFF,
    AS_CARRY,
    AS_CLOSE,
    AS_DONE,
    AS_GO,
    AS_GRIP,
    AS_HOLD,
    AS_HOME,
    AS_IDLE,
    AS_IN,
    AS_JIT,
    AS_LOWER,
    AS_MODES,
    AS_MOVING,
    AS_OPEN,
    AS_REACT,
    AS_REIN,
    AS_RETREAT,
    AS_WAIT,
    CARRY_Z,
    CUT_POINT,
    LIFT_Z,
    MS_AT_EXCH,
    MS_CLOSE,
    MS_CUT,
    MS_DESCEND,
    MS_DONE,
    MS_GRIP,
    MS_HOME,
    MS_IDLE,
    MS_JIT,
    MS_LIFT,
    MS_MISS,
    MS_MODES,
    MS_MOVING,
    MS_OPEN,
    MS_PRESENT,
    MS_REACH,
    MS_REACT,
    MS_RETRY,
    MS_SHOW,
    MS_START,
    MS_TO_EXCH,
    MS_WITHDRAW,
    STANDOFF,
    TaskSpec,
    action_of,
    goals,
    idle_point,
)
from sims.users import UserParams

__all__ = [
    "AS_TRANSITIONS",
    "MS_TRANSITIONS",
    "assistant_step",
    "init_assistant",
    "init_surgeon",
    "operator_step",
    "surgeon_step",
]


# ----------------------------------------------------------------- one scripted arm
class _Machine(NamedTuple):
    """One scripted arm's state machine as data.

    transitions: its :class:`sims.operator_table.Transition` table (highest priority
      first); conditions and effects read the tick's context (``_advance``).
    goals: per mode, ``ctx -> (3,)`` the tip's goal.
    fine, rolls: per mode (bool): the goal's fine tolerance; the jaws turn across the rim.
    moving, grip, react: per mode: hesitations may interrupt it, the jaw command, the
      reaction-time factor of its exit (``sims.saras_operator_modes``).
    jit, idle: per mode: the std of its waypoint offset (m), the arm rests (jaws at the
      recording's ``grip_idle``).
    """

    transitions: tuple[Transition, ...]
    goals: tuple[Callable[[dict], jax.Array], ...]
    fine: np.ndarray
    rolls: np.ndarray
    moving: np.ndarray
    grip: np.ndarray
    react: np.ndarray
    jit: np.ndarray
    idle: np.ndarray


def _mask(n, modes):
    return np.isin(np.arange(n), modes)


def _advance(m: _Machine, arm: ArmState, a, ctx: dict, env: EnvState, user, key, ctrl_dt):
    """One tick of scripted arm ``a``: (arm, action row (5,)).

    The transition whose condition holds fires once its reaction delay is spent
    (:func:`sims.saras_operator_arm._tick`); its effect (``anchor``, ``misses``, ``miss``,
    extra delay ``extra`` in ticks) applies when it fires. ``ctx`` holds the tick's points
    and checks; ``reached`` (the mode's goal) and ``miss_draw`` (a fresh grasp-miss draw,
    at most two misses in a row) are added here.
    """
    k_tick, k_miss = jax.random.split(key)
    tip = ctx["tip"]
    ctx = dict(ctx, start=arm.start)  # where the current movement began
    goal = jnp.stack([g(ctx) for g in m.goals])[arm.mode] + arm.jit
    fine = jnp.asarray(m.fine)[arm.mode]
    draw = (jax.random.uniform(k_miss) < user.grasp_fail) & (arm.misses < 2)
    ctx = dict(ctx, reached=reached_goal(jnp.linalg.norm(goal - tip), fine), miss_draw=draw)
    record = dict(anchor=arm.anchor, misses=arm.misses, miss=arm.miss, extra=0.0)
    nxt, holds, rec = operator_table.step(m.transitions, arm.mode, ctx, record)
    go = jnp.any(jnp.stack(holds))
    extra = jnp.asarray(rec["extra"]).astype(jnp.int32)
    new, v, grip_cmd, fired = arm_tick(
        arm,
        nxt,
        go,
        goal,
        fine,
        m.moving,
        m.grip,
        m.react,
        user,
        user.speed,
        tip,
        extra,
        k_tick,
        ctrl_dt,
        m.jit,
        ctx["var"].jitter,
    )
    idle = jnp.asarray(m.idle)[arm.mode]
    grip_cmd = jnp.where(idle, ctx["var"].grip_idle[a], grip_cmd)
    new = new.replace(
        **{k: jnp.where(fired, rec[k], getattr(arm, k)) for k in record if k != "extra"}
    )
    rolls = jnp.asarray(m.rolls)[arm.mode]
    vroll = roll_rate(a, env.tip[a, 3], ctx["rpos"], rolls)
    return new, jnp.concatenate([v, vroll[None], grip_cmd[None]])


def _attempt(c: dict) -> dict:
    return dict(miss=c["miss_draw"])  # a grasp attempt begins: a fresh miss draw


_reached_now = lambda c: c["reached"]  # noqa: E731
_always = lambda c: jnp.ones((), bool)  # noqa: E731


# ----------------------------------------------------------------- main surgeon
def _ms_missed(c: dict) -> dict:
    return dict(anchor=c["tip"] + jnp.array([0.0, 0.0, 0.015]), misses=c["misses"] + 1)


def _ms_withdraws(c: dict) -> dict:
    back = 0.5 * (jnp.asarray(S.MS_HOME) - c["tip"]) * jnp.array([1.0, 1.0, 0.0])
    return dict(anchor=c["tip"] + back + jnp.array([0.0, 0.0, 0.01]))


_N_MS = len(MS_MODES)
MS_GOALS = {
    MS_START: lambda c: c["rest"],
    MS_REACH: lambda c: c["hover"],
    MS_DESCEND: lambda c: c["gp"],
    MS_CLOSE: lambda c: c["tip"],
    MS_MISS: lambda c: c["anchor"],
    MS_RETRY: lambda c: c["hover"],
    MS_LIFT: lambda c: jnp.append(c["start"][:2], LIFT_Z - c["off"][2]),
    MS_SHOW: lambda c: jnp.asarray(S.SHOW_POINT) + c["var"].show,
    MS_PRESENT: lambda c: c["tip"],
    MS_CUT: lambda c: jnp.asarray(CUT_POINT),
    MS_TO_EXCH: lambda c: c["exch_tip"],
    # An adversary drifts the ring around the exchange point.
    MS_AT_EXCH: lambda c: c["exch_tip"] + jnp.where(c["adversarial"], 1.0, 0.0) * c["drift"],
    MS_OPEN: lambda c: c["tip"],
    MS_WITHDRAW: lambda c: c["anchor"],
    MS_HOME: lambda c: jnp.asarray(S.MS_HOME) + c["var"].home[S.MS_ARM],
    MS_DONE: lambda c: c["rest"],
}
# Highest priority first; a mode without a row (DONE) stays.
MS_TRANSITIONS = (
    Transition("start: reach for the ring", (MS_START,), _always, MS_REACH, _attempt),
    Transition("over the ring: descend", (MS_REACH,), _reached_now, MS_DESCEND),
    Transition("at the rim: close", (MS_DESCEND,), _reached_now, MS_CLOSE),
    Transition("caught it: lift", (MS_CLOSE,), lambda c: c["closed"] & c["has"], MS_LIFT),
    Transition(
        "missed: back off", (MS_CLOSE,), lambda c: c["closed"] & ~c["has"], MS_MISS, _ms_missed
    ),
    Transition("backed off: over the ring again", (MS_MISS,), _reached_now, MS_RETRY, _attempt),
    Transition("over the ring: descend again", (MS_RETRY,), _reached_now, MS_DESCEND),
    Transition("lifted: to the camera", (MS_LIFT,), _reached_now, MS_SHOW),
    # Entering PRESENT: hold for show_s.
    Transition(
        "at the camera: present",
        (MS_SHOW,),
        _reached_now,
        MS_PRESENT,
        lambda c: dict(extra=c["show_s"] / c["ctrl_dt"]),
    ),
    Transition(
        "shown: to the exchange (an adversary cuts across first)",
        (MS_PRESENT,),
        _always,
        lambda c: jnp.where(c["adversarial"], MS_CUT, MS_TO_EXCH),
    ),
    Transition("cut across: to the exchange", (MS_CUT,), _reached_now, MS_TO_EXCH),
    # Entering AT_EXCH as an adversary: dawdle_s more.
    Transition(
        "at the exchange: wait for the assistant",
        (MS_TO_EXCH,),
        _reached_now,
        MS_AT_EXCH,
        lambda c: dict(extra=jnp.where(c["adversarial"], c["dawdle_s"] / c["ctrl_dt"], 0.0)),
    ),
    Transition("the assistant holds it: open", (MS_AT_EXCH,), lambda c: c["as_holds"], MS_OPEN),
    Transition("open: withdraw", (MS_OPEN,), lambda c: c["opened"], MS_WITHDRAW, _ms_withdraws),
    Transition("withdrawn: home", (MS_WITHDRAW,), _reached_now, MS_HOME),
    Transition("home: done", (MS_HOME,), _reached_now, MS_DONE),
)
_SURGEON = _Machine(
    MS_TRANSITIONS,
    tuple(MS_GOALS[i] for i in range(_N_MS)),
    fine=_mask(_N_MS, [MS_DESCEND]),
    rolls=_mask(_N_MS, [MS_REACH, MS_DESCEND, MS_RETRY]),
    moving=MS_MOVING,
    grip=MS_GRIP,
    react=MS_REACT,
    jit=MS_JIT,
    idle=MS_IDLE,
)


def init_surgeon() -> ArmState:
    return init_arm(S.MS_HOME)


def surgeon_step(
    user: UserParams, ms: ArmState, env: EnvState, spec: TaskSpec, key, ctrl_dt: float = 0.1
):
    """One tick of the main surgeon (left arm). Returns (ms, action row (5,))."""
    a = S.MS_ARM
    tip = env.tip[a, :3]
    rpos = env.ring_pos[spec.ring]
    off = rpos - tip
    gp = _grasp_point(a, rpos, ms.miss)
    t = env.tick.astype(jnp.float32) * ctrl_dt
    grip = env.grip[a]
    ctx = dict(
        tip=tip,
        rpos=rpos,
        off=off,
        gp=gp,
        hover=gp + jnp.array([0.0, 0.0, HOVER_DZ]),
        exch_tip=jnp.asarray(S.EXCHANGE_POINT) + spec.var.exchange - off,
        rest=idle_point(spec.var, a, S.MS_HOME, t),
        var=spec.var,
        drift=0.008 * jnp.array([jnp.sin(1.3 * t), jnp.sin(0.9 * t + 1.0), 0.0]),
        anchor=ms.anchor,
        misses=ms.misses,
        has=env.held[a] == spec.ring,
        as_holds=env.held[S.AS_ARM] == spec.ring,
        closed=grip < 0.08,
        opened=grip > 0.92,
        adversarial=spec.adversarial,
        show_s=spec.show_s,
        dawdle_s=spec.dawdle_s,
        ctrl_dt=ctrl_dt,
    )
    return _advance(_SURGEON, ms, a, ctx, env, user, key, ctrl_dt)


# ----------------------------------------------------------------- assistant
def _as_missed(c: dict) -> dict:
    return dict(misses=c["misses"] + 1)


def _as_withdraws(c: dict) -> dict:
    return dict(anchor=c["tip"] + jnp.array([0.0, 0.0, 0.02]))


_N_AS = len(AS_MODES)
AS_GOALS = {
    AS_WAIT: lambda c: c["rest"],
    AS_GO: lambda c: c["standoff"],
    AS_IN: lambda c: c["gp"],
    AS_CLOSE: lambda c: c["tip"],
    AS_BACKOFF: lambda c: c["standoff"],
    AS_HOLD: lambda c: c["tip"],
    AS_CARRY: lambda c: jnp.append(c["square"], CARRY_Z) + c["var"].carry - c["off"],
    AS_LOWER: lambda c: c["target"] - c["off"],
    AS_OPEN: lambda c: c["tip"],
    AS_RETREAT: lambda c: c["anchor"],
    AS_HOME: lambda c: jnp.asarray(S.AS_HOME) + c["var"].home[S.AS_ARM],
    AS_DONE: lambda c: c["rest"],
    AS_REIN: lambda c: c["gp"],  # a second try after a miss: part of A05
}
AS_TRANSITIONS = (
    # The scripted assistant starts once the MS waits at the exchange area.
    Transition(
        "the surgeon waits: go for the ring",
        (AS_WAIT,),
        lambda c: c["ms_mode"] == MS_AT_EXCH,
        AS_GO,
        _attempt,
    ),
    Transition("at the stand-off: close in", (AS_GO,), _reached_now, AS_IN),
    Transition("at the rim: close", (AS_IN,), _reached_now, AS_CLOSE),
    Transition("caught it: hold", (AS_CLOSE,), lambda c: c["closed"] & c["has"], AS_HOLD),
    Transition(
        "missed: back off", (AS_CLOSE,), lambda c: c["closed"] & ~c["has"], AS_BACKOFF, _as_missed
    ),
    Transition("backed off: in again", (AS_BACKOFF,), _reached_now, AS_REIN, _attempt),
    Transition(
        "the surgeon let go: carry", (AS_HOLD,), lambda c: c["ms_free"] & c["has"], AS_CARRY
    ),
    Transition("over the square: lower", (AS_CARRY,), _reached_now, AS_LOWER),
    Transition("down: open", (AS_LOWER,), _reached_now, AS_OPEN),
    Transition("open: withdraw", (AS_OPEN,), lambda c: c["opened"], AS_RETREAT, _as_withdraws),
    Transition("withdrawn: home", (AS_RETREAT,), _reached_now, AS_HOME),
    Transition("home: done", (AS_HOME,), _reached_now, AS_DONE),
    Transition("at the rim again: close", (AS_REIN,), _reached_now, AS_CLOSE),
)
_ASSISTANT = _Machine(
    AS_TRANSITIONS,
    tuple(AS_GOALS[i] for i in range(_N_AS)),
    fine=_mask(_N_AS, [AS_IN, AS_LOWER, AS_REIN]),
    rolls=_mask(_N_AS, [AS_GO, AS_IN, AS_REIN]),
    moving=AS_MOVING,
    grip=AS_GRIP,
    react=AS_REACT,
    jit=AS_JIT,
    idle=AS_IDLE,
)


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
    a = S.AS_ARM
    tip = env.tip[a, :3]
    g = goals(spec, env)
    rpos = g.ring
    gp = _grasp_point(a, rpos, as_.miss)
    out = (gp[:2] - rpos[:2]) / jnp.maximum(jnp.linalg.norm(gp[:2] - rpos[:2]), 1e-6)
    grip = env.grip[a]
    has = env.held[a] == spec.ring
    ctx = dict(
        tip=tip,
        rpos=rpos,
        off=rpos - tip,
        gp=gp,
        standoff=gp + STANDOFF * jnp.append(out, 0.0),
        square=g.square,
        target=g.target,
        anchor=as_.anchor,
        misses=as_.misses,
        has=has,
        ms_free=env.held[S.MS_ARM] != spec.ring,
        ms_mode=ms_mode,
        closed=grip < 0.08,
        opened=grip > 0.92,
        rest=idle_point(spec.var, a, S.AS_HOME, env.tick.astype(jnp.float32) * ctrl_dt),
        var=spec.var,
    )
    return _advance(_ASSISTANT, as_, a, ctx, env, user, key, ctrl_dt)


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
