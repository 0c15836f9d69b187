"""Causal temporal layers shared by the SPARTAN and SARAS networks.

Every layer here maps (B, T, d) -> (B, T', d') so that output step t depends on
input steps <= t only: convolutions are padded on the left, attention uses a
causal mask, and the Conformer convolution module normalises with LayerNorm
(per step) instead of BatchNorm, whose training-mode statistics pool over time
and would let the future leak into the past.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

Dtype = Any


class CausalConv1D(nn.Module):
    """1D convolution padded on the left so that output t sees inputs <= t.

    With ``strides=2`` the padding is ``kernel - 2`` instead of ``kernel - 1``, so
    the last output window ends exactly on the last (newest) input when T is
    even: output j covers inputs [2j - k + 2, 2j + 1].
    """

    features: int
    kernel_size: int
    dilation: int = 1
    strides: int = 1
    groups: int = 1
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        span = (self.kernel_size - 1) * self.dilation
        pad = span if self.strides == 1 else span + 1 - self.strides
        return nn.Conv(
            self.features,
            (self.kernel_size,),
            strides=(self.strides,),
            kernel_dilation=(self.dilation,),
            padding=((pad, 0),),
            feature_group_count=self.groups,
            dtype=self.dtype,
            param_dtype=self.param_dtype,
        )(x)


class DilatedTCN(nn.Module):
    """Multi-scale causal TCN: residual layers with dilations 1, 2, 4, ... (TeCNO style).

    Layer l has receptive field growing as 2^l, so the stack sees every scale
    from one step to 2^L steps; each residual layer is
    ``x + Dense(dropout(GELU(CausalConv_k,dil(LayerNorm(x)))))``.
    """

    num_layers: int
    kernel_size: int = 3
    dropout: float = 0.0
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        d = x.shape[-1]
        for i in range(self.num_layers):
            y = nn.LayerNorm(dtype=self.dtype, param_dtype=self.param_dtype)(x)
            y = CausalConv1D(
                d, self.kernel_size, dilation=2**i, dtype=self.dtype, param_dtype=self.param_dtype
            )(y)
            y = nn.gelu(y)
            y = nn.Dropout(self.dropout, deterministic=not train)(y)
            x = x + nn.Dense(d, dtype=self.dtype, param_dtype=self.param_dtype)(y)
        return x


class ConformerBlock(nn.Module):
    """Causal Conformer block (Gulati et al. 2020): half FFN, MHSA, conv module, half FFN."""

    num_heads: int
    ff_mult: int = 4
    conv_kernel: int = 7
    dropout: float = 0.0
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    def _ffn(self, x: jax.Array, train: bool) -> jax.Array:
        d = x.shape[-1]
        y = nn.LayerNorm(dtype=self.dtype, param_dtype=self.param_dtype)(x)
        y = nn.Dense(d * self.ff_mult, dtype=self.dtype, param_dtype=self.param_dtype)(y)
        y = nn.Dropout(self.dropout, deterministic=not train)(nn.swish(y))
        y = nn.Dense(d, dtype=self.dtype, param_dtype=self.param_dtype)(y)
        return nn.Dropout(self.dropout, deterministic=not train)(y)

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        d = x.shape[-1]
        kw = dict(dtype=self.dtype, param_dtype=self.param_dtype)
        x = x + 0.5 * self._ffn(x, train)
        y = nn.LayerNorm(**kw)(x)
        mask = nn.make_causal_mask(jnp.ones(x.shape[:2], bool))
        y = nn.MultiHeadDotProductAttention(
            num_heads=self.num_heads,
            dropout_rate=self.dropout,
            deterministic=not train,
            **kw,
        )(y, y, mask=mask)
        x = x + nn.Dropout(self.dropout, deterministic=not train)(y)
        # Convolution module: pointwise -> GLU -> causal depthwise -> LN -> swish -> pointwise.
        y = nn.LayerNorm(**kw)(x)
        y = nn.glu(nn.Dense(2 * d, **kw)(y), axis=-1)
        y = CausalConv1D(d, self.conv_kernel, groups=d, **kw)(y)
        y = nn.swish(nn.LayerNorm(**kw)(y))
        y = nn.Dense(d, **kw)(y)
        x = x + nn.Dropout(self.dropout, deterministic=not train)(y)
        x = x + 0.5 * self._ffn(x, train)
        return nn.LayerNorm(**kw)(x)


class SpatialAttentionPool(nn.Module):
    """1x1 attention mask over a feature map: (B, H, W, C) -> (B, C).

    A 1x1 conv scores every position; a softmax over the H*W positions turns
    the scores into weights that average the feature vectors.
    """

    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        logits = nn.Conv(1, (1, 1), dtype=self.dtype, param_dtype=self.param_dtype)(x)
        b, h, w, c = x.shape
        weights = jax.nn.softmax(logits.reshape(b, h * w).astype(jnp.float32), axis=-1)
        return jnp.einsum("bn,bnc->bc", weights.astype(x.dtype), x.reshape(b, h * w, c))


class QueryAttentionPool(nn.Module):
    """A learned query attends over a sequence: (B, T, d) -> (B, T, d).

    Row t attends over steps <= t (causal), so row T-1 is the paper's "single
    query per sample over the entire E" and every earlier row is the same pooling
    of the prefix, which keeps the per-step outputs causal.
    """

    num_heads: int
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        b, t, d = x.shape
        q = self.param("query", nn.initializers.normal(0.02), (d,), self.param_dtype)
        queries = jnp.broadcast_to(q.astype(self.dtype), (b, t, d))
        mask = nn.make_causal_mask(jnp.ones((b, t), bool))
        return nn.MultiHeadDotProductAttention(
            num_heads=self.num_heads, dtype=self.dtype, param_dtype=self.param_dtype
        )(queries, x, mask=mask)


class MLP(nn.Module):
    """``num_layers`` GELU hidden layers of width ``hidden``, then a linear output."""

    hidden: int
    out: int
    num_layers: int = 1
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for _ in range(self.num_layers):
            x = nn.gelu(nn.Dense(self.hidden, dtype=self.dtype, param_dtype=self.param_dtype)(x))
        return nn.Dense(self.out, dtype=self.dtype, param_dtype=self.param_dtype)(x)
