"""Waypoints around an obstacle (SARAS paper, section V-B and Fig. 5).

A laparoscopic tool can always move along its own axis towards the trocar
without hitting anything, so when the straight path of the tip to the goal
would bring the instrument within ``d_s`` of the obstacle, the MPC is given an
intermediate waypoint instead of the goal:

1. sample uniformly a circle centred on the obstacle (centre: the point of the
   obstacle axis nearest to the straight tip path; plane: perpendicular to the
   obstacle axis; radius: the clearance the two capsules need);
2. keep the sample nearest to the own trocar;
3. project it onto the plane of the motion (the plane through the trocar, the
   tip and the goal, which the shaft sweeps on a straight tip path).

When the straight path is free the goal is returned unchanged. Everything is
branch-free (``jnp.where``), so it jits, vmaps and differentiates.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mpc.geometry import closest_params, safe_norm, segment_distance

__all__ = ["path_clearance", "circle_samples", "waypoint"]


def _obstacle_distance(trocar: jax.Array, tip: jax.Array, obstacles: jax.Array) -> jax.Array:
    """Axis distance of instrument [trocar, tip] to the nearest obstacle (n, 2, 3)."""
    d = jax.vmap(lambda o: segment_distance(trocar, tip, o[0], o[1]))(obstacles)
    return jnp.min(d)


def path_clearance(
    trocar: jax.Array, tip: jax.Array, goal: jax.Array, obstacles: jax.Array, n_path: int = 8
) -> jax.Array:
    """Smallest axis distance of the instrument to the obstacles along the straight tip path.

    Args:
      trocar, tip, goal: (3,).
      obstacles: (n, 2, 3) obstacle axes [trocar, tip].
      n_path: number of tip positions sampled on (tip, goal], goal included.

    Returns:
      Scalar axis distance (radii not subtracted).
    """
    s = jnp.arange(1, n_path + 1, dtype=tip.dtype) / n_path
    tips = tip + s[:, None] * (goal - tip)
    return jnp.min(jax.vmap(lambda q: _obstacle_distance(trocar, q, obstacles))(tips))


def _perpendicular_basis(axis: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Two unit vectors orthogonal to ``axis`` (3,) and to each other (any basis if axis is 0)."""
    n = safe_norm(axis)
    u = jnp.where(n > 0, axis / jnp.where(n > 0, n, 1.0), jnp.array([0.0, 0.0, 1.0], axis.dtype))
    # Cross with the world axis least aligned with u: never parallel.
    helper = jnp.eye(3, dtype=axis.dtype)[jnp.argmin(jnp.abs(u))]
    e1 = jnp.cross(u, helper)
    e1 = e1 / safe_norm(e1)
    return e1, jnp.cross(u, e1)


def circle_samples(
    center: jax.Array, axis: jax.Array, radius: jax.Array, n_circle: int = 16
) -> jax.Array:
    """(n_circle, 3) points evenly spaced on the circle of ``radius`` around ``axis``."""
    e1, e2 = _perpendicular_basis(axis)
    phi = jnp.arange(n_circle, dtype=center.dtype) * (2 * jnp.pi / n_circle)
    return center + radius * (jnp.cos(phi)[:, None] * e1 + jnp.sin(phi)[:, None] * e2)


def waypoint(
    trocar: jax.Array,
    tip: jax.Array,
    goal: jax.Array,
    obstacles: jax.Array,
    clearance: jax.Array,
    n_circle: int = 16,
    n_path: int = 8,
    radius: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """The paper's waypoint for the tip, or the goal when the straight path is free.

    Args:
      trocar: (3,) own remote centre of motion.
      tip, goal: (3,) current and desired tip position.
      obstacles: (n, 2, 3) obstacle axes [trocar, tip] (or (2, 3) for one).
      clearance: scalar axis distance that counts as free: own radius plus
        obstacle radius plus the safety distance d_s.
      n_circle, n_path: static sample counts of the circle and the path.
      radius: circle radius (default ``clearance``); a little larger than the
        clearance so that, once the tip is at the waypoint, the path onward
        counts as free and the goal is tracked again.

    Returns:
      (waypoint (3,), blocked) where blocked is a bool scalar: True when the
      straight path is not free and the waypoint differs from the goal.
    """
    obstacles = obstacles.reshape(-1, 2, 3)
    blocked = path_clearance(trocar, tip, goal, obstacles, n_path) < clearance
    # Nearest obstacle to the straight path; circle centre on its axis.
    d = jax.vmap(lambda o: segment_distance(tip, goal, o[0], o[1]))(obstacles)
    o = obstacles[jnp.argmin(d)]
    _, t = closest_params(tip, goal, o[0], o[1])
    center = o[0] + t * (o[1] - o[0])
    radius = clearance if radius is None else radius
    pts = circle_samples(center, o[1] - o[0], radius, n_circle)
    q = pts[jnp.argmin(jnp.sum((pts - trocar) ** 2, axis=-1))]
    # Plane of motion through trocar, tip and goal; skip when it is undefined.
    normal = jnp.cross(goal - tip, trocar - tip)
    nn = safe_norm(normal)
    ok = nn > 1e-9
    n_hat = normal / jnp.where(ok, nn, 1.0)
    w = jnp.where(ok, q - jnp.sum((q - tip) * n_hat) * n_hat, q)
    return jnp.where(blocked, w, goal), blocked
