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

from sims import layout as L
from sims import operators as O


def _travel_time(d0, d1, speed, dt=1e-3):
    """Euler-integrates a straight, unbowed movement from distance d0 until it is within d1."""
    goal = jnp.array([d0, 0.0, 0.0])
    move = jax.jit(O._move, static_argnames="fitts_d")
    t = 0.0
    tip = np.zeros(3)
    while np.linalg.norm(np.asarray(goal) - tip) > d1:
        v, _ = move(jnp.asarray(tip), goal, speed, jnp.zeros(3), 0.0, fitts_d=O.FITTS_D)
        tip = tip + dt * np.asarray(v)
        t += dt
    return t


def test_far_movement_time_follows_the_log_law():
    """Outside the slow-down radius the travel time matches the closed form within 1 %."""
    s, r = 0.015, 0.008
    for d0 in (0.03, 0.12):
        want = O.FITTS_D / s * np.log((O.FITTS_D + d0) / (O.FITTS_D + r))
        got = _travel_time(d0, r, s)
        assert abs(got - want) / want < 0.01, (d0, got, want)
    # A reach five times longer takes 3x, not 5x, as long (log law, not constant speed).
    t_short, t_long = _travel_time(0.03, r, s), _travel_time(0.12, r, s)
    assert t_long / t_short < 0.65 * (0.12 - r) / (0.03 - r)


def test_without_fitts_d_the_speed_is_constant_far_from_the_goal():
    """The SARAS operators call ``_move`` without ``fitts_d``: |v| = speed outside the
    slow-down radius, a quarter of it at the goal (hand-worked from the profile)."""
    goal = jnp.array([0.1, 0.0, 0.0])
    for x, want in ((0.0, 0.015), (0.05, 0.015), (0.099, 0.015 * 0.25)):
        v, _ = O._move(jnp.array([x, 0.0, 0.0]), goal, 0.015, jnp.zeros(3), 0.0)
        assert abs(float(jnp.linalg.norm(v)) - want) < 1e-6


def test_chained_sub_movements_belong_to_one_labelled_action():
    """Short pauses only between modes with the same (verb, target kind) label."""
    pairs = np.argwhere(O._CHAINED)
    assert len(pairs) == 7
    for a, b in pairs:
        assert tuple(O._LABEL[a]) == tuple(O._LABEL[b]), (O.MODES[a], O.MODES[b])
    # Action boundaries keep the full reaction time.
    assert not O._CHAINED[O.LIFT, O.CARRY] and not O._CHAINED[O.GIVE_WAIT, O.GIVE_OPEN]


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
    op = O.init_operator(jnp.array([0, 1], jnp.uint32))
    return op.replace(mode=op.mode.at[1].set(other_mode), dest_loc=op.dest_loc.at[1].set(9))


def test_handover_waits_for_a_free_receiver():
    """Phase 1 -> 2 moves the rings to the red and blue pegs (right half): from this board the
    left arm can only hand over. It starts when the right arm is idle or carrying or putting
    a ring down, not while the right arm is still picking one up or receiving one."""
    env = _left_only_board()
    ring_loc = O.B.ring_location(env.ring_pos)
    phase = jnp.int32(1)
    pegs = (L.PEG_OF_COLOUR["red"], L.PEG_OF_COLOUR["blue"])
    for free in (O.IDLE, O.CARRY, O.LOWER, O.RETREAT):
        ring, loc, _, give = O._choose_work(0, _op(free), env, phase, ring_loc)
        assert int(ring) >= 0 and bool(give) and int(loc) in pegs
    for busy in (O.REACH, O.DESCEND, O.LIFT, O.RECV_GO, O.RECV_HOLD):
        ring, *_ = O._choose_work(0, _op(busy), env, phase, ring_loc)
        assert int(ring) == -1, O.MODES[busy]
    # The right arm has nothing of its own on this board either way.
    op = _op(O.IDLE).replace(mode=jnp.zeros(2, jnp.int32))
    ring, *_ = O._choose_work(1, op, env, phase, ring_loc)
    assert int(ring) == -1
