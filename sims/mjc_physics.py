"""MuJoCo C physics for CPU dataset generation: the same operator, arms and labels as the MJX
path, with the ring physics stepped by ``mujoco.mj_step`` on the host.

Why: on a CPU, MJX steps the board at about 3,500 scene-steps/s over 16 scenes, MuJoCo C at
several times that per core; MJX stays the accelerator path (``sim.physics``, resolved by
:func:`physics_mode`).

What is the same: everything but the integrator's arithmetic. A control tick is split at the
physics: :meth:`sims.env.PegRingEnv.tick_writes` (JAX, vmapped over scenes) gives what the
MJX step writes before each substep (the instruments' mocap poses, the held rings' poses and
velocities), :class:`MjcScenes` applies those writes and steps each scene's ``MjData`` with
the MJX step's guard (ring velocities capped at ``sims.env.MAX_LIN`` / ``MAX_ANG``, a
non-finite step rejected and the scene restarted at rest), and
:meth:`sims.env.PegRingEnv.finish_tick` applies the grasp rule to the stepped poses. The
operator reads a :class:`HostState`, which has the fields of :class:`sims.env.EnvState`
that the operator and the phase rule read. MuJoCo C integrates in float64 where MJX uses
float32, so trajectories agree closely over a few ticks and then diverge as any two
contact-rich simulations do (compared in ``tests/test_sims_mjc.py``).

Scenes are split over worker processes (:mod:`sims.mjc_worker`), one per host core by
default; a scene whose episode has ended is no longer stepped.
"""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from common import platforms
from common.errors import UserError
from sims import layout as L
from sims import mjc_worker as W
from sims import rotations as R
from sims.env import MAX_ANG, MAX_LIN, PegRingEnv

PHYSICS_MODES = platforms.PHYSICS_MODES
# A velocity can exceed its cap only if one of its components exceeds cap / sqrt(3); the
# smaller (linear) bound is applied to every component, so the exact cap runs whenever it
# could bind (and, harmlessly, when a ring spins faster than 0.46 rad/s).
_LIN_BOUND = MAX_LIN / 3.0**0.5


def physics_mode(mode: str, what: str = "sim.physics", scenes: int | None = None) -> str:
    """``mjx`` or ``mujoco`` (C) on this process's platform; ``auto``: MuJoCo C on a CPU and,
    on an accelerator, for a batch of ``scenes`` small for the host's cores
    (:func:`common.platforms.physics`)."""
    return platforms.physics(mode, platforms.current_platform(), scenes, what=what)


@struct.dataclass
class HostState:
    """One scene between ticks on the MuJoCo C path: the arm fields of
    :class:`sims.env.EnvState` plus the ring poses and velocities read back from MuJoCo."""

    tip: jax.Array
    tip_vel: jax.Array
    grip: jax.Array
    held: jax.Array
    held_off: jax.Array
    held_quat: jax.Array
    held_roll: jax.Array
    held_since: jax.Array
    tick: jax.Array
    ring_pos: jax.Array  # (4, 3) body positions (``xpos``) as the last substep left them
    ring_quat: jax.Array  # (4, 4)
    qvel: jax.Array  # (nv,)

    @property
    def data(self):
        """``state.data.qvel`` reads as on an :class:`sims.env.EnvState`."""
        return self


def host_state(tip, ring_pos, ring_quat, qvel) -> HostState:
    """A scene at rest with open jaws and nothing held (the reset of :class:`PegRingEnv`)."""
    return HostState(
        tip=tip,
        tip_vel=jnp.zeros((2, 4)),
        grip=jnp.ones(2),
        held=-jnp.ones(2, jnp.int32),
        held_off=jnp.zeros((2, 3)),
        held_quat=jnp.tile(jnp.array([1.0, 0, 0, 0]), (2, 1)),
        held_roll=jnp.zeros(2),
        held_since=jnp.zeros(2, jnp.int32),
        tick=jnp.zeros((), jnp.int32),
        ring_pos=ring_pos,
        ring_quat=ring_quat,
        qvel=qvel,
    )


def home_tip() -> np.ndarray:
    return np.concatenate([np.asarray(L.TIP_HOME), np.zeros((2, 1))], 1).astype(np.float32)


class MjcScenes:
    """``n`` scenes of ``env``'s model, one ``MjData`` each, stepped on the host by
    ``workers`` processes (:mod:`sims.mjc_worker`; 1: in this process). Worker ``w`` owns
    scenes ``w, w + workers, ...``; every call sends each worker its scenes' writes first
    and then collects the answers, so the workers step in parallel."""

    def __init__(self, env: PegRingEnv, n: int, workers: int = 1):
        if not env.tools_are_all_mocaps:
            raise UserError("the MuJoCo C path needs the instruments to be every mocap body")
        self.n = n
        self.workers = max(1, min(int(workers), n))
        qp = np.asarray(env.ids.ring_qpos)[:, None] + np.arange(7)[None]  # (4, 7)
        qv = np.asarray(env.ids.ring_qvel)[:, None] + np.arange(6)[None]  # (4, 6)
        spec = dict(
            model=env.mj_model,
            qp=qp,
            qv=qv,
            body=np.asarray(env.ids.ring_body),
            caps=(_LIN_BOUND, MAX_LIN, MAX_ANG),
        )
        self.owned = [np.arange(w, n, self.workers) for w in range(self.workers)]
        self.local = None
        self.procs = []
        if self.workers == 1:
            self.local = W.Scenes(dict(spec, n=n))
            return
        script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "mjc_worker.py")
        # Run as a file, without the script's folder (or the working directory) on the path:
        # a module of sims/ named like one numpy or mujoco imports cannot shadow it.
        boot = (
            f"import sys, runpy; sys.path.pop(0); runpy.run_path({script!r}, run_name='__main__')"
        )
        try:
            for own in self.owned:
                p = subprocess.Popen(
                    [sys.executable, "-c", boot], stdin=subprocess.PIPE, stdout=subprocess.PIPE
                )
                self.procs.append(p)
                self._send(p, ("init", dict(spec, n=len(own))))
            self._answers()
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _ended(p) -> RuntimeError:
        return RuntimeError(
            f"a MuJoCo C worker process ended (exit status {p.poll()}): see its stderr"
        )

    def _send(self, p, message) -> None:
        try:
            W.send(p.stdin, message)
        except OSError:  # a broken pipe: the worker is gone
            raise self._ended(p) from None

    def _answers(self) -> list:
        out = []
        for p in self.procs:
            try:
                status, result = W.receive(p.stdout)
            except EOFError:
                raise self._ended(p) from None
            if status != "ok":
                raise RuntimeError(f"a MuJoCo C worker failed: {result}")
            out.append(result)
        return out

    def _gather(self, parts) -> tuple:
        """Per-worker (pos, quat, qvel) back in scene order."""
        full = [np.empty((self.n, *a.shape[1:]), a.dtype) for a in parts[0]]
        for own, part in zip(self.owned, parts):
            for f, a in zip(full, part):
                f[own] = a
        return tuple(full)

    def reset(self, ring_qpos, mocap_pos, mocap_quat) -> None:
        """Rings at ``ring_qpos`` (n, 4, 7), at rest; instruments at the mocap poses."""
        args = [np.asarray(a, np.float64) for a in (ring_qpos, mocap_pos, mocap_quat)]
        if self.local is not None:
            self._last = self.local.reset(*args)
            return
        for p, own in zip(self.procs, self.owned):
            self._send(p, ("reset", [a[own] for a in args]))
        self._last = self._gather(self._answers())

    def read(self):
        """(ring_pos (n, 4, 3), ring_quat (n, 4, 4), qvel (n, nv)) as float32."""
        return self._last

    def step(self, writes: dict, active: np.ndarray) -> None:
        """Runs one tick's substeps on every ``active`` scene; ``writes`` holds the numpy
        arrays of :meth:`sims.env.PegRingEnv.tick_writes` with a leading scene axis."""
        if not np.any(active):
            return
        mp = np.asarray(writes["mocap_pos"], np.float64)
        mq = np.asarray(writes["mocap_quat"], np.float64)
        rq = np.asarray(writes["ring_qpos"], np.float64)
        rv = np.asarray(writes["ring_qvel"], np.float64)
        held = np.asarray(writes["held"], bool)

        def jobs(own):
            out = []
            for j, i in enumerate(own):
                if active[i]:
                    h = held[i] if held[i].any() else None
                    ring = (rq[i], rv[i]) if h is not None else (None, None)  # held rings only
                    out.append((j, mp[i], mq[i], h, *ring))
            return out

        if self.local is not None:
            self._last = self.local.step(jobs(range(self.n)))
            return
        for p, own in zip(self.procs, self.owned):
            self._send(p, ("step", jobs(own)))
        self._last = self._gather(self._answers())

    def close(self) -> None:
        for p in self.procs:
            try:
                W.send(p.stdin, ("close", None))
                p.stdin.close()
            except OSError:  # the worker already ended
                pass
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            p.stdout.close()
        self.procs = []


def ring_qpos0(ring_pos, ring_yaw) -> jax.Array:
    """(4, 7) free-joint positions of flat rings at ``ring_pos`` (4, 3) rotated by ``ring_yaw``."""
    return jnp.concatenate([ring_pos, R.yaw(ring_yaw)], 1)
