"""ResNet-18/34/50 in Flax Linen, laid out like torchvision's so its weights load.

Layout is NHWC (the tensor-core friendly layout XLA picks on GPU). Padding is
explicit and symmetric as in torchvision (7x7/2 pad 3, 3x3 pad 1, max-pool 3x3/2
pad 1), not ``SAME``: for even input sizes ``SAME`` shifts the sampling grid by
one pixel, and ImageNet weights would see a different image.

Normalisation is BatchNorm (momentum 0.9 = torchvision's 0.1, eps 1e-5) rather
than GroupNorm: ImageNet weights are BatchNorm weights, and in inference
BatchNorm is an affine map that :func:`jspartan.models.fold.fold_batchnorm`
folds into the preceding convolution; the ``fused=True`` variant of every
module below is that folded network (convolutions with a bias, no norm), which
XLA lowers to single cuDNN conv+bias(+residual)+ReLU calls.

Parameter names mirror torchvision's (``layer1_0/conv1`` = ``layer1.0.conv1``),
see :mod:`jspartan.models.convert`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

Dtype = Any


def _conv_norm(
    x: jax.Array,
    features: int,
    kernel: int,
    strides: int,
    conv_name: str,
    bn_name: str,
    *,
    fused: bool,
    train: bool,
    dtype: Dtype,
    param_dtype: Dtype,
) -> jax.Array:
    """Creates (inside the caller's compact scope) conv ``conv_name`` and BN ``bn_name``."""
    pad = (kernel - 1) // 2
    x = nn.Conv(
        features,
        (kernel, kernel),
        strides=(strides, strides),
        padding=((pad, pad), (pad, pad)),
        use_bias=fused,
        dtype=dtype,
        param_dtype=param_dtype,
        kernel_init=nn.initializers.variance_scaling(2.0, "fan_out", "normal"),
        name=conv_name,
    )(x)
    if not fused:
        x = nn.BatchNorm(
            use_running_average=not train,
            momentum=0.9,
            epsilon=1e-5,
            dtype=dtype,
            param_dtype=param_dtype,
            name=bn_name,
        )(x)
    return x


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with an identity (or 1x1 projection) shortcut."""

    filters: int
    strides: int = 1
    fused: bool = False
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32
    expansion = 1

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        cn = functools.partial(
            _conv_norm,
            fused=self.fused,
            train=train,
            dtype=self.dtype,
            param_dtype=self.param_dtype,
        )
        y = nn.relu(cn(x, self.filters, 3, self.strides, "conv1", "bn1"))
        y = cn(y, self.filters, 3, 1, "conv2", "bn2")
        if x.shape[-1] != self.filters or self.strides != 1:
            x = cn(x, self.filters, 1, self.strides, "downsample_conv", "downsample_bn")
        return nn.relu(x + y)


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3 (carrying the stride, torchvision "v1.5"), 1x1 expand by 4."""

    filters: int
    strides: int = 1
    fused: bool = False
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32
    expansion = 4

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        cn = functools.partial(
            _conv_norm,
            fused=self.fused,
            train=train,
            dtype=self.dtype,
            param_dtype=self.param_dtype,
        )
        out = self.filters * self.expansion
        y = nn.relu(cn(x, self.filters, 1, 1, "conv1", "bn1"))
        y = nn.relu(cn(y, self.filters, 3, self.strides, "conv2", "bn2"))
        y = cn(y, out, 1, 1, "conv3", "bn3")
        if x.shape[-1] != out or self.strides != 1:
            x = cn(x, out, 1, self.strides, "downsample_conv", "downsample_bn")
        return nn.relu(x + y)


class ResNet(nn.Module):
    """ResNet v1.5 (torchvision), any number of input channels.

    Attributes:
      stage_sizes: blocks per stage, e.g. (2, 2, 2, 2) for ResNet-18.
      block: ``"basic"`` or ``"bottleneck"``.
      num_filters: width of the first stage (64 in torchvision).
      num_classes: size of the linear head; ``None`` for no head.
      global_pool: if False, return the last feature map (B, Hb, Wb, Cb).
      fused: BatchNorm folded into the convolutions (inference only).
      dtype: compute dtype (e.g. ``jnp.bfloat16``); params stay ``param_dtype``.
    """

    stage_sizes: Sequence[int]
    block: str = "basic"
    num_filters: int = 64
    num_classes: int | None = 1000
    global_pool: bool = True
    fused: bool = False
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    @property
    def out_features(self) -> int:
        """Channels of the last feature map (C_b: 512 for ResNet-18/34, 2048 for ResNet-50)."""
        expansion = 4 if self.block == "bottleneck" else 1
        return self.num_filters * 2 ** (len(self.stage_sizes) - 1) * expansion

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        """Args: x: (B, H, W, C_in) normalised images. Returns (B, num_classes) logits,
        (B, Cb) pooled features when ``num_classes`` is None, or (B, Hb, Wb, Cb)."""
        if self.block not in ("basic", "bottleneck"):
            raise ValueError(f"ResNet block must be 'basic' or 'bottleneck', got {self.block!r}")
        if not self.global_pool and self.num_classes is not None:
            raise ValueError("ResNet: a classification head needs global_pool=True")
        block_cls = BasicBlock if self.block == "basic" else Bottleneck
        x = x.astype(self.dtype)
        x = _conv_norm(
            x,
            self.num_filters,
            7,
            2,
            "conv_init",
            "bn_init",
            fused=self.fused,
            train=train,
            dtype=self.dtype,
            param_dtype=self.param_dtype,
        )
        x = nn.relu(x)
        x = nn.max_pool(x, (3, 3), strides=(2, 2), padding=((1, 1), (1, 1)))
        for i, n_blocks in enumerate(self.stage_sizes):
            for j in range(n_blocks):
                x = block_cls(
                    self.num_filters * 2**i,
                    strides=2 if i > 0 and j == 0 else 1,
                    fused=self.fused,
                    dtype=self.dtype,
                    param_dtype=self.param_dtype,
                    name=f"layer{i + 1}_{j}",
                )(x, train)
        if not self.global_pool:
            return x
        x = jnp.mean(x, axis=(1, 2))
        if self.num_classes is None:
            return x
        return nn.Dense(
            self.num_classes, dtype=self.dtype, param_dtype=self.param_dtype, name="fc"
        )(x)


ResNet18 = functools.partial(ResNet, stage_sizes=(2, 2, 2, 2), block="basic")
ResNet34 = functools.partial(ResNet, stage_sizes=(3, 4, 6, 3), block="basic")
ResNet50 = functools.partial(ResNet, stage_sizes=(3, 4, 6, 3), block="bottleneck")
# For tests: two stages of width 8/16, so a 32x32 frame costs microseconds.
ResNetTiny = functools.partial(ResNet, stage_sizes=(1, 1), block="basic", num_filters=8)

BACKBONES = {
    "resnet18": ResNet18,
    "resnet34": ResNet34,
    "resnet50": ResNet50,
    "tiny": ResNetTiny,
}


def make_backbone(name: str, num_filters: int = 0, **kwargs) -> ResNet:
    """Returns the backbone called ``name`` (resnet18/34/50, tiny), without head or pool.

    ``num_filters`` > 0 sets the width of the first stage (the later stages double it,
    as in torchvision); 0 keeps the named backbone's own width (64; 8 for ``tiny``).
    """
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r}: choose one of {sorted(BACKBONES)}")
    if num_filters < 0:
        raise ValueError(f"num_filters must be >= 0, got {num_filters}")
    if num_filters:
        kwargs["num_filters"] = int(num_filters)
    return BACKBONES[name](num_classes=None, global_pool=False, **kwargs)
