"""Supervisor automaton vs hand-worked sequences from section IV of the SARAS paper.

Compared: the state sequence for nominal action streams (the Fig. 4 chain),
no transition below T_h or on a non-successor action, Error below T_l (and
on NaN), UserInput after exactly M_tol ticks in the band [T_l, T_h), the
surgeon's answer after the configured delay, event counts, goals per state.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jspartan import supervisor as SV

CFG = SV.SupervisorConfig(m_tol_s=0.3, user_delay_s=0.2, ctrl_dt=0.1)  # M_tol 3, delay 2 ticks


def _run(actions, confs, surgeon, cfg=CFG):
    def body(s, x):
        s = SV.step(cfg, s, *x)
        return s, s.mode

    xs = (jnp.asarray(actions), jnp.asarray(confs, jnp.float32), jnp.asarray(surgeon))
    s, modes = jax.jit(lambda xs: jax.lax.scan(body, SV.init(), xs))(xs)
    return s, np.asarray(modes)


def test_nominal_chain():
    """Confident A01..A08 walk Idle -> GoToRing -> Grasp -> GoToTarget -> Release -> End."""
    acts = [0, 1, 2, 3, 3, 4, 5, 6, 7, 7]
    s, modes = _run(acts, [0.95] * 10, acts)
    assert modes.tolist() == [0, 0, 0, 1, 1, 2, 3, 4, 5, 5]
    assert int(s.error_events) == 0 and int(s.user_input_events) == 0


def test_no_skip_no_low_confidence_transition():
    """A06 from Idle (not the successor) and A04 at 0.8 < T_h leave the state unchanged."""
    _, modes = _run([5, 3, 3], [0.99, 0.8, 0.84], [0, 0, 0])
    assert modes.tolist() == [0, 0, 0]


def test_user_input_after_m_tol_and_answer():
    """Band confidence for M_tol + 1 ticks -> UserInput; stopped for the delay; then the
    surgeon's action (A05) sets Grasp."""
    acts = [3, 3, 3, 3, 3, 3, 3, 3]
    confs = [0.9, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    _, modes = _run(acts, confs, [4] * 8)
    # tick 1-3: uncertain 1..3 (= M_tol) stays; tick 4: 4 > 3 -> UI; two ticks waiting.
    assert modes.tolist() == [1, 1, 1, 1, SV.USER_INPUT, SV.USER_INPUT, SV.GRASP, SV.GRASP]
    s, _ = _run(acts, confs, [4] * 8)
    assert int(s.user_input_events) == 1 and int(s.answers) == 1
    assert bool(SV.is_stopped(jnp.asarray(SV.USER_INPUT))) and not bool(
        SV.is_stopped(jnp.asarray(4))
    )


def test_error_below_t_low_and_nan():
    """alpha < 1/8 or NaN -> Error from any state, counted; resumed by the surgeon after
    the delay; with error_resume=False it stays."""
    acts = [3, 3, 0, 0, 0, 0]
    confs = [0.9, 0.1, 0.9, 0.9, 0.9, 0.9]
    s, modes = _run(acts, confs, [3] * 6)
    assert modes.tolist() == [1, SV.ERROR, SV.ERROR, 1, 1, 1]
    assert int(s.error_events) == 1
    s, modes = _run([0, 0], [float("nan"), 0.9], [0, 0])
    assert modes[0] == SV.ERROR and int(s.error_events) == 1
    cfg = SV.SupervisorConfig(user_delay_s=0.1, ctrl_dt=0.1, error_resume=False)
    _, modes = _run(acts, confs, [3] * 6, cfg)
    assert modes.tolist()[1:] == [SV.ERROR] * 5


def test_goals_and_grip_per_state():
    """Goals: home in Idle, the grasp point in GoToRing/Grasp, above the target in
    GoToTarget, the current tip when stopped; grip open/closed per the table."""
    from sims import saras_operator_modes as SOM

    g = SOM.Goals(ring=jnp.zeros(3), grasp=jnp.array([0.01, 0.0, 0.04]),
                target=jnp.array([0.07, 0.0, 0.0055]), target_tip=jnp.array([0.06, 0.0, 0.0055]),
                square=jnp.array([0.07, 0.0]), exchange=jnp.zeros(3),
                home=jnp.array([0.05, -0.02, 0.05]))  # fmt: skip
    tip = jnp.array([0.02, 0.01, 0.05, 0.3])
    goal = lambda m: np.asarray(SV.goal_of(jnp.asarray(m), g, tip, jnp.asarray(0.0), 0.0))
    np.testing.assert_allclose(goal(SV.IDLE)[:3], g.home)
    np.testing.assert_allclose(goal(SV.GO_TO_RING)[:3], g.grasp)
    np.testing.assert_allclose(goal(SV.GO_TO_TARGET)[:3], [0.06, 0.0, 0.035], atol=1e-6)
    np.testing.assert_allclose(goal(SV.USER_INPUT), tip)
    assert goal(SV.GRASP)[3] == tip[3]
    grip = lambda m, prev, tipp, held=False, gr=1.0: float(
        SV.grip_of(jnp.asarray(m), jnp.asarray(prev), jnp.asarray(gr), jnp.asarray(held), tipp, g)
    )
    at = jnp.concatenate([g.grasp, jnp.zeros(1)])
    assert grip(SV.GRASP, 1.0, at) == 0.0  # at the grasp point, open: close
    assert grip(SV.GRASP, 1.0, tip) == 1.0  # not there yet
    assert grip(SV.GRASP, 0.0, at, gr=0.05) == 1.0  # closed on nothing: reopen
    assert grip(SV.GO_TO_TARGET, 1.0, tip) == 0.0
    assert grip(SV.ERROR, 0.0, tip) == 0.0


def test_calibrate_m_tol():
    """Median A05 (id 4) duration of label streams, hand-computed: 0.2 s, 0.4 s, 0.5 s."""
    acts = [[0, 4, 4, 5], [4, 4, 4, 4, 6], [3, 4, 4, 4, 4, 4]]
    assert SV.calibrate_m_tol(acts) == 0.4


@pytest.mark.parametrize("bad", [float("inf"), float("-inf"), float("nan"), 1.5, -0.2])
def test_non_confidences_mean_error(bad):
    """+inf, -inf, NaN and values outside [0, 1] are no confidence: Error (counted), never a
    transition (+inf used to pass alpha >= T_h and fire GoToRing); no surgeon answer is
    taken while the reading stays invalid."""
    s, modes = _run([3, 3, 3, 3, 3], [bad] * 5, [3] * 5)
    assert modes.tolist() == [SV.ERROR] * 5
    assert int(s.error_events) == 1 and int(s.answers) == 0
