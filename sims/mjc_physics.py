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

Scenes are split over ``threads`` host threads (``mj_step`` releases the GIL); a scene whose
episode has ended is no longer stepped.
"""

from __future__ import annotations

import concurrent.futures
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from jspartan.errors import UserError
from sims import layout as L
from sims import rotations as R
from sims.env import MAX_ANG, MAX_LIN, PegRingEnv

PHYSICS_MODES = ("mjx", "mujoco", "auto")
# A velocity can exceed its cap only if one of its components exceeds cap / sqrt(3); the
# smaller (linear) bound is applied to every component, so the exact cap runs whenever it
# could bind (and, harmlessly, when a ring spins faster than 0.46 rad/s).
_LIN_BOUND = MAX_LIN / 3.0**0.5


def physics_mode(mode: str, what: str = "sim.physics") -> str:
    """``mjx`` or ``mujoco`` (C); ``auto``: MuJoCo C on a CPU, MJX on an accelerator."""
    if mode not in PHYSICS_MODES:
        raise UserError(f"{what}={mode!r}: use one of {', '.join(PHYSICS_MODES)}")
    if mode == "auto":
        return "mujoco" if jax.devices()[0].platform == "cpu" else "mjx"
    return mode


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
    """``n`` scenes of ``env``'s model, one ``MjData`` each, stepped on the host."""

    def __init__(self, env: PegRingEnv, n: int, threads: int = 2):
        self.m = env.mj_model
        if not env.tools_are_all_mocaps:
            raise UserError("the MuJoCo C path needs the instruments to be every mocap body")
        self.data = [mujoco.MjData(self.m) for _ in range(n)]
        self.qp = np.asarray(env.ids.ring_qpos)[:, None] + np.arange(7)[None]  # (4, 7)
        self.qv = np.asarray(env.ids.ring_qvel)[:, None] + np.arange(6)[None]  # (4, 6)
        self.body = np.asarray(env.ids.ring_body)
        self.threads = max(1, min(int(threads), n))
        self.pool = concurrent.futures.ThreadPoolExecutor(self.threads)

    def reset(self, ring_qpos, mocap_pos, mocap_quat) -> None:
        """Rings at ``ring_qpos`` (n, 4, 7), at rest; instruments at the mocap poses."""
        for i, d in enumerate(self.data):
            mujoco.mj_resetData(self.m, d)
            d.qpos[self.qp] = ring_qpos[i]
            d.mocap_pos[:] = mocap_pos[i]
            d.mocap_quat[:] = mocap_quat[i]
            mujoco.mj_forward(self.m, d)

    def read(self):
        """(ring_pos (n, 4, 3), ring_quat (n, 4, 4), qvel (n, nv)) as float32."""
        pos = np.stack([d.xpos[self.body] for d in self.data]).astype(np.float32)
        quat = np.stack([d.xquat[self.body] for d in self.data]).astype(np.float32)
        qvel = np.stack([d.qvel for d in self.data]).astype(np.float32)
        return pos, quat, qvel

    def _step(self, d, mocap_pos, mocap_quat, held, ring_qpos, ring_qvel):
        """One substep of one scene, as ``PegRingEnv.step`` does it in MJX; ``held``: a
        boolean mask of the held rings, or None when no ring is held."""
        d.mocap_pos[:] = mocap_pos
        d.mocap_quat[:] = mocap_quat
        if held is not None:
            d.qpos[self.qp[held]] = ring_qpos[held]
            d.qvel[self.qv[held]] = ring_qvel[held]
        old = (d.qpos.copy(), d.xpos.copy(), d.xquat.copy(), d.time)
        mujoco.mj_step(self.m, d)
        # This runs every physics step: small-array checks in plain Python (numpy's
        # reductions cost several microseconds each at this size), norms only when a
        # component could be over its cap.
        qv = d.qvel.tolist()
        if max(qv) > _LIN_BOUND or min(qv) < -_LIN_BOUND:
            v = d.qvel.reshape(-1, 6)
            for part, cap in ((v[:, :3], MAX_LIN), (v[:, 3:], MAX_ANG)):
                norm = np.sqrt(np.einsum("ij,ij->i", part, part))[:, None]
                part *= np.minimum(1.0, cap / np.maximum(norm, 1e-12))
        if not math.isfinite(sum(qv) + sum(d.qpos.tolist())):
            d.qpos[:], d.xpos[:], d.xquat[:], d.time = old
            d.qvel[:] = 0.0
            d.qacc_warmstart[:] = 0.0

    def step(self, writes: dict, active: np.ndarray) -> None:
        """Runs one tick's substeps on every ``active`` scene; ``writes`` holds the numpy
        arrays of :meth:`sims.env.PegRingEnv.tick_writes` with a leading scene axis."""
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            return
        mp = np.asarray(writes["mocap_pos"], np.float64)
        mq = np.asarray(writes["mocap_quat"], np.float64)
        rq = np.asarray(writes["ring_qpos"], np.float64)
        rv = np.asarray(writes["ring_qvel"], np.float64)
        held = np.asarray(writes["held"], bool)
        n_sub = mp.shape[1]

        def run(group):
            for i in group:
                d, h = self.data[i], (held[i] if held[i].any() else None)
                for s in range(n_sub):
                    self._step(d, mp[i, s], mq[i, s], h, rq[i, s], rv[i, s])

        groups = [g for g in np.array_split(idx, self.threads) if len(g)]
        for f in [self.pool.submit(run, g) for g in groups]:
            f.result()

    def close(self) -> None:
        self.pool.shutdown(wait=True)


def ring_qpos0(ring_pos, ring_yaw) -> jax.Array:
    """(4, 7) free-joint positions of flat rings at ``ring_pos`` (4, 3) rotated by ``ring_yaw``."""
    return jnp.concatenate([ring_pos, R.yaw(ring_yaw)], 1)
