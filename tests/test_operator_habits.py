"""The SPARTAN operator's novice habits (``sims.users``: ``regrasp_p``, ``abort_p``,
``retarget_p``, ``wrong_peg_p``, ``misplace_p``, ``idle_look_rate``).

Compared against: each habit's configured chance (hand-built boards, one tick of one arm
over 4000 keys: the share of ticks on which the habit starts lies within 4.5 binomial
standard deviations of the user's probability), the label table (what an annotator gives
each step of the habit), and the operator with the habits off (``novice`` 0: none of them
starts, and no other field of the users moves).
"""

import functools
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from sims import board_state as B
from sims import layout as L
from sims import operator_choice as OC
from sims import operator_modes as OM
from sims import operator_motion as OMO
from sims import operator_params as OPR
from sims import operators as O
from sims import users as U
from sims import vocab as V
from sims.operator_modes import _LOC_TARGET, Q_ABORT, Q_NONE, Q_RETARGET, Q_WRONG_PEG
from tests.test_operators import _ops, _phase4_board, _still_user

N_KEYS = 4000
REACH, GRASP, RELEASE = (V.VERBS.index(v) for v in ("reach", "grasp", "release"))


def _habits(**p):
    """The test user (no tremor, no pauses, fully two-handed) with the given habit chances
    and the others zero."""
    z = dict(
        regrasp_p=0.0,
        abort_p=0.0,
        retarget_p=0.0,
        wrong_peg_p=0.0,
        misplace_p=0.0,
        idle_look_rate=0.0,
    )
    z.update(p)
    return _still_user().replace(**{k: jnp.float32(v) for k, v in z.items()})


_ENV_FIELDS = ("ring_pos", "ring_quat", "held", "grip", "tip")


def _env_of(e: dict):
    return SimpleNamespace(data=SimpleNamespace(qvel=e["qvel"]), **{k: e[k] for k in _ENV_FIELDS})


@functools.cache
def _step(arm):
    def one(user, op, env, phase, key):
        return O.arm_update(arm, user, op, _env_of(env), phase, key, 0.1)[0]

    return jax.jit(jax.vmap(one, in_axes=(None, None, None, None, 0)))


def _ticks(arm, user, op, env, phase):
    """One tick of arm ``arm`` for each of N_KEYS keys: the operators after it (stacked)."""
    keys = jax.random.split(jax.random.PRNGKey(11), N_KEYS)
    e = {k: jnp.asarray(getattr(env, k)) for k in _ENV_FIELDS}
    e["qvel"] = jnp.asarray(env.data.qvel)
    e["grip"] = e["grip"].astype(jnp.float32)
    return _step(arm)(user, op, e, jnp.int32(phase), keys)


def _near(count, p, what):
    sd = np.sqrt(N_KEYS * p * (1 - p))
    assert abs(count - N_KEYS * p) <= 4.5 * sd + 1, (what, count / N_KEYS, p)


def _labels(op, arm):
    verb, target = OM.labels_of(op)
    return int(verb[arm]), int(target[arm])


def _grasp_env():
    """Ring 0 (red) on the board on the left half, held by the left arm whose jaws just
    closed on its rim; the others on the right half."""
    z = L.RING_TUBE + 1e-4
    pos = jnp.array(
        [(-0.075, 0.0, z), (0.075, 0.0, z), (0.036, -0.048, z), (0.03, 0.0, z)], jnp.float32
    )
    gp = OMO.grasp_point(0, pos[0], False)
    tip = jnp.stack([gp, jnp.asarray(L.TIP_HOME[1])])
    return SimpleNamespace(
        ring_pos=pos,
        ring_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (4, 1)),
        data=SimpleNamespace(qvel=jnp.zeros(36)),
        held=jnp.array([0, -1], jnp.int32),
        grip=jnp.array([0.0, 1.0]),
        tip=jnp.concatenate([tip, jnp.zeros((2, 1))], 1),
    )


def test_a_regrasp_lets_go_of_a_caught_ring_and_grasps_it_again_at_its_rate():
    """Jaws closed on ring 0 (held): with ``regrasp_p`` 0.3 about 30 % of the ticks go to
    ``miss`` (open and back off up, labelled release <red ring>, not counted as a missed
    grasp), the rest lift (grasp <red ring>); once regrasped, never again for this ring; from
    the backed-off point the hand descends again (grasp <red ring>): grasp, release, grasp on
    the same ring. ``regrasp_p`` 0: always a lift."""
    env = _grasp_env()
    green = L.PEG_OF_COLOUR["green"]
    op = _ops(
        [OM.CLOSE, OM.IDLE],
        ring=jnp.array([0, -1], jnp.int32),
        dest_loc=jnp.array([green, 0], jnp.int32),
        dest=jnp.array([(*L.PEG_XY[green], OC.PEG_DROP_Z), (0, 0, 0)], jnp.float32),
    )
    assert _labels(op, 0) == (GRASP, V.T_RING["red"])
    out = _ticks(0, _habits(regrasp_p=0.3), op, env, 0)
    mode = np.asarray(out.mode[:, 0])
    assert set(np.unique(mode)) <= {OM.MISS, OM.LIFT}
    _near(int(np.sum(mode == OM.MISS)), 0.3, "regrasp")
    regr = mode == OM.MISS
    assert np.all(np.asarray(out.regrasped[:, 0]) == regr)
    assert np.all(np.asarray(out.misses[:, 0]) == 0)  # a regrasp is not a missed grasp
    i = int(np.argmax(regr))
    after = jax.tree_util.tree_map(lambda a: a[i], out)
    assert _labels(after, 0) == (RELEASE, V.T_RING["red"])
    # At most once per ring: a regrasped hand lifts.
    again = _ticks(
        0, _habits(regrasp_p=0.9), op.replace(regrasped=jnp.array([True, False])), env, 0
    )
    assert np.all(np.asarray(again.mode[:, 0]) == OM.LIFT)
    assert np.all(np.asarray(_ticks(0, _habits(), op, env, 0).mode[:, 0]) == OM.LIFT)
    # Backed off (at its anchor, jaws open, the ring released): down again onto the same ring.
    env_open = SimpleNamespace(
        **{**vars(env), "held": -jnp.ones(2, jnp.int32), "grip": jnp.ones(2)}
    )
    env_up = SimpleNamespace(**{**vars(env_open), "tip": env.tip.at[0, 2].add(OPR.MISS_UP)})
    back = after.replace(wait=jnp.zeros(2, jnp.int32))
    op2, _, _ = O.arm_update(0, _habits(), back, env_up, jnp.int32(0), jax.random.PRNGKey(1), 0.1)
    assert int(op2.mode[0]) == OM.DESCEND and _labels(op2, 0) == (GRASP, V.T_RING["red"])


def test_a_new_reach_is_broken_off_or_heads_for_the_wrong_ring_at_its_rates():
    """Phase-4 board, both arms idle, the left arm has work: with ``abort_p`` 0.2 and
    ``retarget_p`` 0.25 a new reach is marked to be broken off in about 20 % of the ticks
    (reach <the ring on offer>) and heads for another ring in about 25 % (reach <that
    ring>, the ring on offer kept as ``alt_ring``), each with ABORT_AFTER_S of moving left;
    both zero: plain reaches."""
    env = _phase4_board()
    op = _ops([OM.IDLE, OM.IDLE], par_u=jnp.array([0.0, 0.0]))
    plain = _ticks(0, _habits(), op, env, 4)
    assert np.all(np.asarray(plain.mode[:, 0]) == OM.REACH)
    assert np.all(np.asarray(plain.quirk[:, 0]) == Q_NONE)
    ring = int(plain.ring[0, 0])
    out = _ticks(0, _habits(abort_p=0.2, retarget_p=0.25), op, env, 4)
    assert np.all(np.asarray(out.mode[:, 0]) == OM.REACH)
    q = np.asarray(out.quirk[:, 0])
    _near(int(np.sum(q == Q_ABORT)), 0.2, "abort")
    _near(int(np.sum(q == Q_RETARGET)), 0.25, "retarget")
    rings, alt = np.asarray(out.ring[:, 0]), np.asarray(out.alt_ring[:, 0])
    assert np.all(alt == ring)
    assert np.all(rings[q != Q_RETARGET] == ring) and np.all(rings[q == Q_RETARGET] != ring)
    assert len(np.unique(rings[q == Q_RETARGET])) >= 2  # the wrong ring varies
    t = np.asarray(out.quirk_t[:, 0]) * 0.1
    lo, hi = U.ABORT_AFTER_S
    assert t.min() >= lo - 0.1 and t.max() <= hi
    verb, target = jax.vmap(OM.labels_of)(out)
    colours = np.asarray([V.T_RING[c] for c in L.RING_COLOURS])
    assert np.all(np.asarray(verb[:, 0]) == REACH)
    assert np.all(np.asarray(target[:, 0]) == colours[rings])


def _reaching(quirk, quirk_t, ring, alt_ring):
    env = _phase4_board()
    op = _ops(
        [OM.REACH, OM.IDLE],
        ring=jnp.array([ring, -1], jnp.int32),
        alt_ring=jnp.array([alt_ring, -1], jnp.int32),
        quirk=jnp.array([quirk, 0], jnp.int32),
        quirk_t=jnp.array([quirk_t, 0], jnp.int32),
        dest_loc=jnp.array([B.LOC_OUTSIDE, 0], jnp.int32),
    )
    return env, op


def test_a_broken_off_reach_goes_back_to_rest_and_a_wrong_ring_is_turned_from():
    """A reach marked to be broken off keeps reaching (reach <ring>) while its time of
    moving lasts, counting it down, then goes back to rest (null) with a planning pause; a
    reach heading for the wrong ring (ring 1) turns to the meant one (ring 0: reach <red
    ring>, the same mode) when its time is up, or goes back to rest if the other hand holds
    the meant ring by then."""
    user = _habits().replace(think_s=jnp.float32(2.0), phase_think=jnp.ones(6))
    key = jax.random.PRNGKey(3)
    env, op = _reaching(Q_ABORT, 5, 0, 0)
    op1, _, _ = O.arm_update(0, user, op, env, jnp.int32(4), key, 0.1)
    assert int(op1.mode[0]) == OM.REACH and int(op1.quirk_t[0]) == 4
    assert _labels(op1, 0) == (REACH, V.T_RING["red"])
    env, op = _reaching(Q_ABORT, 0, 0, 0)
    op1, _, _ = O.arm_update(0, user, op, env, jnp.int32(4), key, 0.1)
    assert int(op1.mode[0]) == OM.IDLE and int(op1.quirk[0]) == Q_NONE
    assert _labels(op1, 0) == (V.NULL_VERB, V.NULL_TARGET) and int(op1.think) > 0
    env, op = _reaching(Q_RETARGET, 0, 1, 0)
    assert _labels(op, 0) == (REACH, V.T_RING["green"])
    op1, _, _ = O.arm_update(0, user, op, env, jnp.int32(4), key, 0.1)
    assert int(op1.mode[0]) == OM.REACH and int(op1.ring[0]) == 0
    assert _labels(op1, 0) == (REACH, V.T_RING["red"]) and int(op1.quirk[0]) == Q_NONE
    gone = SimpleNamespace(**{**vars(env), "held": jnp.array([-1, 0], jnp.int32)})
    op1, _, _ = O.arm_update(0, user, op, gone, jnp.int32(4), key, 0.1)
    assert int(op1.mode[0]) == OM.IDLE
    # While the right hand reaches for the wrong ring (3) meaning ring 2 (the left half's
    # green-peg ring, first by the priorities), the left hand sees ring 2 as taken.
    loc = B.ring_location(env.ring_pos)
    prio = jnp.tile(jnp.array([1.0, 2.0, 0.0, 3.0]), (6, 1))
    for quirk, want in ((Q_RETARGET, 0), (Q_NONE, 2)):
        right = _ops(
            [OM.IDLE, OM.REACH],
            ring=jnp.array([-1, 3], jnp.int32),
            alt_ring=jnp.array([-1, 2], jnp.int32),
            quirk=jnp.array([0, quirk], jnp.int32),
            ring_prio=prio,
        )
        ring, *_ = OC.choose_work(0, right, env, jnp.int32(4), loc)
        assert int(ring) == want, quirk


def _lifted_env():
    """Ring 0 (red) lifted by the left arm to the carry height, over the yellow peg."""
    env = _phase4_board()
    tip = jnp.array([(*L.PEG_XY[0], OPR.CARRY_Z), tuple(L.TIP_HOME[1])], jnp.float32)
    pos = env.ring_pos.at[0].set(jnp.array([L.PEG_XY[0][0] + 0.008, L.PEG_XY[0][1], OPR.CARRY_Z]))
    return SimpleNamespace(
        **{
            **vars(env),
            "ring_pos": pos,
            "held": jnp.array([0, -1], jnp.int32),
            "grip": jnp.array([0.0, 1.0]),
            "tip": jnp.concatenate([tip, jnp.zeros((2, 1))], 1),
        }
    )


def test_a_carry_heads_for_a_wrong_peg_or_ends_on_one_at_its_rates():
    """Ring 0 lifted in phase 4 (bound outside the board): with ``wrong_peg_p`` 0.2 and
    ``misplace_p`` 0.15 the carry sets off for a peg of the left half (reach <that peg>,
    the destination kept as ``alt_loc``) in about 20 % of the ticks, and is put down on such
    a peg (its destination becomes the peg, no habit pending) in about 15 %; the others go
    outside. A carry heading for the wrong peg turns to the destination (reach <outside>)
    when its time is up. A ring left on a peg that the phase does not use is taken again."""
    env = _lifted_env()
    dest = jnp.array([(-0.115, 0.025, OC.SLOT_DROP_Z), (0, 0, 0)], jnp.float32)
    op = _ops(
        [OM.LIFT, OM.IDLE],
        ring=jnp.array([0, -1], jnp.int32),
        dest_loc=jnp.array([B.LOC_OUTSIDE, 0], jnp.int32),
        dest=dest,
    )
    out = _ticks(0, _habits(wrong_peg_p=0.2, misplace_p=0.15), op, env, 4)
    assert np.all(np.asarray(out.mode[:, 0]) == OM.CARRY)
    q, loc = np.asarray(out.quirk[:, 0]), np.asarray(out.dest_loc[:, 0])
    left = [i for i in range(B.N_PEGS) if L.PEG_XY[i, 0] < 0]
    wrong_way, misplaced = q == Q_WRONG_PEG, (q == Q_NONE) & (loc < B.N_PEGS)
    _near(int(wrong_way.sum()), 0.2, "wrong peg")
    _near(int(misplaced.sum()), 0.15, "misplace")
    assert set(np.unique(loc[wrong_way | misplaced])) <= set(left)
    assert len(np.unique(loc[wrong_way])) >= 3  # any peg of the half (phase 5 uses none)
    assert np.all(loc[~(wrong_way | misplaced)] == B.LOC_OUTSIDE)
    assert np.all(np.asarray(out.alt_loc[:, 0]) == B.LOC_OUTSIDE)
    _, target = jax.vmap(OM.labels_of)(out)
    peg_t = np.asarray(_LOC_TARGET)
    assert np.all(np.asarray(target[:, 0]) == peg_t[loc])
    # Heading for the wrong peg, its time up: turns to the destination in the same carry.
    i = int(np.argmax(wrong_way))
    turning = jax.tree_util.tree_map(lambda a: a[i], out).replace(
        wait=jnp.zeros(2, jnp.int32), quirk_t=jnp.zeros(2, jnp.int32)
    )
    op1, _, _ = O.arm_update(0, _habits(), turning, env, jnp.int32(4), jax.random.PRNGKey(2), 0.1)
    assert int(op1.mode[0]) == OM.CARRY and int(op1.dest_loc[0]) == B.LOC_OUTSIDE
    assert _labels(op1, 0) == (REACH, V.T_OUTSIDE) and int(op1.quirk[0]) == Q_NONE
    # No habit of the carry at 0.
    plain = _ticks(0, _habits(), op, env, 4)
    assert np.all(np.asarray(plain.dest_loc[:, 0]) == B.LOC_OUTSIDE)
    # Moved twice: a ring put down on a black peg in phase 4 -> 5 is offered again.
    board = _phase4_board()
    black = L.BLACK_PEGS[0]
    t = L.RING_TUBE + 1e-4
    board.ring_pos = board.ring_pos.at[0].set(jnp.array([*L.PEG_XY[black], t]))
    loc0 = B.ring_location(board.ring_pos)
    assert int(loc0[0]) == black
    rings = {
        int(OC.choose_work(0, _ops([OM.IDLE, OM.IDLE], ring_prio=p), board, jnp.int32(4), loc0)[0])
        for p in (jnp.tile(jnp.arange(4.0), (6, 1)), jnp.tile(jnp.arange(4.0)[::-1], (6, 1)))
    }
    assert 0 in rings


def test_a_hand_at_rest_looks_around_at_its_rate_only_while_the_other_rests():
    """Both arms idle (a planning pause: no work may start): with ``idle_look_rate`` 1.5 per
    second the right arm starts looking around on about 15 % of the 0.1 s ticks, to a point
    off the board beside its half (reach <outside>), over the centre strip (reach <inside>)
    or over one of its pegs (reach <that peg>), a third each, clear of the pegs' tops; never
    while the other arm works. A looking hand goes back
    to rest (null) at its point, or as soon as the other hand starts work; it takes up work
    of its own from there."""
    env = _phase4_board()
    op = _ops([OM.IDLE, OM.IDLE], think=jnp.int32(50))
    out = _ticks(1, _habits(idle_look_rate=1.5), op, env, 4)
    looking = np.asarray(out.mode[:, 1]) == OM.LOOK
    assert set(np.unique(np.asarray(out.mode[:, 1]))) <= {OM.IDLE, OM.LOOK}
    _near(int(looking.sum()), 0.15, "look around")
    loc = np.asarray(out.dest_loc[looking, 1])
    pt = np.asarray(out.anchor[looking, 1])
    right_pegs = {i for i in range(B.N_PEGS) if L.PEG_XY[i, 0] > 0}
    assert set(np.unique(loc)) == {B.LOC_CENTRE, B.LOC_OUTSIDE} | right_pegs
    for kind in (loc == B.LOC_OUTSIDE, loc == B.LOC_CENTRE, loc < B.N_PEGS):
        _near(int(kind.sum()), looking.sum() / N_KEYS / 3, "where the look goes")
    assert np.all(pt[:, 0] > 0) and np.all(pt[:, 2] > L.PEG_HEIGHT + 0.005)
    off, centre, peg = loc == B.LOC_OUTSIDE, loc == B.LOC_CENTRE, loc < B.N_PEGS
    assert np.all(pt[off, 0] > L.BOARD_HALF[0])
    assert np.all(np.abs(pt[centre, :2]) < np.asarray(L.CENTRE_HALF))
    np.testing.assert_allclose(pt[peg, :2], L.PEG_XY[loc[peg]], atol=1e-6)
    _, target = jax.vmap(OM.labels_of)(out)
    want = {V.T_INSIDE, V.T_OUTSIDE} | {V.T_PEG[c] for c in ("blue", "black", "red")}
    assert set(np.asarray(target[looking, 1])) == want
    busy = op.replace(mode=jnp.array([OM.REACH, OM.IDLE]), ring=jnp.array([0, -1], jnp.int32))
    assert not np.any(np.asarray(_ticks(1, _habits(idle_look_rate=1.5), busy, env, 4).mode[:, 1]))
    assert not np.any(np.asarray(_ticks(1, _habits(), op, env, 4).mode[:, 1]))
    i = int(np.argmax(looking))
    look = jax.tree_util.tree_map(lambda a: a[i], out).replace(wait=jnp.zeros(2, jnp.int32))
    key = jax.random.PRNGKey(4)
    op1, _, _ = O.arm_update(1, _habits(), look, env, jnp.int32(4), key, 0.1)
    assert int(op1.mode[1]) == OM.LOOK  # not there yet, the other at rest
    there = SimpleNamespace(**{**vars(env), "tip": env.tip.at[1, :3].set(look.anchor[1])})
    op1, _, _ = O.arm_update(1, _habits(), look, there, jnp.int32(4), key, 0.1)
    assert int(op1.mode[1]) == OM.IDLE and _labels(op1, 1) == (V.NULL_VERB, V.NULL_TARGET)
    other_goes = look.replace(mode=look.mode.at[0].set(OM.REACH), ring=look.ring.at[0].set(0))
    op1, _, _ = O.arm_update(1, _habits(), other_goes, env, jnp.int32(4), key, 0.1)
    assert int(op1.mode[1]) == OM.IDLE
    free = look.replace(think=jnp.int32(0))
    op1, _, _ = O.arm_update(1, _habits(), free, env, jnp.int32(4), key, 0.1)
    assert int(op1.mode[1]) == OM.REACH


def test_habits_are_per_user_in_their_ranges_and_novice_0_turns_them_off():
    """``sample_users``: each habit's chance is uniform in its range times ``novice`` (so
    users differ: the spread over 400 users is near the uniform's), and ``novice`` 0 gives
    zeros and keeps every other field's bits (the habits come from their own fold)."""
    users = U.sample_users(jax.random.PRNGKey(1), 400, novice=2.0)
    off = U.sample_users(jax.random.PRNGKey(1), 400)
    habits = (
        ("regrasp_p", U.REGRASP_RANGE),
        ("abort_p", U.ABORT_RANGE),
        ("retarget_p", U.RETARGET_RANGE),
        ("wrong_peg_p", U.WRONG_PEG_RANGE),
        ("misplace_p", U.MISPLACE_RANGE),
        ("idle_look_rate", U.IDLE_LOOK_RANGE),
    )
    for f, (lo, hi) in habits:
        x = np.asarray(getattr(users, f)) / 2.0
        assert x.min() >= lo and x.max() <= hi, f
        assert abs(x.std() - (hi - lo) / np.sqrt(12)) < 0.15 * (hi - lo) / np.sqrt(12), f
        assert np.all(np.asarray(getattr(off, f)) == 0), f
    for f in users.__dataclass_fields__:
        if f not in dict(habits):
            assert np.array_equal(np.asarray(getattr(users, f)), np.asarray(getattr(off, f))), f


def _segments(x):
    """Run-length segments of a 1-D array: list of (value, start, length)."""
    out, start = [], 0
    for t in range(1, len(x) + 1):
        if t == len(x) or x[t] != x[start]:
            out.append((int(x[start]), start, t - start))
            start = t
    return out


# Per phase: the coloured pegs that the configuration worked towards leaves empty.
_UNUSED_PEGS = {
    p: {
        V.T_PEG[c]
        for c in ("red", "green", "blue", "yellow")
        if B.CAPACITY[min(p + 1, 5), L.PEG_OF_COLOUR[c]] == 0
    }
    for p in range(6)
}


def test_the_habits_in_whole_rollouts_carry_their_labels(monkeypatch):
    """Two 40 s episodes of the ``tiny`` config on the MuJoCo C path, both users with every
    habit likely. Each habit the stored modes show is labelled as an annotator would label
    it, read from the stored per-arm (verb, target) per tick: a regrasp (``close`` ->
    ``miss`` with the ring held) is grasp <r>, release <r>, grasp <r> on the same ring; a
    broken-off reach (``reach`` -> ``idle``) is reach <ring> then null; a turned reach (the
    target changes inside ``reach``) is reach <ring>, reach <another ring>; a turned carry
    is reach <peg>, reach <another location>; a look around is reach <outside, inside or a
    peg> then null. At least four of the six habits show in these episodes, and the phases
    run in order."""
    from jspartan.config import load_config
    from sims import spartan_task

    cfg = load_config("spartan:tiny", ["sim.physics=mujoco", "sim.episode_s_max=40.0"])
    users = spartan_task.users_of(cfg)
    likely = dict(
        regrasp_p=0.5,
        abort_p=0.15,
        retarget_p=0.3,
        wrong_peg_p=0.6,
        misplace_p=0.2,
        idle_look_rate=0.8,
    )
    forced = users.replace(**{k: jnp.full(cfg.users, v, jnp.float32) for k, v in likely.items()})
    monkeypatch.setattr(spartan_task, "users_of", lambda c: forced)
    out = spartan_task.make_mjc_chunk_runner(cfg)(np.arange(2))
    rings = {V.T_RING[c] for c in L.RING_COLOURS}
    seen = set()
    for e in range(2):
        end = int(out["end"][e])
        ph = out["phase"][e, :end]
        assert np.all(np.diff(ph) >= 0)
        for a in range(2):
            mode = out["mode"][e, :end, a]
            verb, target = out["verb"][e, :end, a], out["target"][e, :end, a]
            held = out["held"][e, :end, a]
            for t in range(1, end - 1):
                p, c = mode[t - 1], mode[t]
                # (``held`` is stored before the tick's physics: the grasp shows at ``t``.)
                if p == OM.CLOSE and c == OM.MISS and held[t] >= 0:
                    seen.add("regrasp")
                    r = target[t - 1]
                    assert (verb[t - 1], verb[t]) == (GRASP, RELEASE) and target[t] == r
                    nxt = t + int(np.argmax(mode[t:] != OM.MISS))
                    assert verb[nxt] == GRASP and target[nxt] == r
                elif p == OM.REACH and c == OM.IDLE:
                    seen.add("abort")
                    assert verb[t - 1] == REACH and target[t - 1] in rings
                    assert (verb[t], target[t]) == (V.NULL_VERB, V.NULL_TARGET)
                elif p == c == OM.REACH and target[t] != target[t - 1]:
                    seen.add("retarget")
                    assert verb[t] == verb[t - 1] == REACH
                    assert {target[t - 1], target[t]} <= rings
                elif p == c == OM.CARRY and target[t] != target[t - 1]:
                    seen.add("wrong peg")
                    pegs = {V.T_PEG[c] for c in V.T_PEG}
                    assert verb[t] == verb[t - 1] == REACH and target[t - 1] in pegs
                elif c == OM.LOOK and p != OM.LOOK:
                    seen.add("look")
                    assert verb[t] == REACH and target[t] not in rings
                    nxt = t + int(np.argmax(mode[t:] != OM.LOOK))
                    if mode[nxt] == OM.IDLE:
                        assert (verb[nxt], target[nxt]) == (V.NULL_VERB, V.NULL_TARGET)
            # A release on a coloured peg that the phase worked towards does not use (relay
            # parks are on black pegs): a misplaced ring.
            for v, s, _ in _segments(verb * 100 + target):
                if v // 100 == RELEASE and (v % 100) in _UNUSED_PEGS[int(ph[s])]:
                    seen.add("misplace")
    assert len(seen) >= 4, seen
