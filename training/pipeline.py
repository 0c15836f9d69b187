"""On-device input pipeline: stored states -> rendered frames -> embeddings -> windows.

Frames are rendered inside the jitted step from the stored simulator states
(``sims.render``), so a dataset on disk is a few megabytes of poses and the
augmentation (camera within a cone, light, colour jitter, noise) is fresh at
every step. One set of render params per chunk (a clip keeps its camera),
a noise key per frame.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import ml_collections

from common import platforms
from common.errors import UserError
from jspartan.models import DTYPES, SpartanNet
from sims import render as sim_render
from training.baselines import FrameOnlyNet

ROWS = ("spartan", "frame_only", "prior")


def compute_dtype(name: str) -> str:
    """``auto`` -> bfloat16 on GPU/TPU (tensor cores), float32 on CPU
    (:func:`common.platforms.compute_dtype`)."""
    return platforms.compute_dtype(name, platforms.current_platform())


def build_model(cfg: ml_collections.ConfigDict) -> nn.Module:
    """The network of ``cfg.model`` (``name`` spartan or frame_only)."""
    m = cfg.model
    if m.name not in ROWS:
        raise UserError(f"unknown model.name '{m.name}': use one of {', '.join(ROWS)}")
    if tuple(m.image_size) != (m.image_size[0], m.image_size[1]):
        raise UserError("model.image_size must be (height, width)")
    dtype = compute_dtype(m.dtype)
    if m.name == "spartan":
        base = ml_collections.ConfigDict(m.to_dict())
        base.dtype = dtype
        return SpartanNet.from_config(base)

    keys = (
        "backbone",
        "num_filters",
        "num_phases",
        "num_verbs",
        "num_targets",
        "d_model",
        "long_len",
        "arm_hidden",
        "arm_layers",
        "head_hidden",
        "horizon",
    )
    kw = {k: m[k] for k in keys}
    return FrameOnlyNet(image_size=tuple(m.image_size), dtype=DTYPES[dtype], **kw)


RENDERERS = ("raycast", "splat")
# Splat colours: red, green, blue, yellow rings, then the two (grey) tips.
_SPLAT_RGB = (
    (0.85, 0.1, 0.1),
    (0.1, 0.7, 0.2),
    (0.1, 0.3, 0.9),
    (0.9, 0.8, 0.1),
    (0.6, 0.6, 0.6),
    (0.6, 0.6, 0.6),
)
_SPLAT_RADIUS = (0.012,) * 4 + (0.006,) * 2  # metres


def splat(frame: sim_render.Frame, params, height: int, width: int, fovy: float) -> jax.Array:
    """A cheap stand-in renderer: one Gaussian disc per ring and tip, pinhole-projected.

    Same camera model and colour jitter inputs as :func:`sims.render.render`
    but no geometry, so it compiles in well under a second: for CPU tests
    and throughput runs that exercise the training loop, not for results.
    """
    pts = jnp.concatenate([frame.ring_pos, frame.tip[:, :3]], axis=0)  # (6, 3)
    cam = (pts - params.cam_pos) @ params.cam_mat  # camera coordinates, looking along -z
    depth = jnp.maximum(-cam[:, 2], 1e-3)
    f = 0.5 * height / jnp.tan(jnp.deg2rad(fovy) / 2)
    u = width / 2 + f * cam[:, 0] / depth
    v = height / 2 - f * cam[:, 1] / depth
    r = f * jnp.asarray(_SPLAT_RADIUS) / depth
    yy, xx = jnp.meshgrid(jnp.arange(height) + 0.5, jnp.arange(width) + 0.5, indexing="ij")
    d2 = (xx[None] - u[:, None, None]) ** 2 + (yy[None] - v[:, None, None]) ** 2
    alpha = jnp.exp(-0.5 * d2 / jnp.square(r)[:, None, None])  # (6, H, W)
    rgb = jnp.asarray(_SPLAT_RGB, jnp.float32)
    img = jnp.full((height, width, 3), 0.8, jnp.float32)
    for i in range(pts.shape[0]):
        img = img * (1 - alpha[i, ..., None]) + alpha[i, ..., None] * rgb[i]
    img = (img - 0.5) * params.contrast + 0.5
    return jnp.clip(img * params.brightness, 0.0, 1.0)


def chunk_render_inputs(key: jax.Array, n: int, randomize: bool, render_cfg=None):
    """(render params, (n,) per-frame noise keys) of one chunk of ``n`` frames from ``key``.

    The params are :func:`sims.render.sample_render_params` of the first half of
    ``split(key)`` (nominal ones when not ``randomize``); the noise keys split the second.
    """
    kp, kn = jax.random.split(key)
    params = (
        sim_render.sample_render_params(kp, render_cfg)
        if randomize
        else sim_render.nominal_render_params()
    )
    return params, jax.random.split(kn, n)


def render_frames(
    states: dict, params, keys: jax.Array, height: int, width: int, renderer: str = "raycast"
) -> jax.Array:
    """Renders frames under one set of params. states: (N, ...) per field, keys (N,) ->
    (N, H, W, 3) float32 in [0, 1]; frame i gets noise key ``keys[i]``."""
    frames = sim_render.Frame(**{k: states[k] for k in ("ring_pos", "ring_quat", "tip", "grip")})
    if renderer == "splat":
        fovy = float(sim_render.render_scene("spartan").cam_fovy)
        return jax.vmap(lambda f: splat(f, params, height, width, fovy))(frames)
    if renderer != "raycast":
        raise UserError(f"unknown train.renderer '{renderer}': use one of {', '.join(RENDERERS)}")
    return jax.vmap(lambda f, k: sim_render.render(f, params, height, width, key=k))(frames, keys)


def render_chunk(
    states: dict,
    key: jax.Array,
    height: int,
    width: int,
    randomize: bool,
    render_cfg=None,
    renderer: str = "raycast",
) -> jax.Array:
    """Renders one chunk. states: (C, ...) per field -> (C, H, W, 3) float32 in [0, 1].

    One set of render params per chunk (from ``key``), a noise key per frame
    (:func:`chunk_render_inputs`).
    """
    params, keys = chunk_render_inputs(key, states["tip"].shape[0], randomize, render_cfg)
    return render_frames(states, params, keys, height, width, renderer)


def render_batch(
    states: dict,
    key: jax.Array,
    height: int,
    width: int,
    randomize: bool,
    renderer: str = "raycast",
) -> jax.Array:
    """states (B, C, ...) -> (B, C, H, W, 3); chunk b uses ``split(key, B)[b]``."""
    keys = jax.random.split(key, states["tip"].shape[0])
    return jax.vmap(lambda s, k: render_chunk(s, k, height, width, randomize, None, renderer))(
        states, keys
    )


def window_outputs(
    model: nn.Module, variables: dict, emb: jax.Array, windows: jax.Array, train: bool, rngs=None
) -> dict:
    """Heads of every window. emb (B, C, d), windows (P, T) ints -> dict of (B, P, ...)."""
    b = emb.shape[0]
    p, t = windows.shape
    win = emb[:, windows].reshape(b * p, t, emb.shape[-1])
    out = model.apply(variables, win, train, method=model.temporal, rngs=rngs)
    return {k: v.reshape((b, p) + v.shape[1:]) for k, v in out.items()}


def arm_stack(out: dict, kind: str) -> jax.Array:
    """(…, 2, K) per-arm logits of ``kind`` (verb or target), left arm first."""
    return jnp.stack([out[f"{kind}_left"], out[f"{kind}_right"]], axis=-2)
