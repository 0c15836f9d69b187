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

__all__ = [
    "Mp4Writer",
    "mj_data_from_frame",
    "interpolate_frames",
    "render_video_mujoco",
    "write_mp4",
]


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


class Mp4Writer:
    """An H.264 MP4 writer fed RGB uint8 frames (``with Mp4Writer(path, fps) as w: w.append(img)``).

    It pipes the frames to the ffmpeg binary that imageio-ffmpeg installs. imageio's own
    writer starts ffmpeg with a Python ``preexec_fn``, which forks the interpreter: after JAX
    has started its threads that fork is unsafe (JAX warns "os.fork() was called ... will
    likely lead to a deadlock"). Here the child is started with ``start_new_session`` (the
    same protection against the terminal's Ctrl-C as imageio's ``setpgrp``), which
    ``subprocess`` does without running Python code in the child.
    """

    def __init__(self, path: str, fps: float, crf: int = 20):
        self.path, self.fps, self.crf = path, fps, crf
        self._proc = None
        self._shape = None

    def _start(self, h: int, w: int) -> None:
        import subprocess

        import imageio_ffmpeg  # the ffmpeg binary (a dependency of imageio's ffmpeg plugin)

        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error"]
        cmd += ["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{self.fps:g}"]
        cmd += ["-i", "-", "-an", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", str(self.crf)]
        # yuv420p needs even sizes: pad odd ones by one pixel.
        cmd += ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", self.path]
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
        )
        self._shape = (h, w, 3)

    def append(self, img) -> None:
        img = np.asarray(img)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[-1] != 3:
            raise ValueError(f"frames must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
        if self._proc is None:
            self._start(*img.shape[:2])
        elif img.shape != self._shape:
            raise ValueError(f"frame of shape {img.shape} after frames of {self._shape}")
        self._proc.stdin.write(np.ascontiguousarray(img).tobytes())

    def close(self) -> None:
        if self._proc is None:
            return
        proc, self._proc = self._proc, None
        proc.stdin.close()
        err = proc.stderr.read().decode(errors="replace").strip()
        if proc.wait() != 0:
            raise RuntimeError(f"ffmpeg could not write '{self.path}': {err[-300:]}")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_mp4(path: str, frames, fps: float) -> None:
    """Writes RGB uint8 ``frames`` (N, H, W, 3) to an MP4 at ``fps`` (see :class:`Mp4Writer`)."""
    with Mp4Writer(path, fps) as w:
        for img in frames:
            w.append(img)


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
    m = scene_lib.load_model(task)
    if width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
        m = mujoco.MjModel.from_xml_path(scene_lib.asset_path(task))
        m.vis.global_.offwidth, m.vis.global_.offheight = max(width, 720), max(height, 576)
    d = mujoco.MjData(m)
    rp, rq, tp, gr = interpolate_frames(frames, src_dt, fps)
    with (
        mujoco.Renderer(m, height, width) as r,
        Mp4Writer(path, fps) as out,
    ):
        for t in range(len(rp)):
            mj_data_from_frame(m, d, rp[t], rq[t], tp[t], gr[t])
            r.update_scene(d, camera)
            out.append(r.render())
    return len(rp)
