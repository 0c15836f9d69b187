"""MuJoCo C substeps of the dataset's scenes, in this process or in worker processes.

:class:`sims.mjc_physics.MjcScenes` steps its scenes here: with one worker in its own
process, with more each worker process owns every ``workers``-th scene and steps it, so
the scenes of a chunk run on as many cores as there are workers. Processes, not threads:
``mj_step`` releases the GIL, but the per-substep Python around it (the writes, the
velocity cap, the finiteness guard: about a fifth of a substep) does not, and holds 16
threads to about a third of 16 cores.

A worker is this file run as a script (by path, without its folder on ``sys.path``): it
imports numpy and mujoco only (no JAX, nothing of the project's packages), reads
length-prefixed pickles on stdin and answers on stdout. A scene's arithmetic is the same in either place
(:func:`step_scene`), so the datasets are the same bytes with any number of workers.
"""

from __future__ import annotations

import math
import os
import pickle
import struct
import sys

import mujoco
import numpy as np


class Scenes:
    """MjData of some scenes of one model, stepped as :func:`step_scene` does.

    ``spec``: ``model`` (an ``MjModel``), ``qp`` (4, 7) and ``qv`` (4, 6) ring qpos/qvel
    addresses, ``body`` (4,) ring body ids, ``caps`` (linear bound, max linear, max angular
    velocity), ``n`` scenes.
    """

    def __init__(self, spec: dict):
        self.m = spec["model"]
        self.qp, self.qv, self.body = spec["qp"], spec["qv"], spec["body"]
        self.caps = spec["caps"]
        self.data = [mujoco.MjData(self.m) for _ in range(spec["n"])]

    def reset(self, ring_qpos, mocap_pos, mocap_quat):
        for i, d in enumerate(self.data):
            mujoco.mj_resetData(self.m, d)
            d.qpos[self.qp] = ring_qpos[i]
            d.mocap_pos[:] = mocap_pos[i]
            d.mocap_quat[:] = mocap_quat[i]
            mujoco.mj_forward(self.m, d)
        return self.read()

    def read(self):
        """(ring_pos (n, 4, 3), ring_quat (n, 4, 4), qvel (n, nv)) as float32."""
        pos = np.stack([d.xpos[self.body] for d in self.data]).astype(np.float32)
        quat = np.stack([d.xquat[self.body] for d in self.data]).astype(np.float32)
        qvel = np.stack([d.qvel for d in self.data]).astype(np.float32)
        return pos, quat, qvel

    def step(self, jobs):
        """``jobs``: (scene, mocap_pos (S, 2, 3), mocap_quat (S, 2, 4), held (4,) bool or
        None, ring_qpos (S, 4, 7), ring_qvel (S, 4, 6); both None when nothing is held) per
        scene to step S substeps."""
        for i, mp, mq, held, rq, rv in jobs:
            d = self.data[i]
            for s in range(mp.shape[0]):
                ring = (rq[s], rv[s]) if rq is not None else (None, None)
                step_scene(self, d, mp[s], mq[s], held, *ring)
        return self.read()


def step_scene(sc: Scenes, d, mocap_pos, mocap_quat, held, ring_qpos, ring_qvel) -> None:
    """One substep of one scene, as ``PegRingEnv.step`` does it in MJX; ``held``: a boolean
    mask of the held rings, or None when no ring is held."""
    lin_bound, max_lin, max_ang = sc.caps
    d.mocap_pos[:] = mocap_pos
    d.mocap_quat[:] = mocap_quat
    if held is not None:
        d.qpos[sc.qp[held]] = ring_qpos[held]
        d.qvel[sc.qv[held]] = ring_qvel[held]
    old = (d.qpos.copy(), d.xpos.copy(), d.xquat.copy(), d.time)
    mujoco.mj_step(sc.m, d)
    # This runs every physics step: small-array checks in plain Python (numpy's reductions
    # cost several microseconds each at this size), norms only when a component could be
    # over its cap.
    qv = d.qvel.tolist()
    if max(qv) > lin_bound or min(qv) < -lin_bound:
        v = d.qvel.reshape(-1, 6)
        for part, cap in ((v[:, :3], max_lin), (v[:, 3:], max_ang)):
            norm = np.sqrt(np.einsum("ij,ij->i", part, part))[:, None]
            part *= np.minimum(1.0, cap / np.maximum(norm, 1e-12))
    if not math.isfinite(sum(qv) + sum(d.qpos.tolist())):
        d.qpos[:], d.xpos[:], d.xquat[:], d.time = old
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0


def send(f, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    f.write(struct.pack("<Q", len(data)))
    f.write(data)
    f.flush()


def receive(f):
    head = f.read(8)
    if len(head) < 8:
        raise EOFError("MuJoCo C worker pipe closed")
    (n,) = struct.unpack("<Q", head)
    return pickle.loads(f.read(n))


def serve(inp, out) -> None:
    """The worker loop: ``("init", spec)``, ``("reset", args)``, ``("step", jobs)`` until
    ``("close", None)`` or end of input; each call but close answers its result."""
    scenes = None
    while True:
        try:
            verb, arg = receive(inp)
        except EOFError:
            return
        if verb == "close":
            return
        try:
            if verb == "init":
                scenes = Scenes(arg)
                result = None
            elif verb == "reset":
                result = scenes.reset(*arg)
            else:
                result = scenes.step(arg)
            send(out, ("ok", result))
        except Exception as e:  # noqa: BLE001 - reported to the parent, which raises it
            send(out, ("error", f"{type(e).__name__}: {e}"))


if __name__ == "__main__":
    # The answers go to the original stdout; anything else printed goes to stderr.
    answers = open(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    serve(sys.stdin.buffer, answers)
