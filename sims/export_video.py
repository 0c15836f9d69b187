"""High-resolution MP4 export with MuJoCo's OpenGL renderer (not jittable).

``render_video_mujoco(frames, "ep.mp4")`` writes 720x576 at 30 fps from a
trajectory of :class:`sims.rollout.Frame` (leading time axis, 10 Hz control
ticks). Frames are **interpolated**, not repeated: each output frame time is
mapped onto the tick timeline and ring and tip positions, gripper openings
and the roll are interpolated linearly and ring orientations by normalised
quaternion lerp (the shortest way), so motion is smooth at 30 fps.

Needs an OpenGL backend: set ``MUJOCO_GL=egl`` (or ``osmesa`` after
``apt-get install libosmesa6``) before mujoco is first imported.
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np

from sims import scene as scene_lib
from sims.tool_geometry import tool_poses

__all__ = ["mj_data_from_frame", "interpolate_frames", "render_video_mujoco"]


def mj_data_from_frame(m: mujoco.MjModel, d: mujoco.MjData, ring_pos, ring_quat, tip, grip) -> None:
    """Writes one frame's ring poses and instrument mocap poses into ``d`` and runs mj_forward."""
    ids = scene_lib.Ids(m)
    tip_q, jaw_q = (
        np.asarray(x, np.float64) for x in tool_poses(jnp.asarray(tip), jnp.asarray(grip))
    )
    tip = np.asarray(tip, np.float64)
    for i, a in enumerate(ids.ring_qpos):
        d.qpos[a : a + 3] = ring_pos[i]
        d.qpos[a + 3 : a + 7] = np.asarray(ring_quat[i]) / np.linalg.norm(ring_quat[i])
    for arm in range(2):
        d.mocap_pos[ids.tip_mocap[arm]] = tip[arm, :3]
        d.mocap_quat[ids.tip_mocap[arm]] = tip_q[arm]
        for j in range(2):
            d.mocap_pos[ids.jaw_mocap[arm, j]] = tip[arm, :3]
            d.mocap_quat[ids.jaw_mocap[arm, j]] = jaw_q[arm, j]
    mujoco.mj_forward(m, d)


def interpolate_frames(frames, src_dt: float, fps: float):
    """Resamples a trajectory (arrays with a leading time axis) to ``fps``.

    Returns (ring_pos (T, 4, 3), ring_quat (T, 4, 4), tip (T, 2, 4), grip (T, 2))
    at times 0, 1/fps, ... up to the last tick.
    """
    get = (lambda k: frames[k]) if isinstance(frames, dict) else (lambda k: getattr(frames, k))
    rp, rq = np.asarray(get("ring_pos"), np.float64), np.asarray(get("ring_quat"), np.float64)
    tp, gr = np.asarray(get("tip"), np.float64), np.asarray(get("grip"), np.float64)
    n = len(rp)
    times = np.arange(int(np.floor((n - 1) * src_dt * fps + 1e-9)) + 1) / fps
    s = np.clip(times / src_dt, 0, n - 1)
    i0 = np.minimum(np.floor(s).astype(int), max(n - 2, 0))
    i1 = np.minimum(i0 + 1, n - 1)
    w = (s - i0)[:, None, None]
    lerp = lambda x: (1 - w) * x[i0] + w * x[i1]  # x: (n, a, b)
    q1 = rq[i1] * np.sign(np.sum(rq[i0] * rq[i1], -1, keepdims=True) + 1e-12)  # same hemisphere
    q = (1 - w) * rq[i0] + w * q1
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    grip = (1 - w[:, :, 0]) * gr[i0] + w[:, :, 0] * gr[i1]
    return lerp(rp), q, lerp(tp), grip


def render_video_mujoco(
    frames,
    path: str,
    width: int = 720,
    height: int = 576,
    fps: int = 30,
    task: str = "spartan",
    src_dt: float = 0.1,
    camera: str = "endoscope",
) -> int:
    """Renders ``frames`` (10 Hz ticks by default) to an MP4 at ``fps``; returns the frame count."""
    import imageio.v2 as imageio  # heavy (ffmpeg plugin), only when writing a video

    m = scene_lib.load_model(task)
    if width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
        m = mujoco.MjModel.from_xml_path(scene_lib.asset_path(task))
        m.vis.global_.offwidth, m.vis.global_.offheight = max(width, 720), max(height, 576)
    d = mujoco.MjData(m)
    rp, rq, tp, gr = interpolate_frames(frames, src_dt, fps)
    with (
        mujoco.Renderer(m, height, width) as r,
        imageio.get_writer(path, fps=fps, codec="libx264", quality=8, macro_block_size=1) as out,
    ):
        for t in range(len(rp)):
            mj_data_from_frame(m, d, rp[t], rq[t], tp[t], gr[t])
            r.update_scene(d, camera)
            out.append_data(r.render())
    return len(rp)
