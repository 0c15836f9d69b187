"""Per-user operator parameters: each simulated surgeon moves in their own way.

A dataset draws ``n_users`` users from a seed; each episode is performed by
one of them. The ranges are chosen so that the default users complete the
six SPARTAN phases in about six minutes with actions of 2-6 s (checked
with ``jspartan stats``; the distributions in ``docs/SIMULATOR.md``, the levers in
``docs/bench/operator.md``). The
SARAS operators (:mod:`sims.saras_operators`) draw from the same population; the
SPARTAN operator narrows its spread of pace with :func:`compress_pace` and alone reads the
placement fields (``place_miss``, ``place_err``: releases beside the peg, then retried) and
the novice habits (``regrasp_p`` ... ``idle_look_rate``, drawn only with ``novice`` > 0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class UserParams:
    """One operator. Scalars unless noted; times in seconds, speeds in m/s."""

    speed: jax.Array  # free-space tip speed of the dominant hand
    offhand: jax.Array  # speed factor of the other hand (< 1)
    dominant: jax.Array  # int32: 0 left-handed, 1 right-handed
    reaction: jax.Array  # mean delay before each new sub-movement
    hesitation_rate: jax.Array  # pauses per second of movement
    hesitation_s: jax.Array  # mean pause length
    tremor: jax.Array  # std of the tremor velocity (AR(1), m/s)
    curvature: jax.Array  # lateral bow of paths, fraction of the distance
    grasp_fail: jax.Array  # probability that a grasp attempt misses
    precision: jax.Array  # aim error std at grasp/release (m)
    speed_scale: jax.Array  # the population's speed multiplier the user was drawn with
    place_miss: jax.Array  # probability that a release over a peg is misaimed sideways
    place_err: jax.Array  # size of such a misaimed release's lateral error (m)
    # Routes of a ring that must cross to the other half (SPARTAN only):
    reach_across: jax.Array  # probability of carrying it across to the peg oneself
    relay: jax.Array  # probability of parking it on one's inner black peg for the other hand
    # Bimanual coordination and pauses (SPARTAN only; ``sims.operators``):
    parallel: jax.Array  # probability that a free hand starts work while the other works
    anticipate: jax.Array  # probability of pre-positioning over the next phase's ring
    think_s: jax.Array  # mean planning pause before each new piece of work
    phase_think: jax.Array  # (6,) per-phase factor of think_s (this user's hard phases)
    look_p: jax.Array  # probability that a finished piece of work is followed by a long look
    look_s: jax.Array  # mean length of such a look (re-planning, checking the board)
    # Uneven learning of the phases (SPARTAN only; ``at_phase``):
    phase_skill: jax.Array  # (6,) per-phase factor on the pace of the work towards that phase
    phase_miss: jax.Array  # (6,) per-phase factor on ``place_miss`` (a phase this user fumbles)
    # Novice habits (SPARTAN only; ``sims.operator_transitions``), per user:
    regrasp_p: jax.Array  # a grasp that caught the ring is let go and made again
    abort_p: jax.Array  # a reach for a ring is broken off part way: back to rest, re-plan
    retarget_p: jax.Array  # a reach sets off for the wrong ring, then turns to the right one
    wrong_peg_p: jax.Array  # a carry sets off for a wrong peg, then turns to the destination
    misplace_p: jax.Array  # a ring is put on a wrong peg (then moved again, a second time)
    idle_look_rate: jax.Array  # per second of both hands at rest: one moves over/off the board


# The drawn speed (m/s) and reaction (s) ranges (before ``speed_scale``) and their
# geometric midpoints.
SPEED_RANGE = (0.012, 0.024)
REACTION_RANGE = (0.3, 1.2)
SPEED_MID = (SPEED_RANGE[0] * SPEED_RANGE[1]) ** 0.5
REACTION_MID = (REACTION_RANGE[0] * REACTION_RANGE[1]) ** 0.5


# A misaimed release (depth misjudged through the endoscope) puts the ring's hole this far
# beside the peg. Dropped from the release height in MJX: up to 5 mm the ring slides onto the
# peg (hole radius 6.5 mm, peg 2.5 mm), 6 mm jams it tilted on the peg or tips it off, 7-12 mm
# drops it beside the peg (docs/bench/sim.md, "The scene").
PLACE_ERR_RANGE = (0.006, 0.011)
PLACE_MISS_RANGE = (0.1, 0.35)
# Routing of a ring bound for the other half (the SPARTAN operator, ``sims.operator_choice``):
# instead of handing it over, a user sometimes carries it across (``reach_across``) or parks
# it on the black peg by the middle of their own half for the other hand to take (``relay``).
# Per user, each in this range (means 0.15: most crossings stay handovers).
REACH_ACROSS_RANGE = (0.0, 0.3)
RELAY_RANGE = (0.0, 0.3)

# Bimanual coordination. Novices mostly move one instrument at a time: a free hand starts
# work of its own while the other hand works only with the user's ``parallel`` probability
# (drawn once each time the hand becomes free), and pre-positions over the next phase's
# ring with ``anticipate``. Both come from the population's level ``bimanual`` in [0, 1]:
# ``parallel = bimanual ** e`` with ``e`` uniform in PARALLEL_EXP per user, and
# ``anticipate = bimanual ** e'`` with ``e'`` in ANTICIPATE_EXP; ``bimanual = 1`` makes every
# user fully parallel (each free hand takes work at once, the operator's parallel mode),
# 0 strictly one hand at a time but for handovers. Handovers always overlap (the giver
# holds, the receiver reaches and grasps).
BIMANUAL_DEFAULT = 0.08
PARALLEL_EXP = (0.6, 1.8)
ANTICIPATE_EXP = (0.15, 1.0)
# Pauses between pieces of work (labelled null: the operator looks and plans). Per user the
# mean planning pause is log-uniform in THINK_S_RANGE; after a piece of work the operator
# looks at the board for longer with probability LOOK_P_RANGE (per user, uniform), for a
# mean LOOK_S_RANGE (per user, log-uniform; each look gamma-distributed, shape 2). Both are
# times a per-phase factor log-uniform in PHASE_THINK_RANGE, drawn independently for each
# phase (a user slow to plan transfers may be quick to plan placements).
THINK_S_RANGE = (0.05, 4.0)
PHASE_THINK_RANGE = (0.2, 6.0)
LOOK_P_RANGE = (0.0, 0.3)
LOOK_S_RANGE = (2.0, 12.0)
# Slow movers deliberate longer: both pause means are also times ``slowness ** pause_pace``,
# slowness = sqrt((SPEED_MID / speed) * (reaction / REACTION_MID)) of the user as drawn (times
# ``speed_scale``), in [0.5, 2]: at PAUSE_PACE 2.5 the slowest users plan about 5.7x as long
# as the quickest (0: pauses independent of pace).
PAUSE_PACE = 2.5
# The form of the day: the same user varies between episodes. Each episode draws, at
# ``episode_spread`` 1, a pace factor log-uniform in EPISODE_PACE_RANGE (speed times it,
# reaction and hesitations divided by it), a pause factor log-uniform in EPISODE_PAUSE_RANGE
# (planning pauses and looks) and, per phase, a factor log-uniform in EPISODE_PHASE_RANGE on
# that phase's pauses (the board of the day: a transfer that needs re-planning). Each
# factor is divided by its mean, so the user's mean pauses are kept; ``episode_spread``
# scales the log-widths (0: every episode of a user alike).
EPISODE_PACE_RANGE = (0.88, 1.14)
EPISODE_PAUSE_RANGE = (0.4, 2.5)
EPISODE_PHASE_RANGE = (0.33, 3.0)
# Uneven learning of the phases (SPARTAN only, read through ``at_phase``): per user and
# phase, a skill factor log-uniform in PHASE_SKILL_RANGE on the pace of the work towards that
# phase (speed times it, reaction and hesitations divided by it: a user slow on transfers may
# be quick on placing) and a factor log-uniform in PHASE_MISS_RANGE, divided by its mean (the
# user's misses are kept on average), on the chance of a misaimed release there, the
# probability capped at PLACE_MISS_CAP. Their log-widths are
# times ``phase_spread`` (0: every phase at the user's own pace and misses). The form of the
# day adds, per episode, a factor log-uniform in EPISODE_WORK_RANGE on each phase's skill (the
# board of the day: rings far from where they must go) and a factor log-uniform in
# EPISODE_MISS_RANGE on all of the episode's misaimed releases times one in
# EPISODE_PHASE_MISS_RANGE per phase (a fumbling day, a phase that goes wrong), each divided
# by its mean.
PHASE_SKILL_RANGE = (0.8, 1.25)
PHASE_MISS_RANGE = (0.4, 2.5)
PLACE_MISS_CAP = 0.75
EPISODE_WORK_RANGE = (0.85, 1.18)
EPISODE_MISS_RANGE = (0.5, 2.0)
EPISODE_PHASE_MISS_RANGE = (0.5, 2.0)
# Novice habits (the SPARTAN operator, ``sims.operator_transitions``). Per user, each chance
# is uniform in its range times the population's ``novice`` level (``sim.novice``; 0: none,
# the operator without them bit for bit), so users differ in what they fumble: per grasp
# that caught its ring, REGRASP_RANGE (let go, grasp again: grasp, release, grasp <ring>);
# per own reach for a ring, ABORT_RANGE (broken off after ABORT_AFTER_S of reaching: back
# to rest, null, then a planning pause) and RETARGET_RANGE (the reach sets off for another
# ring on top of its stack, then turns to the right one after ABORT_AFTER_S); per carry to a
# peg or slot of the phase, WRONG_PEG_RANGE (it sets off for a peg of its own half that the
# phase does not use, then turns to the destination after ABORT_AFTER_S) and
# MISPLACE_RANGE (the ring is put down on such a peg, release <that peg>, and moved again
# later); per second of both hands at rest (planning pauses and looks), IDLE_LOOK_RANGE
# (one hand moves over the board, reach <inside>, or off it, reach <outside>, and back).
REGRASP_RANGE = (0.0, 0.3)
ABORT_RANGE = (0.0, 0.12)
RETARGET_RANGE = (0.0, 0.25)
WRONG_PEG_RANGE = (0.1, 0.8)
MISPLACE_RANGE = (0.0, 0.08)
IDLE_LOOK_RANGE = (0.15, 0.9)
ABORT_AFTER_S = (0.6, 2.0)
NOVICE_DEFAULT = 1.0


def _log_uniform(key, lo, hi, shape=()):
    return jnp.exp(jax.random.uniform(key, shape, minval=jnp.log(lo), maxval=jnp.log(hi)))


def sample_user(
    key: jax.Array,
    speed_scale: float = 1.0,
    place_miss_scale: float = 1.0,
    bimanual: float = BIMANUAL_DEFAULT,
    pause_scale: float = 1.0,
    phase_spread: float = 1.0,
    pause_pace: float = PAUSE_PACE,
    novice: float = 0.0,
) -> UserParams:
    """Draws one user from the population.

    The placement fields come from a separate fold of ``key``, the routing fields
    (``reach_across``, ``relay``) from another and the coordination and pause fields from a
    third, so the motion fields are independent of them (the SARAS operators, which read
    none of them, see the same users).
    ``place_miss_scale`` multiplies the probability of a misaimed release (0: none);
    ``bimanual`` in [0, 1] is the population's level of two-handed overlap (above);
    ``pause_scale`` multiplies the planning pauses and looks (0: none); ``phase_spread``
    scales the log-widths of the per-phase skill and misses (from a fourth fold; 0: ones);
    ``pause_pace`` ties the pauses to the user's pace (PAUSE_PACE above; 0: independent);
    ``novice`` scales the chances of the novice habits (from a fifth fold; 0, the default
    here: none; the SPARTAN task's is ``sim.novice``, NOVICE_DEFAULT).
    """
    k = jax.random.split(key, 10)
    kp = jax.random.split(jax.random.fold_in(key, 1), 2)
    kr = jax.random.split(jax.random.fold_in(key, 2), 2)
    kc = jax.random.split(jax.random.fold_in(key, 3), 6)
    kl = jax.random.split(jax.random.fold_in(key, 4), 2)
    kn = jax.random.split(jax.random.fold_in(key, 5), 6)
    nov = jnp.asarray(novice, jnp.float32)
    habit = lambda i, r: jax.random.uniform(kn[i], (), minval=r[0], maxval=r[1]) * nov  # noqa: E731
    u = lambda i, lo, hi: jax.random.uniform(k[i], (), minval=lo, maxval=hi)
    level = jnp.clip(jnp.asarray(bimanual, jnp.float32), 0.0, 1.0)
    e_par = jax.random.uniform(kc[0], (), minval=PARALLEL_EXP[0], maxval=PARALLEL_EXP[1])
    e_pre = jax.random.uniform(kc[1], (), minval=ANTICIPATE_EXP[0], maxval=ANTICIPATE_EXP[1])
    speed, reaction = u(0, *SPEED_RANGE), u(3, *REACTION_RANGE)
    slowness = jnp.sqrt((SPEED_MID / speed) * (reaction / REACTION_MID))
    pauses = pause_scale / speed_scale * slowness**pause_pace
    return UserParams(
        speed=speed * speed_scale,
        offhand=u(1, 0.75, 0.95),
        dominant=(jax.random.uniform(k[2]) < 0.8).astype(jnp.int32),  # most are right-handed
        reaction=reaction / speed_scale,
        hesitation_rate=u(4, 0.03, 0.15),
        hesitation_s=u(5, 0.4, 2.0) / speed_scale,
        tremor=u(6, 0.0008, 0.0025),
        curvature=u(7, 0.0, 0.35),
        grasp_fail=u(8, 0.03, 0.25),
        precision=u(9, 0.0002, 0.0008),
        speed_scale=jnp.asarray(speed_scale, jnp.float32),
        place_miss=jax.random.uniform(
            kp[0], (), minval=PLACE_MISS_RANGE[0], maxval=PLACE_MISS_RANGE[1]
        )
        * place_miss_scale,
        place_err=jax.random.uniform(
            kp[1], (), minval=PLACE_ERR_RANGE[0], maxval=PLACE_ERR_RANGE[1]
        ),
        reach_across=jax.random.uniform(
            kr[0], (), minval=REACH_ACROSS_RANGE[0], maxval=REACH_ACROSS_RANGE[1]
        ),
        relay=jax.random.uniform(kr[1], (), minval=RELAY_RANGE[0], maxval=RELAY_RANGE[1]),
        parallel=level**e_par,
        anticipate=level**e_pre,
        think_s=_log_uniform(kc[2], *THINK_S_RANGE) * pauses,
        phase_think=_log_uniform(kc[3], *PHASE_THINK_RANGE, shape=(6,)),
        look_p=jax.random.uniform(kc[4], (), minval=LOOK_P_RANGE[0], maxval=LOOK_P_RANGE[1]),
        look_s=_log_uniform(kc[5], *LOOK_S_RANGE) * pauses,
        phase_skill=_log_uniform(kl[0], *PHASE_SKILL_RANGE, shape=(6,)) ** phase_spread,
        phase_miss=_mean_one_log_uniform(kl[1], *PHASE_MISS_RANGE, phase_spread, shape=(6,)),
        regrasp_p=habit(0, REGRASP_RANGE),
        abort_p=habit(1, ABORT_RANGE),
        retarget_p=habit(2, RETARGET_RANGE),
        wrong_peg_p=habit(3, WRONG_PEG_RANGE),
        misplace_p=habit(4, MISPLACE_RANGE),
        idle_look_rate=habit(5, IDLE_LOOK_RANGE),
    )


def _mean_one_log_uniform(key, lo, hi, spread, shape=()):
    """Log-uniform in ``[lo, hi] ** spread``, divided by its mean (so the mean is 1)."""
    a, b = spread * jnp.log(lo), spread * jnp.log(hi)
    x = jnp.exp(jax.random.uniform(key, shape, minval=a, maxval=b))
    mean = jnp.where(b > a, (jnp.exp(b) - jnp.exp(a)) / jnp.maximum(b - a, 1e-12), 1.0)
    return x / mean


def episode_form(user: UserParams, key: jax.Array, spread=1.0, phase_spread=1.0) -> UserParams:
    """``user`` as they perform one episode (the form of the day, ranges above).

    ``spread`` 0 returns ``user`` unchanged; the factors come from ``key`` alone, so an
    episode's form does not depend on which other episodes are generated with it. The pace
    factor keeps the mean speed only approximately (it is near 1 on a narrow range). The
    per-phase work and miss factors come from a fold of ``key`` apart from the others and
    their log-widths are also times ``phase_spread`` (0: none, as for the user's own).
    """
    k_pace, k_pause, k_phase = jax.random.split(key, 3)
    k_work, k_miss, k_pmiss = jax.random.split(jax.random.fold_in(key, 1), 3)
    pace = jnp.exp(
        jax.random.uniform(
            k_pace,
            (),
            minval=spread * jnp.log(EPISODE_PACE_RANGE[0]),
            maxval=spread * jnp.log(EPISODE_PACE_RANGE[1]),
        )
    )
    pause = _mean_one_log_uniform(k_pause, *EPISODE_PAUSE_RANGE, spread)
    phase = _mean_one_log_uniform(k_phase, *EPISODE_PHASE_RANGE, spread, shape=(6,))
    ps = spread * phase_spread
    work = _mean_one_log_uniform(k_work, *EPISODE_WORK_RANGE, ps, shape=(6,))
    miss = _mean_one_log_uniform(k_miss, *EPISODE_MISS_RANGE, ps) * _mean_one_log_uniform(
        k_pmiss, *EPISODE_PHASE_MISS_RANGE, ps, shape=(6,)
    )
    return user.replace(
        speed=user.speed * pace,
        reaction=user.reaction / pace,
        hesitation_s=user.hesitation_s / pace,
        think_s=user.think_s * pause,
        look_s=user.look_s * pause,
        phase_think=user.phase_think * phase,
        phase_skill=user.phase_skill * work,
        phase_miss=user.phase_miss * miss,
    )


def at_phase(user: UserParams, phase, spread=1.0) -> UserParams:
    """``user`` while working towards phase ``phase + 1`` (clipped to 5; ``phase`` the
    current phase, a scalar), as the SPARTAN operator reads them: speed times that phase's
    ``phase_skill``, reaction and hesitations divided by it, ``place_miss`` times its
    ``phase_miss`` and capped at PLACE_MISS_CAP (or the user's own, if higher). A skill
    above 1 makes the hand no quicker than the population's quickest: speed at most the top
    of SPEED_RANGE, reaction at least the bottom of REACTION_RANGE (times ``speed_scale``,
    pulled toward the midpoints by the pace ``spread`` as :func:`compress_pace` does), or
    the user's own if quicker still. Ones leave the user's bits unchanged."""
    k = jnp.clip(phase + 1, 0, 5)
    skill = user.phase_skill[k]
    s = user.speed_scale
    v_top = SPEED_MID * s * (SPEED_RANGE[1] / SPEED_MID) ** spread
    r_low = REACTION_MID / s * (REACTION_RANGE[0] / REACTION_MID) ** spread
    return user.replace(
        speed=jnp.minimum(user.speed * skill, jnp.maximum(v_top, user.speed)),
        reaction=jnp.maximum(user.reaction / skill, jnp.minimum(r_low, user.reaction)),
        hesitation_s=user.hesitation_s / skill,
        place_miss=jnp.minimum(
            user.place_miss * user.phase_miss[k], jnp.maximum(PLACE_MISS_CAP, user.place_miss)
        ),
    )


def sample_users(
    key: jax.Array,
    n: int,
    speed_scale: float = 1.0,
    place_miss_scale: float = 1.0,
    bimanual: float = BIMANUAL_DEFAULT,
    pause_scale: float = 1.0,
    phase_spread: float = 1.0,
    pause_pace: float = PAUSE_PACE,
    novice: float = 0.0,
) -> UserParams:
    """``n`` users, stacked on a leading axis."""
    return jax.vmap(
        lambda k: sample_user(
            k,
            speed_scale,
            place_miss_scale,
            bimanual,
            pause_scale,
            phase_spread,
            pause_pace,
            novice,
        )
    )(jax.random.split(key, n))


def compress_pace(user: UserParams, spread) -> UserParams:
    """The user with speed and reaction time pulled toward the population's midpoints.

    In log space: ``x -> mid * (x / mid) ** spread`` with ``mid`` the geometric midpoint of
    the drawn range times the user's ``speed_scale`` (divided, for the reaction), so
    ``spread`` 1 keeps the user, 0 gives every user the midpoint pace, and 0.5 halves each
    user's log-distance from it. The other fields (handedness, tremor, hesitations, misses)
    are kept. Works on one user or a stack.
    """
    s = user.speed_scale
    v_mid, r_mid = SPEED_MID * s, REACTION_MID / s
    return user.replace(
        speed=v_mid * (user.speed / v_mid) ** spread,
        reaction=r_mid * (user.reaction / r_mid) ** spread,
    )
