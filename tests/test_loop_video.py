"""The closed loop's ray-cast video (``jspartan.loop_cli``, the fallback without OpenGL).

At 50 Hz control a 40 s episode has 2,000 ticks; rendering them in one vmapped call took
more than 20 GB on a 24 GB machine and the process was killed. The video now shows every
``stride``-th tick (at most ``VIDEO_FPS`` frames per second) and renders them a fixed
chunk at a time. Compared here: the ticks and frame rate against hand-computed values, and
the chunked images against the same frames rendered one call each with
``sims.render.render`` (the reference), bit for bit.
"""

import jax
import jax.numpy as jnp
import numpy as np

from jspartan import loop_cli as LC
from sims import render as sim_render
from sims import saras_scene
from sims.kinematic_env import KinematicEnv


def test_video_ticks_keep_the_rate_at_most_25_fps():
    ticks, fps = LC.video_ticks(2000, 0.02)  # 50 Hz control, 40 s
    assert fps == 25.0 and len(ticks) == 1000 and ticks[1] == 2 and ticks[-1] == 1998
    ticks, fps = LC.video_ticks(400, 0.1)  # 10 Hz: every tick
    assert fps == 10.0 and np.array_equal(ticks, np.arange(400))
    ticks, fps = LC.video_ticks(7, 0.01)  # 100 Hz: every 4th tick, 25 fps
    assert fps == 25.0 and np.array_equal(ticks, [0, 4])


def test_chunked_raycast_frames_equal_one_call_per_frame():
    env = KinematicEnv().reset(jnp.zeros((4, 3)).at[:, 2].set(0.002), jnp.zeros(4))
    n = 5
    steps = jnp.arange(n, dtype=jnp.float32)[:, None]
    tips = env.tip[None] + steps[..., None] * jnp.array([0.004, 0.002, 0.0, 0.0])
    frames = sim_render.Frame(
        jnp.repeat(env.ring_pos[None], n, 0), jnp.repeat(env.ring_quat[None], n, 0),
        tips, jnp.repeat(env.grip[None], n, 0),
    )  # fmt: skip
    ticks = np.array([0, 2, 4])
    h, w = 24, 32
    got = LC.raycast_frames(frames, 1, ticks, height=h, width=w, chunk=2)  # 2 chunks, 1 padded
    assert got.shape == (3, h, w, 3) and got.dtype == np.uint8
    scene = saras_scene.render_scene(1)
    params = sim_render.nominal_render_params(scene)
    for j, t in enumerate(ticks):
        f = jax.tree_util.tree_map(lambda a, t=t: a[t], frames)
        ref = np.asarray(sim_render.render(f, params, h, w, scene=scene))
        want = (np.clip(ref, 0.0, 1.0) * 255.0).astype(np.uint8)
        np.testing.assert_array_equal(got[j], want)
    assert not np.array_equal(got[0], got[2])  # the instruments moved
