"""Persistent XLA compilation cache, so a second run (or test process) skips compiles.

Compiles of the batched rollouts and of the networks take tens of seconds on
CPU; JAX's on-disk cache makes repeated CLI calls and the test workers reuse
them. Location: ``$JSPARTAN_CACHE_DIR`` or ``~/.cache/jspartan/xla``; set
``JSPARTAN_CACHE_DIR=off`` to disable.
"""

from __future__ import annotations

import os


def enable(path: str | None = None) -> str | None:
    path = (
        path or os.environ.get("JSPARTAN_CACHE_DIR") or os.path.expanduser("~/.cache/jspartan/xla")
    )
    if path == "off":
        return None
    import jax

    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
