"""Kinematic stand-in for the MJX scene: the same action, grasp and release rules.

Used by the closed loop (``physics="kinematic"``) for CPU tests and demos and
for differentiating through the loop (``training/tune_mpc.py``): the tips
integrate the commanded velocity exactly, a ring follows the gripper that
grasped it first, and a released ring drops straight onto the table. It
exposes the fields of :class:`sims.env.EnvState` that the SARAS task reads.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from sims import layout as L
from sims import rotations as R
from sims.tool_geometry import GRASP_CLOSE, GRASP_OPEN, ring_axis_distance

__all__ = ["KinState", "KinematicEnv"]


@struct.dataclass
class KinState:
    """Kinematic scene: the fields of :class:`sims.env.EnvState` the task reads."""

    tip: jax.Array  # (2, 4)
    tip_vel: jax.Array  # (2, 4)
    grip: jax.Array  # (2,)
    held: jax.Array  # (2,) int32
    held_off: jax.Array  # (2, 3)
    held_since: jax.Array  # (2,) int32
    ring_pos: jax.Array  # (4, 3)
    ring_quat: jax.Array  # (4, 4)
    tick: jax.Array


def effective_velocity(tip0, tip1, vel, dt):
    """``tip_vel`` of a tick: the commanded velocity (2, 4), or, for an arm the workspace box
    stopped (its tip more than 1 um from where the command would have put it), the mean
    velocity it actually moved at, so that a predictor reading ``tip_vel`` sees the clip."""
    eff = jnp.concatenate([(tip1[:, :3] - tip0[:, :3]) / dt, vel[:, 3:]], 1)
    clipped = jnp.any(jnp.abs(tip0[:, :3] + dt * vel[:, :3] - tip1[:, :3]) > 1e-6, axis=1)
    return jnp.where(clipped[:, None], eff, vel)


class KinematicEnv:
    """Fast proxy of :class:`sims.env.PegRingEnv` (same action, grasp and release rules)."""

    def __init__(self, substeps: int = 50, v_max=0.08, roll_max=3.0, grip_rate=5.0, grasp_tol=0.0035,
                 fall_speed=0.3):  # fmt: skip
        self.dt, self.substeps = 0.002, substeps
        self.ctrl_dt = self.dt * substeps
        self.v_max, self.roll_max, self.grip_rate = v_max, roll_max, grip_rate
        self.grasp_tol, self.fall_speed = grasp_tol, fall_speed

    def reset(self, ring_pos, ring_yaw, tip=None) -> KinState:
        tip = (
            jnp.concatenate([jnp.asarray(L.TIP_HOME), jnp.zeros((2, 1))], 1) if tip is None else tip
        )
        z = jnp.zeros(2, jnp.int32)
        return KinState(tip=tip, tip_vel=jnp.zeros((2, 4)), grip=jnp.ones(2), held=z - 1,
                        held_off=jnp.zeros((2, 3)), held_since=z, ring_pos=ring_pos,
                        ring_quat=jax.vmap(R.yaw)(ring_yaw), tick=jnp.zeros((), jnp.int32))  # fmt: skip

    def step(self, s: KinState, action) -> KinState:
        h = self.ctrl_dt
        v = jnp.clip(action[:, :3], -self.v_max, self.v_max)
        w = jnp.clip(action[:, 3:4], -self.roll_max, self.roll_max)
        xyz = jnp.clip(s.tip[:, :3] + h * v, L.WORKSPACE_LO, L.WORKSPACE_HI)
        tip = jnp.concatenate([xyz, s.tip[:, 3:] + h * w], 1)
        cmd = jnp.clip(action[:, 4], 0.0, 1.0)
        grip = s.grip + jnp.clip(cmd - s.grip, -self.grip_rate * h, self.grip_rate * h)
        # Held rings follow the arm that grasped first; free rings fall onto the table.
        since = jnp.where(s.held[:, None] == jnp.arange(4), s.held_since[:, None], 2**30)
        arm = jnp.argmin(since, 0)  # (4,)
        held = jnp.any(s.held[:, None] == jnp.arange(4), 0)
        follow = xyz[arm] + s.held_off[arm]
        rest = L.RING_TUBE + 1e-4
        fall = s.ring_pos.at[:, 2].set(jnp.maximum(s.ring_pos[:, 2] - self.fall_speed * h, rest))
        ring_pos = jnp.where(held[:, None], follow, fall)
        closing = (s.grip >= GRASP_CLOSE) & (grip < GRASP_CLOSE)
        sg = jax.lax.stop_gradient  # the grasp test is a threshold
        dist = ring_axis_distance(sg(xyz), sg(ring_pos), s.ring_quat)
        near = jnp.argmin(dist, -1)
        ok = jnp.take_along_axis(dist, near[:, None], 1)[:, 0] < self.grasp_tol
        start = (s.held < 0) & closing & ok
        release = (s.held >= 0) & (grip > GRASP_OPEN)
        new_held = jnp.where(start, near, jnp.where(release, -1, s.held)).astype(jnp.int32)
        return s.replace(
            tip=tip, tip_vel=effective_velocity(s.tip, tip, jnp.concatenate([v, w], 1), h), grip=grip, held=new_held,
            held_off=jnp.where(start[:, None], ring_pos[near] - xyz, s.held_off),
            held_since=jnp.where(start, s.tick + 1, s.held_since), ring_pos=ring_pos,
            tick=s.tick + 1,
        )  # fmt: skip
