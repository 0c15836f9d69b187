"""The two baseline rows of the results table.

* :class:`FrameOnlyNet`: the SPARTAN backbone and attention pooling with the
  same heads, applied to the current frame's embedding alone: no temporal
  branch, so whatever it gains over the prior comes from vision, and whatever
  the unified network gains over it comes from time.
* :class:`PhasePrior`: no image at all: per elapsed-time bin, the training
  frequency of each phase, verb and target and the mean anticipation target.
  It is what "knowing the clock" is worth on a task with a fixed phase order.

Both produce the prediction dict of :func:`training.evaluate.predict_episode`.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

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


@struct.dataclass
class PhasePrior:
    """Training statistics per elapsed-time bin (all arrays over bins on axis 0).

    Fields:
      phase: (nb, C) phase frequencies. ant: (nb, C) mean anticipation (min).
      verb: (nb, 2, V) and target: (nb, 2, U) per-arm frequencies.
      bin_s: () bin width in seconds (static).
    """

    phase: np.ndarray
    ant: np.ndarray
    verb: np.ndarray
    target: np.ndarray
    bin_s: float = struct.field(pytree_node=False, default=10.0)

    @classmethod
    def fit(
        cls, episodes, label_hz: float, bin_s: float, n_phases: int, n_verbs: int, n_targets: int
    ) -> PhasePrior:
        """Fits on label-rate episodes: dicts with ``phase`` (n,), ``ant`` (n, C), ``verb``/``target`` (n, 2)."""
        nb = 1 + max(int(len(e["phase"]) / label_hz // bin_s) for e in episodes)
        ph, ant = np.zeros((nb, n_phases)), np.zeros((nb, n_phases))
        vb, tg, cnt = np.zeros((nb, 2, n_verbs)), np.zeros((nb, 2, n_targets)), np.zeros(nb)
        for e in episodes:
            b = _bins(len(e["phase"]), label_hz, bin_s, nb)
            np.add.at(ph, (b, e["phase"]), 1.0)
            np.add.at(ant, b, e["ant"])
            np.add.at(cnt, b, 1.0)
            for arm in range(2):
                np.add.at(vb, (b, arm, e["verb"][:, arm]), 1.0)
                np.add.at(tg, (b, arm, e["target"][:, arm]), 1.0)
        # Bins no training episode reached (long test episodes) copy the last seen bin.
        seen = np.flatnonzero(cnt)
        fill = seen[np.maximum(np.searchsorted(seen, np.arange(nb), side="right") - 1, 0)]
        c = np.maximum(cnt, 1.0)
        norm = lambda a: a / c.reshape((-1,) + (1,) * (a.ndim - 1))
        return cls(norm(ph)[fill], norm(ant)[fill], norm(vb)[fill], norm(tg)[fill], float(bin_s))

    def predict(self, n: int, label_hz: float) -> dict[str, np.ndarray]:
        """Predictions for the n label-rate frames of an episode (same keys as the networks)."""
        b = _bins(n, label_hz, self.bin_s, len(self.phase))
        return {
            "phase_probs": self.phase[b],
            "anticipation": self.ant[b],
            "verb_probs": self.verb[b],
            "target_probs": self.target[b],
        }


def _bins(n: int, label_hz: float, bin_s: float, nb: int) -> np.ndarray:
    return np.minimum((np.arange(n) / label_hz // bin_s).astype(int), nb - 1)
