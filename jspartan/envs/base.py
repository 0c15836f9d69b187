"""The state and interface every registered task shares (:mod:`jspartan.envs`).

The shape follows MuJoCo Playground's ``MjxEnv`` (``mujoco_playground/_src/mjx_env.py``)
and Brax's ``envs/base.py``: one scene per call, ``reset(rng) -> State``,
``step(state, action) -> State``, both pure and jittable, batched with ``jax.vmap``
at the edge; the env object holds only static constants. ``step`` after ``done`` keeps
simulating: resetting finished episodes is a wrapper's job (as Brax's ``AutoResetWrapper``).
"""

from __future__ import annotations

from typing import Any

import jax
import ml_collections
from flax import struct

__all__ = ["State", "Env"]


@struct.dataclass
class State:
    """One scene of a task after ``reset`` or ``step``.

    Fields:
      data: the physics state (:class:`sims.env.EnvState` with MJX physics,
        :class:`sims.kinematic_env.KinState` with kinematic physics).
      obs: (observation_size,) float32 observation.
      reward: () float32 reward of the last step (0 after ``reset``).
      done: () float32, 1.0 once the episode has ended (success or time limit).
      metrics: dict of () arrays to log; the same keys after ``reset`` and ``step``.
      info: dict of per-episode task state the next ``step`` reads (and ``rng``).
    """

    data: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)


class Env:
    """A registered task: static constants plus pure ``reset`` and ``step``.

    Subclasses set ``action_size`` and ``observation_size`` and implement ``reset`` and
    ``step``; ``config`` is the task's :func:`default_config`-shaped ConfigDict, read
    into Python constants in ``__init__`` (never traced).
    """

    action_size: int
    observation_size: int

    def __init__(self, config: ml_collections.ConfigDict):
        self.config = config

    def reset(self, rng: jax.Array) -> State:
        raise NotImplementedError

    def step(self, state: State, action: jax.Array) -> State:
        raise NotImplementedError

    @property
    def ctrl_dt(self) -> float:
        """Seconds of simulated time per ``step``."""
        return float(self.physics.ctrl_dt)
