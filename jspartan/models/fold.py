"""Folding inference BatchNorm into the preceding convolution.

In inference BatchNorm is ``y = gamma * (x - mean) / sqrt(var + eps) + beta``, an
affine map per channel. Folding it into the conv kernel and a bias removes one
memory-bound pass over every activation map, and leaves conv + bias (+ residual)
+ ReLU, which XLA's GPU backend fuses into single cuDNN calls. The folded tree
is the variables of the same module built with ``fused=True``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp

# Conv/BN name pairs used by jspartan.models.resnet.
_PAIRS = {
    "conv_init": "bn_init",
    "conv1": "bn1",
    "conv2": "bn2",
    "conv3": "bn3",
    "downsample_conv": "downsample_bn",
}


def _fold(params: Mapping[str, Any], stats: Mapping[str, Any], eps: float) -> dict:
    out: dict[str, Any] = {}
    for name, sub in params.items():
        if name in _PAIRS.values() and _inverse(name) in params:
            continue  # consumed with its conv
        bn_name = _PAIRS.get(name)
        if bn_name is not None and bn_name in params and isinstance(sub, Mapping):
            bn, st = params[bn_name], stats[bn_name]
            inv = bn["scale"] * (st["var"] + eps) ** -0.5
            kernel = sub["kernel"] * inv.astype(sub["kernel"].dtype)
            bias = bn["bias"] - st["mean"] * inv
            out[name] = {"kernel": kernel, "bias": bias.astype(sub["kernel"].dtype)}
        elif isinstance(sub, Mapping):
            out[name] = _fold(sub, stats.get(name, {}), eps)
        else:
            out[name] = sub
    return out


def _inverse(bn_name: str) -> str:
    return next(c for c, b in _PAIRS.items() if b == bn_name)


def fold_batchnorm(variables: Mapping[str, Any], eps: float = 1e-5) -> dict:
    """Folds every ResNet conv+BN pair of ``variables`` (a whole model, any nesting).

    Args:
      variables: ``{"params": ..., "batch_stats": ...}`` of a model whose ResNet
        was built with ``fused=False``.
      eps: the BatchNorm epsilon (1e-5 here and in torchvision).

    Returns:
      ``{"params": ...}`` for the same model built with ``fused=True``; its
      inference output equals the unfused model's (to rounding).
    """
    params = variables["params"]
    stats = variables.get("batch_stats", {})
    folded = _fold(params, stats, eps)
    return {"params": _cast_like(folded)}


def _cast_like(tree: dict) -> dict:
    return {k: _cast_like(v) if isinstance(v, dict) else jnp.asarray(v) for k, v in tree.items()}
