"""The SPARTAN arm's state machine as a table of named transitions (``TRANSITIONS``).

Each :class:`sims.operator_table.Transition` names the modes it leaves, its condition, the
mode it enters and its effect on the arm's record (``record_of``); conditions and effects
read the tick's :class:`Tick` (what the arm sees, :mod:`sims.operator_arm`, and its random
draws, :class:`Draws`). :func:`sims.operators.operator_step` runs it.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sims.operator_modes import (
    CARRY,
    CLOSE,
    DESCEND,
    GIVE_BACK,
    GIVE_GO,
    GIVE_OPEN,
    GIVE_WAIT,
    IDLE,
    LIFT,
    LOOK,
    LOWER,
    MISS,
    OPEN,
    PRE,
    Q_ABORT,
    Q_NONE,
    Q_RETARGET,
    Q_WRONG_PEG,
    REACH,
    RECV_CLOSE,
    RECV_GO,
    RECV_HOLD,
    RECV_IN,
    RETREAT,
    OperatorState,
)
from sims.operator_params import HANDOFF_S, MISS_UP, MISS_UP_RECV, RETREAT_UP
from sims.operator_table import Transition
from sims.users import UserParams


# ----------------------------------------------------------------- what a tick reads
class Draws(NamedTuple):
    """One tick's random draws for one arm (each from its own key; used where it applies)."""

    miss: jax.Array  # the next grasp attempt misses (at most two in a row)
    place_off: jax.Array  # (3,) lateral error of the next release (zero unless misaimed)
    react: jax.Array  # reaction delay, ticks (float)
    hes: jax.Array  # a hesitation starts
    hes_len: jax.Array  # its length, ticks (float)
    bow: jax.Array  # (3,) lateral direction of the next sub-movement
    tremor: jax.Array  # (3,) the AR(1) tremor after this tick
    par_u: jax.Array  # the next free spell's draws (``OperatorState.par_u``, ``pre_u``)
    pre_u: jax.Array
    think_s: jax.Array  # the planning pause (and look) before the next piece of work, s
    # Novice habits (``sims.users``: their chances; all false or unused at ``novice`` 0):
    regrasp: jax.Array  # a grasp that caught its ring lets go and grasps again
    reach_u: jax.Array  # uniform: a new reach is broken off or heads for the wrong ring
    carry_u: jax.Array  # uniform: a new carry heads for a wrong peg or ends on one
    habit_t: jax.Array  # int32 ticks of moving before a reach or carry turns (ABORT_AFTER_S)
    look: jax.Array  # a hand at rest beside a resting hand starts looking around
    look_point: jax.Array  # (3,) where it goes
    look_loc: jax.Array  # int32 its location (over the board: centre; off it: outside)


@dataclasses.dataclass(frozen=True)
class Tick:
    """What one arm's transitions read on one tick (scalars unless noted).

    arm, other: the arm and the other one. mode, ring: the arm's mode and ring (-1 none).
    tip, home: (3,) its tip and home. give: its ring goes to the other arm. other_mode,
    other_ring: the other arm's. reached: the mode's goal is reached. work: the work on
    offer (:func:`sims.operator_arm.take_work`, with ``pre``:
    :func:`sims.operator_arm.pre_position`). checks: of the jaws and the board
    (:func:`sims.operator_arm.checks`). draws: the tick's random draws. op: the operator
    before the tick. ctrl_dt: the control period, s. user: the user as the tick reads them
    (the chances of the novice habits).
    """

    arm: jax.Array
    other: jax.Array
    mode: jax.Array
    ring: jax.Array
    tip: jax.Array
    home: jax.Array
    give: jax.Array
    other_mode: jax.Array
    other_ring: jax.Array
    reached: jax.Array
    work: dict
    checks: dict
    draws: Draws
    op: OperatorState
    ctrl_dt: float
    user: UserParams


# ----------------------------------------------------------------- one arm: transitions
# Effects of the transitions (the fields of the arm's record they set, see ``record_of``).
def _takes_handover(t: Tick) -> dict:
    o = t.other
    return dict(
        ring=t.other_ring,
        dest_loc=t.op.dest_loc[o],
        dest=t.op.dest[o],
        give=False,
        place_misses=0,
        miss=t.draws.miss,
        regrasped=False,
    )


def _takes_work(t: Tick) -> dict:
    w, d, u = t.work, t.draws, t.user
    # From hovering over a ring to taking it: the hand was waiting for this moment.
    chained = (t.mode == PRE) & (w["ring"] == t.ring)
    # Novice habits of a new reach (not one from hovering over the ring): broken off part
    # way, or set off for another ring first (the decoy of ``habit_targets``).
    h = w["habit"]
    abort = ~chained & (d.reach_u < u.abort_p)
    decoy = ~chained & ~abort & (d.reach_u < u.abort_p + u.retarget_p) & h["decoy_ok"]
    quirk = jnp.where(abort, Q_ABORT, jnp.where(decoy, Q_RETARGET, Q_NONE))
    return dict(
        ring=jnp.where(decoy, h["decoy"], w["ring"]),
        dest_loc=w["loc"],
        dest=w["dest"],
        give=w["give"],
        place_misses=0,
        miss=t.draws.miss,
        chained=chained,
        quirk=quirk,
        quirk_t=d.habit_t,
        alt_ring=w["ring"],
        regrasped=False,
    )


def _breaks_off(t: Tick) -> dict:
    # Back to rest, and a planning pause before the next piece of work.
    return dict(quirk=Q_NONE, freed=True)


def _turns_to_the_ring(t: Tick) -> dict:
    return dict(ring=t.op.alt_ring[t.arm], quirk=Q_NONE, miss=t.draws.miss)


def _turns_to_the_destination(t: Tick) -> dict:
    a = t.arm
    return dict(dest=t.op.alt_dest[a], dest_loc=t.op.alt_loc[a], quirk=Q_NONE)


def _regrasps(t: Tick) -> dict:
    # Not happy with the grip: it opens and backs off up as after a miss, not counted as one.
    return dict(anchor=t.tip + jnp.append(jnp.zeros(2), MISS_UP), regrasped=True)


def _looks_around(t: Tick) -> dict:
    return dict(anchor=t.draws.look_point, dest_loc=t.draws.look_loc)


def _pre_positions(t: Tick) -> dict:
    p = t.work["pre"]
    return dict(ring=p["ring"], dest_loc=p["loc"], dest=p["dest"], give=False, place_misses=0)


def _missed(t: Tick) -> dict:
    # The hand opens and backs off up; a receiver (the giver still holds the ring) 1 cm, not 2.
    up = jnp.where(t.checks["other_holds"], MISS_UP_RECV, MISS_UP)
    return dict(anchor=t.tip + jnp.append(jnp.zeros(2), up), misses=t.op.misses[t.arm] + 1)


def _grasped(t: Tick) -> dict:
    return dict(misses=0)


def _tries_again(t: Tick) -> dict:
    return dict(miss=t.draws.miss)  # a fresh miss draw for the new attempt


def _carries(t: Tick) -> dict:
    # The release's aim error, drawn as the carry starts; and the novice habits of a carry to
    # a destination of the phase: it sets off for a wrong peg of this half and turns to the
    # destination (``Q_WRONG_PEG``), or ends on the wrong peg (the ring is moved again later).
    d, u, h, a = t.draws, t.user, t.work["habit"], t.arm
    can = h["wrong_ok"] & h["real_dest"]
    wrong_way = can & (d.carry_u < u.wrong_peg_p)
    misplace = can & ~wrong_way & (d.carry_u < u.wrong_peg_p + u.misplace_p)
    wrong = wrong_way | misplace
    return dict(
        place_off=jnp.where(misplace, jnp.zeros(3), d.place_off),
        dest=jnp.where(wrong, h["wrong_point"], t.op.dest[a]),
        dest_loc=jnp.where(wrong, h["wrong_peg"], t.op.dest_loc[a]),
        alt_dest=t.op.dest[a],
        alt_loc=t.op.dest_loc[a],
        quirk=jnp.where(wrong_way, Q_WRONG_PEG, Q_NONE),
        quirk_t=d.habit_t,
    )


def _withdraws(t: Tick) -> dict:
    return dict(anchor=t.tip + jnp.append(jnp.zeros(2), RETREAT_UP))


def _retries_placing(t: Tick) -> dict:
    return dict(miss=t.draws.miss, place_misses=t.op.place_misses[t.arm] + 1)


def _holds_still(t: Tick) -> dict:
    return dict(anchor=t.tip)  # the giver keeps the ring still for the receiver


def _lets_go(t: Tick) -> dict:
    # It lets go HANDOFF_S after it would react to the receiver's closing.
    return dict(handoff=HANDOFF_S / t.ctrl_dt)


def _gives_back(t: Tick) -> dict:
    back = 0.5 * (t.home - t.tip) * jnp.array([1.0, 1.0, 0.0])  # a little back toward home
    return dict(anchor=t.tip + back + jnp.array([0.0, 0.0, 0.01]))


def _freed(t: Tick) -> dict:
    return dict(freed=True)


def _closes_in(t: Tick) -> dict:
    return dict(chained=True)  # it watched the giver come: it closes in at once


_FREE = (IDLE, PRE, LOOK)
_reached = lambda t: t.reached  # noqa: E731
_ch = lambda name: lambda t: t.checks[name]  # noqa: E731


def _habit_due(q):
    """The pending habit ``q`` shows: its time of moving is up, or the goal is reached."""
    return lambda t: (t.op.quirk[t.arm] == q) & ((t.op.quirk_t[t.arm] <= 0) | t.reached)


def _may_look(t: Tick):
    # Only while the other hand rests too (both-arms-active stays what it was), and not
    # while hovering (PRE): looking around fills a pause, it does not start one.
    return t.draws.look & (t.other_mode == IDLE) & (t.op.wait[t.arm] <= 0)


def _other_works(t: Tick):
    return ~jnp.isin(t.other_mode, jnp.array([IDLE, LOOK, PRE]))


# Highest priority first (``sims.operator_table``).
TRANSITIONS = (
    Transition(
        "receive a handover", _FREE, lambda t: t.work["start_recv"], RECV_GO, _takes_handover
    ),
    Transition("take work", _FREE, lambda t: t.work["start_work"], REACH, _takes_work),
    Transition("pre-position", (IDLE,), lambda t: t.work["pre"]["start"], PRE, _pre_positions),
    Transition("stand down from hovering", (PRE,), lambda t: t.work["pre"]["lost"], IDLE),
    Transition("at rest: look around", (IDLE,), _may_look, LOOK, _looks_around),
    Transition("looked: back to rest", (LOOK,), lambda t: t.reached | _other_works(t), IDLE),
    Transition("second thoughts: back to rest", (REACH,), _habit_due(Q_ABORT), IDLE, _breaks_off),
    Transition(
        "the wrong ring, the meant one gone: back to rest",
        (REACH,),
        lambda t: _habit_due(Q_RETARGET)(t) & ~t.checks["alt_free"],
        IDLE,
        _breaks_off,
    ),
    Transition(
        "the wrong ring: turn to the right one",
        (REACH,),
        _habit_due(Q_RETARGET),
        REACH,
        _turns_to_the_ring,
    ),
    Transition("over the ring: descend", (REACH,), _reached, DESCEND),
    Transition("at the rim: close", (DESCEND,), _reached, CLOSE),
    Transition(
        "a poor grip: let go and grasp again",
        (CLOSE,),
        lambda t: (
            t.checks["closed"] & t.checks["has_ring"] & t.draws.regrasp & ~t.op.regrasped[t.arm]
        ),
        MISS,
        _regrasps,
    ),
    Transition(
        "caught it: lift",
        (CLOSE,),
        lambda t: t.checks["closed"] & t.checks["has_ring"],
        LIFT,
        _grasped,
    ),
    Transition(
        "missed: back off",
        (CLOSE,),
        lambda t: t.checks["closed"] & ~t.checks["has_ring"],
        MISS,
        _missed,
    ),
    Transition("lifted: to the exchange", (LIFT,), lambda t: t.checks["lifted"] & t.give, GIVE_GO),
    Transition("lifted: carry", (LIFT,), _ch("lifted"), CARRY, _carries),
    Transition(
        "the wrong peg: turn to the destination",
        (CARRY,),
        _habit_due(Q_WRONG_PEG),
        CARRY,
        _turns_to_the_destination,
    ),
    Transition("over the destination: lower", (CARRY,), _reached, LOWER),
    Transition("down: open", (LOWER,), _reached, OPEN),
    Transition("open: withdraw", (OPEN,), _ch("opened"), RETREAT, _withdraws),
    Transition(
        "misplaced: take it again",
        (RETREAT,),
        lambda t: t.reached & t.checks["retry"],
        REACH,
        _retries_placing,
    ),
    Transition(
        "placed: free", (RETREAT,), lambda t: t.reached & t.checks["look_done"], IDLE, _freed
    ),
    Transition(
        "backed off: in again (a receiver)",
        (MISS,),
        lambda t: t.reached & t.checks["other_holds"],
        RECV_IN,
        _tries_again,
    ),
    Transition("backed off: descend again", (MISS,), _reached, DESCEND, _tries_again),
    Transition("at the exchange: wait", (GIVE_GO,), _reached, GIVE_WAIT, _holds_still),
    Transition("the receiver has it: open", (GIVE_WAIT,), _ch("other_holds"), GIVE_OPEN, _lets_go),
    Transition("given: withdraw", (GIVE_OPEN,), _ch("opened"), GIVE_BACK, _gives_back),
    Transition("withdrawn: free", (GIVE_BACK,), _reached, IDLE, _freed),
    Transition(
        "the giver waits: close in",
        (RECV_GO,),
        lambda t: t.reached & (t.other_mode == GIVE_WAIT),
        RECV_IN,
        _closes_in,
    ),
    Transition("at the rim: close on it", (RECV_IN,), _reached, RECV_CLOSE),
    Transition(
        "caught it: hold",
        (RECV_CLOSE,),
        lambda t: t.checks["closed"] & t.checks["has_ring"],
        RECV_HOLD,
        _grasped,
    ),
    Transition(
        "missed: back off",
        (RECV_CLOSE,),
        lambda t: t.checks["closed"] & ~t.checks["has_ring"],
        MISS,
        _missed,
    ),
    Transition(
        "the giver let go: carry", (RECV_HOLD,), lambda t: ~t.checks["other_holds"], CARRY, _carries
    ),
    # The other arm gave up its handover (or it never happened).
    Transition(
        "no handover: stand down",
        (RECV_GO, RECV_IN),
        lambda t: ~t.work["other_giving"],
        IDLE,
        _freed,
    ),
)


def record_of(arm, op: OperatorState) -> dict:
    """The fields that transitions set, as they are when none fires: the arm's own, plus
    the tick's ``chained`` (the next sub-movement flows on from this one: a short pause),
    ``handoff`` (extra ticks of delay) and ``freed`` (the hand became free)."""
    return dict(
        ring=op.ring[arm],
        dest=op.dest[arm],
        dest_loc=op.dest_loc[arm],
        give=op.give[arm],
        anchor=op.anchor[arm],
        miss=op.miss[arm],
        misses=op.misses[arm],
        place_off=op.place_off[arm],
        place_misses=op.place_misses[arm],
        chained=jnp.zeros((), bool),
        handoff=0.0,
        freed=jnp.zeros((), bool),
        quirk=op.quirk[arm],
        # A pending habit's time counts down while the hand moves in a reach or a carry.
        quirk_t=jnp.where(
            jnp.isin(op.mode[arm], jnp.array([REACH, CARRY])),
            jnp.maximum(op.quirk_t[arm] - 1, 0),
            op.quirk_t[arm],
        ),
        alt_ring=op.alt_ring[arm],
        alt_dest=op.alt_dest[arm],
        alt_loc=op.alt_loc[arm],
        regrasped=op.regrasped[arm],
    )
