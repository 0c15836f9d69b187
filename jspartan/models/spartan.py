"""The SPARTAN unified network: phase, phase anticipation and per-arm triplets.

frames (B, N<=T, H, W, 3) -> shared ResNet (no global pool) -> 1x1 spatial
attention pooling -> projection to d -> F (B, T, d) (edge-padded to T, see
:mod:`jspartan.models.inputs`), then two causal temporal branches:

* long (all T steps): dilated causal TCN -> causal Conformer blocks -> E;
  phase = MLP(E[T-1]); anticipation = H * sigmoid(MLP(query-attention over E)).
* short (last Ts steps): shallower TCN -> Conformer -> E_s; two arm MLPs on
  E_s[Ts-1] -> (verb, target) logits per arm.

Beyond the paper's last-token outputs the heads are applied to every step
(``return_sequence=True``): with causal layers, step t of those sequences is
a function of frames <= t, which is what the causality tests check. A
learned positional embedding per window position is added before each
branch; window positions are relative, so the streaming predictor (which
recomputes the branches over its buffer every frame) sees the same positions.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import ml_collections

from jspartan.models import inputs
from jspartan.models._config import module_kwargs
from jspartan.models.layers import (
    MLP,
    ConformerBlock,
    DilatedTCN,
    QueryAttentionPool,
    SpatialAttentionPool,
)
from jspartan.models.resnet import make_backbone

Dtype = Any


def default_config() -> ml_collections.ConfigDict:
    """The paper's sizes (d = 256, T = 16, Ts = 8) on SPARTAN labels (6 phases, V=4, U=14).

    ``pretrained``: optional path of torchvision ImageNet weights (.npz/.safetensors)
    for the backbone, loaded with ``load_torchvision_weights(variables, path,
    prefix=("resnet",))``; empty for none.
    """
    c = ml_collections.ConfigDict()
    c.name = "spartan"
    c.pretrained = ""
    c.backbone = "resnet18"
    c.num_filters = 0  # first-stage width of the backbone; 0: the backbone's own (64)
    c.image_size = (224, 224)
    c.num_phases = 6  # C
    c.num_verbs = 4  # V: reach, grasp, release + null
    c.num_targets = 14  # U: 13 targets + null
    c.d_model = 256
    c.long_len = 16  # T
    c.short_len = 8  # Ts
    c.long_tcn_layers = 4  # dilations 1, 2, 4, 8
    c.short_tcn_layers = 2  # dilations 1, 2
    c.tcn_kernel = 3
    c.long_blocks = 2
    c.short_blocks = 1
    c.num_heads = 4
    c.ff_mult = 4
    c.conv_kernel = 7
    c.arm_hidden = 256  # h_t
    c.arm_layers = 2
    c.head_hidden = 256
    c.horizon = 2.0  # H (minutes): anticipation lies in [0, H]
    c.dropout = 0.1
    c.dtype = "float32"  # compute dtype; "bfloat16" on GPU
    c.param_dtype = "float32"
    return c


def tiny_config() -> ml_collections.ConfigDict:
    """A few-thousand-parameter variant for tests (32x32 frames, T = 6, Ts = 3)."""
    c = default_config()
    c.backbone = "tiny"
    c.image_size = (32, 32)
    c.d_model = 16
    c.long_len = 6
    c.short_len = 3
    c.long_tcn_layers = 2
    c.short_tcn_layers = 1
    c.long_blocks = 1
    c.short_blocks = 1
    c.num_heads = 2
    c.ff_mult = 2
    c.conv_kernel = 3
    c.arm_hidden = 16
    c.head_hidden = 16
    c.dropout = 0.0
    return c


def embed_frames(module: nn.Module, frames: jax.Array, train: bool = False) -> jax.Array:
    """The shared frame path: checks, normalise, ResNet, attention pooling, projection.

    ``module`` has ``resnet``, ``pool``, ``proj``, ``proj_norm`` submodules and
    ``image_size`` (SpartanNet and the frame-only baseline).
    frames: (B, H, W, 3) uint8/float -> (B, d) float32.
    """
    inputs.check_frames(frames, "frames", module.image_size, ndim=4)
    x = inputs.normalize_rgb(inputs.to_unit(frames))
    z = module.proj_norm(module.proj(module.pool(module.resnet(x, train))))
    return z.astype(jnp.float32)


class SpartanNet(nn.Module):
    """SPARTAN network; see the module docstring. Build with :meth:`from_config`."""

    backbone: str = "resnet18"
    image_size: tuple[int, int] = (224, 224)
    num_phases: int = 6
    num_verbs: int = 4
    num_targets: int = 14
    d_model: int = 256
    long_len: int = 16
    short_len: int = 8
    long_tcn_layers: int = 4
    short_tcn_layers: int = 2
    tcn_kernel: int = 3
    long_blocks: int = 2
    short_blocks: int = 1
    num_heads: int = 4
    ff_mult: int = 4
    conv_kernel: int = 7
    arm_hidden: int = 256
    arm_layers: int = 2
    head_hidden: int = 256
    horizon: float = 2.0
    dropout: float = 0.1
    fused_backbone: bool = False
    num_filters: int = 0
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    @classmethod
    def from_config(cls, cfg: ml_collections.ConfigDict, **overrides) -> SpartanNet:
        """Builds the network from :func:`default_config`-shaped ``cfg``."""
        return cls(**module_kwargs(cls, cfg, overrides))

    def setup(self):
        if not 1 <= self.short_len <= self.long_len:
            raise ValueError(f"short_len must be in [1, long_len], got {self.short_len}")
        kw = dict(dtype=self.dtype, param_dtype=self.param_dtype)
        blk = dict(
            num_heads=self.num_heads,
            ff_mult=self.ff_mult,
            conv_kernel=self.conv_kernel,
            dropout=self.dropout,
            **kw,
        )
        self.resnet = make_backbone(
            self.backbone, self.num_filters, fused=self.fused_backbone, **kw
        )
        self.pool = SpatialAttentionPool(**kw)
        self.proj = nn.Dense(self.d_model, **kw)
        self.proj_norm = nn.LayerNorm(**kw)
        init = nn.initializers.normal(0.02)
        self.long_pos = self.param("long_pos", init, (self.long_len, self.d_model))
        self.short_pos = self.param("short_pos", init, (self.short_len, self.d_model))
        self.long_tcn = DilatedTCN(self.long_tcn_layers, self.tcn_kernel, self.dropout, **kw)
        self.short_tcn = DilatedTCN(self.short_tcn_layers, self.tcn_kernel, self.dropout, **kw)
        self.long_conformer = [ConformerBlock(**blk) for _ in range(self.long_blocks)]
        self.short_conformer = [ConformerBlock(**blk) for _ in range(self.short_blocks)]
        self.phase_head = MLP(self.head_hidden, self.num_phases, **kw)
        self.ant_pool = QueryAttentionPool(self.num_heads, **kw)
        self.ant_head = MLP(self.head_hidden, self.num_phases, **kw)
        arm = dict(hidden=self.arm_hidden, out=self.arm_hidden, num_layers=self.arm_layers, **kw)
        self.arm_left = MLP(**arm)
        self.arm_right = MLP(**arm)
        self.verb_left = nn.Dense(self.num_verbs, **kw)
        self.target_left = nn.Dense(self.num_targets, **kw)
        self.verb_right = nn.Dense(self.num_verbs, **kw)
        self.target_right = nn.Dense(self.num_targets, **kw)

    def embed(self, frames: jax.Array, train: bool = False) -> jax.Array:
        """Per-frame embeddings. frames: (B, H, W, 3) uint8/float -> (B, d) float32."""
        return embed_frames(self, frames, train)

    def temporal(
        self, emb: jax.Array, train: bool = False, return_sequence: bool = False
    ) -> dict[str, jax.Array]:
        """Both temporal branches and heads. emb: (B, T, d) embeddings of a full window.

        Returns:
          ``phase`` (B, C) logits, ``anticipation`` (B, C) in [0, horizon], and
          ``verb_left``/``verb_right`` (B, V), ``target_left``/``target_right`` (B, U)
          logits, all at the last step; with ``return_sequence`` also the same
          heads at every step as ``<name>_seq`` ((B, T, .) long, (B, Ts, .) short)
          and the branch outputs ``long_tokens`` (B, T, d), ``short_tokens`` (B, Ts, d).
        """
        if emb.shape[1:] != (self.long_len, self.d_model):
            raise ValueError(f"emb must be (B, {self.long_len}, {self.d_model}), got {emb.shape}")
        x = emb.astype(self.dtype) + self.long_pos.astype(self.dtype)
        x = self.long_tcn(x, train)
        for blk in self.long_conformer:
            x = blk(x, train)
        long_tokens = x
        xs = emb[:, -self.short_len :].astype(self.dtype) + self.short_pos.astype(self.dtype)
        xs = self.short_tcn(xs, train)
        for blk in self.short_conformer:
            xs = blk(xs, train)
        short_tokens = xs
        hl, hr = nn.gelu(self.arm_left(xs)), nn.gelu(self.arm_right(xs))
        f32 = lambda a: a.astype(jnp.float32)
        seq = {
            "phase": f32(self.phase_head(long_tokens)),
            "anticipation": self.horizon
            * jax.nn.sigmoid(f32(self.ant_head(self.ant_pool(long_tokens)))),
            "verb_left": f32(self.verb_left(hl)),
            "target_left": f32(self.target_left(hl)),
            "verb_right": f32(self.verb_right(hr)),
            "target_right": f32(self.target_right(hr)),
        }
        out = {k: v[:, -1] for k, v in seq.items()}
        if return_sequence:
            out.update({f"{k}_seq": v for k, v in seq.items()})
            out["long_tokens"] = f32(long_tokens)
            out["short_tokens"] = f32(short_tokens)
        return out

    def __call__(
        self, frames: jax.Array, train: bool = False, return_sequence: bool = False
    ) -> dict[str, jax.Array]:
        """Full-window forward. frames: (B, N, H, W, 3), 1 <= N <= T, uint8 or float [0, 1].

        Windows shorter than T are left-padded by repeating the first frame's
        embedding (the padding rule of :mod:`jspartan.models.inputs`).
        """
        inputs.check_frames(frames, "frames", self.image_size, ndim=5, max_len=self.long_len)
        b, n = frames.shape[:2]
        emb = self.embed(frames.reshape((b * n,) + frames.shape[2:]), train)
        emb = inputs.edge_pad(emb.reshape(b, n, -1), self.long_len, axis=1)
        return self.temporal(emb, train, return_sequence)
