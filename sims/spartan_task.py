"""The SPARTAN task as the dataset generator sees it (see :mod:`sims.generate`).

Stored per episode (frames on axis 0, at the control rate ``fps``):
``ring_pos (T,4,3)``, ``ring_quat (T,4,4)``, ``tip (T,2,4)``, ``tip_vel (T,2,4)``,
``grip (T,2)``, ``held (T,2)``, ``phase (T,)``, ``verb (T,2)``, ``target (T,2)``,
``mode (T,2)``, plus ``user ()`` and ``complete ()`` (phase 5 reached).
Labels at the annotation rate are ``frames[::round(fps / label_hz)]`` (see
:func:`jspartan.data.labels.sample_labels`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from sims import vocab
from sims.env import PegRingEnv
from sims.rollout import rollout
from sims.users import sample_users


@functools.lru_cache(maxsize=8)
def make_env(substeps: int) -> PegRingEnv:
    return PegRingEnv("spartan", substeps=substeps)


def fps(cfg) -> float:
    return 1.0 / make_env(int(cfg.sim.substeps)).ctrl_dt


def n_ticks(cfg) -> int:
    return int(round(cfg.sim.episode_s_max * fps(cfg)))


def users_of(cfg):
    return sample_users(
        jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 10**6),
        cfg.users,
        cfg.sim.speed_scale,
        place_miss_scale=cfg.sim.get("place_miss_scale", 1.0),
    )


def episode_key(cfg, i):
    return jax.random.fold_in(jax.random.PRNGKey(cfg.seed), i)


def episode_sharding():
    """Sharding of a batch of episodes over every device of the process group (None if one)."""
    if jax.device_count() == 1:
        return None
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.asarray(jax.devices()), ("episodes",))
    return NamedSharding(mesh, PartitionSpec("episodes"))


def make_chunk_runner(cfg):
    """Returns ``run(indices (C,)) -> dict of numpy arrays (C, T, ...)`` (one compile)."""
    env = make_env(int(cfg.sim.substeps))
    users = users_of(cfg)
    n, hold = n_ticks(cfg), float(cfg.sim.hold_s)

    def one(i):
        user = jax.tree_util.tree_map(lambda a: a[i % cfg.users], users)
        traj, end = rollout(env, user, jax.random.fold_in(jax.random.PRNGKey(cfg.seed), i), n, hold)
        return traj, end

    batched = jax.jit(jax.vmap(one))
    shard = episode_sharding()

    def run(indices):
        idx = jnp.asarray(indices, jnp.int32)
        if shard is not None and len(indices) % jax.device_count() == 0:
            idx = jax.device_put(idx, shard)  # episodes split over devices (SPMD, no comms)
        traj, end = batched(idx)
        out = {k: np.asarray(getattr(traj, k)) for k in traj.__dataclass_fields__}
        out["end"] = np.asarray(end)
        return out

    return run


_DTYPES = {"held": np.int8, "phase": np.int8, "verb": np.int8, "target": np.int8, "mode": np.int8}


def finish_episode(cfg, i, arrays):
    end = int(arrays.pop("end"))
    out = {}
    for k, v in arrays.items():
        v = v[:end]
        out[k] = v.astype(_DTYPES.get(k, np.float32))
    out["user"] = np.int32(i % cfg.users)
    out["complete"] = np.bool_(np.any(out["phase"] == 5))
    return out


def episode_summary(arrays):
    return {"complete": bool(arrays["complete"])}


def dataset_meta(cfg):
    return {
        "fps": fps(cfg),
        "label_hz": float(cfg.label_hz),
        "vocab": vocab.as_dict(),
    }
