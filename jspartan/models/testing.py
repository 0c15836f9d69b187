"""Fast random variables for tests: ``model.init`` shapes, numpy-drawn values.

Compiling ``model.init`` for a network with a hundred parameter tensors takes
seconds on CPU (mostly the random initialisers); tests only need plausible
values, so this draws them with numpy from ``jax.eval_shape`` shapes: kernels
~ N(0, 1/fan_in), BN scales near 1, running variances in [0.5, 1.5] (so BN
folding is exercised), biases, means and embeddings small.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
from flax import traverse_util


def random_variables(model, *args, seed: int = 0, **kwargs) -> dict[str, Any]:
    """Variables shaped like ``model.init(key, *args, **kwargs)`` with numpy random values."""
    shapes = jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), *args, **kwargs))
    rng = np.random.default_rng(seed)
    flat = traverse_util.flatten_dict(shapes)
    out = {}
    for path, s in flat.items():
        name, shape = path[-1], s.shape
        if name == "kernel":
            fan_in = int(np.prod(shape[:-1])) or 1
            v = rng.normal(size=shape) / np.sqrt(fan_in)
        elif name == "scale":
            v = rng.uniform(0.8, 1.2, size=shape)
        elif name == "var":
            v = rng.uniform(0.5, 1.5, size=shape)
        else:  # bias, mean, positional embeddings, learned queries
            v = 0.1 * rng.normal(size=shape)
        out[path] = np.asarray(v, dtype=s.dtype)
    return traverse_util.unflatten_dict(out)
