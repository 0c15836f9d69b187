"""The SPARTAN task as the dataset generator sees it (see :mod:`jspartan.data.generate`).

Stored per episode (frames on axis 0, at the control rate ``fps``):
``ring_pos (T,4,3)``, ``ring_quat (T,4,4)``, ``tip (T,2,4)``, ``tip_vel (T,2,4)``,
``grip (T,2)``, ``held (T,2)``, ``phase (T,)``, ``verb (T,2)``, ``target (T,2)``,
``mode (T,2)``, plus ``user ()`` and ``complete ()`` (phase 5 reached).
Labels at the annotation rate are ``frames[::round(fps / label_hz)]`` (see
:func:`jspartan.data.labels.sample_labels`).
"""

from __future__ import annotations

import concurrent.futures
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from common import platforms
from common.errors import UserError
from sims import vocab
from sims.env import PegRingEnv, solver_mode
from sims.mjc_physics import MjcScenes, home_tip, host_state, physics_mode, ring_qpos0
from sims.operator_modes import init_operator
from sims.rollout import (
    episode_end,
    initial_rings,
    next_phase,
    operate,
    rollout_segment,
    rollout_start,
)
from sims.users import BIMANUAL_DEFAULT, PAUSE_PACE, episode_form, sample_users


@functools.lru_cache(maxsize=8)
def make_env(
    substeps: int,
    solver: str = "loops",
    timestep: float | None = None,
    iterations: int | None = None,
    ls_iterations: int | None = None,
) -> PegRingEnv:
    """``timestep`` (s), ``iterations``, ``ls_iterations`` (the solver's caps): MuJoCo options
    over the asset's (None: the asset's)."""
    given = dict(timestep=timestep, iterations=iterations, ls_iterations=ls_iterations)
    for k, v in given.items():
        if v is not None and not v > 0:
            raise UserError(f"sim.{k}={v}: must be positive (the asset's: sims.scene)")
    options = {k: v for k, v in given.items() if v is not None} or None
    return PegRingEnv("spartan", substeps=substeps, solver=solver_mode(solver), options=options)


def env_of(cfg) -> PegRingEnv:
    sim = cfg.sim
    return make_env(
        int(sim.substeps),
        sim.get("solver", "loops"),
        sim.get("timestep"),
        sim.get("iterations"),
        sim.get("ls_iterations"),
    )


def fps(cfg) -> float:
    return 1.0 / env_of(cfg).ctrl_dt


def n_ticks(cfg) -> int:
    return int(round(cfg.sim.episode_s_max * fps(cfg)))


def users_of(cfg):
    return sample_users(
        jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 10**6),
        cfg.users,
        cfg.sim.speed_scale,
        place_miss_scale=cfg.sim.get("place_miss_scale", 1.0),
        bimanual=cfg.sim.get("bimanual", BIMANUAL_DEFAULT),
        pause_scale=cfg.sim.get("pause_scale", 1.0),
        phase_spread=cfg.sim.get("phase_spread", 1.0),
        pause_pace=cfg.sim.get("pause_pace", PAUSE_PACE),
        novice=cfg.sim.get("novice", 0.0),
    )


def episode_key(cfg, i):
    return jax.random.fold_in(jax.random.PRNGKey(cfg.seed), i)


# The key of an episode's form of the day (``sims.users.episode_form``): a fold of the episode
# key apart from the splits that draw its board, operator state and ticks.
_FORM_FOLD = 7


def episode_users(cfg, users, indices):
    """The users of episodes ``indices`` (user ``i % cfg.users``), each in their form of the
    day (``sim.episode_spread``); numpy arrays stacked on the episodes."""
    idx = np.asarray(indices, np.int32)
    picked = jax.tree_util.tree_map(lambda a: np.asarray(a)[idx % cfg.users], users)
    spread = float(cfg.sim.get("episode_spread", 1.0))
    if spread == 0.0:
        return picked
    keys = jax.vmap(lambda i: jax.random.fold_in(episode_key(cfg, i), _FORM_FOLD))(jnp.asarray(idx))
    phase_spread = float(cfg.sim.get("phase_spread", 1.0))
    formed = jax.vmap(lambda u, k: episode_form(u, k, spread, phase_spread))(picked, keys)
    return jax.tree_util.tree_map(np.asarray, formed)


def episode_sharding():
    """Sharding of a batch of episodes over every device of the process group (None if one)."""
    if jax.device_count() == 1:
        return None

    mesh = Mesh(np.asarray(jax.devices()), ("episodes",))
    return NamedSharding(mesh, PartitionSpec("episodes"))


# Simulated seconds per device call of a chunk (progress, early stop). A chunk overruns its
# longest episode by half a segment on average, ~5 s of wall time per 20 s segment for 46
# scenes on an H100 (60 s segments: ~16 s); the host work between calls is milliseconds.
SEGMENT_S = 20.0


def chunk_ended(phase, n_ticks: int, hold_ticks: int) -> bool:
    """True when the ticks run so far (``phase`` (C, t), t < n_ticks) hold every episode's
    end: running more ticks could not change any episode's stored frames."""
    t = phase.shape[1]
    return bool(t < n_ticks and np.all(episode_end(phase, n_ticks, hold_ticks) <= t))


def make_chunk_runner(cfg):
    """Returns ``run(indices (C,), progress=None) -> dict of numpy arrays (C, T, ...)``,
    with the physics that ``sim.physics`` names for the platform's chunk of episodes
    (:func:`sims.mjc_physics.physics_mode`): MJX (below) or MuJoCo C
    (:func:`make_mjc_chunk_runner`).

    A chunk runs in device calls of ``SEGMENT_S`` simulated seconds (two compiles: the
    initial board and one segment; both shared by configs of any episode length and
    users with the same chunk size and segment length) and stops after the segment in
    which every episode of the chunk has ended (phase 5 held for ``hold_s``), so a chunk
    costs its longest episode, not ``episode_s_max``. The frames are those of one
    ``rollout`` of ``n_ticks`` (same keys, same tick function); ``T`` is the ticks run, at
    most ``n_ticks``. ``progress(ticks_done)`` is called after each segment.
    """
    chunk = platforms.dataset_chunk(cfg, platforms.current_platform(), jax.device_count())
    if physics_mode(cfg.sim.get("physics", "mjx"), scenes=chunk) == "mujoco":
        return make_mjc_chunk_runner(cfg)
    env = env_of(cfg)
    users = users_of(cfg)
    n = n_ticks(cfg)
    hold = int(round(float(cfg.sim.hold_s) / env.ctrl_dt))
    seg = min(n, max(1, int(round(SEGMENT_S / env.ctrl_dt))))
    n_seg = -(-n // seg)
    pad = n_seg * seg - n  # ticks past n_ticks run on the last key and are dropped

    def init(i):
        return rollout_start(env, episode_key(cfg, i))

    def segment(user, carry, keys):
        return rollout_segment(env, user, carry, keys)

    # The programs depend on the chunk size (and the segment on ``seg``) only: users and
    # keys are arguments, so configs that differ in episode length or users share compiles.
    init_b = jax.jit(jax.vmap(init))
    segment_b = jax.jit(jax.vmap(segment))
    split_b = jax.jit(jax.vmap(lambda k: jax.random.split(k, n)))  # rollout_init's keys
    shard = episode_sharding()
    compiled = {}  # chunk size -> future of the segment's executable (one device)

    def segment_fn(user, idx, split):
        """Returns a function that gives this chunk's segment program. On one device its XLA
        compile runs in a thread while the initial board compiles and runs (a cold start pays
        the longer of the two, not their sum); traced here, as MJX is patched while tracing
        (``sims.solver_unroll.masked_solver``).
        """
        if split:
            return lambda: segment_b
        c = int(idx.shape[0])
        if c not in compiled:
            carry = jax.eval_shape(lambda i: init_b(i)[0], idx)
            keys = jax.ShapeDtypeStruct((c, seg, 2), jnp.uint32)
            lowered = segment_b.lower(user, carry, keys)
            pool = concurrent.futures.ThreadPoolExecutor(1)
            compiled[c] = pool.submit(lowered.compile)
            pool.shutdown(wait=False)
        return compiled[c].result

    def run(indices, progress=None):
        split = shard is not None and len(indices) % jax.device_count() == 0
        put = (lambda x: jax.device_put(x, shard)) if split else jnp.asarray
        idx = put(np.asarray(indices, np.int32))  # episodes split over devices (SPMD, no comms)
        user = jax.tree_util.tree_map(put, episode_users(cfg, users, indices))
        get_step = segment_fn(user, idx, split)
        carry, k_run = init_b(idx)
        keys = np.asarray(split_b(k_run))
        keys = np.concatenate([keys, np.repeat(keys[:, -1:], pad, axis=1)], axis=1)
        step = get_step()
        parts = []
        for s in range(n_seg):
            carry, frames = step(user, carry, put(keys[:, s * seg : (s + 1) * seg]))
            parts.append(jax.device_get(frames))
            done = min((s + 1) * seg, n)
            if progress is not None:
                progress(done)
            if chunk_ended(np.concatenate([f.phase for f in parts], axis=1)[:, :done], n, hold):
                break
        out = {
            k: np.concatenate([getattr(f, k) for f in parts], axis=1)[:, :done]
            for k in parts[0].__dataclass_fields__
        }
        out["end"] = episode_end(out["phase"], n, hold)
        return out

    return run


def make_mjc_chunk_runner(cfg, workers: int | None = None):
    """The chunk runner of :func:`make_chunk_runner` with MuJoCo C physics
    (:mod:`sims.mjc_physics`): the same episode keys, initial boards, operator, arms and
    labels; the rings stepped by ``mj_step`` in ``workers`` host processes (default: every
    core, at most one per scene; the same bytes with any number). A scene is no longer
    stepped once its episode has ended, and the chunk stops when every episode has (frames
    past an episode's end are not stored), so a chunk costs the sum of its episodes'
    lengths.

    The operator, the arms and the labels run on the host's CPU device whatever JAX's
    default device is: each tick exchanges a few arrays with the physics, and on an
    accelerator the round trips of a per-tick device call cost more than the operator
    (docs/SIMULATOR.md, "Physics")."""
    try:
        host = jax.devices("cpu")[0]
    except RuntimeError:  # JAX_PLATFORMS without cpu: the default device it is
        host = jax.devices()[0]
    with jax.default_device(host):
        return _mjc_chunk_runner(cfg, workers, host)


def _mjc_chunk_runner(cfg, workers, host):

    env = env_of(cfg)
    users = users_of(cfg)
    n = n_ticks(cfg)
    hold = int(round(float(cfg.sim.hold_s) / env.ctrl_dt))
    seg = max(1, int(round(SEGMENT_S / env.ctrl_dt)))
    tip0 = jnp.asarray(home_tip())

    @jax.jit
    @jax.vmap
    def start(i):
        k_init, k_op, k_run = jax.random.split(episode_key(cfg, i), 3)
        ring_pos, ring_yaw = initial_rings(k_init)
        pos, quat = env.mocap_poses(tip0, jnp.ones(2))
        return ring_qpos0(ring_pos, ring_yaw), pos, quat, init_operator(k_op), k_run

    split_b = jax.jit(jax.vmap(lambda k: jax.random.split(k, n)))

    @jax.jit
    @jax.vmap
    def first_half(user, hs, op, phase, key):
        op, action, frame = operate(env, user, hs, op, phase, key)
        return op, frame, env.tick_writes(hs, action)

    @jax.jit
    @jax.vmap
    def second_half(hs, tip, grip, vel, ring_pos, ring_quat, qvel, phase):
        hs = hs.replace(ring_pos=ring_pos, ring_quat=ring_quat, qvel=qvel)
        hs = env.finish_tick(hs, tip, grip, vel)
        return hs, next_phase(hs, phase)

    def run(indices, progress=None):
        with jax.default_device(host):
            return run_on_host(indices, progress)

    def run_on_host(indices, progress):
        idx = np.asarray(indices, np.int32)
        c = len(idx)
        user = jax.tree_util.tree_map(jnp.asarray, episode_users(cfg, users, idx))
        qpos0, mpos, mquat, op, k_run = start(jnp.asarray(idx))
        keys = np.asarray(split_b(k_run))  # (C, n, 2): rollout_init's per-tick keys
        scenes = MjcScenes(env, c, workers or min(platforms.host_cores(), c))
        try:
            scenes.reset(np.asarray(qpos0), np.asarray(mpos), np.asarray(mquat))
            rp, rq, qv = scenes.read()
            hs = jax.vmap(host_state)(jnp.tile(tip0, (c, 1, 1)), rp, rq, qv)
            phase = jnp.zeros(c, jnp.int32)
            end = np.full(c, n, np.int64)  # episode ends known so far
            frames, t = [], 0
            while t < n:
                op, frame, w = first_half(user, hs, op, phase, jnp.asarray(keys[:, t]))
                frames.append(frame)
                w = jax.device_get(w)
                scenes.step(w, active=t < end)
                rp, rq, qv = scenes.read()
                hs, phase = second_half(hs, w["tip"], w["grip"], w["vel"], rp, rq, qv, phase)
                t += 1
                ph = np.asarray(frame.phase)
                end = np.where((ph == 5) & (end == n), np.minimum(t - 1 + hold, n), end)
                if progress is not None and (t % seg == 0 or t == n):
                    progress(t)
                if np.all(end <= t):
                    break
        finally:
            scenes.close()
        frames = jax.device_get(frames)
        out = {
            k: np.stack([getattr(f, k) for f in frames], axis=1)
            for k in frames[0].__dataclass_fields__
        }
        out["end"] = episode_end(out["phase"], n, hold)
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
