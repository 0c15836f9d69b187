"""The closed loop's frames (jspartan.loop.render_frame through sims.render's public API).

Reference: SHA-256 of the uint8 frames the loop rendered with its own copy of the
renderer's layer code, for fixed keys (CPU); the refactor onto
``sims.render.render(..., bg=...)`` must reproduce them bit for bit.
"""

import hashlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jspartan import loop as LP
from sims import render as sim_render
from sims import saras_layout as S
from sims import saras_scene
from sims.kinematic_env import KinematicEnv

# (plate orientation of the background, image size) -> SHA-256 of the uint8 frame.
EXPECTED = {
    (0, 32): "4ccac88022ac40fa370c806b406103d6ce3171e397f9e7700fdbb25fac94e291",
    (1, 32): "91042860ac1e85937f8aec0e633cb0c18bda1ff10e9769f6de73a03d498a2d3f",
    (2, 48): "ff35521da39b4280e9bda61ad50f9cfea1ab9c4a10138cf6d29115b318ffd190",
}


@pytest.mark.parametrize("i, orient, size", [(i, *k) for i, k in enumerate(EXPECTED)])
def test_loop_frames_are_unchanged(i, orient, size):
    """Randomised camera and light, pixel noise, a lifted ring; the loop passes the
    orientation-0 scene for the moving bodies and the episode's background."""
    if jax.default_backend() != "cpu":
        pytest.skip("checksums taken on CPU")
    scene = saras_scene.render_scene(orient)
    params = sim_render.sample_render_params(jax.random.PRNGKey(10 + i), None, scene)
    env = KinematicEnv().reset(jnp.asarray(np.c_[S.PARK_XY, np.full(4, 0.002)]), jnp.zeros(4))
    env = env.replace(ring_pos=env.ring_pos.at[i].set(jnp.array([0.01 * i, 0.0, 0.03])))
    frame = sim_render.Frame(env.ring_pos, env.ring_quat, env.tip, env.grip)
    bg = sim_render.background(params, size, size, scene)
    key = jax.random.PRNGKey(100 + i)
    img = np.asarray(
        LP.render_frame(frame, params, bg, size, size, saras_scene.render_scene(0), key)
    )
    assert img.dtype == np.uint8 and img.shape == (size, size, 3)
    assert hashlib.sha256(img.tobytes()).hexdigest() == EXPECTED[(orient, size)]
    # The same frame without the precomputed background.
    ref = sim_render.render(frame, params, size, size, scene=scene, key=key)
    np.testing.assert_array_equal(np.round(np.asarray(ref) * 255).astype(np.uint8), img)
