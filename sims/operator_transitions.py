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
    LOWER,
    MISS,
    OPEN,
    PRE,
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


@dataclasses.dataclass(frozen=True)
class Tick:
    """What one arm's transitions read on one tick (scalars unless noted).

    arm, other: the arm and the other one. mode, ring: the arm's mode and ring (-1 none).
    tip, home: (3,) its tip and home. give: its ring goes to the other arm. other_mode,
    other_ring: the other arm's. reached: the mode's goal is reached. work: the work on
    offer (:func:`sims.operator_arm.take_work`, with ``pre``:
    :func:`sims.operator_arm.pre_position`). checks: of the jaws and the board
    (:func:`sims.operator_arm.checks`). draws: the tick's random draws. op: the operator
    before the tick. ctrl_dt: the control period, s.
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
    )


def _takes_work(t: Tick) -> dict:
    w = t.work
    # From hovering over a ring to taking it: the hand was waiting for this moment.
    chained = (t.mode == PRE) & (w["ring"] == t.ring)
    return dict(
        ring=w["ring"],
        dest_loc=w["loc"],
        dest=w["dest"],
        give=w["give"],
        place_misses=0,
        miss=t.draws.miss,
        chained=chained,
    )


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
    return dict(place_off=t.draws.place_off)  # the release's aim error, drawn as the carry starts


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


_FREE = (IDLE, PRE)
_reached = lambda t: t.reached  # noqa: E731
_ch = lambda name: lambda t: t.checks[name]  # noqa: E731

# Highest priority first (``sims.operator_table``).
TRANSITIONS = (
    Transition(
        "receive a handover", _FREE, lambda t: t.work["start_recv"], RECV_GO, _takes_handover
    ),
    Transition("take work", _FREE, lambda t: t.work["start_work"], REACH, _takes_work),
    Transition("pre-position", (IDLE,), lambda t: t.work["pre"]["start"], PRE, _pre_positions),
    Transition("stand down from hovering", (PRE,), lambda t: t.work["pre"]["lost"], IDLE),
    Transition("over the ring: descend", (REACH,), _reached, DESCEND),
    Transition("at the rim: close", (DESCEND,), _reached, CLOSE),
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
    )
