"""Instrument and ring geometry shared by the physics, the renderer and the video export.

Pure functions of the arm state (tip x, y, z, roll and gripper opening per arm)
and of the ring poses; no MuJoCo model needed.
"""

from __future__ import annotations

import jax.numpy as jnp

from sims import layout as L
from sims import rotations as R

__all__ = ["GRASP_CLOSE", "GRASP_OPEN", "ring_axis_distance", "tool_poses"]

GRASP_CLOSE = 0.3  # a gripper opening below this grasps a ring within reach
GRASP_OPEN = 0.55  # an opening above this releases it


def ring_axis_distance(tip, ring_pos, ring_quat):
    """Distance from points to each ring's centre line: tip (..., 3) -> (..., 4)."""
    n = R.rotate(ring_quat, jnp.array([0.0, 0.0, 1.0]))  # (4, 3) ring normals
    d = tip[..., None, :] - ring_pos  # (..., 4, 3)
    h = jnp.sum(d * n, -1)
    radial = jnp.linalg.norm(d - h[..., None] * n, axis=-1)
    return jnp.sqrt((radial - L.RING_RADIUS) ** 2 + h**2)


def tool_poses(tip, grip):
    """Instrument poses from the arm state (pure; the renderer uses it too).

    Args:
      tip: (2, 4) tip x, y, z, roll per arm. grip: (2,) opening in [0, 1].
    Returns:
      tip_quat (2, 4): the tip body (shaft + wrist), local z toward the trocar.
      jaw_quat (2, 2, 4): the two jaw bodies, both at the tip position, local -z
        along each jaw; they open symmetrically about the tip's local x axis.
    """
    q = R.align_z(jnp.asarray(L.TROCARS) - tip[:, :3], tip[:, 3])
    ex = R.rotate(q, jnp.array([1.0, 0.0, 0.0]))  # jaw hinge axis (2, 3)
    ang = 0.15 + 0.45 * grip  # half opening angle, rad
    jaws = [R.quat_mul(R.axis_angle(ex, s * ang), q) for s in (1.0, -1.0)]
    return q, jnp.stack(jaws, axis=1)
