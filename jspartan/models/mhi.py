"""Motion history images (Bobick & Davis 2001) in JAX.

A pixel moves at step i when its grey level changes by more than
``threshold`` since step i-1. The MHI at step t weighs the most recent motion
of each pixel by recency over a window of L steps:
``mhi_t = (L - age_t) / L`` with ``age_t`` = steps since the pixel last moved,
capped at L (so motion older than L steps, or none, gives 0, motion now gives 1).

The age is an integer counter, so the recursive (streaming) and scanned
(full-window) forms give bit-identical images; with at least L steps of
history the result does not depend on where the recursion started.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_LUMA = (0.299, 0.587, 0.114)


def grayscale(unit_rgb: jax.Array) -> jax.Array:
    """(..., H, W, 3) float [0, 1] -> (..., H, W) luma (ITU-R 601)."""
    # Written as multiply-adds rather than a dot so that every batch shape rounds alike.
    r, g, b = unit_rgb[..., 0], unit_rgb[..., 1], unit_rgb[..., 2]
    return _LUMA[0] * r + _LUMA[1] * g + _LUMA[2] * b


def update_age(
    age: jax.Array, prev_gray: jax.Array, gray: jax.Array, window: int, threshold: float
) -> jax.Array:
    """One recursion step: age 0 where the pixel moved, else age + 1 (capped at ``window``)."""
    moved = jnp.abs(gray - prev_gray) > threshold
    return jnp.where(moved, 0, jnp.minimum(age + 1, window)).astype(jnp.int32)


def mhi_from_age(age: jax.Array, window: int) -> jax.Array:
    """Age counter -> MHI in [0, 1] (float32)."""
    return (window - age).astype(jnp.float32) / window


def motion_history(gray: jax.Array, window: int, threshold: float) -> jax.Array:
    """MHI of every step of a grey sequence. gray: (B, N, H, W) -> (B, N, H, W).

    The first step is taken to have no motion (age = window); steps earlier
    than ``window`` therefore see only the motion inside the sequence.
    """
    age0 = jnp.full(gray.shape[:1] + gray.shape[2:], window, jnp.int32)
    prev = jnp.concatenate([gray[:, :1], gray[:, :-1]], axis=1)

    def body(age, xs):
        p, g = xs
        age = update_age(age, p, g, window, threshold)
        return age, mhi_from_age(age, window)

    _, mhis = jax.lax.scan(body, age0, (jnp.swapaxes(prev, 0, 1), jnp.swapaxes(gray, 0, 1)))
    return jnp.swapaxes(mhis, 0, 1)
