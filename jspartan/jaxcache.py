"""Persistent XLA compilation cache, so a second run (or test process) skips compiles.

Compiles of the batched rollouts and of the networks take tens of seconds on
CPU; JAX's on-disk cache makes repeated CLI calls and the test workers reuse
them. Location: ``$JSPARTAN_CACHE_DIR`` or ``~/.cache/jspartan/xla``; set
``JSPARTAN_CACHE_DIR=off`` to disable. Programs of every compile time are kept
(``JSPARTAN_CACHE_MIN_COMPILE_S``, default 0, sets a threshold in seconds).
"""

from __future__ import annotations

import os

from common.errors import UserError


def enable(path: str | None = None) -> str | None:
    path = (
        path or os.environ.get("JSPARTAN_CACHE_DIR") or os.path.expanduser("~/.cache/jspartan/xla")
    )
    if path == "off":
        return None
    # Every program, not only those over JAX's default 1 s: a run traces and compiles hundreds
    # of small ones (eager ops, RNG splits, metric reductions), ~20% of a warm SARAS training
    # stage on CPU (docs/bench/tests.md). Read first, so a bad value leaves nothing behind.
    raw = os.environ.get("JSPARTAN_CACHE_MIN_COMPILE_S", "0")
    try:
        min_s = float(raw)
    except ValueError:
        raise UserError(
            f"JSPARTAN_CACHE_MIN_COMPILE_S='{raw}' is not a number of seconds: unset it or set e.g. 1.0"
        ) from None
    import jax  # heavy: jax, only when the cache is enabled

    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_s)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
