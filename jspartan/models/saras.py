"""EdSkResNet (SARAS paper, section III) and its ablations, chosen by ``variant``.

Per step t (10 Hz), the Spatial-Kinematic network sees

* a 4-channel frame: RGB (ImageNet-normalised) + the motion history image of
  the last ``mhi_window`` = 20 steps (2 s), through ResNet-34 -> 512 features;
* the kinematic window of the last ``kin_window`` = 20 samples (2 s) of both
  arms (x, y, z, gripper opening each: ``kin_dim`` = 8), flattened and mapped
  by a dense layer to ``kin_features`` = 512, concatenated with the image's 512.

The per-step features of the last ``seq_len`` = 100 steps (10 s) go through the
temporal stage and a per-step softmax over the 8 actions. ``tcn_type`` picks it:

* ``"dilated"`` (default): a causal multi-scale TCN (``tcn_levels`` residual layers of
  kernel ``tcn_kernel`` = 3, dilations 1, 2, 4, ...: 63 steps of context at 5 levels)
  whose short kernels keep the newest frame's evidence in every layer, then the
  classifier. With ``tcn_residual`` the TCN instead **corrects** the frame evidence: the
  logits are the per-frame classifier's (the skResNet's, kept frozen in stage 2) plus the
  TCN's correction (a zero-initialised dense layer), so an untrained TCN is the skResNet
  (measured 2.2 accuracy points below the plain stack: docs/RESULTS.md).
* ``"ed"``: the paper's encoder-decoder as first coded (one level: causal conv k=60
  stride 2 -> upsample x2 -> causal conv k=60), replacing the classifier's input.

A buffer not yet full (the first ``seq_len - 1`` steps of a recording) is marked by a
**validity channel** (``tcn_valid``): the missing steps' features are zeros and the
channel 0, instead of repeating step 0 (which gave the network a clock and
out-of-distribution inputs).

Ablations (Table I): ``kClass`` two dense layers on the kinematic window;
``ResNet`` RGB-only ResNet-34 + linear classifier; ``sResNet`` RGB+MHI;
``skResNet`` RGB+MHI and kinematics; ``EdSkResNet`` skResNet + ED-TCN. All but
EdSkResNet classify each step on its own.

Causality: the ED-TCN's convolutions are padded on the left; the stride-2
encoder is aligned to the window's end (its last output covers the newest two
steps), and the x2 upsampling is shifted by one step so that decoder step t
reads the encoder output that ends at or before t. ``seq_len`` must be even.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import ml_collections

from common.errors import UserError
from jspartan.models import inputs, mhi
from jspartan.models._config import module_kwargs
from jspartan.models.layers import CausalConv1D, DilatedTCN
from jspartan.models.resnet import make_backbone

Dtype = Any
VARIANTS = ("kClass", "ResNet", "sResNet", "skResNet", "EdSkResNet")


def default_config() -> ml_collections.ConfigDict:
    """The paper's EdSkResNet: ResNet-34, 2 s MHI and kinematics, 10 s ED-TCN (k=60).

    ``pretrained``: optional torchvision ResNet-34 weights (.npz/.safetensors) for
    ``load_torchvision_weights(variables, path, prefix=("resnet",))``; empty for none.
    """
    c = ml_collections.ConfigDict()
    c.pretrained = ""
    c.variant = "EdSkResNet"  # one of VARIANTS
    c.backbone = "resnet34"
    c.num_filters = 0  # first-stage width of the backbone; 0: the backbone's own (64)
    c.image_size = (224, 224)
    c.num_actions = 8  # A01..A08
    c.seq_len = 100  # 10 s at 10 Hz
    c.mhi_window = 20  # 2 s
    c.mhi_threshold = 0.12  # grey-level change that counts as motion (above the render noise)
    # Image features: "spatial" keeps where things are (a 1x1 conv to pool_channels, then
    # the (H/32, W/32) map flattened); "gap" averages the map over positions.
    c.image_pool = "spatial"
    c.pool_channels = 32
    c.kin_window = 20  # 2 s
    c.kin_dim = 8  # 2 arms x (x, y, z, gripper opening)
    c.kin_features = 512
    c.kclass_hidden = 256
    c.tcn_type = "dilated"  # "dilated" (residual multi-scale) or "ed" (the k=60 encoder-decoder)
    c.tcn_channels = 128
    c.tcn_kernel = 3
    c.tcn_levels = 5  # dilated: dilations 1, 2, ..., 2**(levels - 1)
    c.tcn_residual = False  # True: logits = frame classifier's + the TCN's correction
    c.tcn_valid = True  # validity channel for a partly filled buffer (else step 0 repeated)
    c.dropout = 0.1
    c.dtype = "float32"
    c.param_dtype = "float32"
    return c


def tiny_config(variant: str = "EdSkResNet") -> ml_collections.ConfigDict:
    """Test-sized variant: 32x32 frames, 8-step buffer, kernel 4, 3-step windows."""
    c = default_config()
    c.variant = variant
    c.backbone = "tiny"
    c.image_size = (32, 32)
    c.seq_len = 8
    c.mhi_window = 3
    c.kin_window = 3
    c.kin_features = 16
    c.kclass_hidden = 16
    c.tcn_channels = 8
    c.tcn_kernel = 3
    c.tcn_levels = 2
    c.dropout = 0.0
    return c


class EdSkResNet(nn.Module):
    """SARAS action segmentation network; see the module docstring."""

    variant: str = "EdSkResNet"
    backbone: str = "resnet34"
    image_size: tuple[int, int] = (224, 224)
    num_actions: int = 8
    seq_len: int = 100
    mhi_window: int = 20
    mhi_threshold: float = 0.12
    image_pool: str = "spatial"
    pool_channels: int = 32
    kin_window: int = 20
    kin_dim: int = 8
    kin_features: int = 512
    kclass_hidden: int = 256
    tcn_type: str = "dilated"
    tcn_channels: int = 128
    tcn_kernel: int = 3
    tcn_levels: int = 5
    tcn_residual: bool = False
    tcn_valid: bool = True
    dropout: float = 0.1
    fused_backbone: bool = False
    num_filters: int = 0
    dtype: Dtype = jnp.float32
    param_dtype: Dtype = jnp.float32

    @classmethod
    def from_config(cls, cfg: ml_collections.ConfigDict, **overrides) -> EdSkResNet:
        """Builds the network from :func:`default_config`-shaped ``cfg``.

        A config without ``tcn_type`` (weights saved before the temporal stage had a choice)
        builds that network: the replacing encoder-decoder, step 0 repeated."""
        kw = module_kwargs(cls, cfg, overrides)
        if "tcn_type" not in cfg:
            legacy = dict(tcn_type="ed", tcn_residual=False, tcn_valid=False)
            legacy.update(image_pool="gap", mhi_threshold=0.05)
            kw = {**legacy, **kw}
        return cls(**kw)

    @property
    def history(self) -> int:
        """Steps of past input each step needs (MHI: ``mhi_window``; kinematics: window - 1)."""
        return max(self.mhi_window, self.kin_window - 1)

    def image_feature_dim(self) -> int:
        """Width of the image part of the frame features."""
        if not self.uses_image:
            return 0
        if self.image_pool == "gap":
            return make_backbone(self.backbone, self.num_filters, parent=None).out_features
        h, w = self.image_size
        bb = make_backbone(self.backbone, self.num_filters, parent=None)
        x = jnp.zeros((1, h, w, 4 if self.uses_mhi else 3))
        out = jax.eval_shape(lambda: bb.init_with_output(jax.random.PRNGKey(0), x, False)[0])
        return self.pool_channels * out.shape[1] * out.shape[2]

    @property
    def uses_image(self) -> bool:
        return self.variant != "kClass"

    @property
    def uses_mhi(self) -> bool:
        return self.variant not in ("kClass", "ResNet")

    @property
    def uses_kinematics(self) -> bool:
        return self.variant in ("kClass", "skResNet", "EdSkResNet")

    def setup(self):
        if self.variant not in VARIANTS:
            raise UserError(
                f"unknown SARAS model variant {self.variant!r}: choose one of {VARIANTS}"
            )
        if self.tcn_type not in ("dilated", "ed"):
            raise UserError(f"model.tcn_type must be 'dilated' or 'ed', got {self.tcn_type!r}")
        if self.variant == "EdSkResNet" and self.tcn_type == "ed" and self.seq_len % 2:
            raise UserError(f"EdSkResNet seq_len must be even (stride-2 TCN), got {self.seq_len}")
        kw = dict(dtype=self.dtype, param_dtype=self.param_dtype)
        if self.image_pool not in ("spatial", "gap"):
            raise UserError(f"model.image_pool must be 'spatial' or 'gap', got {self.image_pool!r}")
        if self.uses_image:
            self.resnet = make_backbone(
                self.backbone, self.num_filters, fused=self.fused_backbone, **kw
            )
            if self.image_pool == "spatial":
                self.pool_conv = nn.Conv(self.pool_channels, (1, 1), **kw)
        if self.variant == "kClass":
            self.kin_dense = nn.Dense(self.kclass_hidden, **kw)
        elif self.uses_kinematics:
            self.kin_dense = nn.Dense(self.kin_features, **kw)
        if self.variant == "EdSkResNet":
            if self.tcn_type == "ed":
                self.enc = CausalConv1D(self.tcn_channels, self.tcn_kernel, strides=2, **kw)
                self.dec = CausalConv1D(self.tcn_channels, self.tcn_kernel, **kw)
                self.enc_drop = nn.Dropout(self.dropout)
                self.dec_drop = nn.Dropout(self.dropout)
            else:
                self.tcn_in = nn.Dense(self.tcn_channels, **kw)
                self.tcn = DilatedTCN(self.tcn_levels, self.tcn_kernel, self.dropout, **kw)
            if self.tcn_residual:
                self.tcn_out = nn.Dense(self.num_actions, kernel_init=nn.initializers.zeros, **kw)
        self.classifier = nn.Dense(self.num_actions, **kw)

    def frame_features(
        self, frame: jax.Array, mhi_img: jax.Array, kin_win: jax.Array, train: bool = False
    ) -> jax.Array:
        """Spatial-kinematic features of one step.

        Args:
          frame: (B, H, W, 3) uint8 or float [0, 1].
          mhi_img: (B, H, W) motion history image in [0, 1].
          kin_win: (B, kin_window, kin_dim) kinematics, oldest first.
        Returns:
          (B, F) float32 features (F = 1024 for EdSkResNet/skResNet).
        """
        feats = []
        if self.uses_image:
            x = inputs.normalize_rgb(inputs.to_unit(frame))
            if self.uses_mhi:
                x = jnp.concatenate([x, mhi_img[..., None]], axis=-1)
            fmap = self.resnet(x, train)
            if self.image_pool == "spatial":
                y = nn.relu(self.pool_conv(fmap))
                feats.append(y.reshape(y.shape[0], -1).astype(jnp.float32))
            else:
                feats.append(jnp.mean(fmap, axis=(1, 2)).astype(jnp.float32))
        if self.uses_kinematics:
            flat = kin_win.reshape(kin_win.shape[0], -1).astype(self.dtype)
            feats.append(nn.relu(self.kin_dense(flat)).astype(jnp.float32))
        return jnp.concatenate(feats, axis=-1)

    def temporal(
        self, feats: jax.Array, train: bool = False, valid: jax.Array | None = None
    ) -> jax.Array:
        """feats: (B, T, F) -> per-step logits (B, T, num_actions) float32.

        ``valid`` (B, T): 1 where the step is a real one (None: all); with ``tcn_valid`` the
        others' features are zeroed and the validity channel tells the TCN so.
        """
        x = feats.astype(self.dtype)
        if self.variant != "EdSkResNet":
            return self.classifier(x).astype(jnp.float32)
        v = jnp.ones(x.shape[:2], x.dtype) if valid is None else valid.astype(x.dtype)
        if self.tcn_valid:
            x = jnp.concatenate([x * v[..., None], v[..., None]], axis=-1)
        if self.tcn_type == "ed":
            x = self.enc_drop(nn.relu(self.enc(x)), deterministic=not train)  # (B, T/2, c)
            up = jnp.repeat(x, 2, axis=1)  # up[t] = enc[t // 2]
            # Shift by one so step t reads enc[(t - 1) // 2], which ends at step t or before.
            x = jnp.concatenate([jnp.zeros_like(up[:, :1]), up[:, :-1]], axis=1)
            x = self.dec_drop(nn.relu(self.dec(x)), deterministic=not train)
        else:
            x = self.tcn(self.tcn_in(x), train)
            x = nn.gelu(x)
        if not self.tcn_residual:  # the classifier reads the TCN's output instead
            return self.classifier(x).astype(jnp.float32)
        base = self.classifier(feats.astype(self.dtype)).astype(jnp.float32)  # frame evidence
        return base + self.tcn_out(x).astype(jnp.float32)

    def __call__(
        self, frames: jax.Array, kinematics: jax.Array, train: bool = False
    ) -> dict[str, jax.Array]:
        """Full-window forward over the last ``seq_len`` steps.

        Args:
          frames: (B, N, H, W, 3) uint8 or float [0, 1], 1 <= N <= seq_len + history;
            steps before the window's first ``history`` are context for MHI and
            kinematic windows. Shorter inputs are left-padded by repeating step 0 for
            the MHI and kinematic windows; the temporal stage marks the missing steps of
            its window invalid (``tcn_valid``).
          kinematics: (B, N, kin_dim) float, aligned with ``frames``.
        Returns:
          ``logits`` and ``probs`` (per-step softmax), both (B, seq_len, num_actions).
        """
        n_max = self.seq_len + self.history
        inputs.check_frames(frames, "frames", self.image_size, ndim=5, max_len=n_max)
        b, n = frames.shape[:2]
        inputs.check_kinematics(kinematics, "kinematics", self.kin_dim, (b, n))
        # Steps of the window before the first input are not real (the validity channel).
        valid = jnp.arange(self.seq_len) + self.history >= n_max - n
        valid = jnp.broadcast_to(valid, (b, self.seq_len))
        frames = inputs.edge_pad(frames, n_max, axis=1)
        kinematics = inputs.edge_pad(kinematics.astype(jnp.float32), n_max, axis=1)
        t, h = self.seq_len, self.history
        gray = mhi.grayscale(inputs.to_unit(frames))
        mhis = mhi.motion_history(gray, self.mhi_window, self.mhi_threshold)[:, h:]
        idx = jnp.arange(t)[:, None] + (h - self.kin_window + 1) + jnp.arange(self.kin_window)
        kin_win = kinematics[:, idx]  # (B, T, Lk, K)
        flat = lambda a: a.reshape((b * t,) + a.shape[2:])
        feats = self.frame_features(flat(frames[:, h:]), flat(mhis), flat(kin_win), train).reshape(
            b, t, -1
        )
        logits = self.temporal(feats, train, valid)
        return {"logits": logits, "probs": jax.nn.softmax(logits, axis=-1)}


def build_saras_model(name: str, cfg: ml_collections.ConfigDict | None = None) -> EdSkResNet:
    """The ablation ``name`` (kClass, ResNet, sResNet, skResNet, EdSkResNet) with ``cfg`` sizes."""
    if name not in VARIANTS:
        raise UserError(f"unknown SARAS model {name!r}: choose one of {VARIANTS}")
    cfg = default_config() if cfg is None else cfg
    return EdSkResNet.from_config(cfg, variant=name)
