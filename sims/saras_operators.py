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

Human-like motion reuses :func:`sims.operators._move` (slow-down near goals,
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
import numpy as np
from flax import struct

from sims import layout as L
from sims import saras_layout as S
from sims.env import EnvState
from sims.operators import HOVER_DZ, TOL_COARSE, TOL_FINE, _grasp_point, _move
from sims.users import UserParams

ACTIONS = ("A01", "A02", "A03", "A04", "A05", "A06", "A07", "A08")
N_ACTIONS = len(ACTIONS)
PHASES = ("surgeon", "cooperation", "execution")
PHASE_OF_ACTION = np.array([0, 0, 1, 1, 1, 2, 2, 2], np.int32)

(
    MS_START,
    MS_REACH,
    MS_DESCEND,
    MS_CLOSE,
    MS_MISS,
    MS_RETRY,
    MS_LIFT,
    MS_SHOW,
    MS_PRESENT,
    MS_CUT,
    MS_TO_EXCH,
    MS_AT_EXCH,
    MS_OPEN,
    MS_WITHDRAW,
    MS_HOME,
    MS_DONE,
) = range(16)
MS_MODES = (
    "start reach descend close miss retry lift show present cut to_exch at_exch open "
    "withdraw home done"
).split()
(
    AS_WAIT,
    AS_GO,
    AS_IN,
    AS_CLOSE,
    AS_BACKOFF,
    AS_HOLD,
    AS_CARRY,
    AS_LOWER,
    AS_OPEN,
    AS_RETREAT,
    AS_HOME,
    AS_DONE,
    AS_REIN,
) = range(13)
AS_MODES = "wait go in close backoff hold carry lower open retreat home done rein".split()

# Action of each mode (-1: the AS is waiting, the MS's mode decides).
_MS_ACTION = np.array([0, 0, 1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 2], np.int32)
_AS_ACTION = np.array([-1, 3, 3, 4, 4, 4, 5, 6, 6, 7, 7, 7, 4], np.int32)
_MS_GRIP = np.array([1, 1, 1, 0, 1, 1, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1], np.float32)
_AS_GRIP = np.array([1, 1, 1, 0, 1, 0, 0, 0, 1, 1, 1, 1, 1], np.float32)
# Reaction-time factor of each mode's exit: full at waits on the other arm (and the
# start), a third between the sub-movements of one action (people chain those).
_MS_REACT = np.array(
    [1, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 1, 0.3, 0.3, 0.3, 0.3], np.float32
)
_AS_REACT = np.array([1, 0.3, 0.3, 0.3, 0.3, 1, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3], np.float32)
_MS_MOVING = np.array([0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1, 0, 0, 1, 1, 0], bool)
_AS_MOVING = np.array([0, 1, 1, 0, 1, 0, 1, 1, 0, 1, 1, 0, 1], bool)

LIFT_Z = 0.02  # ring centre height after the pick (then straight on to the camera)
CARRY_Z = 0.035  # ring centre height while the AS carries it
DROP_Z = L.RING_TUBE + 0.004  # ring centre height at release over the square
STANDOFF = 0.015  # the AS pauses this far outside the rim before closing in
CUT_POINT = np.array([0.03, -0.028, 0.05], np.float32)  # adversarial MS cut-in waypoint


@struct.dataclass
class TaskSpec:
    """One recording's task: ring index (into the 4 scene rings), its colour id
    (0 red, 1 green, 2 blue), the target plate orientation, adversarial MS,
    extra MS dwell at the exchange (s) and camera-presentation time (s)."""

    ring: jax.Array
    colour: jax.Array
    orient: jax.Array
    adversarial: jax.Array
    dawdle_s: jax.Array
    show_s: jax.Array


def make_spec(colour, orient, adversarial=False, dawdle_s=3.0, show_s=0.8) -> TaskSpec:
    f = lambda v: jnp.asarray(v, jnp.float32)
    return TaskSpec(
        ring=jnp.asarray(S.RING_OF_COLOUR)[colour].astype(jnp.int32),
        colour=jnp.asarray(colour, jnp.int32),
        orient=jnp.asarray(orient, jnp.int32),
        adversarial=jnp.asarray(adversarial, bool),
        dawdle_s=f(dawdle_s),
        show_s=f(show_s),
    )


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


@struct.dataclass
class Goals:
    """Task points for a supervisor (world frame, m).

    ring: (3,) ring centre. grasp: (3,) the AS's grasp point on the ring's rim.
    target: (3,) ring-centre release point over the square of its colour.
    target_tip: (3,) AS tip position that puts the held ring at ``target``.
    square: (2,) centre of that square. exchange: (3,). home: (3,) AS home.
    """

    ring: jax.Array
    grasp: jax.Array
    target: jax.Array
    target_tip: jax.Array
    square: jax.Array
    exchange: jax.Array
    home: jax.Array


def goals(spec: TaskSpec, env: EnvState) -> Goals:
    """Where the assistant has to go (see :class:`Goals`); jittable."""
    rpos = env.ring_pos[spec.ring]
    sq = S.square_xy(spec.orient)[spec.colour]
    target = jnp.append(sq, DROP_Z)
    holds = env.held[S.AS_ARM] == spec.ring
    off = jnp.where(holds, rpos - env.tip[S.AS_ARM, :3], jnp.zeros(3))
    return Goals(
        ring=rpos,
        grasp=_grasp_point(S.AS_ARM, rpos, False),
        target=target,
        target_tip=target - off,
        square=sq,
        exchange=jnp.asarray(S.EXCHANGE_POINT),
        home=jnp.asarray(S.AS_HOME),
    )


# ----------------------------------------------------------------- shared motion
def _react_ticks(key, user: UserParams, ctrl_dt):
    return (jax.random.exponential(key) * user.reaction / ctrl_dt).astype(jnp.int32)


def _roll_rate(arm, tip_roll, rpos, approaching):
    """Turn the jaws across the rim while approaching a ring (as the SPARTAN operator)."""
    gp = _grasp_point(arm, rpos, False)
    u = gp[:2] - rpos[:2]
    err = jnp.angle(jnp.exp(1j * (jnp.arctan2(u[1], u[0]) + 0.5 * jnp.pi - tip_roll)))
    return jnp.where(approaching, 1.5 * err, 0.0)


def _tick(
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
    v, dist = _move(env_tip, goal, speed, arm.bow, user.curvature)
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


def _reached(dist, fine):
    return dist < jnp.where(fine, TOL_FINE, TOL_COARSE)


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


# ----------------------------------------------------------------- labels
def action_of(ms_mode, as_mode):
    """Action id 0..7 (A01..A08) of the current tick from both arms' modes."""
    as_act = jnp.asarray(_AS_ACTION)[as_mode]
    return jnp.where(as_act >= 0, as_act, jnp.asarray(_MS_ACTION)[ms_mode]).astype(jnp.int32)


def phase_of(action):
    """Phase id 0..2 (surgeon, cooperation, execution) of action ids."""
    return jnp.asarray(PHASE_OF_ACTION)[action]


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
