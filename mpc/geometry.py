"""Tool geometry: segment-segment distance, capsules, instrument capsules.

A laparoscopic instrument is a rigid shaft through a fixed trocar (remote
centre of motion) to its tip, so its bounding shape is a capsule from trocar
to tip (SARAS paper, eq. 2). The segment-segment distance is the closed form
of Ericson, *Real-Time Collision Detection*, 5.1.9, written branch-free with
``jnp.where`` so that it jits, vmaps and differentiates. Every division uses a
safe denominator and the final square root is guarded, so gradients are finite
for parallel, crossing and degenerate (zero-length) segments.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "closest_params",
    "segment_distance",
    "capsule_distance",
    "instrument_capsule",
    "safe_norm",
]

# Relative threshold below which a segment counts as a point or two segments
# count as parallel. float32 rounding of a*e - b*b is ~1e-7 of a*e.
_EPS = 1e-6


def safe_norm(v: jax.Array, axis: int = -1) -> jax.Array:
    """Euclidean norm with a zero (not NaN) gradient at the origin."""
    sq = jnp.sum(v * v, axis=axis)
    pos = sq > jnp.finfo(v.dtype).tiny
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _safe_div(num: jax.Array, den: jax.Array, ok: jax.Array) -> jax.Array:
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def closest_params(
    p0: jax.Array, p1: jax.Array, q0: jax.Array, q1: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Parameters (s, t) in [0, 1] of the closest points of two segments.

    Args:
      p0, p1: (3,) endpoints of segment P(s) = p0 + s (p1 - p0).
      q0, q1: (3,) endpoints of segment Q(t) = q0 + t (q1 - q0).

    Returns:
      s, t: scalars. For parallel segments s is the clamped projection of q0
      (any point of the overlap is a minimiser; this choice is continuous).
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    dot = lambda x, y: jnp.dot(x, y, precision=jax.lax.Precision.HIGHEST)  # no TF32 on GPU
    a, e = dot(d1, d1), dot(d2, d2)
    b, c, f = dot(d1, d2), dot(d1, r), dot(d2, r)
    scale = jnp.maximum(jnp.maximum(a, e), jnp.finfo(p0.dtype).tiny)
    p_pt = a <= _EPS * scale  # P degenerates to a point
    q_pt = e <= _EPS * scale
    denom = a * e - b * b
    general = denom > _EPS * a * e
    # General case: unconstrained minimiser over s, clamped, then t follows.
    s = jnp.clip(_safe_div(b * f - c * e, denom, general), 0.0, 1.0)
    t = _safe_div(b * s + f, e, ~q_pt)
    # t outside [0, 1]: clamp t, recompute s for the clamped t.
    s = jnp.where(t < 0.0, jnp.clip(_safe_div(-c, a, ~p_pt), 0.0, 1.0), s)
    s = jnp.where(t > 1.0, jnp.clip(_safe_div(b - c, a, ~p_pt), 0.0, 1.0), s)
    t = jnp.clip(t, 0.0, 1.0)
    # Degenerate segments.
    s_q_pt = jnp.clip(_safe_div(-c, a, ~p_pt), 0.0, 1.0)
    t_p_pt = jnp.clip(_safe_div(f, e, ~q_pt), 0.0, 1.0)
    s = jnp.where(q_pt, s_q_pt, s)
    t = jnp.where(q_pt, 0.0, t)
    s = jnp.where(p_pt, 0.0, s)
    t = jnp.where(p_pt, jnp.where(q_pt, 0.0, t_p_pt), t)
    return s, t


def segment_distance(p0: jax.Array, p1: jax.Array, q0: jax.Array, q1: jax.Array) -> jax.Array:
    """Distance between segments [p0, p1] and [q0, q1] (all (3,)); a scalar.

    The closest-point parameters are held fixed under differentiation
    (``stop_gradient``): at a minimiser the distance is stationary in them
    (envelope theorem), so the gradient is the same and it stays finite where
    the parameters themselves jump (parallel segments).
    """
    s, t = closest_params(p0, p1, q0, q1)
    s, t = jax.lax.stop_gradient(s), jax.lax.stop_gradient(t)
    gap = (p0 + s * (p1 - p0)) - (q0 + t * (q1 - q0))
    return safe_norm(gap)


def capsule_distance(
    a0: jax.Array, a1: jax.Array, ra: jax.Array, b0: jax.Array, b1: jax.Array, rb: jax.Array
) -> jax.Array:
    """Signed surface distance of capsules (a0, a1, ra) and (b0, b1, rb).

    Args:
      a0, a1, b0, b1: (3,) axis endpoints; ra, rb: radii (scalars).

    Returns:
      Scalar: axis distance minus both radii (negative when they overlap).
    """
    return segment_distance(a0, a1, b0, b1) - ra - rb


def instrument_capsule(trocar: jax.Array, tip: jax.Array) -> jax.Array:
    """Capsule axis of an instrument: (2, 3) array [trocar, tip].

    The shaft passes through the trocar (remote centre of motion) and ends at
    the tip; the part outside the body is not an obstacle, so the capsule is
    the trocar-to-tip segment.
    """
    return jnp.stack([trocar, tip])
