"""Every task of the registry (``jspartan.envs``): load, reset, step, jit, vmap.

Kinematic physics (the fast stand-in of the MJX scene, :mod:`sims.kinematic_env`):
one compile per task. The MJX path of both tasks is the same code with another
physics object (``config.physics``), stepped by the dataset and closed-loop tests.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jspartan import envs

pytestmark = pytest.mark.xdist_group("envs")  # one compile per task: one worker

KIN = {"physics": "kinematic", "episode_s": 1.0}
BATCH = 3


def _idle(env):
    """Zero velocities, grippers open: (action_size,)."""
    a = np.zeros((env.action_size // 5, 5), np.float32)
    a[:, 4] = 1.0
    return jnp.asarray(a.reshape(-1))


@functools.cache
def _episodes(name):
    """A batch of BATCH episodes with idle actions, reset and stepped in one jitted call:
    (env, reset states, states after each step (T, B))."""
    extra = {"action_cost": 0.0} if name == "SpartanPegRing" else {}
    env = envs.load(name, config_overrides=dict(KIN, **extra))
    act = jnp.tile(_idle(env), (BATCH, 1))
    step = jax.vmap(env.step)

    @jax.jit
    def run(keys):
        s0 = jax.vmap(env.reset)(keys)
        return s0, jax.lax.scan(lambda s, _: (step(s, act),) * 2, s0, None, length=env.n_ticks)[1]

    s0, traj = run(jax.random.split(jax.random.PRNGKey(0), BATCH))
    run(jax.random.split(jax.random.PRNGKey(5), BATCH))  # other scenes: no second compile
    assert run._cache_size() == 1
    return env, s0, traj


def test_registry_lists_both_tasks():
    assert set(envs.ALL_ENVS) == {"SpartanPegRing", "SarasHandover"}
    with pytest.raises(ValueError, match="SpartanPegRing"):
        envs.load("NoSuchTask")


@pytest.mark.parametrize("name", envs.ALL_ENVS)
def test_default_config_is_copied_not_changed(name):
    env = envs.load(name, config_overrides=KIN)
    assert env.config.physics == "kinematic"
    assert envs.get_default_config(name).physics == "mjx"


@pytest.mark.parametrize("name", envs.ALL_ENVS)
def test_reset_step_vmap(name):
    env, s0, traj = _episodes(name)
    b, t, n_obs = BATCH, env.n_ticks, env.observation_size
    assert s0.obs.shape == (b, n_obs) and s0.obs.dtype == jnp.float32
    assert traj.obs.shape == (t, b, n_obs)
    assert s0.reward.shape == (b,) and traj.reward.shape == (t, b) and traj.done.shape == (t, b)
    np.testing.assert_array_equal(s0.reward, 0.0)
    np.testing.assert_array_equal(s0.done, 0.0)
    assert set(traj.metrics) == set(s0.metrics)
    assert all(v.shape == (t, b) for v in traj.metrics.values())
    assert np.all(np.isfinite(np.asarray(traj.obs)))
    np.testing.assert_array_equal(traj.data.tick[:, 0], np.arange(1, t + 1))
    assert not np.allclose(s0.obs[0], s0.obs[1])  # scenes differ with the key
    # The time limit ends the episode: done and truncated on the last step only.
    np.testing.assert_array_equal(traj.done[:-1], 0.0)
    np.testing.assert_array_equal(traj.done[-1], 1.0)
    np.testing.assert_array_equal(traj.info["truncation"][-1], 1.0)


def test_spartan_reward_counts_reached_phases():
    """The reward pays one per phase reached (action cost 0): its sum is the last phase;
    idle arms hold nothing."""
    _, _, traj = _episodes("SpartanPegRing")
    np.testing.assert_array_equal(traj.reward.sum(0), traj.metrics["phase"][-1])
    np.testing.assert_array_equal(traj.metrics["rings_held"], 0.0)


def test_saras_surgeon_moves_and_an_idle_assistant_earns_nothing():
    """The scripted surgeon moves on its own; an assistant that stays still makes no
    handover progress, so its reward is at most 0 (action cost, collision)."""
    env, s0, traj = _episodes("SarasHandover")
    assert np.all(np.asarray(traj.reward) <= 0.0)
    assert not np.allclose(traj.data.tip[-1, :, 0], s0.data.tip[:, 0])  # surgeon moved
    np.testing.assert_allclose(traj.data.tip[-1, :, 1], s0.data.tip[:, 1], atol=1e-6)
