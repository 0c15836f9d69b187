"""The SPARTAN operator's motion law, action chaining and handover gating.

Compared against: the closed-form travel time of the Fitts-like speed law
(the ODE ``d' = -s (1 + d / D)`` integrates to ``t = (D / s) ln((D + d0) / (D + d1))``),
the operator's own label table (chained sub-movements must belong to one labelled
action) and hand-worked boards whose only work for the left arm is a handover.
"""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sims import board_state as B
from sims import layout as L
from sims import operator_choice as C
from sims import operator_modes as OM
from sims import operator_motion as OMO
from sims import operator_params as OPR
from sims import operators as O
from sims import vocab as V


def _travel_time(d0, d1, speed, dt=1e-3):
    """Euler-integrates a straight, unbowed movement from distance d0 until it is within d1."""
    goal = jnp.array([d0, 0.0, 0.0])
    move = jax.jit(OMO.move_velocity, static_argnames="fitts_d")
    t = 0.0
    tip = np.zeros(3)
    while np.linalg.norm(np.asarray(goal) - tip) > d1:
        v, _ = move(jnp.asarray(tip), goal, speed, jnp.zeros(3), 0.0, fitts_d=OMO.FITTS_D)
        tip = tip + dt * np.asarray(v)
        t += dt
    return t


def test_far_movement_time_follows_the_log_law():
    """Outside the slow-down radius the travel time matches the closed form within 1 %."""
    s, r = 0.015, 0.008
    for d0 in (0.03, 0.12):
        want = OMO.FITTS_D / s * np.log((OMO.FITTS_D + d0) / (OMO.FITTS_D + r))
        got = _travel_time(d0, r, s)
        assert abs(got - want) / want < 0.01, (d0, got, want)
    # A reach five times longer takes 3x, not 5x, as long (log law, not constant speed).
    t_short, t_long = _travel_time(0.03, r, s), _travel_time(0.12, r, s)
    assert t_long / t_short < 0.65 * (0.12 - r) / (0.03 - r)


def test_without_fitts_d_the_speed_is_constant_far_from_the_goal():
    """The SARAS operators call ``_move`` without ``fitts_d``: |v| = speed outside the
    slow-down radius, a quarter of it at the goal (hand-worked from the profile); the SPARTAN
    operator's ``NEAR_FLOOR`` sets that fraction (1 mm from the goal: the floor, 4 mm: half)."""
    goal = jnp.array([0.1, 0.0, 0.0])
    for x, want in ((0.0, 0.015), (0.05, 0.015), (0.099, 0.015 * 0.25)):
        v, _ = OMO.move_velocity(jnp.array([x, 0.0, 0.0]), goal, 0.015, jnp.zeros(3), 0.0)
        assert abs(float(jnp.linalg.norm(v)) - want) < 1e-6
    for x, want in ((0.099, 0.015 * OPR.NEAR_FLOOR), (0.096, 0.015 * 0.5)):
        v, _ = OMO.move_velocity(
            jnp.array([x, 0.0, 0.0]), goal, 0.015, jnp.zeros(3), 0.0, floor=OPR.NEAR_FLOOR
        )
        assert abs(float(jnp.linalg.norm(v)) - want) < 1e-6


def test_chained_sub_movements_belong_to_one_labelled_action():
    """Short pauses only between modes with the same (verb, target kind) label."""
    pairs = np.argwhere(OM.CHAINED)
    assert len(pairs) == 7
    for a, b in pairs:
        assert tuple(OM.LABEL[a]) == tuple(OM.LABEL[b]), (OM.MODES[a], OM.MODES[b])
    # Action boundaries keep the full reaction time.
    assert not OM.CHAINED[OM.LIFT, OM.CARRY] and not OM.CHAINED[OM.GIVE_WAIT, OM.GIVE_OPEN]


def _left_only_board():
    """Four rings resting on the left half of the board or table, none on a peg."""
    z = L.RING_TUBE + 1e-4
    pos = jnp.array(
        [(-0.075, 0.0, z), (-0.03, 0.0, z), (-0.115, 0.025, z), (-0.036, 0.048, z)], jnp.float32
    )
    return SimpleNamespace(
        ring_pos=pos, data=SimpleNamespace(qvel=jnp.zeros(36)), held=-jnp.ones(2, jnp.int32)
    )


def _op(other_mode):
    op = OM.init_operator(jnp.array([0, 1], jnp.uint32))
    return op.replace(mode=op.mode.at[1].set(other_mode), dest_loc=op.dest_loc.at[1].set(9))


def _ops(modes, **fields):
    """Operator state of users 0 and 1 with both arms' modes and the given fields set."""
    op = OM.init_operator(jnp.array([0, 1], jnp.uint32))
    return op.replace(mode=jnp.array(modes, jnp.int32), **fields)


def test_handover_waits_for_a_free_receiver():
    """Phase 1 -> 2 moves the rings to the red and blue pegs (right half): from this board the
    left arm can only hand over. It starts when the right arm is idle or carrying or putting
    a ring down, not while the right arm is still picking one up or receiving one."""
    env = _left_only_board()
    ring_loc = B.ring_location(env.ring_pos)
    phase = jnp.int32(1)
    pegs = (L.PEG_OF_COLOUR["red"], L.PEG_OF_COLOUR["blue"])
    for free in (OM.IDLE, OM.CARRY, OM.LOWER, OM.RETREAT):
        ring, loc, _, give = C.choose_work(0, _op(free), env, phase, ring_loc)
        assert int(ring) >= 0 and bool(give) and int(loc) in pegs
    for busy in (OM.REACH, OM.DESCEND, OM.LIFT, OM.RECV_GO, OM.RECV_HOLD):
        ring, *_ = C.choose_work(0, _op(busy), env, phase, ring_loc)
        assert int(ring) == -1, OM.MODES[busy]
    # The right arm has nothing of its own on this board either way.
    op = _op(OM.IDLE).replace(mode=jnp.zeros(2, jnp.int32))
    ring, *_ = C.choose_work(1, op, env, phase, ring_loc)
    assert int(ring) == -1


def test_a_hand_with_nothing_of_its_own_fetches_for_the_other_hand():
    """The left-only board mirrored onto the right half, phase 1 -> 2 (red and blue pegs, right
    half): the right arm's work only. The left arm fetches a ring for it (a handover, destination
    one of those pegs) while the right arm is finishing its own ring (carrying, lowering,
    withdrawing), not while it is idle (it takes the ring itself) or still picking one up."""
    env = _left_only_board()
    env = SimpleNamespace(**{**vars(env), "ring_pos": env.ring_pos * jnp.array([-1.0, 1.0, 1.0])})
    ring_loc = B.ring_location(env.ring_pos)
    phase = jnp.int32(1)
    pegs = (L.PEG_OF_COLOUR["red"], L.PEG_OF_COLOUR["blue"])
    for finishing in (OM.CARRY, OM.LOWER, OM.RETREAT):
        ring, loc, _, give = C.choose_work(0, _op(finishing), env, phase, ring_loc)
        assert int(ring) >= 0 and bool(give) and int(loc) in pegs, OM.MODES[finishing]
        assert float(env.ring_pos[int(ring), 0]) > 0.015  # from the other half
        # A fetched ring is handed over whatever the user's routes (they route own rings).
        ring, loc, _, give = C.choose_work(0, _op(finishing), env, phase, ring_loc, 1.0, 1.0)
        assert int(ring) >= 0 and bool(give) and int(loc) in pegs, OM.MODES[finishing]
    for other in (OM.IDLE, OM.REACH, OM.DESCEND, OM.LIFT, OM.RECV_GO):
        ring, *_ = C.choose_work(0, _op(other), env, phase, ring_loc)
        assert int(ring) == -1, OM.MODES[other]
    # The right arm takes its own rings, no handover.
    op = _op(OM.IDLE).replace(mode=jnp.zeros(2, jnp.int32))
    ring, _, _, give = C.choose_work(1, op, env, phase, ring_loc)
    assert int(ring) >= 0 and not bool(give)


def test_a_ring_for_the_other_half_is_carried_across_or_relayed_on_a_black_peg():
    """The left-only board, phase 1 -> 2 (red and blue pegs, right half). Without routes the
    left arm hands a ring over when the right arm is free and waits while it is busy. With
    the ring's route draw under the user's ``reach_across`` it carries the ring across
    itself (no handover, the peg as destination), busy right arm or not; drawn in the
    ``relay`` band after it, it parks the ring on its inner black peg (peg 1: destination
    that peg's axis at release height), unless a ring is already there. Hand-worked against
    ``layout`` and the route rule of ``choose_work``."""

    env = _left_only_board()
    ring_loc = B.ring_location(env.ring_pos)
    phase = jnp.int32(1)
    blue, red = L.PEG_OF_COLOUR["blue"], L.PEG_OF_COLOUR["red"]
    wp = int(phase) + 1
    for target, far in ((blue, False), (red, True)):
        prio = jnp.ones((6, B.N_LOC)).at[wp, target].set(0.0)
        for other, other_free in ((OM.REACH, False), (OM.IDLE, True)):
            op = _op(other).replace(loc_prio=prio, route_u=jnp.full((6, 4), 0.3))
            # No route: a handover once the right arm is free, else nothing.
            ring, loc, _, give = C.choose_work(0, op, env, phase, ring_loc)
            assert (int(ring) >= 0 and bool(give)) if other_free else int(ring) == -1
            ring, loc, dest, give = C.choose_work(0, op, env, phase, ring_loc, 0.5, 0.0)
            # u = 0.3 < 0.5 to the inner peg; to the far one 0.3 > 0.5 * CROSS_FAR.
            if far:
                assert (int(ring) >= 0 and bool(give)) if other_free else int(ring) == -1
            else:
                assert int(ring) >= 0 and not bool(give) and int(loc) == blue
            ring, loc, dest, give = C.choose_work(0, op, env, phase, ring_loc, 0.1, 0.4)
            assert int(ring) >= 0 and not bool(give) and int(loc) == C.RELAY_PEGS[0] == 1
            np.testing.assert_allclose(np.asarray(dest), [*L.PEG_XY[1], C.PEG_DROP_Z], atol=1e-7)
    # The right arm's relay peg is its own (peg 6), mirrored through the middle.
    np.testing.assert_allclose(L.PEG_XY[C.RELAY_PEGS[1]], -L.PEG_XY[1], atol=1e-7)
    # A ring already on the relay peg: no second one is parked there; the right arm (idle,
    # its half holding the destination) takes that ring itself, without a handover, and the
    # left arm leaves it.
    t = L.RING_TUBE + 1e-4
    env2 = SimpleNamespace(**{**vars(env), "ring_pos": env.ring_pos.at[1].set([*L.PEG_XY[1], t])})
    loc2 = B.ring_location(env2.ring_pos)
    assert int(loc2[1]) == 1
    op = _op(OM.REACH).replace(route_u=jnp.full((6, 4), 0.3))
    ring, loc, _, give = C.choose_work(0, op, env2, phase, loc2, 0.0, 1.0)
    assert int(ring) == -1
    op_r = _op(OM.IDLE).replace(mode=jnp.zeros(2, jnp.int32))
    ring, loc, _, give = C.choose_work(1, op_r, env2, phase, loc2)
    assert int(ring) == 1 and not bool(give) and int(loc) in (blue, red)
    ring, *_ = C.choose_work(0, op_r, env2, phase, loc2)
    assert int(ring) != 1


def test_grasp_point_lies_on_the_rim_of_a_tilted_ring():
    """Compared against the env's own grasp test (``ring_axis_distance``, the distance from a
    point to the ring's centre line): the operator's grasp point is on the rim of rings tilted
    up to 30 degrees (a point on the horizontal circle through the centre would be 3 mm off
    at 17 degrees, beyond ``grasp_tol``), a miss point is ``MISS_OFFSET`` outside it, and for a flat ring it is
    the hand-worked point centre + r * (horizontal unit vector toward the trocar)."""
    from sims import rotations as R
    from sims.tool_geometry import ring_axis_distance

    centre = jnp.array([0.0, 0.0, 0.045])
    for tilt in (0.0, 0.3, 0.52):
        for axis in ((1.0, 0.0, 0.0), (0.6, 0.8, 0.0)):
            q = R.axis_angle(jnp.array(axis), jnp.float32(tilt))
            quats = jnp.tile(q, (4, 1))
            pos = jnp.tile(centre, (4, 1))
            n = R.rotate(q, jnp.array([0.0, 0.0, 1.0]))
            for arm in (0, 1):
                gp = OMO.grasp_point(arm, centre, False, n)
                assert float(ring_axis_distance(gp, pos, quats)[0]) < 1e-5
                miss = OMO.grasp_point(arm, centre, True, n)
                assert abs(float(ring_axis_distance(miss, pos, quats)[0]) - OMO.MISS_OFFSET) < 1e-5
    tro = L.TROCARS[1]
    u = (tro[:2] - np.asarray(centre[:2])) / np.linalg.norm(tro[:2] - np.asarray(centre[:2]))
    want = np.append(np.asarray(centre[:2]) + L.RING_RADIUS * u, 0.045)
    np.testing.assert_allclose(np.asarray(OMO.grasp_point(1, centre, False)), want, atol=1e-7)


def _handover_env(recv_grip, tip):
    """Ring 0 held by the right arm (the giver) at the exchange point; flat rings elsewhere."""
    z = L.RING_TUBE + 1e-4
    pos = jnp.array(
        [tuple(L.EXCHANGE_POINT), (-0.075, 0.0, z), (0.075, 0.0, z), (0.036, -0.048, z)],
        jnp.float32,
    )
    return SimpleNamespace(
        ring_pos=pos,
        ring_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (4, 1)),
        data=SimpleNamespace(qvel=jnp.zeros(36)),
        held=jnp.array([-1, 0], jnp.int32),
        grip=jnp.array([recv_grip, 0.0]),
        tip=jnp.concatenate([jnp.asarray(tip), jnp.zeros((2, 1))], 1),
    )


def _still_user():
    from sims.users import sample_user

    u = sample_user(jax.random.PRNGKey(0))
    # Fully two-handed and without planning pauses: the hand-built boards below test the
    # task's own gating (handovers, pre-positioning, retries), not the turn-taking.
    return u.replace(
        tremor=jnp.float32(0.0),
        hesitation_rate=jnp.float32(0.0),
        parallel=jnp.float32(1.0),
        anticipate=jnp.float32(1.0),
        think_s=jnp.float32(0.0),
        look_p=jnp.float32(0.0),
    )


def test_a_receivers_missed_grasp_is_retried_from_above_and_counted():
    """Hand-built handover: the left arm closed its jaws beside the ring the right arm holds
    at the exchange point without catching it. Like an own-ring miss it opens and backs off
    (``miss``, labelled release <ring> in ``LABEL``) and the miss counts toward the limit of
    two in a row; from there it goes straight back in (``recv_in``), not back to the
    stand-off approach (``recv_go``, a new reach <other arm> while the giver waits)."""
    user = _still_user()
    exch = jnp.asarray(L.EXCHANGE_POINT)
    tip = jnp.stack([exch + jnp.array([-0.012, 0.0, 0.0]), exch + jnp.array([0.008, 0.0, 0.0])])
    op = _ops(
        [OM.RECV_CLOSE, OM.GIVE_WAIT],
        ring=jnp.array([0, 0], jnp.int32),
        give=jnp.array([False, True]),
        anchor=tip,
    )
    phase, key = jnp.int32(1), jax.random.PRNGKey(1)
    op1, _, _ = O.arm_update(0, user, op, _handover_env(0.0, tip), phase, key, 0.1)
    assert int(op1.mode[0]) == OM.MISS and int(op1.misses[0]) == 1
    assert tuple(OM.LABEL[OM.MISS]) == (V.VERBS.index("release"), 1)  # release <ring>
    # Backed off above the ring, jaws open, the delay over: back in for the ring.
    op2 = op1.replace(wait=jnp.zeros(2, jnp.int32))
    tip2 = tip.at[0].set(op1.anchor[0])
    op3, _, _ = O.arm_update(0, user, op2, _handover_env(1.0, tip2), phase, key, 0.1)
    assert int(op3.mode[0]) == OM.RECV_IN and int(op3.ring[0]) == 0


def test_the_giver_holds_the_ring_still_while_waiting():
    """A giver pushed 2 mm off its arrival point while waiting moves back toward it (with a
    zero command, tremor would make the ring drift under the receiver's fine approach)."""
    user = _still_user()
    exch = jnp.asarray(L.EXCHANGE_POINT)
    anchor = jnp.stack([exch + jnp.array([-0.03, 0.0, 0.0]), exch + jnp.array([0.008, 0.0, 0.0])])
    tip = anchor.at[1].add(jnp.array([0.0, 0.002, 0.0]))
    op = _ops(
        [OM.RECV_GO, OM.GIVE_WAIT],
        ring=jnp.array([0, 0], jnp.int32),
        give=jnp.array([False, True]),
        anchor=anchor,
    )
    _, v, _ = O.arm_update(
        1, user, op, _handover_env(1.0, tip), jnp.int32(1), jax.random.PRNGKey(2), 0.1
    )
    back = anchor[1] - tip[1]
    cos = float(jnp.dot(v[:3], back) / (jnp.linalg.norm(v[:3]) * jnp.linalg.norm(back)))
    assert cos > 0.99, v


def test_the_receiver_sets_off_when_the_giver_lifts_the_ring():
    """An idle right arm starts toward the exchange point (``recv_go``, reach <other arm>)
    once the left arm lifts a ring it will hand over; while the left arm is still reaching
    for it or descending onto it the right arm only keeps itself free (setting off then made
    receivers wait 5-20 s at the exchange in the 4-episode run)."""
    user = _still_user()
    env = _left_only_board()
    env = SimpleNamespace(
        **vars(env),
        ring_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (4, 1)),
        grip=jnp.ones(2),
        tip=jnp.concatenate([jnp.asarray(L.TIP_HOME), jnp.zeros((2, 1))], 1),
    )
    for giver_mode, want in ((OM.LIFT, OM.RECV_GO), (OM.DESCEND, OM.IDLE), (OM.REACH, OM.IDLE)):
        op = _ops(
            [giver_mode, OM.IDLE],
            ring=jnp.array([1, -1], jnp.int32),
            give=jnp.array([True, False]),
            dest_loc=jnp.array([L.PEG_OF_COLOUR["red"], 0], jnp.int32),
        )
        op1, _, _ = O.arm_update(1, user, op, env, jnp.int32(1), jax.random.PRNGKey(3), 0.1)
        assert int(op1.mode[1]) == want, OM.MODES[giver_mode]


def test_a_free_hand_pre_positions_over_its_next_ring_while_the_other_finishes():
    """Hand-built end of phase 2 (red and blue pegs, two rings each): the left arm is putting
    the last ring onto the blue peg. The right arm has nothing left in this phase; it moves
    over its ring of phase 3 (the top ring of the red peg, on its side, going to the centre:
    ``pre``, labelled reach <ring> in ``LABEL``), and only once the left arm is putting its
    ring down (not while still carrying it). The blue stack (the left arm's destination,
    covered by the ring coming down) is not a candidate."""
    user = _still_user()
    t = L.RING_TUBE + 1e-4
    red, blue = L.PEG_XY[L.PEG_OF_COLOUR["red"]], L.PEG_XY[L.PEG_OF_COLOUR["blue"]]
    pos = jnp.array([(*red, t), (*red, 3 * t), (*blue, t), (*blue, 0.04)], jnp.float32)
    env = SimpleNamespace(
        ring_pos=pos,
        ring_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (4, 1)),
        data=SimpleNamespace(qvel=jnp.zeros(36)),
        held=jnp.array([3, -1], jnp.int32),
        grip=jnp.array([0.0, 1.0]),
        tip=jnp.concatenate([jnp.asarray(L.TIP_HOME), jnp.zeros((2, 1))], 1),
    )
    assert tuple(OM.LABEL[OM.PRE]) == tuple(OM.LABEL[OM.REACH])
    for other_mode, want in ((OM.LOWER, OM.PRE), (OM.CARRY, OM.IDLE)):
        op = _ops(
            [other_mode, OM.IDLE],
            ring=jnp.array([3, -1], jnp.int32),
            dest_loc=jnp.array([L.PEG_OF_COLOUR["blue"], 0], jnp.int32),
        )
        op1, _, _ = O.arm_update(1, user, op, env, jnp.int32(1), jax.random.PRNGKey(4), 0.1)
        assert int(op1.mode[1]) == want, OM.MODES[other_mode]
        if want == OM.PRE:
            assert int(op1.ring[1]) == 1


def test_the_receivers_closing_tolerance_is_inside_the_envs_grasp_tolerance():
    """The receiver closes within ``TOL_RECV`` of the rim point; the env grasps within its
    ``grasp_tol`` (read from the env's signature): a closing that counts as reached must
    leave at least 1 mm for the jaws' travel and the giver's tremor."""
    import inspect

    from sims import env as E

    grasp_tol = inspect.signature(E.PegRingEnv.__init__).parameters["grasp_tol"].default
    assert OMO.TOL_FINE < OPR.TOL_RECV <= grasp_tol - 0.001


def test_a_receiver_waiting_at_the_stand_off_closes_in_after_a_short_pause():
    """Hand-built handover, the right arm holding ring 0 still at the exchange point. A left
    arm ``RECV_STANDOFF`` outside the rim point (hand-worked: rim point plus that distance
    along the horizontal outward direction) counts as arrived and goes in (``recv_in``); 1 cm
    further out it is still on its way (``recv_go``). Its pause before closing in is ``CHAIN_REACT`` of the reaction delay drawn with the same key
    for a non-chained exit (the giver gave up: ``recv_go`` -> ``idle``), within the one tick
    of integer rounding."""
    user = _still_user()
    exch = jnp.asarray(L.EXCHANGE_POINT)
    rim = OMO.grasp_point(0, exch, False)
    out = np.asarray(rim[:2] - exch[:2]) / np.linalg.norm(np.asarray(rim[:2] - exch[:2]))
    giver_tip = exch + jnp.array([0.008, 0.0, 0.0])
    phase = jnp.int32(1)
    for i in range(4):
        key = jax.random.PRNGKey(10 + i)
        waits = {}
        for dist, giver_mode in (
            (OPR.RECV_STANDOFF, OM.GIVE_WAIT),
            (OPR.RECV_STANDOFF + 0.01, OM.GIVE_WAIT),
        ):
            tip = jnp.stack([rim + dist * jnp.append(jnp.asarray(out), 0.0), giver_tip])
            op = _ops(
                [OM.RECV_GO, giver_mode],
                ring=jnp.array([0, 0], jnp.int32),
                give=jnp.array([False, True]),
                anchor=tip,
            )
            op1, _, _ = O.arm_update(0, user, op, _handover_env(1.0, tip), phase, key, 0.1)
            want = OM.RECV_IN if dist == OPR.RECV_STANDOFF else OM.RECV_GO
            assert int(op1.mode[0]) == want, dist
            waits[dist] = int(op1.wait[0])
        # Same key, the giver no longer giving: the receiver stands down after a full delay.
        tip = jnp.stack([rim + OPR.RECV_STANDOFF * jnp.append(jnp.asarray(out), 0.0), giver_tip])
        op = _ops([OM.RECV_GO, OM.IDLE], ring=jnp.array([0, -1], jnp.int32), anchor=tip)
        op1, _, _ = O.arm_update(0, user, op, _handover_env(1.0, tip), phase, key, 0.1)
        assert int(op1.mode[0]) == OM.IDLE
        full = int(op1.wait[0])
        assert full > 3 and abs(waits[OPR.RECV_STANDOFF] - OPR.CHAIN_REACT * full) <= 1, (
            full,
            waits,
        )


def test_compress_pace_pulls_the_pace_toward_the_midpoint_in_log_space():
    """Hand-worked from the formula ``mid * (x / mid) ** spread``: spread 1 keeps the user,
    0 gives the midpoint (the geometric midpoint of the drawn range, times ``speed_scale`` for
    the speed and divided by it for the reaction), 0.5 the geometric mean of the user and
    the midpoint (speed, reaction); the other fields are kept, and ``speed_scale`` records
    the multiplier."""
    from sims import users as U

    for scale in (1.0, 3.0):
        user = U.sample_users(jax.random.PRNGKey(5), 6, scale)
        np.testing.assert_allclose(np.asarray(user.speed_scale), scale)
        v_mid = np.sqrt(0.012 * 0.024) * scale
        r_mid = np.sqrt(0.3 * 1.2) / scale
        same = U.compress_pace(user, 1.0)
        np.testing.assert_allclose(np.asarray(same.speed), np.asarray(user.speed), rtol=1e-6)
        mid = U.compress_pace(user, 0.0)
        np.testing.assert_allclose(np.asarray(mid.speed), v_mid, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(mid.reaction), r_mid, rtol=1e-6)
        half = U.compress_pace(user, 0.5)
        want_v = np.sqrt(np.asarray(user.speed) * v_mid)
        want_r = np.sqrt(np.asarray(user.reaction) * r_mid)
        np.testing.assert_allclose(np.asarray(half.speed), want_v, rtol=1e-5)
        np.testing.assert_allclose(np.asarray(half.reaction), want_r, rtol=1e-5)
        for f in ("offhand", "tremor", "hesitation_s", "grasp_fail", "dominant"):
            np.testing.assert_array_equal(
                np.asarray(getattr(half, f)), np.asarray(getattr(user, f))
            )
    # The draws themselves are those of the documented ranges (the SARAS task uses them as is).
    k = jax.random.split(jax.random.PRNGKey(7), 10)
    u = U.sample_user(jax.random.PRNGKey(7), 2.0)
    want = jax.random.uniform(k[0], (), minval=0.012, maxval=0.024) * 2.0
    assert float(u.speed) == float(want)
    assert float(u.reaction) == float(jax.random.uniform(k[3], (), minval=0.3, maxval=1.2) / 2.0)
    # The placement fields come from a separate fold of the key, in their documented ranges,
    # the miss probability times ``place_miss_scale``.
    kp = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(7), 1), 2)
    lo, hi = U.PLACE_MISS_RANGE
    assert float(u.place_miss) == float(jax.random.uniform(kp[0], (), minval=lo, maxval=hi))
    lo, hi = U.PLACE_ERR_RANGE
    assert float(u.place_err) == float(jax.random.uniform(kp[1], (), minval=lo, maxval=hi))
    u0 = U.sample_user(jax.random.PRNGKey(7), 2.0, place_miss_scale=0.0)
    assert float(u0.place_miss) == 0.0 and float(u0.speed) == float(u.speed)


def test_the_giver_lets_go_handoff_s_after_its_reaction_to_the_receivers_grasp():
    """Hand-built handover: both jaws on ring 0 at the exchange point. The giver (right arm)
    opens (``give_open``) after a delay of ``HANDOFF_S`` more than the full reaction delay
    drawn with the same key for another non-chained transition (its arrival at the exchange
    point: ``give_go`` -> ``give_wait``), within the one tick of integer rounding."""
    user = _still_user()
    exch = jnp.asarray(L.EXCHANGE_POINT)
    tip = jnp.stack([exch + jnp.array([-0.008, 0.0, 0.0]), exch + jnp.array([0.008, 0.0, 0.0])])
    env = _handover_env(0.0, tip)
    env = SimpleNamespace(**{**vars(env), "held": jnp.array([0, 0], jnp.int32)})
    phase = jnp.int32(1)
    for i in range(4):
        key = jax.random.PRNGKey(20 + i)
        waits = {}
        for mode, want in ((OM.GIVE_WAIT, OM.GIVE_OPEN), (OM.GIVE_GO, OM.GIVE_WAIT)):
            op = _ops(
                [OM.RECV_HOLD, mode],
                ring=jnp.array([0, 0], jnp.int32),
                give=jnp.array([False, True]),
                anchor=tip,
            )
            op1, _, _ = O.arm_update(1, user, op, env, phase, key, 0.1)
            assert int(op1.mode[1]) == want, OM.MODES[mode]
            waits[mode] = int(op1.wait[1])
        assert waits[OM.GIVE_GO] + OPR.HANDOFF_S / 0.1 < OPR.WAIT_MAX_S / 0.1  # not clipped
        assert abs(waits[OM.GIVE_WAIT] - waits[OM.GIVE_GO] - OPR.HANDOFF_S / 0.1) <= 1, waits


def test_no_pre_positioning_while_a_ring_other_than_the_last_one_is_out_of_place():
    """The pre-positioning board of the test above, but ring 2 is off the blue peg, on the
    board and still rolling (so no hand can take it yet): the left arm's ring is not the last
    of the phase, the left arm will take up new work after it, and the right arm stays idle
    (such hovers would stand down within 1.5 s)."""
    user = _still_user()
    t = L.RING_TUBE + 1e-4
    red, blue = L.PEG_XY[L.PEG_OF_COLOUR["red"]], L.PEG_XY[L.PEG_OF_COLOUR["blue"]]
    pos = jnp.array([(*red, t), (*red, 3 * t), (0.0, -0.05, t), (*blue, 0.04)], jnp.float32)
    qvel = jnp.zeros(36).at[12].set(0.05)  # ring 2 moving at 5 cm/s
    env = SimpleNamespace(
        ring_pos=pos,
        ring_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (4, 1)),
        data=SimpleNamespace(qvel=qvel),
        held=jnp.array([3, -1], jnp.int32),
        grip=jnp.array([0.0, 1.0]),
        tip=jnp.concatenate([jnp.asarray(L.TIP_HOME), jnp.zeros((2, 1))], 1),
    )
    op = _ops(
        [OM.LOWER, OM.IDLE],
        ring=jnp.array([3, -1], jnp.int32),
        dest_loc=jnp.array([L.PEG_OF_COLOUR["blue"], 0], jnp.int32),
    )
    op1, _, _ = O.arm_update(1, user, op, env, jnp.int32(1), jax.random.PRNGKey(4), 0.1)
    assert int(op1.mode[1]) == OM.IDLE
    # With ring 2 back on the blue peg the same hand pre-positions (as in the test above).
    env2 = SimpleNamespace(
        **{
            **vars(env),
            "ring_pos": pos.at[2].set(jnp.array([*blue, t])),
            "data": SimpleNamespace(qvel=jnp.zeros(36)),
        }
    )
    op2, _, _ = O.arm_update(1, user, op, env2, jnp.int32(1), jax.random.PRNGKey(4), 0.1)
    assert int(op2.mode[1]) == OM.PRE


def test_encircles_is_the_peg_axis_through_the_rings_hole():
    """Hand-worked boards around the green peg: a flat ring centred on the peg or 4 mm off
    its axis (the peg inside the 6.5 mm hole) encircles it; one 12 mm beside it, one lying flat
    on the peg top (centre above ``PEG_HEIGHT``) and one standing on edge next to it do not.
    Tilted rings, centre off the axis along x by ``off``, plane tilted by ``a`` about y: the
    axis meets the plane ``off * tan(a)`` above the centre, ``off / cos(a)`` from it. 45
    degrees, 3 mm off, centre at 10 mm: 4.2 mm from the centre at 13 mm (inside the hole,
    below the top: jammed on the peg). 75 degrees, 1.9 mm off, centre at 23.8 mm (where a
    6 mm misaimed drop left a ring in MJX): 7.3 mm from the centre at 30.9 mm, outside the
    hole and above the top: the ring hangs by its tube from the peg top, beside the peg."""
    from sims import rotations as R

    g = jnp.asarray(L.PEG_XY[L.PEG_OF_COLOUR["green"]])
    flat = jnp.array([1.0, 0.0, 0.0, 0.0])
    t = L.RING_TUBE
    tilt = lambda deg: R.axis_angle(jnp.array([0.0, 1.0, 0.0]), jnp.float32(np.deg2rad(deg)))
    cases = [
        (jnp.append(g, t), flat, True),
        (jnp.append(g + jnp.array([0.0, 0.004]), t), flat, True),
        (jnp.append(g + jnp.array([0.012, 0.0]), t), flat, False),
        (jnp.append(g + jnp.array([0.003, 0.0]), L.PEG_HEIGHT + t), flat, False),
        (jnp.append(g + jnp.array([0.004, 0.0]), L.RING_RADIUS + t), tilt(90), False),
        (jnp.append(g + jnp.array([0.003, 0.0]), 0.010), tilt(45), True),
        (jnp.append(g + jnp.array([0.0019, 0.0]), 0.0238), tilt(75), False),
    ]
    for pos, q, want in cases:
        assert bool(C.encircles(pos, q, g)) == want, (pos, q)


def _placement_env(ring0, moving=False):
    """Rings 1-3 stacked on the green peg; ring 0 where given, free; the left tip above."""
    g = L.PEG_XY[L.PEG_OF_COLOUR["green"]]
    t = L.RING_TUBE + 1e-4
    pos = jnp.array([ring0, (*g, t), (*g, 3.05 * t), (*g, 5.1 * t)], jnp.float32)
    tip = jnp.array([(g[0], g[1], 0.06), tuple(L.TIP_HOME[1])], jnp.float32)
    return SimpleNamespace(
        ring_pos=pos,
        ring_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (4, 1)),
        data=SimpleNamespace(qvel=jnp.zeros(36).at[0].set(0.05 if moving else 0.0)),
        held=-jnp.ones(2, jnp.int32),
        grip=jnp.ones(2),
        tip=jnp.concatenate([tip, jnp.zeros((2, 1))], 1),
    )


def test_a_ring_that_missed_its_peg_is_seen_from_the_board_and_taken_again():
    """Hand-built end of a withdraw (``retreat`` at its anchor) after putting ring 0 onto the
    green peg, with an aim that was right (``place_off`` zero: the hand believes the ring is
    placed). What it does next depends on the board only: ring 0 encircling the peg (on top of
    the stack) -> idle; lying beside the peg, or perched flat on the peg top, at rest ->
    back for it (``reach``, labelled reach <ring 0>, same destination, one misaimed release
    counted); still rolling -> it keeps looking (``retreat``); while the other arm is handing it
    a ring -> idle (it receives first)."""
    user = _still_user()
    g = L.PEG_XY[L.PEG_OF_COLOUR["green"]]
    green = L.PEG_OF_COLOUR["green"]
    t = L.RING_TUBE + 1e-4
    beside = (g[0] + 0.016, g[1] + 0.012, t)  # 20 mm from the axis (the stack is higher)
    boards = [
        ((*g, 7.15 * t), False, OM.IDLE),
        (beside, False, OM.REACH),
        ((g[0] + 0.002, g[1], L.PEG_HEIGHT + t), False, OM.REACH),
        (beside, True, OM.RETREAT),
    ]
    for ring0, moving, want in boards:
        env = _placement_env(ring0, moving)
        op = _ops(
            [OM.RETREAT, OM.IDLE],
            ring=jnp.array([0, -1], jnp.int32),
            dest_loc=jnp.array([green, 0], jnp.int32),
            dest=jnp.array([(g[0], g[1], C.PEG_DROP_Z), (0.0, 0.0, 0.0)], jnp.float32),
            anchor=env.tip[:, :3],
        )
        op1, _, _ = O.arm_update(0, user, op, env, jnp.int32(0), jax.random.PRNGKey(6), 0.1)
        assert int(op1.mode[0]) == want, (ring0, moving)
        if want == OM.REACH:
            verb, target = OM.labels_of(op1)
            assert int(verb[0]) == V.VERBS.index("reach") and int(target[0]) == V.T_RING["red"]
            assert int(op1.dest_loc[0]) == green and int(op1.place_misses[0]) == 1
    # The same missed ring while the right arm brings the left one a ring (a handover under
    # way): the left hand takes that first and leaves the missed ring for later (idle).
    for giver_mode in (OM.DESCEND, OM.GIVE_WAIT):
        env = _placement_env(beside)
        op = _ops(
            [OM.RETREAT, giver_mode],
            ring=jnp.array([0, 2], jnp.int32),
            give=jnp.array([False, True]),
            dest_loc=jnp.array([green, 0], jnp.int32),
            anchor=env.tip[:, :3],
        )
        op1, _, _ = O.arm_update(0, user, op, env, jnp.int32(0), jax.random.PRNGKey(6), 0.1)
        assert int(op1.mode[0]) == OM.IDLE, OM.MODES[giver_mode]


def test_a_ring_beside_a_stack_is_not_covered_by_the_stacks_tilted_top_ring():
    """``board_state.on_top`` against hand-worked boards (the deadlock of 11 of 16 default
    episodes, built from one such end state): ring 0 fell 19 mm from the green peg's axis, the
    stack's top ring (on the peg, 3.5 mm off-axis towards it, 16 mm away and 3.3 mm higher)
    overhangs its rim. That ring is held by the peg, so ring 0 is free to take, and the hand that
    missed goes back for it (``reach``); otherwise both hands idle to the episode cap. Controls:
    a ring lying across ring 0 on the board covers it, and in a stack the lower rings are
    covered."""

    g = L.PEG_XY[L.PEG_OF_COLOUR["green"]]
    t = L.RING_TUBE + 1e-4
    u = np.array([1.0, -0.15]) / np.hypot(1.0, 0.15)  # from the axis towards the fallen ring
    fallen = (*(g + 0.019 * u), t)
    tilted_top = (*(g + 0.0035 * u), 5.1 * t)
    stack = [(*g, t), (*g, 3.05 * t)]
    board = jnp.array([fallen, *stack, tilted_top], jnp.float32)
    assert (
        np.asarray(B.ring_location(board)).tolist()
        == [B.LOC_BOARD] + [L.PEG_OF_COLOUR["green"]] * 3
    )
    assert np.asarray(B.on_top(board)).tolist() == [True, False, False, True]
    across = (*(g + 0.03 * u), 3.05 * t)  # on the board, lying over ring 0's far rim
    board2 = jnp.array([fallen, *stack, across], jnp.float32)
    assert np.asarray(B.on_top(board2)).tolist() == [False, False, True, True]

    env = _placement_env(fallen)
    env.ring_pos = board
    op = _ops(
        [OM.RETREAT, OM.IDLE],
        ring=jnp.array([0, -1], jnp.int32),
        dest_loc=jnp.array([L.PEG_OF_COLOUR["green"], 0], jnp.int32),
        dest=jnp.array([(g[0], g[1], C.PEG_DROP_Z), (0.0, 0.0, 0.0)], jnp.float32),
        anchor=env.tip[:, :3],
    )
    op1, _, _ = O.arm_update(0, _still_user(), op, env, jnp.int32(0), jax.random.PRNGKey(6), 0.1)
    assert int(op1.mode[0]) == OM.REACH


def test_a_forced_placement_miss_is_recovered_in_mjx(monkeypatch):
    """MJX physics, 40 s: rings 1-3 on the green peg, ring 0 on the board, a user whose every
    release is misaimed by 9 mm (``place_miss`` 1, at most one in a row). Compared against the
    board (``board_state``, the source of the phase labels) and hand-worked geometry: the
    first release is aimed beside the peg (ring centre over 5 mm from its axis: the hole
    leaves 4 mm), and when the left hand goes back for the ring the board does not have it on the
    peg; the left arm's labelled segments are reach <ring>, grasp <ring>, reach <green peg>,
    release <green peg> twice over; the phase turns 1 only after the second release (at the
    latest attempt the physics lets the ring slide on), and then ring 0 lies round the peg
    (within 4 mm of its axis, plus contact, within 40 degrees of flat), below its top."""
    from sims.env import PegRingEnv
    from sims.users import sample_user

    monkeypatch.setattr(O, "PLACE_MISS_MAX", 1)
    env = PegRingEnv("spartan", substeps=50)
    g = L.PEG_XY[L.PEG_OF_COLOUR["green"]]
    t = L.RING_TUBE + 1e-4
    pos = jnp.array([(-0.05, 0.0, t), (*g, t), (*g, 3.05 * t), (*g, 5.1 * t)], jnp.float32)
    user = sample_user(jax.random.PRNGKey(0)).replace(
        phase_skill=jnp.ones(6),  # the same user in every phase
        phase_miss=jnp.ones(6),
        place_miss=jnp.float32(1.0),
        place_err=jnp.float32(0.009),
        tremor=jnp.float32(0.0),
        hesitation_rate=jnp.float32(0.0),
        grasp_fail=jnp.float32(0.0),
        speed=jnp.float32(0.03),
        reaction=jnp.float32(0.3),
    )

    def run(key):
        s = env.reset(pos, jnp.zeros(4))

        def tick(c, k):
            s, op, ph = c
            op, a, (verb, target) = O.operator_step(user, op, s, ph, k, env.ctrl_dt)
            out = (op.mode[0], verb[0], target[0], s.ring_pos[0], s.ring_quat[0], s.tip[0], ph)
            s = env.step(s, a)
            sp = B.ring_speeds(s.data.qvel)
            done = B.configuration_holds(s.ring_pos, sp, s.held >= 0, ph + 1) & (ph < 1)
            return (s, op, ph + done), out

        c0 = (s, OM.init_operator(key), jnp.int32(0))
        return jax.lax.scan(tick, c0, jax.random.split(key, 400))[1]

    mode, verb, target, rp, rq, tip, ph = map(np.asarray, jax.jit(run)(jax.random.PRNGKey(3)))
    segs = [(int(verb[0]), int(target[0]))]
    for v_, t_ in zip(verb[1:], target[1:]):
        if (int(v_), int(t_)) != segs[-1]:
            segs.append((int(v_), int(t_)))
    vi = V.VERBS.index
    ring, peg = V.T_RING["red"], V.T_PEG["green"]
    once = [(vi("reach"), ring), (vi("grasp"), ring), (vi("reach"), peg), (vi("release"), peg)]
    assert segs[:8] == once + once, segs
    opens = np.flatnonzero(mode == OM.OPEN)
    # The first release is aimed beside: the ring's centre (the hand holds the rim) over
    # 5 mm from the peg's axis as the jaws open.
    assert np.linalg.norm(rp[opens[0], :2] - g) > 0.005
    retry = np.flatnonzero((mode[:-1] == OM.RETREAT) & (mode[1:] == OM.REACH))[0] + 1
    assert int(B.ring_location(jnp.asarray(rp[retry : retry + 1].repeat(4, 0)))[0]) != 5
    assert ph[retry] == 0
    turn = int(np.argmax(ph == 1))
    assert ph[-1] == 1 and turn > opens[1]  # the phase turned after the second release or later
    # At the turn ring 0 lies round the peg: centre at most hole minus peg radius (4 mm) off
    # its axis, plus contact, below the top (the episode may go on to phase 2's work after).
    reach = L.RING_RADIUS - L.RING_TUBE - L.PEG_RADIUS + 3e-4
    assert np.linalg.norm(rp[turn, :2] - g) < reach and rp[turn, 2] < L.PEG_HEIGHT
    # Lying round the peg (either face up: the drop beside the peg may have turned it over).
    # The missed drop leaves it leaning ~50 degrees on the peg; it is taken and released at
    # that tilt and settles on the frictionless ring-ring contacts of the stack leaning on the
    # peg, 16-35 degrees in MJX runs (chaotic); a ring standing in the hole would be > 60.
    qx, qy = rq[turn, 1], rq[turn, 2]
    assert abs(1 - 2 * (qx**2 + qy**2)) > 0.766  # |normal_z|: within 40 degrees of vertical


# ------------------------------------------------------- bimanual coordination


def _phase4_board():
    """Phase 4 -> 5: one ring on each coloured peg, all bound outside the board: each arm has
    rings of its own on its half."""
    t = L.RING_TUBE + 1e-4
    pos = jnp.array(
        [(*L.PEG_XY[L.PEG_OF_COLOUR[c]], t) for c in ("yellow", "blue", "green", "red")],
        jnp.float32,
    )
    return SimpleNamespace(
        ring_pos=pos,
        ring_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (4, 1)),
        data=SimpleNamespace(qvel=jnp.zeros(36)),
        held=-jnp.ones(2, jnp.int32),
        grip=jnp.ones(2),
        tip=jnp.concatenate([jnp.asarray(L.TIP_HOME), jnp.zeros((2, 1))], 1),
    )


def _coordinated_user(parallel, anticipate=0.0):
    return _still_user().replace(
        parallel=jnp.float32(parallel),
        anticipate=jnp.float32(anticipate),
        think_s=jnp.float32(0.0),
        look_p=jnp.float32(0.0),
    )


def test_a_waiting_arm_stays_idle_and_still_while_the_other_works():
    """Hand-built phase-4 board, both arms with rings of their own. With the left arm at work
    (reaching, carrying, lowering) the idle right arm of a one-hand-at-a-time user
    (``parallel`` 0) takes no work and holds still at home (no motion but its resting
    tremor, which this user has none of); once the left arm is idle it starts; a user whose
    free spell's draw allows overlap (``par_u < parallel``) starts at once; and during the
    operator's planning pause (``think``) neither starts."""
    env = _phase4_board()
    phase = jnp.int32(4)
    for arm in (0, 1):  # both arms have work on this board
        ring, *_ = C.choose_work(
            arm, _ops([OM.IDLE, OM.IDLE]), env, phase, B.ring_location(env.ring_pos)
        )
        assert int(ring) >= 0
    key = jax.random.PRNGKey(5)
    for left in (OM.REACH, OM.CARRY, OM.LOWER):
        op = _ops([left, OM.IDLE], ring=jnp.array([0, -1], jnp.int32), par_u=jnp.array([0.5, 0.5]))
        op1, vel, _ = O.arm_update(1, _coordinated_user(0.0), op, env, phase, key, 0.1)
        assert int(op1.mode[1]) == OM.IDLE, OM.MODES[left]
        assert float(jnp.linalg.norm(vel[:3])) < 1e-6
        op1, _, _ = O.arm_update(1, _coordinated_user(0.6), op, env, phase, key, 0.1)
        assert int(op1.mode[1]) == OM.REACH, OM.MODES[left]  # 0.5 < 0.6: this spell overlaps
    op = _ops([OM.IDLE, OM.IDLE], par_u=jnp.array([0.5, 0.5]))
    op1, _, _ = O.arm_update(1, _coordinated_user(0.0), op, env, phase, key, 0.1)
    assert int(op1.mode[1]) == OM.REACH
    op1, _, _ = O.arm_update(
        1, _coordinated_user(0.0), op.replace(think=jnp.int32(3)), env, phase, key, 0.1
    )
    assert int(op1.mode[1]) == OM.IDLE


def test_a_handover_still_overlaps_for_a_one_hand_at_a_time_user():
    """The receiver of a handover sets off while the giver is still working (lifting the
    ring to give, going to the exchange point), whatever the user's ``parallel``: the
    handover is the one place two hands must work together."""
    user = _coordinated_user(0.0)
    env = _left_only_board()
    env = SimpleNamespace(
        **vars(env),
        ring_quat=jnp.tile(jnp.array([1.0, 0.0, 0.0, 0.0]), (4, 1)),
        grip=jnp.ones(2),
        tip=jnp.concatenate([jnp.asarray(L.TIP_HOME), jnp.zeros((2, 1))], 1),
    )
    for giver_mode in (OM.GIVE_GO, OM.GIVE_WAIT):
        op = _ops(
            [giver_mode, OM.IDLE],
            ring=jnp.array([1, -1], jnp.int32),
            give=jnp.array([True, False]),
            dest_loc=jnp.array([L.PEG_OF_COLOUR["red"], 0], jnp.int32),
            par_u=jnp.array([0.9, 0.9]),
        )
        op1, _, _ = O.arm_update(1, user, op, env, jnp.int32(1), jax.random.PRNGKey(3), 0.1)
        assert int(op1.mode[1]) == OM.RECV_GO, OM.MODES[giver_mode]


def test_becoming_free_starts_a_planning_pause_and_redraws_the_overlap():
    """An arm whose withdrawal ends (retreat -> idle) sets the operator's pause ``think`` to
    at least ``think_s`` times the phase's factor in expectation (gamma draw: checked as
    positive and below 3x the mean), and draws a new ``par_u``; ``operator_step`` counts the
    pause down by one tick."""
    user = _coordinated_user(0.0).replace(think_s=jnp.float32(2.0), phase_think=jnp.ones(6))
    env = _phase4_board()
    op = _ops(
        [OM.RETREAT, OM.IDLE],
        ring=jnp.array([0, -1], jnp.int32),
        dest_loc=jnp.array([B.LOC_OUTSIDE, 0], jnp.int32),
        anchor=jnp.asarray(env.tip[:, :3]),
        par_u=jnp.array([0.123, 0.5]),
    )
    env = SimpleNamespace(
        **{**vars(env), "ring_pos": env.ring_pos.at[0].set(jnp.array([-0.14, 0.0, L.RING_TUBE]))}
    )
    op1, _, _ = O.arm_update(0, user, op, env, jnp.int32(4), jax.random.PRNGKey(2), 0.1)
    assert int(op1.mode[0]) == OM.IDLE
    assert 0 < int(op1.think) < 60
    assert float(op1.par_u[0]) != 0.123


@pytest.mark.slow
def test_the_bimanual_level_moves_both_arms_active_the_way_it_says():
    """Two demo-pace episodes (speed x3, 40 s, no pauses) per population level
    ``sim.bimanual`` 0, 0.5 and 1 (same users' other fields, boards and keys; MuJoCo C
    physics, the CPU dataset path): the share of 1 Hz label frames with both arms active
    rises with the level (strictly from 0 to 1)."""
    from jspartan.config import load_config
    from sims import spartan_task

    frac = []
    for level in (0.0, 0.5, 1.0):
        cfg = load_config(
            "spartan:tiny",
            [
                "sim.episode_s_max=40.0",
                "sim.physics=mujoco",
                "sim.novice=0.0",  # the habits' looks fill pauses: the levels alone
                "sim.pause_scale=0.0",
                f"sim.bimanual={level}",
            ],
        )
        verb = spartan_task.make_chunk_runner(cfg)(np.arange(2))["verb"][:, ::10]
        frac.append(((verb[..., 0] != V.NULL_VERB) & (verb[..., 1] != V.NULL_VERB)).mean())
    assert frac[0] <= frac[1] <= frac[2] and frac[0] < frac[2], frac


@pytest.mark.slow
def test_planning_pauses_lengthen_the_phases_the_way_they_say():
    """The same two demo-pace episodes (boards, keys, users) with the pauses off
    (``sim.pause_scale`` 0) and three times the users' own (3): with pauses every piece of
    work starts later, so the first configuration (all rings on the green peg) is reached
    no sooner in either episode and later in all (a user who plans quickly may lose less
    than a tick), and the frames where neither hand is active (the pauses are labelled
    null) grow. MuJoCo C physics (the CPU dataset path); the episodes' form of the day is
    off (``sim.episode_spread`` 0) so only the pause scale differs."""
    from jspartan.config import load_config
    from sims import spartan_task

    out = {}
    for scale in (0.0, 3.0):
        cfg = load_config(
            "spartan:tiny",
            [
                "sim.episode_s_max=60.0",
                "sim.physics=mujoco",
                "sim.novice=0.0",  # the habits' looks fill pauses: the pauses alone
                "sim.episode_spread=0.0",
                f"sim.pause_scale={scale}",
            ],
        )
        out[scale] = spartan_task.make_chunk_runner(cfg)(np.arange(2))
    first = {}
    for scale, frames in out.items():
        ph = frames["phase"]
        first[scale] = np.where((ph >= 1).any(1), np.argmax(ph >= 1, axis=1), ph.shape[1])
    assert (first[3.0] >= first[0.0]).all() and first[3.0].sum() > first[0.0].sum(), first
    idle = {
        s: ((f["verb"][..., 0] == V.NULL_VERB) & (f["verb"][..., 1] == V.NULL_VERB))[:, :300].mean()
        for s, f in out.items()
    }
    assert idle[3.0] > idle[0.0], idle


def test_episode_form_varies_a_user_between_episodes_within_its_stated_ranges():
    """``sims.users.episode_form`` on 4000 episode keys of one user: the pace factor
    (speed ratio) stays inside EPISODE_PACE_RANGE and moves the reaction and hesitation
    inversely; the pause and per-phase factors stay inside their ranges divided by the
    log-uniform mean and average 1 (the user's mean pauses are kept, within 3 %);
    ``spread`` 0 returns the user unchanged; the same key gives the same form."""
    from sims import users as U

    user = U.sample_user(jax.random.PRNGKey(3))
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    formed = jax.vmap(lambda k: U.episode_form(user, k))(keys)
    pace = np.asarray(formed.speed / user.speed)
    lo, hi = U.EPISODE_PACE_RANGE
    assert pace.min() >= lo - 1e-6 and pace.max() <= hi + 1e-6 and pace.std() > 0.03
    np.testing.assert_allclose(np.asarray(formed.reaction * pace), float(user.reaction), rtol=1e-5)
    np.testing.assert_allclose(
        np.asarray(formed.hesitation_s * pace), float(user.hesitation_s), rtol=1e-5
    )

    def mean_of(lo, hi):
        return (hi - lo) / np.log(hi / lo)

    for got, ref, rng in (
        (formed.think_s, user.think_s, U.EPISODE_PAUSE_RANGE),
        (formed.look_s, user.look_s, U.EPISODE_PAUSE_RANGE),
        (formed.phase_think, user.phase_think, U.EPISODE_PHASE_RANGE),
    ):
        f = np.asarray(got / ref)
        m = mean_of(*rng)
        assert f.min() >= rng[0] / m - 1e-5 and f.max() <= rng[1] / m + 1e-5
        assert abs(f.mean() - 1.0) < 0.03, f.mean()
    # The pause factor is one per episode (think and look move together), the phase factors
    # one per phase and episode.
    np.testing.assert_allclose(
        np.asarray(formed.think_s / user.think_s),
        np.asarray(formed.look_s / user.look_s),
        rtol=1e-5,
    )
    assert np.asarray(formed.phase_think / user.phase_think).std(axis=1).mean() > 0.2
    same = U.episode_form(user, keys[7])
    assert float(same.speed) == float(formed.speed[7])
    still = U.episode_form(user, keys[7], 0.0)
    for a, b in zip(jax.tree_util.tree_leaves(still), jax.tree_util.tree_leaves(user)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6)


def test_episodes_of_one_user_differ_in_form_only_with_episode_spread():
    """``spartan_task.episode_users``: episodes 0 and 4 of a 4-user config are the same user;
    at ``sim.episode_spread`` 0 their parameters are equal, at 1 their pace and pauses
    differ, and an episode's form does not depend on the other episodes asked with it."""
    from jspartan.config import load_config
    from sims import spartan_task

    cfg = load_config("spartan:tiny", ["users=4", "sim.episode_spread=0.0"])
    users = spartan_task.users_of(cfg)
    flat = spartan_task.episode_users(cfg, users, [0, 4])
    assert flat.speed[0] == flat.speed[1] and (flat.phase_think[0] == flat.phase_think[1]).all()
    cfg1 = load_config("spartan:tiny", ["users=4", "sim.episode_spread=1.0"])
    formed = spartan_task.episode_users(cfg1, users, [0, 4])
    assert formed.speed[0] != formed.speed[1] and formed.think_s[0] != formed.think_s[1]
    alone = spartan_task.episode_users(cfg1, users, [4])
    assert alone.speed[0] == formed.speed[1]


def test_at_phase_reads_the_phase_being_worked_towards_and_ones_change_no_bit():
    """``sims.users.at_phase``: in phase p the user works at ``phase_skill[p + 1]`` (speed
    times it, reaction and hesitations divided by it) and misaims releases with
    ``place_miss * phase_miss[p + 1]`` capped at PLACE_MISS_CAP (a user's own probability
    above it is kept); a skill above 1 makes no
    hand quicker than the population's quickest (or the user's own, if quicker); phase 5
    reads entry 5; with ones every field keeps its bits."""
    from sims import users as U

    user = U.sample_user(jax.random.PRNGKey(4))
    skill = jnp.array([1.0, 0.5, 2.0, 1.0, 1.0, 1.25])
    miss = jnp.array([1.0, 1.0, 10.0, 1.0, 1.0, 0.5])
    u = user.replace(phase_skill=skill, phase_miss=miss)
    at0 = U.at_phase(u, 0)
    assert float(at0.speed) == pytest.approx(0.5 * float(user.speed))
    assert float(at0.reaction) == pytest.approx(2.0 * float(user.reaction))
    assert float(at0.hesitation_s) == pytest.approx(2.0 * float(user.hesitation_s))
    assert float(at0.place_miss) == pytest.approx(float(user.place_miss))
    at1 = U.at_phase(u, 1)
    # Twice the skill, but no quicker than the population's quickest (spread 1: the range's
    # top speed, its bottom reaction time).
    v_top, r_low = U.SPEED_RANGE[1] * float(user.speed_scale), U.REACTION_RANGE[0]
    want_v = min(2.0 * float(user.speed), max(v_top, float(user.speed)))
    assert float(at1.speed) == pytest.approx(want_v)
    assert float(at1.reaction) == pytest.approx(max(float(user.reaction) / 2, r_low))
    assert float(at1.place_miss) == pytest.approx(U.PLACE_MISS_CAP)  # 10x, capped
    careless = u.replace(place_miss=jnp.float32(0.9))  # above the cap already: kept
    assert float(U.at_phase(careless, 1).place_miss) == pytest.approx(0.9)
    assert float(U.at_phase(careless, 4).place_miss) == pytest.approx(0.45)  # 0.5x: lowered
    for p in (4, 5):
        want = min(1.25 * float(user.speed), max(v_top, float(user.speed)))
        assert float(U.at_phase(u, p).speed) == pytest.approx(want)
    fast = u.replace(speed=jnp.float32(0.9 * v_top), reaction=jnp.float32(1.1 * r_low))
    assert float(U.at_phase(fast, 1).speed) == pytest.approx(v_top)  # the ceiling binds
    assert float(U.at_phase(fast, 1).reaction) == pytest.approx(r_low)
    quicker = u.replace(speed=jnp.float32(1.2 * v_top))  # quicker than the ceiling already
    assert float(U.at_phase(quicker, 1).speed) == pytest.approx(1.2 * v_top)
    assert float(U.at_phase(quicker, 0).speed) == pytest.approx(0.6 * v_top)  # slower: halved
    flat = user.replace(phase_skill=jnp.ones(6), phase_miss=jnp.ones(6))
    for a, b in zip(
        jax.tree_util.tree_leaves(U.at_phase(flat, 2)), jax.tree_util.tree_leaves(flat)
    ):
        assert np.array_equal(np.asarray(a), np.asarray(b))


def test_phase_skill_and_misses_are_drawn_in_their_ranges_and_phase_spread_0_turns_them_off():
    """``sample_users``: each user's per-phase skill lies in PHASE_SKILL_RANGE and miss factor
    in PHASE_MISS_RANGE divided by its log-uniform mean (they average 1), varying between
    phases of one user; ``phase_spread`` 0 gives ones and
    keeps every other field's bits (they come from other folds of the key). ``episode_form``
    multiplies them by per-episode factors inside EPISODE_WORK_RANGE and EPISODE_MISS_RANGE x
    EPISODE_PHASE_MISS_RANGE (each divided by its log-uniform mean) that average 1, and none
    at ``phase_spread`` 0."""
    from sims import users as U

    users = U.sample_users(jax.random.PRNGKey(1), 400)

    def mean_of(lo, hi):
        return (hi - lo) / np.log(hi / lo)

    pm = mean_of(*U.PHASE_MISS_RANGE)
    for f, (lo, hi), m in (
        (users.phase_skill, U.PHASE_SKILL_RANGE, 1.0),
        (users.phase_miss, U.PHASE_MISS_RANGE, pm),  # divided by its mean
    ):
        f = np.asarray(f) * m
        assert f.shape == (400, 6) and f.min() >= lo - 1e-5 and f.max() <= hi + 1e-5
        # Uniform in log: the within-user std of the log is near log(hi / lo) / sqrt(12).
        assert np.log(f).std(axis=1).mean() > 0.7 * np.log(hi / lo) / np.sqrt(12)
    assert abs(np.asarray(users.phase_miss).mean() - 1) < 0.03
    off = U.sample_users(jax.random.PRNGKey(1), 400, phase_spread=0.0)
    assert (np.asarray(off.phase_skill) == 1).all() and (np.asarray(off.phase_miss) == 1).all()
    assert np.array_equal(np.asarray(off.speed), np.asarray(users.speed))
    assert np.array_equal(np.asarray(off.phase_think), np.asarray(users.phase_think))

    user = jax.tree_util.tree_map(lambda a: a[0], users)
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    formed = jax.vmap(lambda k: U.episode_form(user, k))(keys)
    work = np.asarray(formed.phase_skill / user.phase_skill)
    lo, hi = U.EPISODE_WORK_RANGE
    m = mean_of(lo, hi)
    assert work.min() >= lo / m - 1e-5 and work.max() <= hi / m + 1e-5
    assert abs(work.mean() - 1) < 0.01 and work.std(axis=1).mean() > 0.03
    miss = np.asarray(formed.phase_miss / user.phase_miss)
    (a, b), (c, d) = U.EPISODE_MISS_RANGE, U.EPISODE_PHASE_MISS_RANGE
    m = mean_of(a, b) * mean_of(c, d)
    assert miss.min() >= a * c / m - 1e-5 and miss.max() <= b * d / m + 1e-5
    assert abs(miss.mean() - 1) < 0.05
    still = jax.vmap(lambda k: U.episode_form(user, k, 1.0, 0.0))(keys[:8])
    assert (np.asarray(still.phase_skill) == np.asarray(user.phase_skill)).all()
    assert (np.asarray(still.phase_miss) == np.asarray(user.phase_miss)).all()


@pytest.mark.slow
def test_phase_skill_and_misses_move_the_phase_durations_the_way_they_say(monkeypatch):
    """The same two fast episodes (boards, keys, users; MuJoCo C physics, no form of the day)
    with the users' skill for the work of phase 0 (entry 1) at 0.5 and at 2 (misaimed
    releases there off, ``phase_miss`` 0), and at 2 with the misaimed releases at the cap
    (10x): half the skill reaches the first configuration (all rings on the green peg)
    later in both episodes than twice the skill, and at the cap more releases are made
    before it than with none (each misaimed release is released again)."""
    from jspartan.config import load_config
    from sims import spartan_task

    cfg = load_config(
        "spartan:tiny",
        [
            "sim.episode_s_max=30.0",
            "sim.physics=mujoco",
            "sim.episode_spread=0.0",
            "sim.novice=0.0",  # the skill and misses alone
        ],
    )
    real = spartan_task.episode_users

    def run(skill, miss):
        def users_with(cfg_, users, indices):
            u = real(cfg_, users, indices)
            n = len(indices)
            return u.replace(
                phase_skill=np.tile(np.array([1, skill, 1, 1, 1, 1], np.float32), (n, 1)),
                phase_miss=np.tile(np.array([1, miss, 1, 1, 1, 1], np.float32), (n, 1)),
            )

        monkeypatch.setattr(spartan_task, "episode_users", users_with)
        f = spartan_task.make_chunk_runner(cfg)(np.arange(2))
        ph = f["phase"]
        first = np.where((ph >= 1).any(1), np.argmax(ph >= 1, axis=1), ph.shape[1])
        # Release segments (rising edges of the release verb) before the first configuration.
        rel = f["verb"] == V.VERBS.index("release")
        starts = rel & ~np.concatenate([np.zeros_like(rel[:, :1]), rel[:, :-1]], axis=1)
        before = np.arange(ph.shape[1])[None, :] < first[:, None]
        return first, int((starts & before[..., None]).sum())

    slow, _ = run(0.5, 0.0)
    quick, none = run(2.0, 0.0)
    assert (slow > quick).all(), (slow, quick)
    _, many = run(2.0, 10.0)
    assert many > none, (many, none)


def test_slow_movers_pause_longer_by_their_slowness_to_the_pause_pace():
    """``sample_users(pause_pace=k)``: each user's planning pause and look means are those at
    ``pause_pace`` 0 times ``slowness ** k``, slowness = sqrt((SPEED_MID / speed) x (reaction /
    REACTION_MID)) in [0.5, 2]; every other field keeps its bits, so the slowest users plan
    longer than the quickest."""
    from sims import users as U

    key = jax.random.PRNGKey(2)
    flat = U.sample_users(key, 300, pause_pace=0.0)
    tied = U.sample_users(key, 300, pause_pace=U.PAUSE_PACE)
    slow = np.sqrt(
        (U.SPEED_MID / np.asarray(flat.speed)) * (np.asarray(flat.reaction) / U.REACTION_MID)
    )
    assert slow.min() >= 0.5 - 1e-6 and slow.max() <= 2.0 + 1e-6
    for f in ("think_s", "look_s"):
        ratio = np.asarray(getattr(tied, f)) / np.asarray(getattr(flat, f))
        np.testing.assert_allclose(ratio, slow**U.PAUSE_PACE, rtol=1e-5)
    for f in ("speed", "reaction", "phase_think", "look_p", "place_miss", "phase_skill"):
        assert np.array_equal(np.asarray(getattr(tied, f)), np.asarray(getattr(flat, f))), f
    q = slow <= np.percentile(slow, 20)
    assert np.median(np.asarray(tied.think_s)[~q]) > np.median(np.asarray(tied.think_s)[q])
