"""Where each ring is, and which phase configuration the board is in.

Locations (ids): 0-7 the pegs (``layout.PEG_XY`` order), 8 the board centre,
9 outside the board, 10 elsewhere on the board, 11 in the air (held or
falling). Each phase k in 1..5 is a multiset of locations with capacities
(``CAPACITY[k]``); a ring is *settled* for phase k when it rests at a location
of phase k and, on a peg, is among the lowest ``capacity`` rings there.
Configuration k holds when all four rings are settled, at rest and not held.

These functions are the single source of truth for the phase labels
(the phase rule in :mod:`sims.rollout`) and for the operators' choices
(:mod:`sims.operator_choice`).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from sims import layout as L

N_LOC = 12
N_PEGS = len(L.PEG_XY)  # location ids 0..7 are the pegs
LOC_CENTRE, LOC_OUTSIDE, LOC_BOARD, LOC_AIR = 8, 9, 10, 11
REST_SPEED = 0.01  # m/s
ON_PEG_XY = 0.006  # ring centre within this of the peg axis (a tilted ring sits off-axis)
ON_TABLE_Z = 0.006

_cap = np.zeros((6, N_LOC), np.int32)
_cap[1, L.PEG_OF_COLOUR["green"]] = 4
_cap[2, L.PEG_OF_COLOUR["red"]] = 2
_cap[2, L.PEG_OF_COLOUR["blue"]] = 2
_cap[3, LOC_CENTRE] = 4
for _c in ("yellow", "blue", "green", "red"):
    _cap[4, L.PEG_OF_COLOUR[_c]] = 1
_cap[5, LOC_OUTSIDE] = 4
CAPACITY = _cap  # (6, N_LOC); phase 0 has none (any configuration matching no phase)


def ring_location(pos):
    """pos (4, 3) ring centres -> (4,) location ids."""
    xy, z = pos[:, :2], pos[:, 2]
    dpeg = jnp.linalg.norm(xy[:, None, :] - jnp.asarray(L.PEG_XY)[None], axis=-1)  # (4, 8)
    peg = jnp.argmin(dpeg, -1)
    on_peg = (jnp.min(dpeg, -1) < ON_PEG_XY) & (z < L.PEG_HEIGHT)
    bx, by = L.BOARD_HALF
    cx, cy = L.CENTRE_HALF
    on_table = z < ON_TABLE_Z
    outside = (jnp.abs(xy[:, 0]) > bx + 0.005) | (jnp.abs(xy[:, 1]) > by + 0.005)
    centre = (jnp.abs(xy[:, 0]) < cx) & (jnp.abs(xy[:, 1]) < cy)
    flat = jnp.where(outside, LOC_OUTSIDE, jnp.where(centre, LOC_CENTRE, LOC_BOARD))
    return jnp.where(on_peg, peg, jnp.where(on_table, flat, LOC_AIR)).astype(jnp.int32)


def stack_rank(pos, loc):
    """(4,) number of rings below each ring at the same location."""
    same = loc[:, None] == loc[None, :]
    below = pos[None, :, 2] < pos[:, None, 2]
    return jnp.sum(same & below, axis=1)


def settled(pos, loc, phase):
    """(4,) bool: ring at a location of ``phase`` within its capacity (pegs: lowest first)."""
    cap = jnp.asarray(CAPACITY)[phase][loc]
    return stack_rank(pos, loc) < cap


# Horizontal distance under which a higher ring lies over another (``on_top``): two flat
# rings' footprints touch at 2 * (RING_RADIUS + RING_TUBE) = 19 mm.
COVER_XY = 2.05 * (L.RING_RADIUS + L.RING_TUBE)


def on_top(pos):
    """(4,) bool: no other ring lies over this one (lifting it would not drag another).

    Judged from geometry among rings at one location: a tilted ring in a stack can sit
    off the peg axis (at most 6 mm), and lifting the ring under it would drag it along.
    The reach is the footprints' own (``COVER_XY``, 19.5 mm), not more: a ring fallen
    beside a peg lies 18-22 mm from its axis (MJX drops), and with a wider reach
    (2.2 times the outer radius, 20.9 mm) a ring stacked on that peg would hold it
    covered, so no hand would take it again. A ring on a peg does not cover a ring at
    another location: the peg through its hole holds it, so lifting a ring fallen beside
    the stack leaves it in place. Without this, a ring in a stack that tilted towards a
    fallen ring (16.5 mm off, 3.3 mm higher) would keep it covered for good: both hands
    idled to the episode cap in 11 of 16 default episodes (docs/bench/operator.md).
    """
    dxy = jnp.linalg.norm(pos[:, None, :2] - pos[None, :, :2], axis=-1)
    higher = pos[None, :, 2] > pos[:, None, 2] + 1e-3
    loc = ring_location(pos)
    # [i, j]: ring j is held by a peg at another location than ring i's.
    pegged_elsewhere = (loc[None, :] < N_PEGS) & (loc[None, :] != loc[:, None])
    return ~jnp.any((dxy < COVER_XY) & higher & ~pegged_elsewhere, axis=1)


def ring_speeds(qvel):
    """(4,) linear speeds of the rings from MJX ``qvel`` (the rings' free joints come first)."""
    return jnp.linalg.norm(qvel.reshape(-1, 6)[:, :3], axis=-1)[:4]


def configuration_holds(pos, speed, held_any, phase):
    """True when the board is in configuration ``phase`` (1..5) with every ring at rest."""
    loc = ring_location(pos)
    ok = jnp.all(settled(pos, loc, phase)) & jnp.all(speed < REST_SPEED) & ~jnp.any(held_any)
    return ok & (phase >= 1)


def any_configuration(pos):
    """(6,) bool: which configurations a resting, free board satisfies (index 0 always False)."""
    loc = ring_location(pos)
    return jnp.array([False] + [bool_all(settled(pos, loc, k)) for k in range(1, 6)])


def bool_all(x):
    return jnp.all(x)
