"""The MuJoCo C physics path of dataset generation against the MJX path.

Compared: the frames of the same episodes (same keys, boards, users and operator) generated
with ``sim.physics=mjx`` (``PegRingEnv.step`` in MJX) and ``sim.physics=mujoco``
(:mod:`sims.mjc_physics`: the env's own per-substep writes applied to MuJoCo C's ``MjData``,
then the env's grasp rule). The two integrate the same model (float32 in MJX, float64 in C),
so over a few seconds of reaching, grasping and lifting every label and operator mode is
the same and the ring poses agree to about a millimetre, as free MJX and C rings do.
"""

import numpy as np
import pytest

from jspartan.config import load_config
from sims import spartan_task
from sims import vocab as V
from sims.mjc_physics import MjcScenes, physics_mode


@pytest.mark.slow
def test_the_mujoco_c_path_follows_mjx_tick_by_tick():
    sets = ["sim.episode_s_max=6.0", "sim.speed_scale=3.0", "sim.pause_scale=0.0"]
    runs = {}
    for physics in ("mjx", "mujoco"):
        cfg = load_config("spartan:tiny", sets + [f"sim.physics={physics}"])
        runs[physics] = spartan_task.make_chunk_runner(cfg)(np.arange(2))
    a, b = runs["mjx"], runs["mujoco"]
    assert a["phase"].shape == b["phase"].shape
    # Something happened: at least one grasp (a ring held) in the compared window.
    assert (a["held"] >= 0).any()
    for k in ("verb", "target", "mode", "held", "phase"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # Ring poses within the MJX-vs-C agreement of free rings (tests/test_sims_physics.py:
    # 1 mm over 500 steps) plus margin; a held ring that did not follow its tip on one path
    # would be centimetres off. The arms steer by the ring poses, so they differ as little.
    np.testing.assert_allclose(a["ring_pos"], b["ring_pos"], atol=1.5e-3)
    np.testing.assert_allclose(a["tip"], b["tip"], atol=5e-3)
    np.testing.assert_allclose(a["grip"], b["grip"], atol=1e-6)
    assert (a["verb"] != V.NULL_VERB).any()


def test_auto_physics_is_mujoco_c_on_cpu_and_a_bad_name_is_refused():
    import jax

    from common.errors import UserError

    want = "mujoco" if jax.devices()[0].platform == "cpu" else "mjx"
    assert physics_mode("auto") == want
    assert physics_mode("mjx") == "mjx"
    with pytest.raises(UserError, match="sim.physics"):
        physics_mode("bullet")


def _rest_writes(env, c, pos, yaw):
    import jax
    import jax.numpy as jnp

    from sims.mjc_physics import home_tip, ring_qpos0

    qpos0 = np.asarray(jax.vmap(ring_qpos0)(pos, yaw))
    mp, mq = (np.asarray(a) for a in env.mocap_poses(jnp.asarray(home_tip()), jnp.ones(2)))
    mp, mq = np.broadcast_to(mp, (c, *mp.shape)), np.broadcast_to(mq, (c, *mq.shape))
    s = env.substeps
    held = np.zeros((c, 4), bool)
    held[1, 2] = True  # one scene holds a ring: its pose is written every substep
    rq = np.repeat(qpos0[:, None], s, 1)
    writes = dict(mocap_pos=np.repeat(mp[:, None], s, 1), mocap_quat=np.repeat(mq[:, None], s, 1),
                  ring_qpos=rq + 0.001, ring_qvel=np.zeros((c, s, 4, 6)), held=held)  # fmt: skip
    return qpos0, mp, mq, writes


def test_worker_processes_step_the_same_bytes_as_one_process():
    """MuJoCo C scenes stepped in this process and split over 2 and 3 worker processes
    (every third scene inactive on the second tick): the same poses, bit for bit."""
    import jax

    from sims.rollout import initial_rings

    cfg = load_config("spartan:tiny", ["sim.substeps=5"])
    env = spartan_task.env_of(cfg)
    c = 4
    pos, yaw = jax.vmap(initial_rings)(jax.random.split(jax.random.PRNGKey(3), c))
    qpos0, mp, mq, writes = _rest_writes(env, c, pos, yaw)
    got = {}
    for workers in (1, 2, 3):
        scenes = MjcScenes(env, c, workers)
        try:
            scenes.reset(qpos0, mp, mq)
            scenes.step(writes, np.ones(c, bool))
            scenes.step(writes, np.arange(c) % 3 != 0)
            got[workers] = scenes.read()
        finally:
            scenes.close()
    for workers in (2, 3):
        for a, b in zip(got[1], got[workers]):
            np.testing.assert_array_equal(a, b)
    assert not np.allclose(got[1][0][1, 2], np.asarray(pos)[1, 2], atol=1e-4)  # the held ring moved


def test_a_worker_that_died_is_reported():
    import jax

    from sims.rollout import initial_rings

    cfg = load_config("spartan:tiny", ["sim.substeps=2"])
    env = spartan_task.env_of(cfg)
    pos, yaw = jax.vmap(initial_rings)(jax.random.split(jax.random.PRNGKey(0), 2))
    qpos0, mp, mq, writes = _rest_writes(env, 2, pos, yaw)
    scenes = MjcScenes(env, 2, 2)
    try:
        scenes.reset(qpos0, mp, mq)
        scenes.procs[1].kill()
        scenes.procs[1].wait()
        with pytest.raises(RuntimeError, match="worker process ended"):
            scenes.step(writes, np.ones(2, bool))
    finally:
        scenes.close()
