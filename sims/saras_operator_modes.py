"""SARAS task definitions: the eight actions, both arms' modes and their tables, the task spec.

:mod:`sims.saras_operators` runs the scripted arms over these modes; this module holds what
the rest of the project reads about them: action and phase ids (``ACTIONS``,
``PHASE_OF_ACTION``, :func:`action_of`), the recording's :class:`TaskSpec` and the task
points a supervisor aims at (:func:`goals`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sims import layout as L
from sims import saras_layout as S
from sims.env import EnvState
from sims.operator_motion import grasp_point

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
MS_ACTION = np.array([0, 0, 1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 2], np.int32)
AS_ACTION = np.array([-1, 3, 3, 4, 4, 4, 5, 6, 6, 7, 7, 7, 4], np.int32)
MS_GRIP = np.array([1, 1, 1, 0, 1, 1, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1], np.float32)
AS_GRIP = np.array([1, 1, 1, 0, 1, 0, 0, 0, 1, 1, 1, 1, 1], np.float32)
# Reaction-time factor of each mode's exit: full at waits on the other arm (and the
# start), a third between the sub-movements of one action (people chain those).
MS_REACT = np.array(
    [1, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 1, 0.3, 0.3, 0.3, 0.3], np.float32
)
AS_REACT = np.array([1, 0.3, 0.3, 0.3, 0.3, 1, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3], np.float32)
MS_MOVING = np.array([0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1, 0, 0, 1, 1, 0], bool)
AS_MOVING = np.array([0, 1, 1, 0, 1, 0, 1, 1, 0, 1, 1, 0, 1], bool)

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
        grasp=grasp_point(S.AS_ARM, rpos, False),
        target=target,
        target_tip=target - off,
        square=sq,
        exchange=jnp.asarray(S.EXCHANGE_POINT),
        home=jnp.asarray(S.AS_HOME),
    )


def action_of(ms_mode, as_mode):
    """Action id 0..7 (A01..A08) of the current tick from both arms' modes."""
    as_act = jnp.asarray(AS_ACTION)[as_mode]
    return jnp.where(as_act >= 0, as_act, jnp.asarray(MS_ACTION)[ms_mode]).astype(jnp.int32)


def phase_of(action):
    """Phase id 0..2 (surgeon, cooperation, execution) of action ids."""
    return jnp.asarray(PHASE_OF_ACTION)[action]
