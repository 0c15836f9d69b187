"""The two baseline rows of the results table.

* :class:`FrameOnlyNet`: the SPARTAN backbone and attention pooling with the
  same heads, applied to the current frame's embedding alone: no temporal
  branch, so whatever it gains over the prior comes from vision, and whatever
  the unified network gains over it comes from time.
* :class:`PhasePrior` (:mod:`jspartan.models.prior`): no image at
  all: per elapsed-time bin, the training frequency of each phase, verb and target
  and the mean anticipation target. It is what "knowing the clock" is worth on a
  task with a fixed phase order.

Both produce the prediction dict of the ``predict`` function that
:func:`training.evaluate.make_predictor` returns.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jspartan.models.layers import MLP, SpatialAttentionPool
from jspartan.models.resnet import make_backbone
from jspartan.models.spartan import embed_frames

Dtype = Any


class FrameOnlyNet(nn.Module):
    """Per-frame heads on the pooled backbone embedding (same ``embed``/``temporal`` API).

    ``temporal(emb (B, T, d))`` reads only ``emb[:, -1]``, so the trainer and
    evaluator treat it exactly like :class:`jspartan.models.SpartanNet`.
    """

    backbone: str = "resnet18"
    num_filters: int = 0
    image_size: tuple[int, int] = (224, 224)
    num_phases: int = 6
    num_verbs: int = 4
    num_targets: int = 14
    d_model: int = 256
    long_len: int = 16
    arm_hidden: int = 256
    arm_layers: int = 2
    head_hidden: int = 256
    horizon: float = 2.0
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    def setup(self):
        kw = dict(dtype=self.dtype, param_dtype=self.param_dtype)
        self.resnet = make_backbone(self.backbone, self.num_filters, **kw)
        self.pool = SpatialAttentionPool(**kw)
        self.proj = nn.Dense(self.d_model, **kw)
        self.proj_norm = nn.LayerNorm(**kw)
        self.phase_head = MLP(self.head_hidden, self.num_phases, **kw)
        self.ant_head = MLP(self.head_hidden, self.num_phases, **kw)
        arm = dict(hidden=self.arm_hidden, out=self.arm_hidden, num_layers=self.arm_layers, **kw)
        self.arm_left, self.arm_right = MLP(**arm), MLP(**arm)
        self.verb_left = nn.Dense(self.num_verbs, **kw)
        self.target_left = nn.Dense(self.num_targets, **kw)
        self.verb_right = nn.Dense(self.num_verbs, **kw)
        self.target_right = nn.Dense(self.num_targets, **kw)

    def embed(self, frames: jax.Array, train: bool = False) -> jax.Array:
        """frames (B, H, W, 3) -> (B, d) float32 (SpartanNet's frame path)."""
        return embed_frames(self, frames, train)

    def temporal(self, emb: jax.Array, train: bool = False) -> dict[str, jax.Array]:
        """emb (B, T, d) -> last-frame heads (same keys as SpartanNet.temporal)."""
        x = emb[:, -1].astype(self.dtype)
        hl, hr = nn.gelu(self.arm_left(x)), nn.gelu(self.arm_right(x))
        f32 = lambda a: a.astype(jnp.float32)
        return {
            "phase": f32(self.phase_head(x)),
            "anticipation": self.horizon * jax.nn.sigmoid(f32(self.ant_head(x))),
            "verb_left": f32(self.verb_left(hl)),
            "target_left": f32(self.target_left(hl)),
            "verb_right": f32(self.verb_right(hr)),
            "target_right": f32(self.target_right(hr)),
        }

    def __call__(self, frames: jax.Array, train: bool = False) -> dict[str, jax.Array]:
        """frames (B, N, H, W, 3) -> heads on the last frame (init and tests)."""
        b, n = frames.shape[:2]
        emb = self.embed(frames.reshape((b * n,) + frames.shape[2:]), train).reshape(b, n, -1)
        return self.temporal(emb, train)


__all__ = ["FrameOnlyNet"]
