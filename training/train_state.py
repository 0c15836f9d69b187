"""The SPARTAN train state and its initialisation (shared by training, evaluation and benches)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

__all__ = ["TrainState", "init_state"]


@struct.dataclass
class TrainState:
    """step: () int32; params, batch_stats: model variables; opt_state: AdamW state."""

    step: jax.Array
    params: Any
    batch_stats: Any
    opt_state: Any


def init_state(model, cfg, key, tx) -> TrainState:
    """Initial state of ``model`` (input size from ``cfg.model``) with optimiser ``tx``."""
    h, w = cfg.model.image_size
    dummy = jnp.zeros((1, cfg.model.long_len, h, w, 3), jnp.float32)
    kp, kd = jax.random.split(key)

    # One jitted init: eager Flax init dispatches hundreds of small compiled ops.
    @jax.jit
    def make(kp, kd):
        variables = model.init({"params": kp, "dropout": kd}, dummy, False)
        params = variables["params"]
        return TrainState(
            jnp.zeros((), jnp.int32), params, variables.get("batch_stats", {}), tx.init(params)
        )

    return make(kp, kd)
