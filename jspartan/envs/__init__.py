"""Task registry in the MuJoCo Playground style.

    from jspartan import envs
    env = envs.load("SarasHandover", config_overrides={"physics": "kinematic"})
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = jax.jit(env.step)(state, jnp.zeros(env.action_size))

``ALL_ENVS`` names every task; ``load(name, config=None, config_overrides=None)``
builds one from its ``default_config()`` (``get_default_config(name)``). Each task's
``reset(rng) -> State`` and ``step(state, action) -> State`` are pure and jittable
(:class:`jspartan.envs.base.State`: ``data``, ``obs``, ``reward``, ``done``,
``metrics``, ``info``); batch with ``jax.vmap``. The layout follows
``mujoco_playground.registry`` (``ALL_ENVS``, ``get_default_config``, ``load``).
Observation, action, reward and termination of each task: its module's docstring
(:mod:`jspartan.envs.spartan`, :mod:`jspartan.envs.saras`).
"""

from __future__ import annotations

from typing import Any

import ml_collections

from jspartan.envs import saras, spartan
from jspartan.envs.base import Env, State

__all__ = ["ALL_ENVS", "Env", "State", "get_default_config", "load"]

_ENVS = {
    "SpartanPegRing": (spartan.SpartanPegRing, spartan.default_config),
    "SarasHandover": (saras.SarasHandover, saras.default_config),
}

ALL_ENVS: tuple[str, ...] = tuple(_ENVS)


def _entry(name: str):
    if name not in _ENVS:
        raise ValueError(f"unknown env {name!r}: use one of {', '.join(ALL_ENVS)}")
    return _ENVS[name]


def get_default_config(name: str) -> ml_collections.ConfigDict:
    """The default config of task ``name``."""
    return _entry(name)[1]()


def load(
    name: str,
    config: ml_collections.ConfigDict | None = None,
    config_overrides: dict[str, Any] | None = None,
) -> Env:
    """Task ``name`` built from ``config`` (default: its ``default_config()``) with
    ``config_overrides`` (flat ``{"key.path": value}``) applied on a copy."""
    cls, default = _entry(name)
    cfg = (config or default()).copy_and_resolve_references()
    if config_overrides:
        cfg.update_from_flattened_dict(dict(config_overrides))
    return cls(cfg)
