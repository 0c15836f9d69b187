"""The human-like bimanual operator of the SPARTAN task.

``op = init_operator(key)``; each control tick
``op, action, (verb, target) = operator_step(user, op, env_state, phase, key)``.
Pure and jittable; vmap over scenes at the edge.

How it works. Each arm runs a small state machine (``MODES``). An idle arm
picks work for the *next* phase (the phase after the last configuration
reached, :mod:`sims.board_state`): a ring that is not yet settled there, on
top of its stack, at rest and not claimed by the other arm, chosen by a
per-episode random priority (so ring order varies). The destination is a
location of that phase with room left, again by a random priority, and the
specific slot the free one farthest from other rings. An arm works on its
half of the board (rings near the middle go to whichever arm asks first, the
dominant hand asking first); a ring whose destination lies on the other half
is carried to the exchange point above the board centre and handed over: the
other arm takes it from the opposite side, the giver opens and withdraws,
and the receiver places it. A hand starts a handover only when the other hand
is free or putting a ring down; that hand then takes no new work and sets off
for the exchange point as soon as the giver lifts the ring, so neither waits
long there; the giver holds the ring still while the receiver closes on it,
and a receiver that misses backs off and goes straight in again. A hand with
nothing left to do in a phase, while the other puts its last ring down, moves
over the ring it will take in the next phase and waits there for the board to
reach the configuration (``PRE``, reach <ring>). Both arms work at the same
time, so two-arm activity overlaps. Grasp points are on the rim in the ring's
own plane, so tilted rings are grasped where they are.

Human-like motion: speed per hand (dominant hand faster), faster over long
distances (movement time grows with the log of the distance, as in Fitts'
law), slow-down near goals, bowed paths (a lateral component that vanishes at
the goal), AR(1) tremor, gamma-distributed reaction delays before each new
action (short ones between the sub-movements of one action), random
hesitations, aim errors and grasp attempts that miss (the arm opens, lifts a
little and descends again).

Labels come from the operator's intent, as an annotator would label them:
each mode maps to a verb and a target (``_LABEL``): reach <ring> while
approaching, grasp <ring> while descending, closing and lifting, reach <dest>
while carrying, release <dest> while lowering, opening and withdrawing,
reach/release <other arm> in a handover, release <ring> after a missed grasp,
and null when idle.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sims import board_state as B
from sims import layout as L
from sims import rotations as R
from sims import vocab as V
from sims.env import EnvState
from sims.users import UserParams

# ----------------------------------------------------------------- modes
(
    IDLE,
    REACH,
    DESCEND,
    CLOSE,
    LIFT,
    CARRY,
    LOWER,
    OPEN,
    RETREAT,
    MISS,
    GIVE_GO,
    GIVE_WAIT,
    GIVE_OPEN,
    GIVE_BACK,
    RECV_GO,
    RECV_IN,
    RECV_CLOSE,
    RECV_HOLD,
    PRE,
) = range(19)
MODES = (
    "idle reach descend close lift carry lower open retreat miss give_go give_wait "
    "give_open give_back recv_go recv_in recv_close recv_hold pre"
).split()
N_MODES = len(MODES)

# Per mode: verb id and target kind (0 null, 1 ring, 2 destination, 3 other arm).
_R, _G, _X, _N = 0, 1, 2, V.NULL_VERB
_LABEL = np.array(
    [
        (_N, 0),
        (_R, 1),
        (_G, 1),
        (_G, 1),
        (_G, 1),
        (_R, 2),
        (_X, 2),
        (_X, 2),
        (_X, 2),
        (_X, 1),
        (_R, 3),
        (_R, 3),
        (_X, 3),
        (_X, 3),
        (_R, 3),
        (_G, 1),
        (_G, 1),
        (_G, 1),
        (_R, 1),
    ],
    np.int32,
)
# Gripper command per mode (1 open, 0 closed).
_GRIP = np.array([1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 0, 1, 1, 1, 1, 0, 0, 1], np.float32)

# Transitions inside one labelled action (the hand does not stop to plan). Opening for the
# receiver is not one of them: it is a new action and a reaction to the other hand's grasp.
_CHAINED = np.zeros((19, 19), bool)
for _a, _b in [
    (DESCEND, CLOSE),
    (CLOSE, LIFT),
    (LOWER, OPEN),
    (OPEN, RETREAT),
    (GIVE_OPEN, GIVE_BACK),
    (RECV_IN, RECV_CLOSE),
    (RECV_CLOSE, RECV_HOLD),
]:
    _CHAINED[_a, _b] = True

# Modes after which a hand has at most one short action left: it can receive a handover.
_FREE_SOON = np.array([IDLE, CARRY, LOWER, OPEN, RETREAT, GIVE_BACK, PRE], np.int32)
# Modes of the other hand in which a hand with no work left in this phase pre-positions
# over its ring of the next phase: the other hand is putting its (last) ring down or has none.
_ENDING = np.array([IDLE, LOWER, OPEN, RETREAT, GIVE_BACK], np.int32)

CARRY_Z = 0.048  # ring centre height while carrying (clears the pegs)
LIFT_SLACK = 0.007  # the lift ends this far below CARRY_Z (ring centre 1 cm above a peg top)
HOVER_DZ = 0.018
PEG_DROP_Z = L.PEG_HEIGHT + 0.007
SLOT_DROP_Z = L.RING_TUBE + 0.004
TOL_FINE, TOL_COARSE = 0.0016, 0.004
# The receiver closes on a ring that the giver's tremor keeps moving: chasing it to within
# TOL_FINE took up to 7 s; the env grasps within 3.5 mm (``grasp_tol``).
TOL_RECV = 0.0024
MISS_OFFSET = 0.0065  # a missed grasp closes this far outside the rim
FITTS_D = 0.03  # m: movement speed doubles at this distance from the goal (see _move)
NEAR_SPEED = 0.7  # speed close to a goal, fraction of the user's speed (far: faster, _move)
# SPARTAN-only pace (``sims.users`` is shared with the SARAS task): reaction delays are this
# times the user's; with NEAR_SPEED it sets the default episodes to about 5-6 minutes.
REACT_SCALE = 1.1
REACT_SHAPE = 4.0  # gamma shape of reaction delays (exponential = 1: too long a tail)
WAIT_MAX_S = 2.0  # longest single pause (a reaction delay or a hesitation)
CHAIN_REACT = 0.3  # delay between sub-movements of one action, fraction of a reaction time


@struct.dataclass
class OperatorState:
    """Per arm (leading axis 2) unless noted.

    mode: int32 state-machine mode. ring: int32 ring being handled (-1 none).
    dest: (2, 3) destination ring-centre point. dest_loc: int32 location id.
    anchor: (2, 3) a reference point fixed at mode entry (withdraw targets).
    wait: int32 ticks left of a reaction delay or hesitation.
    bow: (2, 3) unit lateral direction of the current path. tremor: (2, 3).
    miss: bool, the current grasp attempt will miss. misses: int32 in a row.
    give: bool, the ring in hand goes to the other arm (a handover).
    ring_prio: (6, 4) per-phase ring priorities. loc_prio: (6, 12). (episode constants)
    """

    mode: jax.Array
    ring: jax.Array
    dest: jax.Array
    dest_loc: jax.Array
    anchor: jax.Array
    wait: jax.Array
    bow: jax.Array
    tremor: jax.Array
    miss: jax.Array
    misses: jax.Array
    give: jax.Array
    ring_prio: jax.Array
    loc_prio: jax.Array


def init_operator(key: jax.Array) -> OperatorState:
    k1, k2 = jax.random.split(key)
    return OperatorState(
        mode=jnp.zeros(2, jnp.int32),
        ring=-jnp.ones(2, jnp.int32),
        dest=jnp.zeros((2, 3)),
        dest_loc=jnp.zeros(2, jnp.int32),
        anchor=jnp.asarray(L.TIP_HOME),
        wait=jnp.zeros(2, jnp.int32),
        bow=jnp.zeros((2, 3)),
        tremor=jnp.zeros((2, 3)),
        miss=jnp.zeros(2, bool),
        misses=jnp.zeros(2, jnp.int32),
        give=jnp.zeros(2, bool),
        ring_prio=jax.random.uniform(k1, (6, 4)),
        loc_prio=jax.random.uniform(k2, (6, B.N_LOC)),
    )


def labels_of(op: OperatorState):
    """(verb (2,), target (2,)) ids of the arms' current actions."""
    lab = jnp.asarray(_LABEL)[op.mode]
    verb, kind = lab[:, 0], lab[:, 1]
    ring_t = jnp.asarray([V.T_RING[c] for c in L.RING_COLOURS])[jnp.maximum(op.ring, 0)]
    dest_t = jnp.asarray(_LOC_TARGET)[op.dest_loc]
    arm_t = jnp.asarray([V.T_ARM[1], V.T_ARM[0]])  # the *other* arm
    target = jnp.select([kind == 0, kind == 1, kind == 2], [V.NULL_TARGET, ring_t, dest_t], arm_t)
    return verb.astype(jnp.int32), target.astype(jnp.int32)


_LOC_TARGET = np.array(
    [V.T_PEG[c] for c in L.PEG_COLOURS] + [V.T_INSIDE, V.T_OUTSIDE, V.NULL_TARGET, V.NULL_TARGET],
    np.int32,
)


# ----------------------------------------------------------------- geometry
def _grasp_point(arm, ring_pos, miss, normal=None):
    """Rim point of a ring nearest the arm's trocar (pushed outward on a miss).

    ``normal`` (3,): the ring's axis. The point lies in the ring's plane, so a tilted ring
    (held at an angle, leaning on a peg) is grasped on its rim, not on the horizontal circle
    through its centre (17 degrees of tilt put that circle 3 mm off the rim: a sure miss).
    ``None``: a horizontal ring.
    """
    n = jnp.array([0.0, 0.0, 1.0]) if normal is None else normal
    tro = jnp.asarray(L.TROCARS)[arm]
    d = (tro - ring_pos) * jnp.array([1.0, 1.0, 0.0])  # horizontal, toward the trocar
    d = d - jnp.dot(d, n) * n  # into the ring's plane
    u = d / jnp.maximum(jnp.linalg.norm(d), 1e-6)
    r = L.RING_RADIUS + jnp.where(miss, MISS_OFFSET, 0.0)
    return ring_pos + r * u


def _side(x):
    return jnp.where(x < -0.015, -1, jnp.where(x > 0.015, 1, 0))


def _slot_xy(loc, rings_xy, my_side):
    """Destination centre for a location: a peg's axis, or the freest centre/outside slot."""
    peg_xy = jnp.asarray(L.PEG_XY)[jnp.minimum(loc, 7)]
    slots = jnp.where(
        loc == B.LOC_CENTRE, jnp.asarray(L.CENTRE_SLOTS), jnp.asarray(L.OUTSIDE_SLOTS)
    )
    clear = jnp.min(jnp.linalg.norm(slots[:, None] - rings_xy[None], axis=-1), axis=1)  # (4,)
    score = jnp.minimum(clear, 0.025) + 0.004 * (jnp.sign(slots[:, 0]) == my_side)
    best = slots[jnp.argmax(score)]
    return jnp.where(loc < 8, peg_xy, best)


def _move(tip, goal, speed, bow, curvature, slow_radius=0.008, fitts_d=None):
    """Velocity toward goal with a bell-ish profile and a bowed path.

    With ``fitts_d`` (m) the hand moves faster far from the goal (speed times
    ``1 + dist / fitts_d``), so the time of a movement grows with the log of its
    length as in Fitts' law rather than linearly: a reach across the board takes
    about three times as long as a short one, not five times. ``None``: constant
    speed (the SARAS operators).
    """
    d = goal - tip
    dist = jnp.linalg.norm(d)
    u = d / jnp.maximum(dist, 1e-9)
    if fitts_d is not None:
        speed = speed * (1.0 + dist / fitts_d)
    mag = speed * jnp.clip(dist / slow_radius, 0.25, 1.0)
    lateral = bow - jnp.dot(bow, u) * u
    v = mag * u + speed * curvature * jnp.clip(dist / 0.03, 0.0, 1.0) * lateral
    return jnp.where(dist > 2e-4, v, jnp.zeros(3)), dist


# ----------------------------------------------------------------- decisions
def _choose_work(arm, op, env: EnvState, phase, ring_loc):
    """Next ring and destination for an idle arm, or ring -1."""
    wp = jnp.minimum(phase + 1, 5)
    pos = env.ring_pos
    my_side = jnp.where(arm == 0, -1, 1)
    other = 1 - arm
    speed = jnp.linalg.norm(env.data.qvel.reshape(-1, 6)[:, :3], axis=-1)[:4]
    settled = B.settled(pos, ring_loc, wp)
    top = B.on_top(pos, ring_loc)
    held = jnp.any(env.held[:, None] == jnp.arange(4)[None], axis=0)
    claimed = (op.ring[other] == jnp.arange(4)) & (op.mode[other] != IDLE)
    # An arm hovering over a ring (``PRE``) delivers nothing yet.
    delivering = (op.mode[other] != IDLE) & (op.mode[other] != PRE) & (op.ring[other] >= 0)
    # Remaining room per location: capacity minus settled rings minus the other arm's delivery.
    cap = jnp.asarray(B.CAPACITY)[wp]
    filled = jnp.zeros(B.N_LOC, jnp.int32).at[ring_loc].add(settled.astype(jnp.int32))
    incoming = jnp.zeros(B.N_LOC, jnp.int32).at[op.dest_loc[other]].add(delivering)
    room = cap - filled - incoming
    loc = jnp.argmin(jnp.where(room > 0, op.loc_prio[wp], jnp.inf))
    has_room = jnp.any(room > 0)
    ring_side = _side(pos[:, 0])
    # Slots already promised to the other arm count as taken.
    taken = jnp.where(delivering, op.dest[other, :2], jnp.array([1.0, 1.0]))
    dest_xy = _slot_xy(loc, jnp.concatenate([pos[:, :2], taken[None]]), my_side)
    dest_side = _side(dest_xy[0])
    mine = (ring_side == my_side) | ((ring_side == 0) & (dest_side != -my_side))
    ok = (~settled) & top & (~held) & (~claimed) & (speed < 0.02) & (ring_loc != B.LOC_AIR)
    ok = ok & mine & has_room & (phase < 5)
    # A handover needs the other hand: start one only when that hand is free or will be by
    # the time this one has picked the ring up (it is carrying or putting a ring down), so
    # the giver does not stand at the exchange point for long.
    give_r = (dest_side == -my_side) & (ring_side != 0)  # (4,)
    other_free = jnp.isin(op.mode[other], jnp.asarray(_FREE_SOON))
    ok = ok & (~give_r | other_free)
    # The ring the arm is hovering over comes first.
    pre = (op.mode[arm] == PRE) & (op.ring[arm] == jnp.arange(4))
    ring = jnp.argmin(jnp.where(ok, op.ring_prio[wp] - 1.0 * pre, jnp.inf))
    ring = jnp.where(jnp.any(ok), ring, -1)
    z = jnp.where(loc < 8, PEG_DROP_Z, SLOT_DROP_Z)
    give = give_r[jnp.maximum(ring, 0)]
    return ring.astype(jnp.int32), loc.astype(jnp.int32), jnp.append(dest_xy, z), give


# ----------------------------------------------------------------- one arm
def _arm_update(arm, user: UserParams, op: OperatorState, env: EnvState, phase, key, ctrl_dt):
    """Advances arm ``arm``'s state machine one tick; returns (op, velocity (4,), grip)."""
    k_react, k_hes, k_hlen, k_trem, k_bow, k_miss, k_aim = jax.random.split(key, 7)
    other = 1 - arm
    mode, ring = op.mode[arm], op.ring[arm]
    tip = env.tip[arm, :3]
    pos = env.ring_pos
    rpos = pos[jnp.maximum(ring, 0)]
    held_ring = env.held[arm]
    off = rpos - tip  # ring centre minus tip (valid while held)
    speed = NEAR_SPEED * user.speed * jnp.where(arm == user.dominant, 1.0, user.offhand)
    ring_loc = B.ring_location(pos)

    # --- goal of the current mode (tip position)
    normal = R.rotate(env.ring_quat[jnp.maximum(ring, 0)], jnp.array([0.0, 0.0, 1.0]))
    gp = _grasp_point(arm, rpos, op.miss[arm], normal)
    above = lambda p, dz: p + jnp.array([0.0, 0.0, dz])
    exch = jnp.asarray(L.EXCHANGE_POINT)
    dest = op.dest[arm]
    carry_goal = jnp.append(dest[:2], CARRY_Z) - off
    recv_gp = gp
    # Until the giver is at the exchange point the receiver heads for where the ring will be
    # (the giver brings the ring's centre to EXCHANGE_POINT), not after the moving ring.
    at_exch = op.mode[other] == GIVE_WAIT
    ring_c = jnp.where(at_exch, rpos, exch)
    side_gp = jnp.where(at_exch, recv_gp, _grasp_point(arm, exch, False))
    out = side_gp[:2] - ring_c[:2]
    standoff = side_gp + 0.015 * jnp.append(out / jnp.maximum(jnp.linalg.norm(out), 1e-6), 0.0)
    home = jnp.asarray(L.TIP_HOME)[arm]
    goals = jnp.stack(
        [
            home,  # IDLE
            above(gp, HOVER_DZ),  # REACH
            gp,  # DESCEND
            gp,  # CLOSE
            jnp.append(tip[:2], CARRY_Z),  # LIFT (ring rises with tip)
            carry_goal,  # CARRY
            dest - off,  # LOWER
            tip,  # OPEN
            op.anchor[arm],  # RETREAT
            op.anchor[arm],  # MISS
            exch - off,  # GIVE_GO
            op.anchor[arm],  # GIVE_WAIT: held still where it arrived (the receiver aims at it)
            tip,  # GIVE_OPEN
            op.anchor[arm],  # GIVE_BACK
            standoff,  # RECV_GO
            recv_gp,  # RECV_IN
            recv_gp,  # RECV_CLOSE
            tip,  # RECV_HOLD
            above(gp, HOVER_DZ),  # PRE
        ]
    )
    goal = goals[mode]
    fine = jnp.isin(mode, jnp.array([DESCEND, LOWER]))
    idle_speed = jnp.where(mode == IDLE, 0.4, 1.0)
    v, dist = _move(tip, goal, speed * idle_speed, op.bow[arm], user.curvature, fitts_d=FITTS_D)
    tol = jnp.where(fine, TOL_FINE, jnp.where(mode == RECV_IN, TOL_RECV, TOL_COARSE))
    reached = dist < tol
    grip = env.grip[arm]

    # --- transitions
    choice_ring, choice_loc, choice_dest, give = _choose_work(arm, op, env, phase, ring_loc)
    # The receiver sets off once the giver has the ring up, so both reach the exchange
    # point at about the same time (setting off when the giver starts to descend made the
    # receiver wait 5-20 s at the exchange through the giver's slow or missed grasps);
    # while the giver is still picking the ring up, the receiving hand is promised to it
    # and starts no work of its own.
    other_giving = jnp.isin(op.mode[other], jnp.array([GIVE_GO, GIVE_WAIT])) | (
        (op.mode[other] == LIFT) & op.give[other]
    )
    reserved = op.give[other] & jnp.isin(op.mode[other], jnp.array([REACH, DESCEND, CLOSE, MISS]))
    recv_taken = jnp.isin(op.mode[arm], jnp.arange(RECV_GO, RECV_HOLD + 1))
    free = (mode == IDLE) | (mode == PRE)
    start_recv = free & other_giving & ~recv_taken
    start_work = free & ~start_recv & ~reserved & (choice_ring >= 0)
    # Pre-positioning: a hand with nothing left to do in this phase, while the other hand puts
    # its last ring down, moves over the ring it will take next (reach <ring>) and waits there
    # for the board to reach the configuration; a ring it will hand over, one still to be
    # moved in this phase or one on the other hand's destination does not qualify.
    pre_ring, pre_loc, pre_dest, pre_give = _choose_work(arm, op, env, phase + 1, ring_loc)
    wp = jnp.minimum(phase + 1, 5)
    pr = jnp.maximum(pre_ring, 0)
    other_busy = op.mode[other] != IDLE
    pre_ok = (
        (pre_ring >= 0)
        & ~pre_give
        & B.settled(pos, ring_loc, wp)[pr]
        & ~(other_busy & (ring_loc[pr] == op.dest_loc[other]))
        & jnp.isin(op.mode[other], jnp.asarray(_ENDING))
    )
    start_pre = (mode == IDLE) & ~start_recv & ~reserved & (choice_ring < 0) & pre_ok
    # The ring hovered over was taken, moved or covered, or the other hand took up new work
    # (a ring fell, say) and the phase will not end soon: stand down.
    pre_lost = (mode == PRE) & (
        ~jnp.isin(op.mode[other], jnp.append(jnp.asarray(_ENDING), PRE))
        | jnp.any(env.held == ring)
        | ((op.ring[other] == ring) & other_busy)
        | ~B.on_top(pos)[jnp.maximum(ring, 0)]
        | (ring_loc[jnp.maximum(ring, 0)] == B.LOC_AIR)
    )
    closed = grip < 0.08
    opened = grip > 0.92
    has_ring = held_ring == ring
    other_holds = env.held[other] == ring
    # The lift flows into the carry once the ring is well clear of the pegs (the carry
    # finishes the climb), instead of homing in on the carry height.
    lifted = tip[2] >= CARRY_Z - LIFT_SLACK - off[2]

    nxt = jnp.select(
        [
            start_recv,
            start_work & give,
            start_work,
            start_pre,
            pre_lost,
            (mode == REACH) & reached,
            (mode == DESCEND) & reached,
            (mode == CLOSE) & closed & has_ring,
            (mode == CLOSE) & closed & ~has_ring,
            (mode == LIFT) & lifted & op.give[arm],
            (mode == LIFT) & lifted,
            (mode == CARRY) & reached,
            (mode == LOWER) & reached,
            (mode == OPEN) & opened,
            (mode == RETREAT) & reached,
            (mode == MISS) & reached & other_holds,  # a receiver's miss: in again
            (mode == MISS) & reached,
            (mode == GIVE_GO) & reached,
            (mode == GIVE_WAIT) & other_holds,
            (mode == GIVE_OPEN) & opened,
            (mode == GIVE_BACK) & reached,
            (mode == RECV_GO) & reached & (op.mode[other] == GIVE_WAIT),
            (mode == RECV_IN) & reached,
            (mode == RECV_CLOSE) & closed & has_ring,
            (mode == RECV_CLOSE) & closed & ~has_ring,
            (mode == RECV_HOLD) & ~(env.held[other] == ring),
            # The other arm gave up its handover (or it never happened): stand down.
            jnp.isin(mode, jnp.array([RECV_GO, RECV_IN])) & ~other_giving,
        ],
        [
            RECV_GO,
            REACH,
            REACH,
            PRE,
            IDLE,
            DESCEND,
            CLOSE,
            LIFT,
            MISS,
            GIVE_GO,
            CARRY,
            LOWER,
            OPEN,
            RETREAT,
            IDLE,
            RECV_IN,
            DESCEND,
            GIVE_WAIT,
            GIVE_OPEN,
            GIVE_BACK,
            IDLE,
            RECV_IN,
            RECV_CLOSE,
            RECV_HOLD,
            MISS,
            CARRY,
            IDLE,
        ],
        mode,
    )
    changed = nxt != mode
    new_ring = jnp.select(
        [start_recv, start_work, start_pre], [op.ring[other], choice_ring, pre_ring], ring
    )
    new_loc = jnp.select(
        [start_recv, start_work, start_pre],
        [op.dest_loc[other], choice_loc, pre_loc],
        op.dest_loc[arm],
    )
    new_dest = jnp.select(
        [start_recv, start_work, start_pre], [op.dest[other], choice_dest, pre_dest], dest
    )
    role_give = jnp.where(start_work, give, jnp.where(start_recv | start_pre, False, op.give[arm]))
    # Anchor for withdraw moves: a little above (and back from) where the mode starts.
    back = 0.5 * (home - tip) * jnp.array([1.0, 1.0, 0.0])
    # GIVE_WAIT holds the arrival point: the giver keeps the ring still for the receiver.
    # A receiver that missed backs off 1 cm (the giver still holds the ring), not 2.
    up = jnp.where(other_holds, 0.01, 0.02)
    anchor = jnp.select(
        [changed & jnp.isin(nxt, jnp.array([RETREAT, MISS])), changed & (nxt == GIVE_BACK)],
        [tip + jnp.append(jnp.zeros(2), up), tip + back + jnp.array([0.0, 0.0, 0.01])],
        jnp.where(changed & (nxt == GIVE_WAIT), tip, op.anchor[arm]),
    )
    # Grasp attempts: a fresh miss draw whenever an approach starts; no more than two in a row.
    new_attempt = changed & (jnp.isin(nxt, jnp.array([REACH, RECV_GO])) | (mode == MISS))
    misses = jnp.where(changed & (nxt == MISS), op.misses[arm] + 1, op.misses[arm])
    misses = jnp.where(changed & jnp.isin(nxt, jnp.array([LIFT, RECV_HOLD])), 0, misses)
    draw = (jax.random.uniform(k_miss) < user.grasp_fail) & (misses < 2)
    miss = jnp.where(new_attempt, draw, op.miss[arm])
    # Reaction delay at every new sub-movement; hesitations while moving.
    # Gamma-distributed (not exponential) so that a delay is rarely several times its mean.
    react = jax.random.gamma(k_react, REACT_SHAPE) / REACT_SHAPE * user.reaction / ctrl_dt
    react = REACT_SCALE * react
    hes = jax.random.uniform(k_hes) < user.hesitation_rate * ctrl_dt
    hes_len = jax.random.gamma(k_hlen, 2.0) / 2.0 * user.hesitation_s / ctrl_dt
    moving = ~jnp.isin(mode, jnp.array([IDLE, GIVE_WAIT, RECV_HOLD]))
    # Within one action (descend-close-lift, lower-open-withdraw, ...) the sub-movements
    # flow into each other: only a short pause, not a full reaction time.
    chained = jnp.asarray(_CHAINED)[mode, nxt]
    # From hovering over a ring to taking it: the hand was waiting for this moment.
    chained = chained | ((mode == PRE) & (nxt == REACH) & (new_ring == ring))
    react = jnp.where(chained, CHAIN_REACT * react, react)
    wait = jnp.where(
        changed, react, jnp.where(hes & moving & (op.wait[arm] <= 0), hes_len, op.wait[arm] - 1)
    )
    wait = jnp.clip(wait, 0, WAIT_MAX_S / ctrl_dt).astype(jnp.int32)
    # Path bow: a fresh random lateral direction per sub-movement.
    bow = jnp.where(
        changed, jax.random.normal(k_bow, (3,)) * jnp.array([1.0, 1.0, 0.3]), op.bow[arm]
    )
    tremor = 0.85 * op.tremor[arm] + jnp.sqrt(1 - 0.85**2) * user.tremor * jax.random.normal(
        k_trem, (3,)
    )
    # Nothing happens while waiting but the tremor (and the jaws keep their command).
    v = jnp.where(op.wait[arm] > 0, jnp.zeros(3), v) + tremor
    grip_cmd = jnp.asarray(_GRIP)[mode]
    nxt = jnp.where(op.wait[arm] > 0, mode, nxt)
    keep = op.wait[arm] > 0

    def pick(new, old):
        return jnp.where(keep, old, new)

    op = op.replace(
        mode=op.mode.at[arm].set(nxt),
        ring=op.ring.at[arm].set(pick(jnp.where(nxt == IDLE, -1, new_ring), ring)),
        dest=op.dest.at[arm].set(pick(new_dest, dest)),
        dest_loc=op.dest_loc.at[arm].set(pick(new_loc, op.dest_loc[arm])),
        anchor=op.anchor.at[arm].set(pick(anchor, op.anchor[arm])),
        wait=op.wait.at[arm].set(jnp.where(keep, op.wait[arm] - 1, wait)),
        bow=op.bow.at[arm].set(pick(bow, op.bow[arm])),
        tremor=op.tremor.at[arm].set(tremor),
        miss=op.miss.at[arm].set(pick(miss, op.miss[arm])),
        misses=op.misses.at[arm].set(pick(misses, op.misses[arm])),
        give=op.give.at[arm].set(pick(role_give, op.give[arm])),
    )
    # Roll: turn the jaws across the rim while approaching a ring, else hold.
    u = gp[:2] - rpos[:2]
    roll_goal = jnp.arctan2(u[1], u[0]) + 0.5 * jnp.pi
    err = jnp.angle(jnp.exp(1j * (roll_goal - env.tip[arm, 3])))
    vroll = jnp.where(
        jnp.isin(mode, jnp.array([REACH, DESCEND, RECV_GO, RECV_IN, PRE])), 1.5 * err, 0.0
    )
    return op, jnp.append(v, vroll), grip_cmd


def operator_step(user: UserParams, op: OperatorState, env: EnvState, phase, key, ctrl_dt=0.1):
    """One tick of both arms: returns (op, action (2, 5), (verb (2,), target (2,)))."""
    first = user.dominant
    k1, k2 = jax.random.split(key)
    op, v1, g1 = _arm_update(first, user, op, env, phase, k1, ctrl_dt)
    op, v2, g2 = _arm_update(1 - first, user, op, env, phase, k2, ctrl_dt)
    vel = jnp.where(first == 0, jnp.stack([v1, v2]), jnp.stack([v2, v1]))
    grip = jnp.where(first == 0, jnp.stack([g1, g2]), jnp.stack([g2, g1]))
    action = jnp.concatenate([vel, grip[:, None]], axis=1)
    return op, action, labels_of(op)
