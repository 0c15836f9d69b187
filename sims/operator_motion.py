"""Motion primitives shared by the scripted operators (SPARTAN and SARAS).

:func:`move_velocity` is the hand's velocity law (bell-ish slow-down near a goal, a bowed
path, optionally Fitts-like speed-up over long distances); :func:`grasp_point` is where
jaws close on a ring's rim. Both are pure and jittable, for one arm.
"""

from __future__ import annotations

import jax.numpy as jnp

from sims import layout as L

HOVER_DZ = 0.018  # the approach ends this far above the grasp point
TOL_FINE, TOL_COARSE = 0.0016, 0.004  # goal reached: fine (descend, lower) or coarse moves
MISS_OFFSET = 0.0065  # a missed grasp closes this far outside the rim
FITTS_D = 0.03  # m: movement speed doubles at this distance from the goal (see move_velocity)


def grasp_point(arm, ring_pos, miss, normal=None):
    """Rim point of a ring nearest the arm's trocar (pushed outward on a miss).

    Args:
      arm: int, 0 left or 1 right (picks the trocar).
      ring_pos: (3,) ring centre.
      miss: bool, the attempt misses: the point is ``MISS_OFFSET`` outside the rim.
      normal: (3,) the ring's axis, or ``None`` for a horizontal ring. The point lies in
        the ring's plane, so a tilted ring (held at an angle, leaning on a peg) is grasped
        on its rim, not on the horizontal circle through its centre (17 degrees of tilt put
        that circle 3 mm off the rim: a sure miss).

    Returns:
      (3,) the grasp point.
    """
    n = jnp.array([0.0, 0.0, 1.0]) if normal is None else normal
    tro = jnp.asarray(L.TROCARS)[arm]
    d = (tro - ring_pos) * jnp.array([1.0, 1.0, 0.0])  # horizontal, toward the trocar
    d = d - jnp.dot(d, n) * n  # into the ring's plane
    u = d / jnp.maximum(jnp.linalg.norm(d), 1e-6)
    r = L.RING_RADIUS + jnp.where(miss, MISS_OFFSET, 0.0)
    return ring_pos + r * u


def move_velocity(tip, goal, speed, bow, curvature, slow_radius=0.008, fitts_d=None, floor=0.25):
    """Velocity toward goal with a bell-ish profile and a bowed path.

    With ``fitts_d`` (m) the hand moves faster far from the goal (speed times
    ``1 + dist / fitts_d``), so the time of a movement grows with the log of its
    length as in Fitts' law rather than linearly: a reach across the board takes
    about three times as long as a short one, not five times. ``None``: constant
    speed (the SARAS operators). Inside ``slow_radius`` the speed falls in proportion to
    the distance, down to ``floor`` of it at the goal.

    Args:
      tip: (3,) current tip position. goal: (3,). speed: scalar (m/s).
      bow: (3,) lateral direction of the path. curvature: scalar, bow size per speed.

    Returns:
      (velocity (3,), distance to the goal).
    """
    d = goal - tip
    dist = jnp.linalg.norm(d)
    u = d / jnp.maximum(dist, 1e-9)
    if fitts_d is not None:
        speed = speed * (1.0 + dist / fitts_d)
    mag = speed * jnp.clip(dist / slow_radius, floor, 1.0)
    lateral = bow - jnp.dot(bow, u) * u
    v = mag * u + speed * curvature * jnp.clip(dist / 0.03, 0.0, 1.0) * lateral
    return jnp.where(dist > 2e-4, v, jnp.zeros(3)), dist
