"""Input checks at the model boundary, image normalisation, and the padding rule.

Checks run on static shapes while tracing, so a wrong input raises a
:class:`~common.errors.UserError` naming the argument, never an XLA shape error.
Float frames must lie in [0, 1]: an eager call with NaN or 0-255 float frames is
refused the same way; under ``jit`` values are unknown and are not checked.

**Padding rule** (shared by the full-window forward and the streaming
predictors): before the first frame of an episode the scene is taken to have
been still, so the missing past of a window is filled by repeating the first
frame (and the first kinematics sample). A window of length L ending at step t
is ``x[max(0, t - L + 1) : t + 1]`` left-padded with copies of ``x[0]``; a
motion history image of a repeated frame is zero. :func:`causal_window` builds
such windows for data pipelines and tests.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from common.errors import UserError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def check_frames(
    frames: jax.Array,
    name: str,
    image_size: Sequence[int],
    *,
    ndim: int,
    max_len: int | None = None,
) -> None:
    """Raises UserError unless ``frames`` is (B, [N,] H, W, 3) uint8 or float with N <= max_len."""
    shape = tuple(frames.shape)
    layout = "(B, N, H, W, 3)" if ndim == 5 else "(B, H, W, 3)"
    if len(shape) != ndim:
        raise UserError(f"{name} must have shape {layout}, got {shape}")
    if shape[-1] != 3:
        raise UserError(
            f"{name} must have 3 (RGB) channels last {layout}, got {shape[-1]} in {shape}"
        )
    h, w = image_size
    if shape[-3:-1] != (h, w):
        raise UserError(
            f"{name} must be {h}x{w} images (the model's image_size), got {shape[-3]}x{shape[-2]}: "
            "resize the frames or set model.image_size"
        )
    dt = jnp.dtype(frames.dtype)
    if not (dt == jnp.uint8 or jnp.issubdtype(dt, jnp.floating)):
        raise UserError(f"{name} must be uint8 in [0, 255] or float in [0, 1], got dtype {dt}")
    if ndim == 5 and max_len is not None and not 1 <= shape[1] <= max_len:
        raise UserError(f"{name} must hold 1 to {max_len} time steps, got {shape[1]}")
    check_frame_values(frames, name)


def check_frame_values(frames, name: str) -> None:
    """Float frames of an eager call must be finite and in [0, 1] (a 0-255 float image or NaN
    is refused); under ``jit`` the values are not known and this does nothing."""
    if isinstance(frames, jax.core.Tracer) or not jnp.issubdtype(frames.dtype, jnp.floating):
        return
    x = np.asarray(frames)
    if x.size and not (np.isfinite(x).all() and x.min() >= 0.0 and x.max() <= 1.0):
        lo, hi = np.nanmin(x), np.nanmax(x)
        nan = "NaN, " if not np.isfinite(x).all() else ""
        raise UserError(
            f"{name} must be float in [0, 1], got {nan}values in [{lo:.3g}, {hi:.3g}]: divide "
            "0-255 images by 255 or pass them as uint8"
        )


def check_kinematics(kin: jax.Array, name: str, dim: int, lead: tuple[int, ...]) -> None:
    """Raises UserError unless ``kin`` is float with shape ``lead + (dim,)``."""
    shape = tuple(kin.shape)
    if shape[:-1] != tuple(lead) or not shape or shape[-1] != dim:
        raise UserError(
            f"{name} must have shape {tuple(lead) + (dim,)} (both arms: x, y, z, gripper "
            f"opening per arm = model.kin_dim {dim}), got {shape}"
        )
    if not jnp.issubdtype(jnp.dtype(kin.dtype), jnp.floating):
        raise UserError(f"{name} must be a float array, got dtype {kin.dtype}")


def to_unit(frames: jax.Array) -> jax.Array:
    """uint8 [0, 255] or float [0, 1] -> float32 [0, 1]."""
    if frames.dtype == jnp.uint8:
        return frames.astype(jnp.float32) * (1.0 / 255.0)
    return frames.astype(jnp.float32)


def normalize_rgb(unit: jax.Array) -> jax.Array:
    """ImageNet mean/std normalisation of [0, 1] RGB (what torchvision weights expect)."""
    mean = jnp.asarray(IMAGENET_MEAN, jnp.float32)
    std = jnp.asarray(IMAGENET_STD, jnp.float32)
    return (unit - mean) / std


def edge_pad(x: jax.Array, length: int, axis: int = 1) -> jax.Array:
    """Left-pads ``x`` along ``axis`` to ``length`` by repeating its first entry."""
    n = x.shape[axis]
    if n >= length:
        return x
    first = jax.lax.slice_in_dim(x, 0, 1, axis=axis)
    reps = [1] * x.ndim
    reps[axis] = length - n
    return jnp.concatenate([jnp.tile(first, reps), x], axis=axis)


def causal_window(x: np.ndarray | jax.Array, t: int, length: int, axis: int = 0):
    """The length-``length`` window of ``x`` ending at step ``t`` under the padding rule."""
    lo = max(0, t - length + 1)
    xs = jnp.asarray(x)
    win = jax.lax.slice_in_dim(xs, lo, t + 1, axis=axis)
    if t + 1 < length:
        first = jax.lax.slice_in_dim(xs, 0, 1, axis=axis)
        reps = [1] * xs.ndim
        reps[axis] = length - (t + 1 - lo)
        win = jnp.concatenate([jnp.tile(first, reps), win], axis=axis)
    return win
