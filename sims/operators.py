"""The human-like bimanual operator of the SPARTAN task.

``op = init_operator(key)``; each control tick
``op, action, (verb, target) = operator_step(user, op, env_state, phase, key)``.
Pure and jittable; vmap over scenes at the edge. The modes and their labels live in
:mod:`sims.operator_modes`, the work choice in :mod:`sims.operator_choice`, the motion
law in :mod:`sims.operator_motion`, each mode's goal, speed and tolerance and what an arm
sees in :mod:`sims.operator_arm`, the state machine's table of named transitions (each
with its condition, target mode and effect) in :mod:`sims.operator_transitions` and the
constants in :mod:`sims.operator_params`; import each name from its module.

How it works. Each arm runs a small state machine (``MODES``, ``TRANSITIONS``). An idle arm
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

Novice habits (per user, ``sims.users``: ``regrasp_p``, ``abort_p``, ``retarget_p``,
``wrong_peg_p``, ``misplace_p``, ``idle_look_rate``, scaled by the population's ``sim.novice``;
0: none of them, bit for bit the operator without them): a grasp that caught its ring is let
go and made again (grasp, release, grasp <ring>); a new reach is broken off part way (reach
<ring>, then null and a planning pause) or sets off for another ring and turns to the right
one (reach <wrong ring>, reach <ring>; back to rest if the meant ring was taken meanwhile); a
carry sets off for a peg of the hand's half that the phase does not use and turns to the
destination (reach <wrong peg>, reach <dest>), or puts the ring down on such a peg (release
<wrong peg>), from where it is moved again as a ring not yet in place (a ring moved twice);
and while both hands rest, one looks around: it moves off the board, over the centre strip or
over a peg of its half and back (reach <outside>, <inside> or <peg>, then null; ``LOOK``).
The wrong ring and peg are drawn by :func:`sims.operator_arm.habit_targets`, the look's point
by :func:`sims.operator_arm.look_point`; the draws come from folds of the tick's key of their
own, so the other draws do not move.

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
each mode maps to a verb and a target (``LABEL``): reach <ring> while
approaching, grasp <ring> while descending, closing and lifting, reach <dest>
while carrying, release <dest> while lowering, opening and withdrawing,
reach/release <other arm> in a handover, release <ring> after a missed grasp (or a
regrasp), reach <outside>/<inside>/<peg> while looking around, and null when idle.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sims import board_state as B
from sims import operator_table
from sims.env import EnvState
from sims.operator_arm import (
    MODE_MOVING,
    MODE_TREMOR,
    checks,
    goal_points,
    habit_targets,
    look_point,
    motion,
    pre_position,
    roll_rate,
    take_work,
)
from sims.operator_modes import (
    CHAINED,
    GRIP,
    IDLE,
    OperatorState,
    labels_of,
)
from sims.operator_params import (
    CHAIN_REACT,
    GRASP_FAIL_SCALE,
    PACE_SPREAD,
    PLACE_DEPTH_X,
    PLACE_MISS_MAX,
    REACT_SCALE,
    REACT_SHAPE,
    WAIT_MAX_S,
)
from sims.operator_transitions import TRANSITIONS, Draws, Tick, record_of
from sims.users import ABORT_AFTER_S, UserParams, at_phase, compress_pace

__all__ = [
    "arm_update",
    "operator_step",
]


def _draws(arm, user: UserParams, op: OperatorState, phase, key, ctrl_dt) -> Draws:
    # Seven keys (the last one unused), then the placement and the coordination draws from
    # separate folds of the key: each draw keeps its key whatever other draws are added.
    k_react, k_hes, k_hlen, k_trem, k_bow, k_miss, _ = jax.random.split(key, 7)
    k_pmiss, k_pang, k_psize = jax.random.split(jax.random.fold_in(key, 7), 3)
    k_par, k_pre, k_think, k_look, k_llen = jax.random.split(jax.random.fold_in(key, 8), 5)
    miss = (jax.random.uniform(k_miss) < GRASP_FAIL_SCALE * user.grasp_fail) & (op.misses[arm] < 2)
    # Releases: a misaimed one (over a peg only: a slot is wide) with the user's probability,
    # no more than PLACE_MISS_MAX in a row for one ring; the error is drawn when the carry
    # starts (the hand aims for where it believes the peg is).
    p_draw = (jax.random.uniform(k_pmiss) < user.place_miss) & (
        op.place_misses[arm] < PLACE_MISS_MAX
    )
    p_draw = p_draw & (op.dest_loc[arm] < 8)
    ang = jax.random.uniform(k_pang, maxval=2 * jnp.pi)
    p_dir = jnp.array([PLACE_DEPTH_X * jnp.cos(ang), jnp.sin(ang), 0.0])
    p_err = user.place_err * jax.random.uniform(k_psize, minval=0.8, maxval=1.25)
    place_off = jnp.where(p_draw, p_err * p_dir / jnp.linalg.norm(p_dir), jnp.zeros(3))
    # Gamma-distributed (not exponential) so that a delay is rarely several times its mean.
    react = jax.random.gamma(k_react, REACT_SHAPE) / REACT_SHAPE * user.reaction / ctrl_dt
    tremor = 0.85 * op.tremor[arm] + jnp.sqrt(1 - 0.85**2) * user.tremor * jax.random.normal(
        k_trem, (3,)
    )
    # The planning pause (gamma, shape 4, mean ``think_s``) and, with the user's ``look_p``, a
    # long look at the board (gamma, shape 2, mean ``look_s``), both times the user's factor
    # for the phase being worked towards.
    think_s = jax.random.gamma(k_think, 4.0) / 4.0 * user.think_s
    look = jax.random.uniform(k_look) < user.look_p
    think_s = think_s + jnp.where(look, jax.random.gamma(k_llen, 2.0) / 2.0 * user.look_s, 0.0)
    # The novice habits' draws, from a fold of their own (none of the draws above moves).
    k_rg, k_ru, k_cu, k_ht, k_lk, k_lp = jax.random.split(jax.random.fold_in(key, 9), 6)
    look_at, look_loc = look_point(arm, jax.random.uniform(k_lp, (5,)))
    habit_s = jax.random.uniform(k_ht, minval=ABORT_AFTER_S[0], maxval=ABORT_AFTER_S[1])
    return Draws(
        miss=miss,
        place_off=place_off,
        react=REACT_SCALE * react,
        hes=jax.random.uniform(k_hes) < user.hesitation_rate * ctrl_dt,
        hes_len=jax.random.gamma(k_hlen, 2.0) / 2.0 * user.hesitation_s / ctrl_dt,
        bow=jax.random.normal(k_bow, (3,)) * jnp.array([1.0, 1.0, 0.3]),
        tremor=tremor,
        par_u=jax.random.uniform(k_par),
        pre_u=jax.random.uniform(k_pre),
        think_s=think_s * user.phase_think[jnp.clip(phase + 1, 0, 5)],
        regrasp=jax.random.uniform(k_rg) < user.regrasp_p,
        reach_u=jax.random.uniform(k_ru),
        carry_u=jax.random.uniform(k_cu),
        habit_t=(habit_s / ctrl_dt).astype(jnp.int32),
        look=jax.random.uniform(k_lk) < user.idle_look_rate * ctrl_dt,
        look_point=look_at,
        look_loc=look_loc,
    )


def _commit(t: Tick, nxt, rec: dict) -> OperatorState:
    """The operator after one arm's tick: the fired transition's effects, a reaction delay
    at every new sub-movement, hesitations while moving; nothing changes while the arm is
    still waiting (``wait`` > 0) but the tremor (and the jaws keep their command)."""
    op, arm, mode, d, ctrl_dt = t.op, t.arm, t.mode, t.draws, t.ctrl_dt
    changed = nxt != mode
    # Within one action (descend-close-lift, lower-open-withdraw, ...) the sub-movements
    # flow into each other: only a short pause, not a full reaction time.
    chained = jnp.asarray(CHAINED)[mode, nxt] | rec["chained"]
    react = jnp.where(chained, CHAIN_REACT * d.react, d.react) + rec["handoff"]
    hes = d.hes & jnp.asarray(MODE_MOVING)[mode] & (op.wait[arm] <= 0)
    wait = jnp.where(changed, react, jnp.where(hes, d.hes_len, op.wait[arm] - 1))
    wait = jnp.clip(wait, 0, WAIT_MAX_S / ctrl_dt).astype(jnp.int32)
    keep = op.wait[arm] > 0
    nxt = jnp.where(keep, mode, nxt)
    # A hand that becomes free draws afresh whether it may overlap the other and whether it
    # will pre-position, and the operator pauses before the next piece of work.
    free = ~keep & rec["freed"]
    think = jnp.maximum(op.think, (d.think_s / ctrl_dt).astype(jnp.int32))

    def pick(new, old):
        return jnp.where(keep, old, new)

    def put(field, new):
        return getattr(op, field).at[arm].set(pick(new, getattr(op, field)[arm]))

    return op.replace(
        mode=op.mode.at[arm].set(nxt),
        ring=put("ring", jnp.where(nxt == IDLE, -1, rec["ring"])),
        dest=put("dest", rec["dest"]),
        dest_loc=put("dest_loc", rec["dest_loc"]),
        anchor=put("anchor", rec["anchor"]),
        wait=op.wait.at[arm].set(jnp.where(keep, op.wait[arm] - 1, wait)),
        bow=put("bow", jnp.where(changed, d.bow, op.bow[arm])),  # a fresh path bow
        tremor=op.tremor.at[arm].set(d.tremor),
        miss=put("miss", rec["miss"]),
        misses=put("misses", rec["misses"]),
        give=put("give", rec["give"]),
        place_off=put("place_off", rec["place_off"]),
        place_misses=put("place_misses", rec["place_misses"]),
        par_u=op.par_u.at[arm].set(jnp.where(free, d.par_u, op.par_u[arm])),
        pre_u=op.pre_u.at[arm].set(jnp.where(free, d.pre_u, op.pre_u[arm])),
        think=jnp.where(free, think, op.think),
        quirk=put("quirk", rec["quirk"]),
        quirk_t=put("quirk_t", rec["quirk_t"]),
        alt_ring=put("alt_ring", rec["alt_ring"]),
        alt_dest=put("alt_dest", rec["alt_dest"]),
        alt_loc=put("alt_loc", rec["alt_loc"]),
        regrasped=put("regrasped", rec["regrasped"]),
    )


# ----------------------------------------------------------------- one arm, both arms
def arm_update(arm, user: UserParams, op: OperatorState, env: EnvState, phase, key, ctrl_dt):
    """Advances arm ``arm``'s state machine one tick; returns (op, velocity (4,), grip)."""
    other = 1 - arm
    ring_loc = B.ring_location(env.ring_pos)
    g = goal_points(arm, op, env)
    v, reached = motion(arm, user, op, g, ctrl_dt)
    work = take_work(arm, user, op, env, phase, ring_loc)
    work["pre"] = pre_position(arm, user, op, env, phase, ring_loc, work)
    # The wrong ring and peg of the novice habits, by random priorities of their own fold.
    k_ring, k_peg = jax.random.split(jax.random.fold_in(key, 10))
    work["habit"] = habit_targets(
        arm,
        op,
        env,
        phase,
        ring_loc,
        work,
        jax.random.uniform(k_ring, (4,)),
        jax.random.uniform(k_peg, (B.N_PEGS,)),
    )
    t = Tick(
        arm=arm,
        other=other,
        mode=op.mode[arm],
        ring=op.ring[arm],
        tip=g["tip"],
        home=g["home"],
        give=op.give[arm],
        other_mode=op.mode[other],
        other_ring=op.ring[other],
        reached=reached,
        work=work,
        checks=checks(arm, op, env, ring_loc, g),
        draws=_draws(arm, user, op, phase, key, ctrl_dt),
        op=op,
        ctrl_dt=ctrl_dt,
        user=user,
    )
    nxt, _, rec = operator_table.step(TRANSITIONS, t.mode, t, record_of(arm, op))
    v = jnp.where(op.wait[arm] > 0, jnp.zeros(3), v) + jnp.asarray(MODE_TREMOR)[t.mode] * (
        t.draws.tremor
    )
    vroll = roll_rate(arm, op, env, g)
    return _commit(t, nxt, rec), jnp.append(v, vroll), jnp.asarray(GRIP)[t.mode]


def operator_step(user: UserParams, op: OperatorState, env: EnvState, phase, key, ctrl_dt=0.1):
    """One tick of both arms: returns (op, action (2, 5), (verb (2,), target (2,)))."""
    user = at_phase(compress_pace(user, PACE_SPREAD), phase, PACE_SPREAD)
    first = user.dominant
    k1, k2 = jax.random.split(key)
    op, v1, g1 = arm_update(first, user, op, env, phase, k1, ctrl_dt)
    op, v2, g2 = arm_update(1 - first, user, op, env, phase, k2, ctrl_dt)
    op = op.replace(think=jnp.maximum(op.think - 1, 0))
    vel = jnp.where(first == 0, jnp.stack([v1, v2]), jnp.stack([v2, v1]))
    grip = jnp.where(first == 0, jnp.stack([g1, g2]), jnp.stack([g2, g1]))
    action = jnp.concatenate([vel, grip[:, None]], axis=1)
    return op, action, labels_of(op)
