"""Module construction from ``ml_collections`` configs (shared by the model modules)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import ml_collections

from common import platforms
from common.errors import UserError

DTYPES = {"float32": jnp.float32, "bfloat16": jnp.bfloat16, "float16": jnp.float16}


# Config keys that are not module fields: read by callers, skipped by from_config.
_NON_FIELDS = ("name", "pretrained")


def module_kwargs(cls, cfg: ml_collections.ConfigDict, overrides: dict) -> dict:
    """Constructor kwargs of ``cls`` from ``cfg``; unknown keys raise UserError."""
    fields = {f.name for f in dataclasses.fields(cls)}
    kw = {k: v for k, v in cfg.to_dict().items() if k not in _NON_FIELDS}
    unknown = sorted(set(kw) - fields)
    if unknown:
        raise UserError(
            f"unknown {cls.__name__} config keys {unknown}: remove them or fix the typo"
        )
    for k in ("dtype", "param_dtype"):
        if kw.get(k) == "auto":  # the platform's: common.platforms.compute_dtype
            kw[k] = platforms.compute_dtype("auto", platforms.current_platform())
        if isinstance(kw.get(k), str):
            if kw[k] not in DTYPES:
                raise UserError(f"model.{k} must be one of {sorted(DTYPES)}, got {kw[k]!r}")
            kw[k] = DTYPES[kw[k]]
    if "image_size" in kw:
        kw["image_size"] = tuple(kw["image_size"])
    kw.update(overrides)
    return kw
