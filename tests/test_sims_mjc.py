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
from sims.mjc_physics import physics_mode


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

    from jspartan.errors import UserError

    want = "mujoco" if jax.devices()[0].platform == "cpu" else "mjx"
    assert physics_mode("auto") == want
    assert physics_mode("mjx") == "mjx"
    with pytest.raises(UserError, match="sim.physics"):
        physics_mode("bullet")
