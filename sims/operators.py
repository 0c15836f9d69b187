"""The human-like bimanual operator of the SPARTAN task.

``op = init_operator(key)``; each control tick
``op, action, (verb, target) = operator_step(user, op, env_state, phase, key)``.
Pure and jittable; vmap over scenes at the edge. The modes and their labels live in
:mod:`sims.operator_modes`, the work choice in :mod:`sims.operator_choice` and the motion
law in :mod:`sims.operator_motion`; their names are re-exported here.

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
and the receiver places it; or, as the episode's draw for the ring picks (per user,
``reach_across`` and ``relay``), the hand carries it across and places it itself, or parks it
on the black peg next to the middle of its own half (reach/release <black peg>), from where
the other hand takes it (:func:`sims.operator_choice.choose_work`). A hand starts a
handover only when the other hand is free or putting a ring down; that hand then takes no new work and sets off
for the exchange point as soon as the giver lifts the ring, so neither waits
long there; the giver holds the ring still while the receiver closes on it and
lets go ``HANDOFF_S`` after reacting to the closing (it feels the receiver take
the ring), and a receiver that misses backs off and goes straight in again; a receiver
waiting at its stand-off closes in after a short pause (it watched the giver
come). A hand with no ring of its own while the other is finishing one
fetches a ring from the other half that goes there too and hands it over
(peg-transfer style), rather than waiting while the other does the phase
alone. A hand with nothing left to do in a phase, while the other puts down
the phase's last ring, moves over the ring it will take in the next phase and waits
there for the board to reach the configuration (``PRE``, reach <ring>). Some releases are
misaimed (per user: ``place_miss``, ``place_err``): the ring is carried and lowered beside the
peg, and MJX decides whether it slides on, hangs on the top or falls beside it. After each
put-down the hand waits for the ring to rest and checks the board (``placed``: the peg through
the ring's hole); a ring that is not where it should be is taken and placed again (reach
<ring>, grasp <ring>, release <peg>), after any handover the other hand is making to this
one. Grasp points are on the rim in the ring's own plane, so tilted rings are grasped where
they are.

One hand at a time, as novices work (``sims.users``: ``parallel``, ``anticipate``, from the
population level ``sim.bimanual``): a free hand takes up work of its own while the other
hand works only when the draw made as it became free allows it, and pre-positions (``PRE``)
only with the user's ``anticipate``; otherwise it waits, idle (labelled null) and resting at
home. Handovers always overlap: the receiver sets off as the giver lifts the ring.
``sim.bimanual = 1`` gives every free hand work at once (the fully two-handed operator).
Between pieces of work the operator pauses to plan (``think_s`` times the user's factor for
the phase) and now and then looks at the board for longer (``look_p``, ``look_s``): the
pauses, the per-user pace, the board (distances, handovers, relays) and the misses and
retries make a phase's share of the episode vary between episodes, so that elapsed time
alone does not tell the phase.

Human-like motion: speed per hand (dominant hand faster; the users' spread of
speed and reaction time narrowed by ``PACE_SPREAD``, SPARTAN only), faster over long
distances (movement time grows with the log of the distance, as in Fitts'
law), slow-down near goals (not below ``NEAR_FLOOR`` of the speed, so that
the pull beats the tremor), bowed paths (a lateral component that vanishes at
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

from sims import board_state as B
from sims import layout as L
from sims import rotations as R
from sims.env import EnvState
from sims.operator_choice import (
    PEG_DROP_Z,
    SLOT_DROP_Z,
    choose_work,
    encircles,
    placed,
    side_of,
    slot_xy,
)
from sims.operator_modes import (
    _CHAINED,
    _ENDING,
    _GRIP,
    CARRY,
    CLOSE,
    DESCEND,
    GIVE_BACK,
    GIVE_GO,
    GIVE_OPEN,
    GIVE_WAIT,
    IDLE,
    LIFT,
    LOWER,
    MISS,
    MODES,
    N_MODES,
    OPEN,
    PRE,
    REACH,
    RECV_CLOSE,
    RECV_GO,
    RECV_HOLD,
    RECV_IN,
    RETREAT,
    OperatorState,
    init_operator,
    labels_of,
)
from sims.operator_modes import _LABEL as _LABEL  # re-exported (tests read the label table here)
from sims.operator_motion import (
    FITTS_D,
    HOVER_DZ,
    MISS_OFFSET,
    TOL_COARSE,
    TOL_FINE,
    grasp_point,
    move_velocity,
)
from sims.users import UserParams, compress_pace

# Older names (tests and the SARAS operators used them from here).
_grasp_point, _move, _choose_work, _side, _slot_xy = (
    grasp_point,
    move_velocity,
    choose_work,
    side_of,
    slot_xy,
)

__all__ = [
    "CARRY_Z",
    "FITTS_D",
    "HOVER_DZ",
    "MISS_OFFSET",
    "MODES",
    "NEAR_FLOOR",
    "NEAR_SPEED",
    "HANDOFF_S",
    "PACE_SPREAD",
    "TRANSPORT_SPEED",
    "N_MODES",
    "OperatorState",
    "PEG_DROP_Z",
    "SLOT_DROP_Z",
    "TOL_COARSE",
    "TOL_FINE",
    "TOL_RECV",
    "RECV_STANDOFF",
    "PLACE_MISS_MAX",
    "choose_work",
    "encircles",
    "grasp_point",
    "init_operator",
    "labels_of",
    "move_velocity",
    "operator_step",
    "placed",
] + [m.upper() for m in MODES]

CARRY_Z = 0.048  # ring centre height while carrying (clears the pegs)
LIFT_SLACK = 0.007  # the lift ends this far below CARRY_Z (ring centre 1 cm above a peg top)
# The receiver closes on a ring that the giver's tremor keeps moving: chasing it to within
# TOL_FINE took up to 7 s; the env grasps within 3.5 mm (``grasp_tol``).
TOL_RECV = 0.0024
# The receiver waits this far outside the rim for the giver (then closes in: recv_in).
RECV_STANDOFF = 0.015
NEAR_SPEED = 0.85  # speed close to a goal, fraction of the user's speed (far: faster, _move)
# Slowest approach at a goal, fraction of that speed (the SARAS operators: 0.25). The tremor
# (AR(1), up to 2.5 mm/s) is as fast as a 0.25 approach of a slow user: homing in on a 1.6 mm
# tolerance became a random chase (descend p95 3.9 s against 1.8 s without tremor for
# user 2 of seed 0, simulated); at 0.4 the pull dominates (2.5 s).
NEAR_FLOOR = 0.4
# Own reach and carry moves, fraction of the hand's speed: the long free-space moves, sped up
# so that one hand at a time still completes the task in about six minutes while the
# shortest actions (releases, missed grasps) keep their length.
TRANSPORT_SPEED = 1.0
# SPARTAN-only pace (``sims.users`` is shared with the SARAS task): reaction delays are this
# times the user's; with NEAR_SPEED it sets the default episodes to about 5-6 minutes.
REACT_SCALE = 1.0
REACT_SHAPE = 4.0  # gamma shape of reaction delays (exponential = 1: too long a tail)
WAIT_MAX_S = 2.0  # longest single pause (a reaction delay or a hesitation)
CHAIN_REACT = 0.3  # delay between sub-movements of one action, fraction of a reaction time
# The giver lets go this long after it would react to the receiver's closing: it feels the
# receiver take the ring first. Receiver grasps of quick users took under 1.5 s without it
# (7 of 34 segments under 1.5 s in 4 default episodes).
HANDOFF_S = 0.5
# SPARTAN-only spread of pace (``sims.users.compress_pace``): each user's speed and reaction
# time keep this fraction of their log-distance from the population's midpoint. With the
# full spread the slowest users' actions ran past 6 s (user 2 of seed 0: 18 of the 27
# segments over 6 s in 4 episodes) while the quickest finished in under 4 minutes.
PACE_SPREAD = 0.85
# A hand that missed its grasp opens and backs off this far up before trying again (a
# receiver, whose ring the giver still holds: less); the shortest labelled actions were
# these (50 of 78 under 1.8 s with 2 cm and 1 cm).
MISS_UP, MISS_UP_RECV = 0.03, 0.015
RETREAT_UP = 0.02  # the withdrawal after a release rises this far
# SPARTAN-only scale of each user's ``grasp_fail`` (``sims.users`` is shared with the SARAS
# task): with one hand at a time every miss lengthens the episode.
GRASP_FAIL_SCALE = 0.6
# Tremor of a hand resting idle, fraction of the user's (it rests, not holding a pose).
REST_TREMOR = 0.3
# Misaimed releases (``UserParams.place_miss``, ``place_err``): at most this many in a row
# for one ring (then the hand takes more care and the release is aimed right).
PLACE_MISS_MAX = 2
# The lateral error of a misaimed release lies mostly along the view (depth, y): its x part
# is shrunk by this factor before the error is scaled to its size.
PLACE_DEPTH_X = 0.6


# ----------------------------------------------------------------- one arm
def _arm_update(arm, user: UserParams, op: OperatorState, env: EnvState, phase, key, ctrl_dt):
    """Advances arm ``arm``'s state machine one tick; returns (op, velocity (4,), grip)."""
    k_react, k_hes, k_hlen, k_trem, k_bow, k_miss, k_aim = jax.random.split(key, 7)
    # Keys of the placement draws from a separate fold, so the seven above stay as they are.
    k_pmiss, k_pang, k_psize = jax.random.split(jax.random.fold_in(key, 7), 3)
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
    gp = grasp_point(arm, rpos, op.miss[arm], normal)
    above = lambda p, dz: p + jnp.array([0.0, 0.0, dz])
    exch = jnp.asarray(L.EXCHANGE_POINT)
    dest = op.dest[arm]
    # A misaimed release is aimed beside the peg from the carry on (the hand believes it is
    # over the peg): ``place_off`` is zero otherwise.
    aim = dest + op.place_off[arm]
    carry_goal = jnp.append(aim[:2], CARRY_Z) - off
    recv_gp = gp
    # Until the giver is at the exchange point the receiver heads for where the ring will be
    # (the giver brings the ring's centre to EXCHANGE_POINT), not after the moving ring.
    at_exch = op.mode[other] == GIVE_WAIT
    ring_c = jnp.where(at_exch, rpos, exch)
    side_gp = jnp.where(at_exch, recv_gp, grasp_point(arm, exch, False))
    out = side_gp[:2] - ring_c[:2]
    standoff = side_gp + RECV_STANDOFF * jnp.append(
        out / jnp.maximum(jnp.linalg.norm(out), 1e-6), 0.0
    )
    home = jnp.asarray(L.TIP_HOME)[arm]
    goals = jnp.stack(
        [
            home,  # IDLE
            above(gp, HOVER_DZ),  # REACH
            gp,  # DESCEND
            gp,  # CLOSE
            jnp.append(tip[:2], CARRY_Z),  # LIFT (ring rises with tip)
            carry_goal,  # CARRY
            aim - off,  # LOWER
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
    # The env stops the tips at the workspace box, so a goal outside it (the grasp point of a
    # ring tilted on the board can lie below the box's floor) is never reached: aim for the
    # nearest point inside instead (the jaws close there; a grasp that misses is retried).
    goal = jnp.clip(goals[mode], jnp.asarray(L.WORKSPACE_LO), jnp.asarray(L.WORKSPACE_HI))
    fine = jnp.isin(mode, jnp.array([DESCEND, LOWER]))
    idle_speed = jnp.where(mode == IDLE, 0.4, 1.0)
    # Own free-space transports (reach a ring, carry it) go at TRANSPORT_SPEED: they were the
    # short actions (p95 4.5 s against 6-8 s for grasps and handovers in 4 default episodes).
    idle_speed = jnp.where(jnp.isin(mode, jnp.array([REACH, CARRY])), TRANSPORT_SPEED, idle_speed)
    v, dist = move_velocity(
        tip,
        goal,
        speed * idle_speed,
        op.bow[arm],
        user.curvature,
        fitts_d=FITTS_D,
        floor=NEAR_FLOOR,
    )
    tol = jnp.where(fine, TOL_FINE, jnp.where(mode == RECV_IN, TOL_RECV, TOL_COARSE))
    reached = dist < tol
    # A hand does not overshoot a goal it has not reached: a tick's step is at most the
    # distance left. At the default pace the step near a goal (under 1 mm) is shorter than
    # every tolerance, so this never binds there; a quick operator (``speed_scale`` 4: over
    # 2 mm a tick at the slow-down floor) would otherwise oscillate around a 1.6 mm goal.
    step = jnp.linalg.norm(v) * ctrl_dt
    v = jnp.where(~reached & (step > dist), v * dist / jnp.maximum(step, 1e-12), v)
    grip = env.grip[arm]

    # --- transitions
    route = (user.reach_across, user.relay)
    choice_ring, choice_loc, choice_dest, give = choose_work(arm, op, env, phase, ring_loc, *route)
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
    # One hand at a time (``sims.users``: ``parallel``): a free hand takes up work of its own
    # while the other hand works only if this free spell's draw allows it, and only once the
    # operator's planning pause is over. A hand hovering over its next ring (PRE) takes it
    # as soon as the board is ready: it was waiting for that moment.
    other_works = ~jnp.isin(op.mode[other], jnp.array([IDLE, PRE]))
    turn_ok = ~other_works | (op.par_u[arm] < user.parallel)
    may_start = (mode == PRE) | (turn_ok & (op.think <= 0))
    start_work = free & ~start_recv & ~reserved & (choice_ring >= 0) & may_start
    # Pre-positioning: a hand with nothing left to do in this phase, while the other hand puts
    # its last ring down, moves over the ring it will take next (reach <ring>) and waits there
    # for the board to reach the configuration; a ring it will hand over, one still to be
    # moved in this phase or one on the other hand's destination does not qualify.
    pre_ring, pre_loc, pre_dest, pre_give = choose_work(arm, op, env, phase + 1, ring_loc, *route)
    wp = jnp.minimum(phase + 1, 5)
    pr = jnp.maximum(pre_ring, 0)
    other_busy = op.mode[other] != IDLE
    # "Last": every ring but the one the other hand is putting down is in place for this
    # phase (else the other hand takes up new work at once and the hover lasted under 1.5 s:
    # 7 of 34 segments under 1.5 s in 4 default episodes).
    settled_next = B.settled(pos, ring_loc, wp)
    last = ~jnp.any(~settled_next & (jnp.arange(4) != op.ring[other]))
    pre_ok = (
        (pre_ring >= 0)
        & ~pre_give
        & last
        & settled_next[pr]
        & ~(other_busy & (ring_loc[pr] == op.dest_loc[other]))
        & jnp.isin(op.mode[other], jnp.asarray(_ENDING))
        & (op.pre_u[arm] < user.anticipate)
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
    # After putting a ring down and withdrawing, the hand looks: once the ring is at rest, is
    # it where it was meant to go (read from the simulated state: a peg through its hole, see
    # ``placed``)? If not, and it can be taken, the hand goes back for it (reach <ring>,
    # grasp <ring>, release <dest>: the ordinary labels) and places it again.
    r = jnp.maximum(ring, 0)
    ring_rest = B.ring_speeds(env.data.qvel)[r] < 0.02
    ok_placed = placed(env, ring, op.dest_loc[arm], ring_loc)
    retry = ring_rest & ~ok_placed & B.on_top(pos)[r] & ~jnp.any(env.held == ring)
    # ... unless the other hand is bringing this one a ring: it takes that first (the missed
    # ring waits on the board for whichever hand is free). Retrying first kept givers at the
    # exchange point for 12-31 s (6 of the 28 segments over 6 s in the first 4-episode run).
    handover_due = op.give[other] & jnp.isin(
        op.mode[other], jnp.array([REACH, DESCEND, CLOSE, MISS, LIFT, GIVE_GO, GIVE_WAIT])
    )
    retry = retry & ~handover_due
    look_done = ok_placed | ring_rest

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
            (mode == RETREAT) & reached & retry,
            (mode == RETREAT) & reached & look_done,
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
            REACH,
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
    up = jnp.where(nxt == MISS, jnp.where(other_holds, MISS_UP_RECV, MISS_UP), RETREAT_UP)
    anchor = jnp.select(
        [changed & jnp.isin(nxt, jnp.array([RETREAT, MISS])), changed & (nxt == GIVE_BACK)],
        [tip + jnp.append(jnp.zeros(2), up), tip + back + jnp.array([0.0, 0.0, 0.01])],
        jnp.where(changed & (nxt == GIVE_WAIT), tip, op.anchor[arm]),
    )
    # Grasp attempts: a fresh miss draw whenever an approach starts; no more than two in a row.
    new_attempt = changed & (jnp.isin(nxt, jnp.array([REACH, RECV_GO])) | (mode == MISS))
    misses = jnp.where(changed & (nxt == MISS), op.misses[arm] + 1, op.misses[arm])
    misses = jnp.where(changed & jnp.isin(nxt, jnp.array([LIFT, RECV_HOLD])), 0, misses)
    draw = (jax.random.uniform(k_miss) < GRASP_FAIL_SCALE * user.grasp_fail) & (misses < 2)
    miss = jnp.where(new_attempt, draw, op.miss[arm])
    # Releases: a misaimed one (over a peg only: a slot is wide) with the user's probability,
    # no more than PLACE_MISS_MAX in a row for one ring; the error is drawn when the carry
    # starts (the hand aims for where it believes the peg is).
    retrying = changed & (mode == RETREAT) & (nxt == REACH)
    p_misses = jnp.where(start_recv | start_work | start_pre, 0, op.place_misses[arm])
    p_misses = p_misses + retrying.astype(jnp.int32)
    p_draw = (jax.random.uniform(k_pmiss) < user.place_miss) & (p_misses < PLACE_MISS_MAX)
    p_draw = p_draw & (op.dest_loc[arm] < 8)
    ang = jax.random.uniform(k_pang, maxval=2 * jnp.pi)
    p_dir = jnp.array([PLACE_DEPTH_X * jnp.cos(ang), jnp.sin(ang), 0.0])
    p_err = user.place_err * jax.random.uniform(k_psize, minval=0.8, maxval=1.25)
    p_off = jnp.where(p_draw, p_err * p_dir / jnp.linalg.norm(p_dir), jnp.zeros(3))
    place_off = jnp.where(changed & (nxt == CARRY), p_off, op.place_off[arm])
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
    # A receiver waiting at the stand-off has watched the giver come: it closes in at once.
    chained = chained | ((mode == RECV_GO) & (nxt == RECV_IN))
    react = jnp.where(chained, CHAIN_REACT * react, react)
    react = react + jnp.where((mode == GIVE_WAIT) & (nxt == GIVE_OPEN), HANDOFF_S / ctrl_dt, 0.0)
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
    # Nothing happens while waiting but the tremor (and the jaws keep their command). A
    # hand resting idle trembles less (REST_TREMOR): it is not holding a pose in the air.
    tremor_v = jnp.where(mode == IDLE, REST_TREMOR, 1.0) * tremor
    v = jnp.where(op.wait[arm] > 0, jnp.zeros(3), v) + tremor_v
    grip_cmd = jnp.asarray(_GRIP)[mode]
    nxt = jnp.where(op.wait[arm] > 0, mode, nxt)
    keep = op.wait[arm] > 0
    # A hand that becomes free draws afresh whether it may overlap the other and whether it
    # will pre-position, and the operator pauses before the next piece of work: a planning
    # pause (gamma, shape 4, mean ``think_s``) and, with the user's ``look_p``, a long look at
    # the board (gamma, shape 2, mean ``look_s``), both times the user's factor for the phase.
    k_par, k_pre, k_think, k_look, k_llen = jax.random.split(jax.random.fold_in(key, 8), 5)
    became_free = ~keep & changed & (nxt == IDLE) & (mode != PRE)
    par_u = jnp.where(became_free, jax.random.uniform(k_par), op.par_u[arm])
    pre_u = jnp.where(became_free, jax.random.uniform(k_pre), op.pre_u[arm])
    ph = jnp.clip(phase + 1, 0, 5)  # the phase being worked towards
    think_s = jax.random.gamma(k_think, 4.0) / 4.0 * user.think_s
    look = jax.random.uniform(k_look) < user.look_p
    think_s = think_s + jnp.where(look, jax.random.gamma(k_llen, 2.0) / 2.0 * user.look_s, 0.0)
    think_s = think_s * user.phase_think[ph]
    think = jnp.where(
        became_free, jnp.maximum(op.think, (think_s / ctrl_dt).astype(jnp.int32)), op.think
    )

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
        place_off=op.place_off.at[arm].set(pick(place_off, op.place_off[arm])),
        place_misses=op.place_misses.at[arm].set(pick(p_misses, op.place_misses[arm])),
        par_u=op.par_u.at[arm].set(par_u),
        pre_u=op.pre_u.at[arm].set(pre_u),
        think=think,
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
    user = compress_pace(user, PACE_SPREAD)
    first = user.dominant
    k1, k2 = jax.random.split(key)
    op, v1, g1 = _arm_update(first, user, op, env, phase, k1, ctrl_dt)
    op, v2, g2 = _arm_update(1 - first, user, op, env, phase, k2, ctrl_dt)
    op = op.replace(think=jnp.maximum(op.think - 1, 0))
    vel = jnp.where(first == 0, jnp.stack([v1, v2]), jnp.stack([v2, v1]))
    grip = jnp.where(first == 0, jnp.stack([g1, g2]), jnp.stack([g2, g1]))
    action = jnp.concatenate([vel, grip[:, None]], axis=1)
    return op, action, labels_of(op)
