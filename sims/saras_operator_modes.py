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
    extra MS dwell at the exchange (s) and camera-presentation time (s).

    The recording's human variability (:class:`Variability`; zeros: the nominal task)."""

    ring: jax.Array
    colour: jax.Array
    orient: jax.Array
    adversarial: jax.Array
    dawdle_s: jax.Array
    show_s: jax.Array
    var: Variability


@struct.dataclass
class Variability:
    """How one recording's operators depart from the nominal task (m, s; per arm on axis 0).

    jitter: () scale of the per-movement draws (waypoint offsets ``MS_JIT``/``AS_JIT``, pace
    factors). show, exchange: (3,) offsets of the surgeon's camera pose and exchange point.
    home: (2, 3) offsets of each arm's rest point. carry: (3,) offset of the assistant's
    carry waypoint. drift_amp: (2, 3) amplitude of each arm's sine-wave idle motion,
    drift_hz: (2,) its frequency, drift_phase: (2, 3). grip_idle: (2,) the jaw opening an
    idle arm keeps (forceps left half closed at rest)."""

    jitter: jax.Array
    show: jax.Array
    exchange: jax.Array
    home: jax.Array
    carry: jax.Array
    drift_amp: jax.Array
    drift_hz: jax.Array
    drift_phase: jax.Array
    grip_idle: jax.Array


def nominal_variability() -> Variability:
    z3 = jnp.zeros(3)
    return Variability(
        jitter=jnp.zeros(()),
        show=z3,
        exchange=z3,
        home=jnp.zeros((2, 3)),
        carry=z3,
        drift_amp=jnp.zeros((2, 3)),
        drift_hz=jnp.zeros(2),
        drift_phase=jnp.zeros((2, 3)),
        grip_idle=jnp.ones(2),
    )


def make_spec(colour, orient, adversarial=False, dawdle_s=3.0, show_s=0.8, var=None) -> TaskSpec:
    f = lambda v: jnp.asarray(v, jnp.float32)
    return TaskSpec(
        ring=jnp.asarray(S.RING_OF_COLOUR)[colour].astype(jnp.int32),
        colour=jnp.asarray(colour, jnp.int32),
        orient=jnp.asarray(orient, jnp.int32),
        adversarial=jnp.asarray(adversarial, bool),
        dawdle_s=f(dawdle_s),
        show_s=f(show_s),
        var=nominal_variability() if var is None else var,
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


# Per-movement waypoint jitter (std, m; z at half of it), drawn when a mode begins, times the
# recording's ``Variability.jitter``: free-space waypoints only (grasps, the exchange hold and
# the release stay where the task needs them).
_MS_JIT = {MS_REACH: 0.003, MS_MISS: 0.004, MS_RETRY: 0.003, MS_LIFT: 0.004, MS_SHOW: 0.008,
           MS_CUT: 0.010, MS_WITHDRAW: 0.008, MS_HOME: 0.008}  # fmt: skip
_AS_JIT = {AS_GO: 0.003, AS_BACKOFF: 0.003, AS_CARRY: 0.008, AS_RETREAT: 0.008, AS_HOME: 0.008}
MS_JIT = np.array([_MS_JIT.get(i, 0.0) for i in range(len(MS_MODES))], np.float32)
AS_JIT = np.array([_AS_JIT.get(i, 0.0) for i in range(len(AS_MODES))], np.float32)
# Modes in which an arm rests: it drifts around its rest point (sine-wave idle motion) and
# keeps its jaws at ``Variability.grip_idle``.
MS_IDLE = np.isin(np.arange(len(MS_MODES)), [MS_START, MS_HOME, MS_DONE])
AS_IDLE = np.isin(np.arange(len(AS_MODES)), [AS_WAIT, AS_HOME, AS_DONE])

# The distributions of :func:`sample_variability` (at variability 1; each std and range
# times the variability): offsets are normal with these stds (m), clipped at 2.5 std.
SHOW_SD = (0.012, 0.012, 0.008)
EXCHANGE_SD = (0.008, 0.008, 0.005)
HOME_SD = (0.008, 0.008, 0.006)
CARRY_SD = (0.008, 0.008, 0.006)
DRIFT_AMP_RANGE = (0.001, 0.006)  # per arm and axis, uniform (m)
DRIFT_HZ_RANGE = (0.15, 0.5)  # per arm, uniform
GRIP_IDLE_RANGE = (0.2, 1.0)  # per arm, uniform; nominal 1 (open)


def sample_variability(key, scale=1.0) -> Variability:
    """One recording's :class:`Variability` at ``scale`` (0: the nominal task)."""
    k = jax.random.split(key, 8)
    scale = jnp.asarray(scale, jnp.float32)

    def offset(kk, sd, shape=(3,)):
        return scale * jnp.asarray(sd) * jnp.clip(jax.random.normal(kk, shape), -2.5, 2.5)

    u = lambda kk, r, shape: jax.random.uniform(kk, shape, minval=r[0], maxval=r[1])
    return Variability(
        jitter=scale,
        show=offset(k[0], SHOW_SD),
        exchange=offset(k[1], EXCHANGE_SD),
        home=offset(k[2], HOME_SD, (2, 3)),
        carry=offset(k[3], CARRY_SD),
        drift_amp=scale * u(k[4], DRIFT_AMP_RANGE, (2, 3)),
        drift_hz=u(k[5], DRIFT_HZ_RANGE, (2,)),
        drift_phase=u(k[6], (0.0, 2 * np.pi), (2, 3)),
        grip_idle=1.0 - scale * (1.0 - u(k[7], GRIP_IDLE_RANGE, (2,))),
    )


def idle_point(var: Variability, arm: int, home, t):
    """Where a resting arm's tip is at time ``t`` (s): its rest point plus its sine drift."""
    w = 2 * jnp.pi * var.drift_hz[arm] * t
    return (
        jnp.asarray(home) + var.home[arm] + var.drift_amp[arm] * jnp.sin(w + var.drift_phase[arm])
    )
