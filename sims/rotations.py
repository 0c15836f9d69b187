"""Small quaternion helpers (w, x, y, z order, as MuJoCo), jittable."""

from __future__ import annotations

import jax.numpy as jnp


def quat_mul(a, b):
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def axis_angle(axis, angle):
    """Quaternion rotating by ``angle`` about unit ``axis``: axis (..., 3), angle (...)."""
    h = 0.5 * angle
    return jnp.concatenate([jnp.cos(h)[..., None], jnp.sin(h)[..., None] * axis], axis=-1)


def yaw(angle):
    """Rotation about world z: angle (...) -> quat (..., 4)."""
    z = jnp.zeros_like(angle)
    return jnp.stack([jnp.cos(0.5 * angle), z, z, jnp.sin(0.5 * angle)], axis=-1)


def rotate(q, v):
    """Rotates vectors v (..., 3) by unit quaternions q (..., 4)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def to_matrix(q):
    """Unit quaternion (..., 4) -> rotation matrix (..., 3, 3)."""
    e = jnp.eye(3, dtype=q.dtype)
    cols = [rotate(q, jnp.broadcast_to(e[i], q.shape[:-1] + (3,))) for i in range(3)]
    return jnp.stack(cols, axis=-1)


def align_z(direction, roll):
    """Quaternion whose local z axis points along ``direction`` (..., 3), rolled by ``roll``.

    The frame is built without singularity for any direction that is not
    straight down (instrument shafts always point up towards their trocar).
    """
    d = direction / jnp.linalg.norm(direction, axis=-1, keepdims=True)
    z = jnp.array([0.0, 0.0, 1.0], d.dtype)
    c = jnp.clip(jnp.sum(d * z, -1), -1.0, 1.0)
    axis = jnp.cross(z, d)
    s = jnp.linalg.norm(axis, axis=-1, keepdims=True)
    axis = jnp.where(s > 1e-9, axis / jnp.maximum(s, 1e-9), jnp.array([1.0, 0.0, 0.0], d.dtype))
    tilt = axis_angle(axis, jnp.arccos(c))
    spin = axis_angle(jnp.broadcast_to(z, d.shape), roll)
    return quat_mul(tilt, spin)
