"""Work choice of the SPARTAN operator: which ring an idle arm takes next, and where to.

:func:`choose_work` reads the board (ring positions, their locations, what each hand holds)
and both arms' state; it returns the ring, the destination location and ring-centre point,
and whether the ring is handed over to the other arm. :func:`placed` is the check a hand
makes after putting a ring down: is the ring where it was meant to go (a peg through its
hole, not perched on the peg top or lying beside it)? Pure and jittable, for one arm.
"""

from __future__ import annotations

import jax.numpy as jnp

from sims import board_state as B
from sims import layout as L
from sims import rotations as R
from sims.env import EnvState
from sims.operator_modes import (
    CARRY,
    FREE_SOON,
    IDLE,
    LOWER,
    OPEN,
    PRE,
    Q_RETARGET,
    Q_WRONG_PEG,
    RETREAT,
    OperatorState,
)

# Modes of a hand finishing its own ring: the other hand may fetch a ring for it.
_FINISHING = (CARRY, LOWER, OPEN, RETREAT)

PEG_DROP_Z = L.PEG_HEIGHT + 0.007  # ring centre height at release over a peg
SLOT_DROP_Z = L.RING_TUBE + 0.004  # ring centre height at release over a board slot
# Each half's black peg next to the middle (left: far row, right: near row): a hand parks a
# ring there for the other hand (a relay); a ring on it counts as in the middle (either hand).
RELAY_PEGS = (1, 6)
assert all(L.PEG_COLOURS[i] == "black" and abs(L.PEG_XY[i, 0]) < 0.03 for i in RELAY_PEGS)
# Carrying a ring across to the far coloured peg of the other half (yellow, red) is this
# much less likely than to its inner one (blue, green, just past the middle).
CROSS_FAR = 0.35
FAR_X = 0.036  # |x| between the inner (18 mm) and the far (54 mm) peg columns


def encircles(ring_pos, ring_quat, peg_xy):
    """True when the peg's axis passes through the ring's hole below the peg's top.

    The axis (vertical line through ``peg_xy``) meets the ring's plane at one point; the ring
    encircles the peg when that point lies inside the hole (closer to the centre than the
    inner radius ``RING_RADIUS - RING_TUBE``) and between the board and the peg top. A ring
    perched on the top, or lying or leaning beside the peg, fails; a ring jammed tilted on
    the peg passes. A ring standing on edge (axis within 6 degrees of horizontal) fails.

    Args:
      ring_pos: (3,) ring centre. ring_quat: (4,) orientation. peg_xy: (2,) the peg's axis.
    """
    n = R.rotate(ring_quat, jnp.array([0.0, 0.0, 1.0]))
    d = peg_xy - ring_pos[:2]
    nz = jnp.where(jnp.abs(n[2]) > 0.1, n[2], 1.0)
    z = ring_pos[2] - (n[0] * d[0] + n[1] * d[1]) / nz
    r = jnp.linalg.norm(jnp.append(d, z - ring_pos[2]))
    inner = L.RING_RADIUS - L.RING_TUBE
    return (jnp.abs(n[2]) > 0.1) & (r < inner) & (z > 0.0) & (z < L.PEG_HEIGHT)


def placed(env: EnvState, ring, loc, ring_loc):
    """Whether ring ``ring`` lies at location ``loc`` as the state shows (pegs: encircled).

    Read from the simulated state, not the hand's intent: a release aimed beside the peg and
    one that bounced off both fail.
    """
    r = jnp.maximum(ring, 0)
    peg_xy = jnp.asarray(L.PEG_XY)[jnp.minimum(loc, 7)]
    on_peg = encircles(env.ring_pos[r], env.ring_quat[r], peg_xy)
    return (ring_loc[r] == loc) & ((loc >= 8) | on_peg)


def side_of(x):
    """-1 left half, 1 right half, 0 the middle strip (either arm), for x coordinates."""
    return jnp.where(x < -0.015, -1, jnp.where(x > 0.015, 1, 0))


def slot_xy(loc, rings_xy, my_side):
    """Destination centre for a location: a peg's axis, or the freest centre/outside slot."""
    peg_xy = jnp.asarray(L.PEG_XY)[jnp.minimum(loc, 7)]
    slots = jnp.where(
        loc == B.LOC_CENTRE, jnp.asarray(L.CENTRE_SLOTS), jnp.asarray(L.OUTSIDE_SLOTS)
    )
    clear = jnp.min(jnp.linalg.norm(slots[:, None] - rings_xy[None], axis=-1), axis=1)  # (4,)
    score = jnp.minimum(clear, 0.025) + 0.004 * (jnp.sign(slots[:, 0]) == my_side)
    best = slots[jnp.argmax(score)]
    return jnp.where(loc < 8, peg_xy, best)


def choose_work(
    arm, op: OperatorState, env: EnvState, phase, ring_loc, reach_across=0.0, relay=0.0
):
    """Next ring and destination for an idle arm, or ring -1.

    A ring bound for the other half takes the route that this episode's draw for it in this
    phase (``op.route_u``) picks: with probability ``reach_across`` (the user's; times
    ``CROSS_FAR`` to the far coloured peg; pegs only) the hand carries it across and places
    it itself; with probability ``relay`` it parks it on its own inner black peg
    (``RELAY_PEGS``, when no ring is there) for the other hand to take from there; else it
    hands it over, once the other hand is free (or soon will be).

    Returns:
      (ring int32, location int32, destination ring-centre point (3,), give bool).
    """
    wp = jnp.minimum(phase + 1, 5)
    pos = env.ring_pos
    my_side = jnp.where(arm == 0, -1, 1)
    other = 1 - arm
    speed = B.ring_speeds(env.data.qvel)
    settled = B.settled(pos, ring_loc, wp)
    top = B.on_top(pos)
    held = jnp.any(env.held[:, None] == jnp.arange(4)[None], axis=0)
    claimed = (op.ring[other] == jnp.arange(4)) & (op.mode[other] != IDLE)
    # A reach heading for the wrong ring (a novice habit) still claims the ring it means.
    claimed = claimed | ((op.alt_ring[other] == jnp.arange(4)) & (op.quirk[other] == Q_RETARGET))
    # An arm hovering over a ring (``PRE``) delivers nothing yet.
    delivering = (op.mode[other] != IDLE) & (op.mode[other] != PRE) & (op.ring[other] >= 0)
    # Where the other arm delivers (a carry heading for a wrong peg: its destination).
    wrong_way = op.quirk[other] == Q_WRONG_PEG
    o_loc = jnp.where(wrong_way, op.alt_loc[other], op.dest_loc[other])
    o_dest = jnp.where(wrong_way, op.alt_dest[other], op.dest[other])
    # Remaining room per location: capacity minus settled rings minus the other arm's delivery.
    cap = jnp.asarray(B.CAPACITY)[wp]
    filled = jnp.zeros(B.N_LOC, jnp.int32).at[ring_loc].add(settled.astype(jnp.int32))
    incoming = jnp.zeros(B.N_LOC, jnp.int32).at[o_loc].add(delivering)
    room = cap - filled - incoming
    loc = jnp.argmin(jnp.where(room > 0, op.loc_prio[wp], jnp.inf))
    has_room = jnp.any(room > 0)
    relay_pegs = jnp.asarray(RELAY_PEGS)
    ring_side = jnp.where(jnp.isin(ring_loc, relay_pegs), 0, side_of(pos[:, 0]))
    # Slots already promised to the other arm count as taken.
    taken = jnp.where(delivering, o_dest[:2], jnp.array([1.0, 1.0]))
    dest_xy = slot_xy(loc, jnp.concatenate([pos[:, :2], taken[None]]), my_side)
    dest_side = side_of(dest_xy[0])
    mine = (ring_side == my_side) | ((ring_side == 0) & (dest_side != -my_side))
    free = (~settled) & top & (~held) & (~claimed) & (speed < 0.02) & (ring_loc != B.LOC_AIR)
    free = free & has_room & (phase < 5)
    # A handover needs the other hand: start one only when that hand is free or will be by
    # the time this one has picked the ring up (it is carrying or putting a ring down), so
    # the giver does not stand at the exchange point for long.
    give_r = (dest_side == -my_side) & (ring_side != 0)  # (4,)
    other_free = jnp.isin(op.mode[other], jnp.asarray(FREE_SOON))
    # Routes of a ring bound for the other half (the draw per ring): across, relay, handover.
    u = op.route_u[wp]
    far = jnp.abs(dest_xy[0]) > FAR_X
    p_cross = jnp.where(loc < B.N_PEGS, reach_across * jnp.where(far, CROSS_FAR, 1.0), 0.0)
    my_peg = relay_pegs[arm]
    peg_free = ~jnp.any(ring_loc == my_peg) & ~(delivering & (o_loc == my_peg))
    # Own rings only: a ring fetched from the other half (below) is always handed over.
    cross = give_r & mine & (u < p_cross)
    park = give_r & mine & ~cross & (u < p_cross + relay) & peg_free
    ok = free & mine & (~give_r | other_free | cross | park)
    # Fetching (peg-transfer style): a hand with nothing of its own takes a ring from the other
    # half that goes there too and hands it over, while the other hand finishes its own ring
    # (it then receives and places it), instead of waiting idle while that hand does the
    # whole phase alone. A fetched ring is a handover (``give_r``).
    fetch = (ring_side == -my_side) & (dest_side == -my_side)
    finishing = jnp.isin(op.mode[other], jnp.asarray(_FINISHING))
    ok = ok | (free & fetch & finishing & ~jnp.any(ok))
    # The ring the arm is hovering over comes first.
    pre = (op.mode[arm] == PRE) & (op.ring[arm] == jnp.arange(4))
    ring = jnp.argmin(jnp.where(ok, op.ring_prio[wp] - 1.0 * pre, jnp.inf))
    ring = jnp.where(jnp.any(ok), ring, -1)
    r = jnp.maximum(ring, 0)
    give = give_r[r] & ~cross[r] & ~park[r]
    loc = jnp.where(park[r], my_peg, loc)
    dest_xy = jnp.where(park[r], jnp.asarray(L.PEG_XY)[my_peg], dest_xy)
    z = jnp.where(loc < 8, PEG_DROP_Z, SLOT_DROP_Z)
    return ring.astype(jnp.int32), loc.astype(jnp.int32), jnp.append(dest_xy, z), give
