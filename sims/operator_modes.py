"""The SPARTAN operator's state: modes, their labels and grip commands, and OperatorState.

Each arm runs a small state machine over ``MODES``; ``LABEL`` maps every mode to the
(verb, target kind) an annotator would give it (the mode's intent), ``GRIP`` to the jaw
command, and ``CHAINED`` marks the transitions inside one labelled action.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sims import board_state as B
from sims import layout as L
from sims import vocab as V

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
    LOOK,
) = range(20)
MODES = (
    "idle reach descend close lift carry lower open retreat miss give_go give_wait "
    "give_open give_back recv_go recv_in recv_close recv_hold pre look"
).split()
N_MODES = len(MODES)

# Per mode: verb id and target kind (0 null, 1 ring, 2 destination, 3 other arm).
_R, _G, _X, _N = 0, 1, 2, V.NULL_VERB
LABEL = np.array(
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
        (_R, 2),
    ],
    np.int32,
)
# Gripper command per mode (1 open, 0 closed).
GRIP = np.array([1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 0, 1, 1, 1, 1, 0, 0, 1, 1], np.float32)

# Transitions inside one labelled action (the hand does not stop to plan). Opening for the
# receiver is not one of them: it is a new action and a reaction to the other hand's grasp.
CHAINED = np.zeros((N_MODES, N_MODES), bool)
for _a, _b in [
    (DESCEND, CLOSE),
    (CLOSE, LIFT),
    (LOWER, OPEN),
    (OPEN, RETREAT),
    (GIVE_OPEN, GIVE_BACK),
    (RECV_IN, RECV_CLOSE),
    (RECV_CLOSE, RECV_HOLD),
]:
    CHAINED[_a, _b] = True

# A hand at rest: idle, or looking around (``LOOK``: the idle hand moves over or off the
# board and back, no ring in it); either takes up work or a handover at once.
RESTING = np.array([IDLE, LOOK], np.int32)
# Modes after which a hand has at most one short action left: it can receive a handover.
FREE_SOON = np.array([IDLE, CARRY, LOWER, OPEN, RETREAT, GIVE_BACK, PRE, LOOK], np.int32)
# Modes of the other hand in which a hand with no work left in this phase pre-positions
# over its ring of the next phase: the other hand is putting its (last) ring down or has none.
ENDING = np.array([IDLE, LOWER, OPEN, RETREAT, GIVE_BACK, LOOK], np.int32)
# A novice habit pending in the current mode (``OperatorState.quirk``): none; a reach that
# will be broken off (back to rest); a reach set off for the wrong ring (``alt_ring`` is
# the right one); a carry set off for a wrong peg (``alt_dest``, ``alt_loc``: the
# destination).
Q_NONE, Q_ABORT, Q_RETARGET, Q_WRONG_PEG = range(4)

_LOC_TARGET = np.array(
    [V.T_PEG[c] for c in L.PEG_COLOURS] + [V.T_INSIDE, V.T_OUTSIDE, V.NULL_TARGET, V.NULL_TARGET],
    np.int32,
)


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
    place_off: (2, 3) lateral error of the current release (zero unless misaimed).
    place_misses: int32 misaimed releases of the current ring in a row.
    par_u: (2,) uniform draw, made each time the hand becomes free: the hand may start work
    of its own while the other hand works when ``par_u < user.parallel``. pre_u: (2,) the
    same for pre-positioning (``user.anticipate``). think: () int32 ticks before either
    hand may take up new work (a planning pause or a look at the board; 0: none).
    ring_prio: (6, 4) per-phase ring priorities. loc_prio: (6, 12). route_u: (6, 4) uniform
    draws per phase and ring that pick the route of a ring bound for the other half (across,
    relay or handover: ``sims.operator_choice.choose_work``). (episode constants)
    quirk: int32 the novice habit pending (``Q_*`` above). quirk_t: int32 ticks of moving
    left before it shows (a reach broken off or turned, a carry turned). alt_ring: int32 the
    ring meant while a reach heads for another one. alt_dest: (2, 3), alt_loc: int32 the
    destination while a carry heads for a wrong peg. regrasped: bool the current ring was
    let go once and grasped again (at most once per piece of work).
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
    place_off: jax.Array
    place_misses: jax.Array
    ring_prio: jax.Array
    loc_prio: jax.Array
    route_u: jax.Array
    par_u: jax.Array
    pre_u: jax.Array
    think: jax.Array
    quirk: jax.Array
    quirk_t: jax.Array
    alt_ring: jax.Array
    alt_dest: jax.Array
    alt_loc: jax.Array
    regrasped: jax.Array


def init_operator(key: jax.Array) -> OperatorState:
    """Both arms idle at home; per-episode ring and location priorities drawn from ``key``.

    The route draws come from a fold of ``key`` and the coordination draws from another, so
    the priorities do not depend on them.
    """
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
        place_off=jnp.zeros((2, 3)),
        place_misses=jnp.zeros(2, jnp.int32),
        ring_prio=jax.random.uniform(k1, (6, 4)),
        loc_prio=jax.random.uniform(k2, (6, B.N_LOC)),
        route_u=jax.random.uniform(jax.random.fold_in(key, 2), (6, 4)),
        par_u=jax.random.uniform(jax.random.fold_in(key, 3), (2,)),
        pre_u=jax.random.uniform(jax.random.fold_in(key, 4), (2,)),
        think=jnp.zeros((), jnp.int32),
        quirk=jnp.zeros(2, jnp.int32),
        quirk_t=jnp.zeros(2, jnp.int32),
        alt_ring=-jnp.ones(2, jnp.int32),
        alt_dest=jnp.zeros((2, 3)),
        alt_loc=jnp.zeros(2, jnp.int32),
        regrasped=jnp.zeros(2, bool),
    )


def labels_of(op: OperatorState):
    """(verb (2,), target (2,)) ids of the arms' current actions."""
    lab = jnp.asarray(LABEL)[op.mode]
    verb, kind = lab[:, 0], lab[:, 1]
    ring_t = jnp.asarray([V.T_RING[c] for c in L.RING_COLOURS])[jnp.maximum(op.ring, 0)]
    dest_t = jnp.asarray(_LOC_TARGET)[op.dest_loc]
    arm_t = jnp.asarray([V.T_ARM[1], V.T_ARM[0]])  # the *other* arm
    target = jnp.select([kind == 0, kind == 1, kind == 2], [V.NULL_TARGET, ring_t, dest_t], arm_t)
    return verb.astype(jnp.int32), target.astype(jnp.int32)
