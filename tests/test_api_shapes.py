"""Public array functions refuse wrong shapes at trace time, naming the argument.

Checked with ``jax.eval_shape`` (tracing only, no compile): each wrong shape of the
public API listed below gives one UserError naming the function, the argument, the expected
and the received shape; the right shapes trace.
"""

import re

import jax
import jax.numpy as jnp
import pytest

import mpc
from common.errors import UserError
from sims.env import PegRingEnv


@pytest.fixture(scope="module")
def env():
    return PegRingEnv("spartan", substeps=2)


@pytest.mark.parametrize(
    "pos, yaw, msg",
    [
        (
            (3, 3),
            (4,),
            r"PegRingEnv.reset: argument 'ring_pos' must have shape \(4, 3\), got \(3, 3\)",
        ),
        ((12,), (4,), r"'ring_pos' must have shape \(4, 3\), got \(12,\)"),
        ((4, 3), (4, 1), r"'ring_yaw' must have shape \(4,\), got \(4, 1\)"),
    ],
)
def test_reset_shapes(env, pos, yaw, msg):
    with pytest.raises(UserError, match=msg):
        jax.eval_shape(env.reset, jnp.zeros(pos), jnp.zeros(yaw))


@pytest.fixture(scope="module")
def state(env):
    state = jax.eval_shape(env.reset, jnp.zeros((4, 3)), jnp.zeros(4))
    jax.eval_shape(env.step, state, jnp.zeros((2, 5)))  # the right shape traces
    return state


@pytest.mark.parametrize("shape", [(2, 4), (2, 6), (5,), (1, 2, 5)])
def test_step_action_shape(env, state, shape):
    with pytest.raises(
        UserError, match="PegRingEnv.step: argument 'action' .* got " + re.escape(str(shape))
    ):
        jax.eval_shape(env.step, state, jnp.zeros(shape))


def test_mpc_solve_shapes():
    cfg = mpc.MPCConfig(horizon=3, iterations=2)
    state = mpc.init(cfg, jnp.zeros(4))
    args = dict(x=jnp.zeros(4), goal=jnp.ones(4), alpha=jnp.float32(1.0))
    ok = dict(args, obstacle_capsule=jnp.ones((2, 3)), own_trocar=jnp.zeros(3))
    jax.eval_shape(lambda: mpc.solve(cfg, state, **ok))
    for name, bad in (
        ("obstacle_capsule", jnp.ones((3, 2))),
        ("x", jnp.zeros(3)),
        ("alpha", jnp.ones(1)),
        ("own_trocar", jnp.zeros((1, 3))),
    ):
        kw = dict(ok, **{name: bad})
        with pytest.raises(UserError, match=f"mpc.solve: argument '{name}' must have shape"):
            jax.eval_shape(lambda kw=kw: mpc.solve(cfg, state, **kw))
    with pytest.raises(UserError, match="mpc.init: argument 'x0'"):
        mpc.init(cfg, jnp.zeros((2, 4)))


def test_reset_refuses_nan_values_in_an_eager_call(env):
    """Values are known outside a trace: NaN ring positions or yaws are refused by name
    before any physics runs; under a trace they are not checked (the documented rule)."""
    bad = jnp.zeros((4, 3)).at[2, 1].set(jnp.nan)
    with pytest.raises(UserError, match="PegRingEnv.reset: argument 'ring_pos' holds NaN"):
        env.reset(bad, jnp.zeros(4))
    with pytest.raises(UserError, match="argument 'ring_yaw' holds NaN"):
        env.reset(jnp.zeros((4, 3)), jnp.full(4, jnp.inf))
    jax.eval_shape(env.reset, bad, jnp.zeros(4))  # traced: no value check
