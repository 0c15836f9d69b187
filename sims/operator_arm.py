"""One SPARTAN arm's motion and what it sees: per-mode goals, speeds and tolerances
(``MODE_SPECS``), the velocity toward the goal, the work on offer to a free hand and the
checks of its jaws and of the ring it put down. Pure and jittable, for one arm; the state
machine that reads these is :mod:`sims.operator_transitions`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sims import board_state as B
from sims import layout as L
from sims import rotations as R
from sims.env import EnvState
from sims.operator_choice import PEG_DROP_Z, choose_work, placed, side_of
from sims.operator_modes import (
    CARRY,
    CLOSE,
    DESCEND,
    ENDING,
    GIVE_BACK,
    GIVE_GO,
    GIVE_OPEN,
    GIVE_WAIT,
    IDLE,
    LIFT,
    LOOK,
    LOWER,
    MISS,
    N_MODES,
    OPEN,
    PRE,
    REACH,
    RECV_CLOSE,
    RECV_GO,
    RECV_HOLD,
    RECV_IN,
    RESTING,
    RETREAT,
    OperatorState,
)
from sims.operator_motion import FITTS_D, HOVER_DZ, TOL_COARSE, TOL_FINE, grasp_point, move_velocity
from sims.operator_params import (
    CARRY_Z,
    LIFT_SLACK,
    NEAR_FLOOR,
    NEAR_SPEED,
    RECV_STANDOFF,
    REST_TREMOR,
    TOL_RECV,
    TRANSPORT_SPEED,
)
from sims.users import UserParams


# ----------------------------------------------------------------- goals and motion
def _above(p, dz):
    return p + jnp.array([0.0, 0.0, dz])


def _recv_standoff(g: dict):
    """Where a receiver waits for the giver, ``RECV_STANDOFF`` outside the rim. Until the
    giver is at the exchange point the receiver heads for where the ring will be (the giver
    brings the ring's centre to EXCHANGE_POINT), not after the moving ring."""
    at_exch = g["other_mode"] == GIVE_WAIT
    ring_c = jnp.where(at_exch, g["rpos"], g["exch"])
    side_gp = jnp.where(at_exch, g["gp"], grasp_point(g["arm"], g["exch"], False))
    out = side_gp[:2] - ring_c[:2]
    return side_gp + RECV_STANDOFF * jnp.append(out / jnp.maximum(jnp.linalg.norm(out), 1e-6), 0.0)


class ModeSpec(NamedTuple):
    """How an arm moves in one mode.

    goal: ``g -> (3,)`` the tip's goal, of the points in :func:`goal_points`.
    speed: fraction of the hand's speed. tol: distance at which the goal counts as reached.
    moving: hesitations may interrupt it. rolls: the jaws turn across the rim.
    tremor: fraction of the user's tremor.
    """

    goal: Callable[[dict], jax.Array]
    speed: float = 1.0
    tol: float = TOL_COARSE
    moving: bool = True
    rolls: bool = False
    tremor: float = 1.0


# Own free-space transports (reach a ring, carry it) go at TRANSPORT_SPEED: they were the
# short actions (p95 4.5 s against 6-8 s for grasps and handovers in the 4-episode runs). A
# hand resting idle trembles less (REST_TREMOR): it is not holding a pose in the air. A
# misaimed release is aimed beside the peg from the carry on (the hand believes it is over
# the peg): ``aim`` is the destination plus ``place_off``, zero otherwise.
MODE_SPECS = {
    IDLE: ModeSpec(lambda g: g["home"], speed=0.4, moving=False, tremor=REST_TREMOR),
    REACH: ModeSpec(lambda g: _above(g["gp"], HOVER_DZ), speed=TRANSPORT_SPEED, rolls=True),
    DESCEND: ModeSpec(lambda g: g["gp"], tol=TOL_FINE, rolls=True),
    CLOSE: ModeSpec(lambda g: g["gp"]),
    LIFT: ModeSpec(lambda g: jnp.append(g["tip"][:2], CARRY_Z)),  # the ring rises with the tip
    CARRY: ModeSpec(lambda g: jnp.append(g["aim"][:2], CARRY_Z) - g["off"], speed=TRANSPORT_SPEED),
    LOWER: ModeSpec(lambda g: g["aim"] - g["off"], tol=TOL_FINE),
    OPEN: ModeSpec(lambda g: g["tip"]),
    RETREAT: ModeSpec(lambda g: g["anchor"]),
    MISS: ModeSpec(lambda g: g["anchor"]),
    GIVE_GO: ModeSpec(lambda g: g["exch"] - g["off"]),
    # Held still where it arrived: the receiver aims at the ring.
    GIVE_WAIT: ModeSpec(lambda g: g["anchor"], moving=False),
    GIVE_OPEN: ModeSpec(lambda g: g["tip"]),
    GIVE_BACK: ModeSpec(lambda g: g["anchor"]),
    RECV_GO: ModeSpec(_recv_standoff, rolls=True),
    RECV_IN: ModeSpec(lambda g: g["gp"], tol=TOL_RECV, rolls=True),
    RECV_CLOSE: ModeSpec(lambda g: g["gp"]),
    RECV_HOLD: ModeSpec(lambda g: g["tip"], moving=False),
    PRE: ModeSpec(lambda g: _above(g["gp"], HOVER_DZ), rolls=True),
    # Looking around: the idle hand moves to a point over or off the board (``anchor``),
    # unhurried, then goes back to rest.
    LOOK: ModeSpec(lambda g: g["anchor"], speed=0.6),
}
assert sorted(MODE_SPECS) == list(range(N_MODES))
_SPEC = [MODE_SPECS[m] for m in range(N_MODES)]
_MODE_SPEED = np.array([s.speed for s in _SPEC], np.float32)
_MODE_TOL = np.array([s.tol for s in _SPEC], np.float32)
MODE_MOVING = np.array([s.moving for s in _SPEC])
_MODE_ROLLS = np.array([s.rolls for s in _SPEC])
MODE_TREMOR = np.array([s.tremor for s in _SPEC], np.float32)


def goal_points(arm, op: OperatorState, env: EnvState) -> dict:
    """The points the modes' goals are made of (see ``MODE_SPECS``)."""
    other, ring = 1 - arm, op.ring[arm]
    tip = env.tip[arm, :3]
    rpos = env.ring_pos[jnp.maximum(ring, 0)]
    normal = R.rotate(env.ring_quat[jnp.maximum(ring, 0)], jnp.array([0.0, 0.0, 1.0]))
    return dict(
        arm=arm,
        tip=tip,
        rpos=rpos,
        off=rpos - tip,  # ring centre minus tip (valid while held)
        gp=grasp_point(arm, rpos, op.miss[arm], normal),
        exch=jnp.asarray(L.EXCHANGE_POINT),
        aim=op.dest[arm] + op.place_off[arm],
        anchor=op.anchor[arm],
        home=jnp.asarray(L.TIP_HOME)[arm],
        other_mode=op.mode[other],
    )


def motion(arm, user: UserParams, op: OperatorState, g: dict, ctrl_dt):
    """The hand's velocity (3,) toward its mode's goal, and whether it has reached it."""
    mode = op.mode[arm]
    goals = jnp.stack([s.goal(g) for s in _SPEC])
    # The env stops the tips at the workspace box, so a goal outside it (the grasp point of a
    # ring tilted on the board can lie below the box's floor) is never reached: aim for the
    # nearest point inside instead (the jaws close there; a grasp that misses is retried).
    goal = jnp.clip(goals[mode], jnp.asarray(L.WORKSPACE_LO), jnp.asarray(L.WORKSPACE_HI))
    speed = NEAR_SPEED * user.speed * jnp.where(arm == user.dominant, 1.0, user.offhand)
    v, dist = move_velocity(
        g["tip"],
        goal,
        speed * jnp.asarray(_MODE_SPEED)[mode],
        op.bow[arm],
        user.curvature,
        fitts_d=FITTS_D,
        floor=NEAR_FLOOR,
    )
    reached = dist < jnp.asarray(_MODE_TOL)[mode]
    # A hand does not overshoot a goal it has not reached: a tick's step is at most the
    # distance left. At the default pace the step near a goal (under 1 mm) is shorter than
    # every tolerance, so this never binds there; a quick operator (``speed_scale`` 4: over
    # 2 mm a tick at the slow-down floor) would otherwise oscillate around a 1.6 mm goal.
    step = jnp.linalg.norm(v) * ctrl_dt
    v = jnp.where(~reached & (step > dist), v * dist / jnp.maximum(step, 1e-12), v)
    return v, reached


def roll_rate(arm, op: OperatorState, env: EnvState, g: dict):
    """Roll: turn the jaws across the rim while approaching a ring, else hold."""
    u = g["gp"][:2] - g["rpos"][:2]
    roll_goal = jnp.arctan2(u[1], u[0]) + 0.5 * jnp.pi
    err = jnp.angle(jnp.exp(1j * (roll_goal - env.tip[arm, 3])))
    return jnp.where(jnp.asarray(_MODE_ROLLS)[op.mode[arm]], 1.5 * err, 0.0)


# ----------------------------------------------------------------- work on offer and checks
def take_work(arm, user: UserParams, op: OperatorState, env: EnvState, phase, ring_loc) -> dict:
    """Whether a free hand starts receiving a handover or its own work on this tick."""
    other = 1 - arm
    mode, om = op.mode[arm], op.mode[other]
    route = (user.reach_across, user.relay)
    choice_ring, choice_loc, choice_dest, give = choose_work(arm, op, env, phase, ring_loc, *route)
    # The receiver sets off once the giver has the ring up, so both reach the exchange
    # point at about the same time (setting off when the giver starts to descend made the
    # receiver wait 5-20 s at the exchange through the giver's slow or missed grasps);
    # while the giver is still picking the ring up, the receiving hand is promised to it
    # and starts no work of its own.
    other_giving = jnp.isin(om, jnp.array([GIVE_GO, GIVE_WAIT])) | ((om == LIFT) & op.give[other])
    reserved = op.give[other] & jnp.isin(om, jnp.array([REACH, DESCEND, CLOSE, MISS]))
    recv_taken = jnp.isin(mode, jnp.arange(RECV_GO, RECV_HOLD + 1))
    free = (mode == IDLE) | (mode == PRE) | (mode == LOOK)
    start_recv = free & other_giving & ~recv_taken
    # One hand at a time (``sims.users``: ``parallel``): a free hand takes up work of its own
    # while the other hand works only if this free spell's draw allows it, and only once the
    # operator's planning pause is over. A hand hovering over its next ring (PRE) takes it
    # as soon as the board is ready: it was waiting for that moment.
    other_works = ~jnp.isin(om, jnp.array([IDLE, PRE, LOOK]))
    turn_ok = ~other_works | (op.par_u[arm] < user.parallel)
    may_start = (mode == PRE) | (turn_ok & (op.think <= 0))
    start_work = free & ~start_recv & ~reserved & (choice_ring >= 0) & may_start
    return dict(
        other_giving=other_giving,
        reserved=reserved,
        start_recv=start_recv,
        start_work=start_work,
        ring=choice_ring,
        loc=choice_loc,
        dest=choice_dest,
        give=give,
    )


def pre_position(arm, user, op: OperatorState, env: EnvState, phase, ring_loc, work) -> dict:
    """Whether an idle hand moves over its ring of the next phase (or a hovering one stands
    down). A hand with nothing left to do in this phase, while the other hand puts its last
    ring down, moves over the ring it will take next (reach <ring>) and waits there for the
    board to reach the configuration; a ring it will hand over, one still to be moved in
    this phase or one on the other hand's destination does not qualify."""
    other = 1 - arm
    mode, ring, om = op.mode[arm], op.ring[arm], op.mode[other]
    pos = env.ring_pos
    route = (user.reach_across, user.relay)
    pre_ring, pre_loc, pre_dest, pre_give = choose_work(arm, op, env, phase + 1, ring_loc, *route)
    pr = jnp.maximum(pre_ring, 0)
    other_busy = ~jnp.isin(om, jnp.asarray(RESTING))
    # "Last": every ring but the one the other hand is putting down is in place for this
    # phase (else the other hand takes up new work at once and the hover lasted under 1.5 s:
    # 7 of the 34 segments under 1.5 s in the 4-episode runs).
    settled_next = B.settled(pos, ring_loc, jnp.minimum(phase + 1, 5))
    last = ~jnp.any(~settled_next & (jnp.arange(4) != op.ring[other]))
    pre_ok = (
        (pre_ring >= 0)
        & ~pre_give
        & last
        & settled_next[pr]
        & ~(other_busy & (ring_loc[pr] == op.dest_loc[other]))
        & jnp.isin(om, jnp.asarray(ENDING))
        & (op.pre_u[arm] < user.anticipate)
    )
    idle_free = (mode == IDLE) & ~work["start_recv"] & ~work["reserved"] & (work["ring"] < 0)
    # The ring hovered over was taken, moved or covered, or the other hand took up new work
    # (a ring fell, say) and the phase will not end soon: stand down.
    pre_lost = (mode == PRE) & (
        ~jnp.isin(om, jnp.append(jnp.asarray(ENDING), PRE))
        | jnp.any(env.held == ring)
        | ((op.ring[other] == ring) & other_busy)
        | ~B.on_top(pos)[jnp.maximum(ring, 0)]
        | (ring_loc[jnp.maximum(ring, 0)] == B.LOC_AIR)
    )
    return dict(start=idle_free & pre_ok, lost=pre_lost, ring=pre_ring, loc=pre_loc, dest=pre_dest)


def checks(arm, op: OperatorState, env: EnvState, ring_loc, g: dict) -> dict:
    """What the hand feels and sees: its jaws, the ring in them, and the ring it put down."""
    other, ring = 1 - arm, op.ring[arm]
    grip = env.grip[arm]
    r = jnp.maximum(ring, 0)
    # After putting a ring down and withdrawing, the hand looks: once the ring is at rest, is
    # it where it was meant to go (read from the simulated state: a peg through its hole, see
    # ``placed``)? If not, and it can be taken, the hand goes back for it (reach <ring>,
    # grasp <ring>, release <dest>: the ordinary labels) and places it again...
    ring_rest = B.ring_speeds(env.data.qvel)[r] < 0.02
    ok_placed = placed(env, ring, op.dest_loc[arm], ring_loc)
    retry = ring_rest & ~ok_placed & B.on_top(env.ring_pos)[r] & ~jnp.any(env.held == ring)
    # ... unless the other hand is bringing this one a ring: it takes that first (the missed
    # ring waits on the board for whichever hand is free). Retrying first kept givers at the
    # exchange point for 12-31 s (6 of the 28 segments over 6 s in the first 4-episode run).
    handover_due = op.give[other] & jnp.isin(
        op.mode[other], jnp.array([REACH, DESCEND, CLOSE, MISS, LIFT, GIVE_GO, GIVE_WAIT])
    )
    # The ring a reach heading for the wrong one means (a novice habit): still free to take?
    alt = jnp.maximum(op.alt_ring[arm], 0)
    alt_free = (
        B.on_top(env.ring_pos)[alt]
        & ~jnp.any(env.held == alt)
        & ~((op.ring[other] == alt) & ~jnp.isin(op.mode[other], jnp.asarray(RESTING)))
        & (B.ring_speeds(env.data.qvel)[alt] < 0.02)
    )
    return dict(
        alt_free=alt_free,
        closed=grip < 0.08,
        opened=grip > 0.92,
        has_ring=env.held[arm] == ring,
        other_holds=env.held[other] == ring,
        # The lift flows into the carry once the ring is well clear of the pegs (the carry
        # finishes the climb), instead of homing in on the carry height.
        lifted=g["tip"][2] >= CARRY_Z - LIFT_SLACK - g["off"][2],
        retry=retry & ~handover_due,
        look_done=ok_placed | ring_rest,
    )


# ----------------------------------------------------------------- novice habits
# Where a hand looking around goes (``LOOK``), at a height clear of the pegs and stacked
# rings: off the board beside its half (reach <outside>), x in LOOK_OFF_X from the middle;
# over the centre strip of its half (reach <inside>), x in LOOK_CENTRE_X, y within the strip;
# or over one of its half's pegs (reach <that peg>); even odds.
LOOK_OFF_X = (0.105, 0.13)
LOOK_OFF_Y = 0.045
LOOK_CENTRE_X = (0.01, 0.04)
LOOK_Z = (0.038, 0.052)
_LEFT_PEGS = np.flatnonzero(L.PEG_XY[:, 0] < 0)
_RIGHT_PEGS = np.flatnonzero(L.PEG_XY[:, 0] > 0)
assert len(_LEFT_PEGS) == len(_RIGHT_PEGS) == 4


def look_point(arm, u):
    """The point and location (``B.LOC_OUTSIDE``, ``B.LOC_CENTRE`` or a peg) a look around
    goes to, from five uniform draws ``u`` (5,): where (thirds), x, y, z, which peg."""
    sign = jnp.where(arm == 0, -1.0, 1.0)
    off, centre = u[0] < 1 / 3, (u[0] >= 1 / 3) & (u[0] < 2 / 3)
    z = LOOK_Z[0] + (LOOK_Z[1] - LOOK_Z[0]) * u[3]
    off_xy = jnp.array(
        [
            sign * (LOOK_OFF_X[0] + (LOOK_OFF_X[1] - LOOK_OFF_X[0]) * u[1]),
            LOOK_OFF_Y * (2 * u[2] - 1),
        ]
    )
    cx = sign * (LOOK_CENTRE_X[0] + (LOOK_CENTRE_X[1] - LOOK_CENTRE_X[0]) * u[1])
    centre_xy = jnp.array([cx, 0.8 * L.CENTRE_HALF[1] * (2 * u[2] - 1)])
    pegs = jnp.where(arm == 0, jnp.asarray(_LEFT_PEGS), jnp.asarray(_RIGHT_PEGS))
    peg = pegs[jnp.minimum((u[4] * len(_LEFT_PEGS)).astype(jnp.int32), len(_LEFT_PEGS) - 1)]
    xy = jnp.where(off, off_xy, jnp.where(centre, centre_xy, jnp.asarray(L.PEG_XY)[peg]))
    loc = jnp.where(off, B.LOC_OUTSIDE, jnp.where(centre, B.LOC_CENTRE, peg))
    return jnp.append(xy, z), loc.astype(jnp.int32)


def habit_targets(arm, op: OperatorState, env: EnvState, phase, ring_loc, work, ring_u, peg_u):
    """The wrong ring and the wrong peg a novice habit would head for on this tick.

    decoy: a ring other than the one on offer (``work["ring"]``) that is on top of its stack,
    at rest and not held or claimed by the other hand, by the random priorities ``ring_u``
    (4,); decoy_ok: there is one. wrong_peg: a peg on this hand's half that the phase being
    worked towards does not use (capacity 0) and that is not the arm's current destination,
    by the priorities ``peg_u`` (8,), and wrong_point its ring-centre drop point; real_dest:
    the arm's destination is one of the phase's (not a relay peg or the air).
    """
    wp = jnp.minimum(phase + 1, 5)
    other = 1 - arm
    rings = jnp.arange(4)
    claimed = (op.ring[other] == rings) & ~jnp.isin(op.mode[other], jnp.asarray(RESTING))
    held = jnp.any(env.held[:, None] == rings[None], axis=0)
    still = B.ring_speeds(env.data.qvel) < 0.02
    ok = B.on_top(env.ring_pos) & ~held & ~claimed & still & (rings != work["ring"])
    ok = ok & (ring_loc != B.LOC_AIR)
    decoy = jnp.argmin(jnp.where(ok, ring_u, jnp.inf)).astype(jnp.int32)
    cap = jnp.asarray(B.CAPACITY)[wp]
    my_side = jnp.where(arm == 0, -1, 1)
    pegs = jnp.arange(B.N_PEGS)
    peg_ok = (cap[: B.N_PEGS] == 0) & (side_of(jnp.asarray(L.PEG_XY)[:, 0]) == my_side)
    peg_ok = peg_ok & (pegs != op.dest_loc[arm])
    wrong = jnp.argmin(jnp.where(peg_ok, peg_u, jnp.inf)).astype(jnp.int32)
    point = jnp.append(jnp.asarray(L.PEG_XY)[wrong], PEG_DROP_Z)
    return dict(
        decoy=decoy,
        decoy_ok=jnp.any(ok),
        wrong_peg=wrong,
        wrong_point=point,
        wrong_ok=jnp.any(peg_ok),
        real_dest=cap[op.dest_loc[arm]] > 0,
    )
